"""follower: holds a separation and bearing behind its leader (Paper 1 eqs 21-28, 39-42).

Inputs: its own odom, and its leader's formation/state and wheel_torques (Assumption 5), read from
the leader's namespace (`leader` parameter); of a leader with `leader_actuation` velocity its
formation/accel (the acceleration it commanded) instead of wheel_torques. Outputs each
sampling instant: its command (wheel_torques, or cmd_vel and formation/accel), formation/state
(so it can lead another follower) and formation/target (q_jr of eq 17).
lockstep: computes instant t_k only once all three inputs stamped t_k are in. realtime: runs on
the newest odom sample with the latest leader data, braking while that is older than
leader_timeout.
Reshaping: `separation`, `bearing` and `avoidance.s_d` may be set while it runs (ros2 param set;
checked against ranges.PARAMETERS and the controller, refused with the reason, logged when
accepted), and `events.*` give the scenario's timed slots; either way the set point moves to the
new slot at core.formation.SlotRate's bounded rates.
"""

import math
from typing import Sequence

from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, LaserScan

from formation_ros.conversions import CommandError, torque_from_message
from formation_ros.core.base import ACTUATIONS
from formation_ros.core.build import follower_controller, FollowerConfig
from formation_ros.core.follower import check_reshape, FollowerController, LeaderCommand
from formation_ros.core.formation import Slot, SlotEvent
from formation_ros.core.model import Acceleration
from formation_ros.core.sensing import LeaderLink
from formation_ros.core.timing import period_ns, seconds
from formation_ros.nodes import intra
from formation_ros.nodes.barrier import finish_setup
from formation_ros.nodes.common import now_ns, run_node
from formation_ros.nodes.controller import (ControllerNode, read_state, relayable,
                                            UnusableInput, WARN_PERIOD)
from formation_ros.nodes.lidars import SensedScan
from formation_ros.nodes.qos import qos_of, scan_qos
from formation_ros.nodes.sensing import declare_link
from formation_ros.params import (build, declare_avoidance, declare_float, declare_floats,
                                  declare_follower_gains, declare_model, declare_string,
                                  ParameterError)
from formation_ros.scenario.ranges import PARAMETERS
from formation_ros.topics import FORMATION_ACCEL, FORMATION_STATE, ODOM, SCAN, WHEEL_TORQUES
from formation_ros.wire import (decode_accel, decode_joint_state, decode_laser_scan,
                                LaserScanValues, stamp_ns, WireError)

LIVE = ('separation', 'bearing', 'avoidance.s_d')  # what a running follower lets be set
ScanInput = LaserScanValues | SensedScan  # decoded, or a lidar of this process's own


def in_range(name: str, value: object) -> float:
    """A live parameter's new value, refused (ValueError naming it) outside ranges.PARAMETERS."""
    low, high = PARAMETERS[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name}: must be a number, got {value!r}')
    if not low <= value <= high:
        raise ValueError(f'{name}: must be in [{low:g}, {high:g}], got {value:g}')
    return float(value)


def reshaped(controller: FollowerController,
             changes: dict[str, object]) -> tuple[Slot, float | None]:
    """The goal slot and avoidance distance after a parameter change (ValueError naming it)."""
    reshape = controller.reshape
    values = {name: in_range(name, value) for name, value in changes.items()}
    goal = build('', Slot, separation=values.get('separation', reshape.goal.separation),
                 bearing=values.get('bearing', reshape.goal.bearing))
    s_d = values.get('avoidance.s_d')
    avoidance = controller.avoidance.params if controller.avoidance is not None else None
    try:
        check_reshape(goal, avoidance, s_d)
    except ValueError as error:
        raise ValueError(f'avoidance.{error}' if str(error).startswith('s_d') else str(error)
                         ) from None
    return goal, s_d


def declare_events(node: 'FollowerNode') -> list[SlotEvent]:
    """events.t, .separation, .bearing (and .s_d): the scenario's timed slots, checked."""
    names = ('events.t', 'events.separation', 'events.bearing', 'events.s_d')
    descriptions = ('Times [s] from the start of the run of the slots below.',
                    'Separation L_ijd [m] from each time on.',
                    'Bearing psi_ijd [rad] from each time on.',
                    'Avoidance distance avoidance.s_d [m] from each time on (empty: unchanged).')
    t, separation, bearing, s_d = (declare_floats(node, name, (), description)
                                   for name, description in zip(names, descriptions))
    for name, values in zip(names[1:], (separation, bearing, s_d)):
        if len(values) != len(t) and (values or name != names[3]):
            raise ParameterError(f'{name}: needs one value per events.t ({len(t)}), got '
                                 f'{len(values)}')
    events = []
    for index, when in enumerate(t):
        if not (math.isfinite(when) and when >= 0.0):
            raise ParameterError(f'events.t[{index}]: must be a time >= 0, got {when}')
        try:
            event = SlotEvent(when, Slot(in_range('separation', separation[index]),
                                         in_range('bearing', bearing[index])),
                              in_range('avoidance.s_d', s_d[index]) if s_d else None)
        except ValueError as error:
            raise ParameterError(f'events[{index}]: {error}') from None
        events.append(event)
    return events


def leader_namespace(leader: str, own_namespace: str) -> str:
    """The leader's absolute namespace; refuses an empty name and a robot leading itself."""
    name = leader.strip().strip('/')
    if not name:
        raise ParameterError("leader: must name the leader robot's namespace, e.g. robot1")
    namespace = '/' + name
    if namespace == own_namespace.rstrip('/'):
        raise ParameterError(f"leader: '{leader}' is this robot itself; a robot cannot lead "
                             'itself')
    return namespace


class FollowerNode(ControllerNode):
    """Follower controller node."""

    def __init__(self, **node_options: object) -> None:
        defaults = FollowerConfig()
        super().__init__('follower', defaults, **node_options)
        self.leader_ns = leader_namespace(
            declare_string(self, 'leader', '', "The leader robot's namespace (required)."),
            self.get_namespace())
        slot = build('', Slot, separation=declare_float(
            self, 'separation', defaults.slot.separation, 'Desired separation L_ijd from the '
            "leader's rear axle to this robot's front point [m]; settable while running.",
            read_only=False), bearing=declare_float(
            self, 'bearing', defaults.slot.bearing, 'Desired bearing psi_ijd [rad] (eq 19): pi '
            'is directly behind, +2.094 (120 deg) rear left, -2.094 rear right; settable while '
            'running.', read_only=False))
        self.leader_actuation = declare_string(
            self, 'leader_actuation', defaults.leader_actuation, "The leader's actuation: "
            'torque (read its wheel_torques) or velocity (read its formation/accel).', ACTUATIONS)
        avoidance = declare_avoidance(self, defaults.avoidance)
        self.controller = build('', follower_controller, config=build(
            '', FollowerConfig, **self.shared_config(),
            gains=declare_follower_gains(self, defaults.gains), slot=slot,
            leader_model=declare_model(self, 'leader_model.', self.model),
            leader_actuation=self.leader_actuation, avoidance=avoidance,
            events=tuple(declare_events(self)), reshapeable=True))
        self.watch_law(self.controller.law)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        link = declare_link(self)
        self.link = None if link.perfect else LeaderLink(link)
        self.dt_ns = period_ns(self.dt)
        self.leader_timeout = declare_float(
            self, 'leader_timeout', 0.5, "realtime: brake once the leader's data is older than "
            'this [s].')
        # lockstep: stamp -> [odom, leader state, leader torque(, scan)]
        self.pending: dict[int, list] = {}
        self.inputs = 4 if avoidance else 3
        self.latest: list = [None, None, None]  # realtime: leader state, torque, scan
        self.latest_time: list[int | None] = [None, None]  # [ns] of receipt
        intra.create_subscription(self, Odometry, ODOM.name, self.on_odom, qos_of(ODOM))
        command, command_type = ((FORMATION_ACCEL, AccelStamped)
                                 if self.leader_actuation == 'velocity'
                                 else (WHEEL_TORQUES, JointState))
        self.leader_topics = (f'{self.leader_ns}/{FORMATION_STATE.name}',
                              f'{self.leader_ns}/{command.name}')
        self.leader_input = f'leader {self.leader_ns} {command.name}'  # in warnings
        intra.create_subscription(self, Odometry, self.leader_topics[0],
                                  lambda data: self.on_leader(data, 1), qos_of(FORMATION_STATE))
        intra.create_subscription(self, command_type, self.leader_topics[1],
                                  lambda data: self.on_leader(data, 2), qos_of(command))
        if avoidance:
            intra.create_subscription(self, LaserScan, SCAN.name, self.on_scan,
                                      scan_qos(self.lockstep), local_callback=self.take_scan)
        self.scan_time: int | None = None  # [ns]
        timeout = None if self.lockstep else self.leader_timeout
        self.scan_topic = self.resolve_topic_name('scan')
        for topic in self.leader_topics + ((self.scan_topic,) if avoidance else ()):
            self.diag.watch(topic, timeout)
        if self.lockstep:
            finish_setup(self)
        else:
            finish_setup(self, (self.resolve_topic_name(SCAN.name),), self.awaiting)

    def on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """separation, bearing, avoidance.s_d while running: a new goal for the set point."""
        changes = {p.name: p.value for p in parameters if p.name in LIVE}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            goal, s_d = reshaped(self.controller, changes)
        except ValueError as error:
            self.get_logger().warning(f'parameter change refused: {error}')
            return SetParametersResult(successful=False, reason=str(error))
        self.controller.reshape.retarget(goal.separation, goal.bearing, s_d)
        rate = self.controller.reshape.rate
        self.get_logger().info(
            f'reshape: {", ".join(f"{name} = {value:g}" for name, value in changes.items())}; '
            f'the set point moves to L_ijd = {goal.separation:g} m, psi_ijd = '
            f'{goal.bearing:g} rad at <= {rate.separation:g} m/s, {rate.bearing:g} rad/s')
        return SetParametersResult(successful=True)

    def awaiting(self) -> list[str]:
        """realtime: own odometry and the leader's data until each has arrived once."""
        return super().awaiting() + [topic for topic, received in zip(
            self.leader_topics, self.latest_time) if received is None]

    def control_odometry(self, stamp: int, data: bytes) -> None:
        if self.lockstep:
            self.join(stamp, 0, data)
            return
        now = now_ns(self)
        age = max(math.inf if t is None else (now - t) * 1e-9
                  for t in self.latest_time)
        if math.isinf(age):
            self.get_logger().info(f'waiting for leader {self.leader_ns}: zero command until its '
                                   'data arrives', once=True)
            self.publish_outputs(stamp, self.zero_command(), relayable(data))
            return
        leader = f'leader {self.leader_ns}'
        if age > self.leader_timeout:
            self.inputs_stale(leader, min(self.latest_time))
            self.diag.timed_out(f'{leader} silent for {age:.2f} s')
            self.brake(stamp, data, f'{leader} silent for {age:.2f} s')
            return
        self.inputs_fresh(leader)
        self.control(stamp, data, self.latest[0], self.latest[1], self.fresh_scan())

    def on_leader(self, data: bytes, slot: int) -> None:
        """The leader's formation/state (slot 1) or its command (slot 2), raw."""
        self.diag.received(self.leader_topics[slot - 1],
                           stamp_ns(data) if self.lockstep else now_ns(self))
        if not self.lockstep:
            self.latest[slot - 1] = data
            self.latest_time[slot - 1] = now_ns(self)
            return
        stamp = stamp_ns(data)
        if self.sent_stamp is None or stamp > self.sent_stamp:
            self.join(stamp, slot, data)

    def on_scan(self, data: bytes) -> None:
        """A LaserScan, raw: refused (logged) unless its bytes are one."""
        try:
            scan = decode_laser_scan(data)
        except WireError as error:
            self.get_logger().error(f'{self.scan_topic}: not a LaserScan ({error}): ignored',
                                    throttle_duration_sec=WARN_PERIOD)
            return
        self.take_scan(scan)

    def take_scan(self, scan: ScanInput) -> None:
        """A scan, decoded or as a lidar of this process casts it (lidars.SensedScan)."""
        self.diag.received(self.scan_topic, scan.stamp_ns if self.lockstep else now_ns(self))
        if not self.lockstep:
            self.latest[2], self.scan_time = scan, now_ns(self)
            return
        if self.sent_stamp is None or scan.stamp_ns > self.sent_stamp:
            self.join(scan.stamp_ns, 3, scan)

    def fresh_scan(self) -> ScanInput | None:
        """realtime: the latest scan, unless older than leader_timeout (then nothing is seen)."""
        if self.scan_time is None:
            return None
        age = (now_ns(self) - self.scan_time) * 1e-9
        return self.latest[2] if age <= self.leader_timeout else None

    def join(self, stamp: int, slot: int, msg: object) -> None:
        """lockstep: collect the inputs of one instant; control once all of them are in."""
        inputs = self.pending.setdefault(stamp, [None] * self.inputs)
        inputs[slot] = msg
        if all(item is not None for item in inputs):
            for old in [key for key in self.pending if key <= stamp]:
                del self.pending[old]
            self.control(stamp, *inputs)

    def leader_command(self, data: bytes) -> LeaderCommand:
        """The leader's torque (wheel_torques) or commanded acceleration (formation/accel).

        Raises CommandError or WireError when it cannot be used.
        """
        if self.leader_actuation == 'velocity':
            _, (v_dot, w_dot) = decode_accel(data)
            if not (math.isfinite(v_dot) and math.isfinite(w_dot)):
                raise CommandError(f'accel [{v_dot}, {w_dot}] is not finite')
            return Acceleration(v_dot, w_dot)
        return torque_from_message(decode_joint_state(data), self.joints,
                                   self.controller.leader_model)

    def control(self, stamp: int, odom: bytes, leader_state: bytes, leader_torque: bytes,
                scan_msg: ScanInput | None = None) -> None:
        """Control one instant from the raw odometry and leader messages (through the link)."""
        if self.link is not None:
            leader_state, leader_torque = self.link.deliver(stamp // self.dt_ns,
                                                            (leader_state, leader_torque))
        try:
            own = self.own_state(odom)
            leader = read_state(leader_state, f'leader {self.leader_ns} state')
            torque = self.leader_command(leader_torque)
        except UnusableInput as error:
            self.brake(stamp, odom, str(error))
            return
        except (CommandError, WireError) as error:
            self.brake(stamp, odom, f'{self.leader_input} unusable ({error})')
            return
        try:
            scan = scan_msg.scan() if scan_msg is not None else None
        except ValueError as error:
            self.get_logger().warning(f'scan ignored ({error})', throttle_duration_sec=WARN_PERIOD)
            scan = None
        output = self.controller.update(own, leader, torque, scan, seconds(stamp))
        inputs = {'odometry': own, f'leader {self.leader_ns} state': leader,
                  self.leader_input: torque}
        self.publish_outputs(stamp, output.command, odom, [
            self.target(output.target, stamp),
            *self.learning(self.controller.law, stamp, inputs)], inputs)


def main(args: Sequence[str] | None = None) -> None:
    """Console script entry point."""
    raise SystemExit(run_node(FollowerNode, args))


if __name__ == '__main__':
    main()
