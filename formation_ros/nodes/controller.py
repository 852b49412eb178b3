"""What the leader and follower nodes share: outputs, safety and the lockstep bookkeeping.

Each sampling instant a controller publishes, in this order, its command (actuation torque:
wheel_torques; actuation velocity: cmd_vel, then formation/accel), formation/state (the odometry
it measured and used, Assumption 5) and its extras, all stamped with the instant (cmd_vel with
the node clock, zero, or no stamp: cmd_vel_stamp, cmd_vel_stamped). In
lockstep it keeps the last instant's messages and re-publishes them when its odometry of that
instant arrives again (the orchestrator's idempotent re-send). In realtime a watchdog brakes (zero
command) with a throttled warning when odometry goes stale; once a stale input is fresh again the
gap is marked on formation/stale (sensor_msgs/TimeReference: time_ref its newest sample before
the gap, header.stamp when a fresh one came, source the input), which the recorder keeps.

Nothing non-finite is published: a command that would not be finite (huge finite inputs overflow)
becomes a zero command with a warning naming the input of largest magnitude, and the odometry of
an instant is relayed as formation/state only when it holds a finite state.

Odometry in a robot's own frame (parameter `odom_origin`, nodes.sensing) is turned into world as
it is read, and formation/state carries it in world, so that followers need no leader's origin.
"""

from dataclasses import fields
import math
from typing import Mapping, Sequence

from geometry_msgs.msg import AccelStamped, PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64MultiArray, UInt64

from formation_ros.conversions import effort_array_message, time_from_ns
from formation_ros.core.base import ACTUATIONS
from formation_ros.core.build import ControllerConfig
from formation_ros.core.control import CONTROL_MODES
from formation_ros.core.geometry import FramePose, RobotState, world_from_odom
from formation_ros.core.law import TorqueLaw
from formation_ros.core.model import Command, TorqueCommand, VelocityCommand, ZERO_TORQUE
from formation_ros.core.nn import NNTorque
from formation_ros.core.timing import period_ns
from formation_ros.nodes import intra
from formation_ros.nodes.common import declare_common, now_ns, set_sim_time
from formation_ros.nodes.diagnostics import at_limit, NodeDiagnostics
from formation_ros.nodes.qos import qos_of
from formation_ros.nodes.sensing import declare_odom_origin
from formation_ros.params import (declare_bool, declare_cmd_vel, declare_float, declare_limits,
                                  declare_model, declare_nn, declare_string)
from formation_ros.topics import (CMD_VEL, DROPPED, EFFORT_COMMANDS, FORMATION_ACCEL,
                                  FORMATION_STATE, FORMATION_TARGET, NN_WEIGHTS, ODOM, STALE,
                                  START, WHEEL_TORQUES)
from formation_ros.wire import (command_values, decode_clock, decode_odometry, encode_command,
                                encode_twist,
                                JointStateEncoder, OdometryEncoder, PlanarTwistEncoder,
                                PoseStampedEncoder, stamp_ns, WeightsEncoder, WireError)

WARN_PERIOD = 2.0  # [s] between repeats of one warning
CATCH_UP = 0.0  # [s] realtime: the catch-up timer runs once the samples delivered are taken


class ControllerNode(Node):
    """Base of the leader and follower nodes."""

    def __init__(self, name: str, defaults: ControllerConfig, **node_options: object) -> None:
        super().__init__(name, **node_options)
        self.lockstep, self.frames, self.joints = declare_common(self)
        self.mode = declare_string(self, 'mode', defaults.mode,
                                   'Controller mode: computed torque with known dynamics '
                                   '(Paper 1), perfect velocity tracking (kinematic), the NN '
                                   'law (Paper 2) or its baseline case1.', CONTROL_MODES)
        self.actuation = declare_string(
            self, 'actuation', defaults.actuation, 'What it commands: wheel torques on '
            'wheel_torques, or velocities on cmd_vel with its commanded acceleration on '
            'formation/accel (the kinematic layer only).', ACTUATIONS)
        self.model = declare_model(self, '', defaults.model)
        self.dt = declare_float(self, 'dt', defaults.dt, 'Control period [s]: the nn mode '
                                'integrates its weight tuning over it.')
        self.nn = declare_nn(self, defaults.nn)
        self.limits = declare_limits(self, defaults.limits)
        self.cmd_vel = declare_cmd_vel(self, defaults.cmd_vel)
        self.odom_timeout = declare_float(self, 'odom_timeout', 0.5,
                                          'realtime: brake once odometry is older than this [s].')
        self.odom_origin = declare_odom_origin(self) or FramePose()
        self.diag = NodeDiagnostics(self, self.lockstep)
        self.odom_topic = self.resolve_topic_name('odom')
        self.diag.watch(self.odom_topic, None if self.lockstep else self.odom_timeout)
        self.state_encoder = OdometryEncoder(self.frames)  # formation/state in world
        self.torque_encoder = JointStateEncoder(self.joints.names)
        self.target_encoder = PoseStampedEncoder(self.frames.world)
        self.twist_encoder = PlanarTwistEncoder(self.frames.base)  # cmd_vel, formation/accel
        if self.actuation == 'velocity':
            self.command_pub = intra.create_publisher(
                self, TwistStamped if self.cmd_vel.stamped else Twist, CMD_VEL.name,
                qos_of(CMD_VEL))
            self.accel_pub = intra.create_publisher(self, AccelStamped, FORMATION_ACCEL.name,
                                                    qos_of(FORMATION_ACCEL))
        else:
            self.command_pub = intra.create_publisher(self, JointState, WHEEL_TORQUES.name,
                                                      qos_of(WHEEL_TORQUES))
        self.target_pub = intra.create_publisher(self, PoseStamped, FORMATION_TARGET.name,
                                                 qos_of(FORMATION_TARGET))
        self.state_pub = intra.create_publisher(self, Odometry, FORMATION_STATE.name,
                                                qos_of(FORMATION_STATE))
        self.effort_pub: intra.AnyPublisher | None = None
        if declare_bool(self, 'publish_effort_array', False,
                        'Also publish [tau_left, tau_right] as std_msgs/Float64MultiArray on '
                        "effort_commands (remap to a JointGroupEffortController's ~/commands)."):
            self.effort_pub = intra.create_publisher(self, Float64MultiArray,
                                                     EFFORT_COMMANDS.name,
                                                     qos_of(EFFORT_COMMANDS))
        self.sent_stamp: int | None = None
        self.sent: list[tuple[intra.AnyPublisher, object]] = []
        self.last_odom_time: int | None = None  # [ns]; none yet: waiting, not braking
        self.braking = False
        self.rejected = 0  # instants whose inputs the torque law refused, so far
        self.wait_for_start = declare_bool(
            self, 'wait_for_start', False, 'realtime: zero commands until the orchestrator '
            'publishes the start of the run on /formation/start; the reference time runs from '
            'it (set by formation run).')
        self.start_ns: int | None = None  # realtime, wait_for_start: the run's start [ns]
        self.backlog: bytes | None = None  # realtime: the newest stale odometry, to control
        self.dropped = self.dropped_reported = 0  # realtime: stale odometry samples dropped
        if not self.lockstep:
            self.stale_ns = period_ns(self.dt)
            self.catch_up = self.create_timer(CATCH_UP, self.control_backlog, autostart=False)
            self.dropped_pub = self.create_publisher(UInt64, DROPPED.name, qos_of(DROPPED))
            self.stale_pub = self.create_publisher(TimeReference, STALE.name, qos_of(STALE))
            self.stale_since: dict[str, int] = {}  # stale input -> its newest sample's time
            if self.wait_for_start:
                self.create_subscription(Clock, START.name, self.on_start, qos_of(START),
                                         raw=True)
            self.create_timer(self.odom_timeout / 2.0, self.watchdog)

    def shared_config(self) -> dict:
        """The ControllerConfig fields this node declared (core.build), by name."""
        return {'model': self.model, 'mode': self.mode, 'actuation': self.actuation,
                'dt': self.dt, 'nn': self.nn, 'limits': self.limits, 'cmd_vel': self.cmd_vel}

    def watch_law(self, law: TorqueLaw) -> None:
        """The nn mode's law also publishes its weights (formation/nn_weights)."""
        if isinstance(law, NNTorque):
            self.weights_pub = intra.create_publisher(self, JointState, NN_WEIGHTS.name,
                                                      qos_of(NN_WEIGHTS))
            self.weights_encoder = WeightsEncoder(law.weights.shape)

    def learning(self, law: TorqueLaw, stamp_ns: int,
                 inputs: Mapping[str, object]) -> list[tuple[intra.AnyPublisher, object]]:
        """formation/nn_weights of this instant (nn mode only; see wire.WeightsEncoder).

        Warns (throttled) when the law refused this instant's `inputs` (name -> dataclass).
        """
        if law.rejected > self.rejected:
            self.diag.refused()
            self.rejected = law.rejected
            self.get_logger().warning(f'{self.mode} law input not finite, from '
                                      f'{largest_input(inputs)}: braking (zero torque)',
                                      throttle_duration_sec=WARN_PERIOD)
        if not isinstance(law, NNTorque):
            return []
        self.diag.weights(law.weight_norm, law.bound_exceeded)
        if law.bound_exceeded:
            self.get_logger().warning(f'NN weight norm {law.weight_norm:.3g} exceeds its bound '
                                      f'{law.weight_bound:.3g}', throttle_duration_sec=WARN_PERIOD)
        return [(self.weights_pub, self.weights_encoder.encode(law.weights, stamp_ns))]

    def zero_command(self) -> Command:
        """The braking command of this mode's actuation interface."""
        return (VelocityCommand(0.0, 0.0) if self.mode == 'kinematic'
                or self.actuation == 'velocity' else ZERO_TORQUE)

    def already_handled(self, stamp_ns: int) -> bool:
        """lockstep: True for an instant already controlled, whose outputs are then re-sent."""
        if not self.lockstep or self.sent_stamp is None or stamp_ns > self.sent_stamp:
            return False
        if stamp_ns == self.sent_stamp:
            for publisher, msg in self.sent:
                publisher.publish(msg)
        return True

    def on_odom(self, data: bytes) -> None:
        """An odometry sample (raw): control its instant; in realtime the newest sample only.

        realtime: a sample older than a period when it arrives has a successor on its way (the
        plant publishes every dt), so it waits until the samples delivered meanwhile are taken
        (control_backlog), and only the newest of them is controlled; the others are dropped
        and counted. After a stall the reliable queues deliver up to 100 old samples at once,
        which would otherwise each be acted on.
        """
        stamp = stamp_ns(data)
        if self.lockstep:
            if not self.already_handled(stamp):
                self.note_odometry(stamp)
                self.control_odometry(stamp, data)
            return
        stale = now_ns(self) - stamp > self.stale_ns
        if self.backlog is not None:
            self.dropped += 1
        elif stale:
            self.catch_up.reset()
        if stale:
            self.backlog = data
            return
        self.backlog = None
        self.control_newest(stamp, data)

    def control_backlog(self) -> None:
        """realtime: control the newest of the stale samples taken since the wake-up."""
        self.catch_up.cancel()
        data, self.backlog = self.backlog, None
        if data is not None:
            self.control_newest(stamp_ns(data), data)

    def control_newest(self, stamp: int, data: bytes) -> None:
        """realtime: control the newest odometry sample; zero until the start of the run."""
        self.note_odometry(stamp)
        if self.wait_for_start and (self.start_ns is None or stamp < self.start_ns):
            self.get_logger().info(f'waiting for the start of the run on {START.name}: zero '
                                   'command until then', once=True)
            self.publish_outputs(stamp, self.zero_command(), data)
        else:
            self.control_odometry(stamp, data)
        if self.dropped != self.dropped_reported:
            self.get_logger().warning(f'{self.dropped} stale odometry samples dropped so far (a '
                                      'newer one had arrived): acting on the newest only',
                                      throttle_duration_sec=WARN_PERIOD)
            self.diag.missed(self.dropped - self.dropped_reported)
            self.dropped_reported = self.dropped
            self.dropped_pub.publish(UInt64(data=self.dropped))

    def control_odometry(self, stamp_ns: int, data: bytes) -> None:
        """Control the instant of a fresh odometry sample (raw); the subclass' law."""
        raise NotImplementedError

    def on_start(self, data: bytes) -> None:
        """realtime: the orchestrator released the barrier at this time (rosgraph_msgs/Clock)."""
        self.start_ns = decode_clock(data)
        self.get_logger().info('the run has started')

    def awaiting(self) -> list[str]:
        """realtime: the inputs with no sample yet (the start-up barrier waits for them)."""
        return [] if self.last_odom_time is not None else [self.resolve_topic_name(ODOM.name)]

    def destroy_node(self) -> None:
        if self.dropped:
            self.get_logger().info(f'{self.dropped} stale odometry samples dropped in all')
        super().destroy_node()

    def note_odometry(self, stamp_ns: int) -> None:
        """Fresh odometry of instant stamp_ns arrived: lockstep sim time, realtime watchdog."""
        if self.lockstep:
            set_sim_time(self, stamp_ns)
        self.last_odom_time = now_ns(self)
        self.diag.received(self.odom_topic, self.last_odom_time)
        if self.braking:
            self.braking = False
            self.get_logger().info('odometry is back: controlling again')
            self.inputs_fresh('odometry')

    def inputs_stale(self, what: str, since_ns: int) -> None:
        """realtime: braking for want of `what`, whose newest sample came at since_ns."""
        self.stale_since.setdefault(what, since_ns)

    def inputs_fresh(self, what: str) -> None:
        """realtime: `what` is fresh again; a gap it had is marked on formation/stale."""
        since = self.stale_since.pop(what, None)
        if since is None:
            return
        now = now_ns(self)
        mark = TimeReference(time_ref=time_from_ns(since), source=what)
        mark.header.stamp = time_from_ns(now)
        self.stale_pub.publish(mark)
        self.get_logger().info(f'{what} fresh again after a gap of {(now - since) * 1e-9:.2f} s')

    def own_state(self, odom: bytes) -> RobotState:
        """The finite state of own odometry (raw) in world; raises UnusableInput."""
        return world_from_odom(read_state(odom, 'odometry'), self.odom_origin)

    def in_world(self, odom: bytes) -> bytes | None:
        """formation/state of own odometry (raw): the message itself when in world.

        In another frame the state re-encoded in world; None when it is not finite.
        """
        if self.odom_origin.is_identity:
            return odom
        try:
            return self.state_encoder.encode(self.own_state(odom), stamp_ns(odom))
        except UnusableInput:
            return None

    def command_messages(self, command: Command,
                         stamp_ns: int) -> list[tuple[intra.AnyPublisher, object]]:
        """The command's messages: wheel_torques, or cmd_vel and formation/accel."""
        if self.actuation == 'velocity':
            stamp = None if not self.cmd_vel.stamped else (
                0 if self.cmd_vel.stamp == 'zero' else now_ns(self))
            twist = (encode_twist(command) if stamp is None
                     else self.twist_encoder.encode(command.v, command.w, stamp))
            return [(self.command_pub, twist),
                    (self.accel_pub, self.twist_encoder.encode(command.v_dot, command.w_dot,
                                                               stamp_ns))]
        messages = [(self.command_pub, encode_command(self.torque_encoder, command, stamp_ns,
                                                      self.model))]
        if self.effort_pub is not None and isinstance(command, TorqueCommand):
            messages.append((self.effort_pub, effort_array_message(command)))
        return messages

    def publish_outputs(self, stamp_ns: int, command: Command, odom: bytes | None,
                        extras: Sequence[tuple[intra.AnyPublisher, object]] = (),
                        inputs: Mapping[str, object] | None = None,
                        braking: str | None = None) -> None:
        """Publish wheel_torques, formation/state and extras for one instant, in that order.

        formation/state is `odom`, the odometry used, as it was received (none when None). A
        command whose wheel_torques values are not finite is replaced by the zero command, without
        extras, and a throttled warning names the largest of `inputs` (name -> dataclass).
        `braking`: why this instant's command is a brake (diagnostics).
        """
        values = command_values(command, self.model)
        self.diag.braking(braking)
        if not all(map(math.isfinite, values)):
            topic = 'cmd_vel' if self.actuation == 'velocity' else 'wheel_torques'
            self.diag.refused()
            self.get_logger().warning(
                f'{topic} {list(values)} not finite, from {largest_input(inputs or {})}: '
                'braking (zero command)', throttle_duration_sec=WARN_PERIOD)
            command, extras = self.zero_command(), ()
        messages = self.command_messages(command, stamp_ns)
        state = self.in_world(odom) if odom is not None else None
        if state is not None:
            messages.append((self.state_pub, state))
        messages.extend(extras)
        for publisher, msg in messages:
            publisher.publish(msg)
        self.sent_stamp, self.sent = stamp_ns, messages
        self.diag.instant(stamp_ns, at_limit(command, self.model))

    def target(self, pose: tuple[float, float, float],
               stamp_ns: int) -> tuple[intra.AnyPublisher, object]:
        """formation/target of this instant, for publish_outputs' extras."""
        return (self.target_pub, self.target_encoder.encode(pose, stamp_ns))

    def brake(self, stamp_ns: int, odom: bytes, reason: str) -> None:
        """Publish a zero command for this instant and say why (throttled)."""
        self.get_logger().warning(f'{reason}: braking (zero command)',
                                  throttle_duration_sec=WARN_PERIOD)
        self.publish_outputs(stamp_ns, self.zero_command(), relayable(odom), braking=reason)

    def watchdog(self) -> None:
        if self.last_odom_time is None:
            return
        now = now_ns(self)
        age = (now - self.last_odom_time) * 1e-9
        if age <= self.odom_timeout:
            return
        self.diag.timed_out(f'no odometry for {age:.2f} s')
        self.braking = True
        self.inputs_stale('odometry', self.last_odom_time)
        self.get_logger().warning(f'no odometry for {age:.2f} s: braking (zero command)',
                                  throttle_duration_sec=WARN_PERIOD)
        for publisher, msg in self.command_messages(self.zero_command(), now):
            publisher.publish(msg)


class UnusableInput(ValueError):
    """An input a controller cannot use this instant; the message says which and why."""


def largest_input(inputs: Mapping[str, object]) -> str:
    """'<input> <field> = <value>' of the input value of largest magnitude (what overflowed)."""
    candidates = [(abs(getattr(item, field.name)), name, field.name, getattr(item, field.name))
                  for name, item in inputs.items() if item is not None
                  for field in fields(item)]
    if not candidates:
        return 'no input'
    _, name, field, value = max(candidates, key=lambda candidate: candidate[0])
    return f'{name} {field} = {value:.6g}'


def read_state(data: bytes, what: str) -> RobotState:
    """The finite planar state of a raw Odometry message; raises UnusableInput naming `what`."""
    try:
        _, state = decode_odometry(data)
    except WireError as error:
        raise UnusableInput(f'{what} unreadable ({error})') from None
    if not state.is_finite():
        values = ((field.name, getattr(state, field.name)) for field in fields(state))
        bad = ', '.join('orientation (not a finite unit quaternion)' if name == 'yaw'
                        else f'{name} {value}' for name, value in values
                        if not math.isfinite(value))
        raise UnusableInput(f'{what} is not finite: {bad}')
    return state


def relayable(odom: bytes) -> bytes | None:
    """The odometry bytes if they hold a finite state (formation/state relays them), else None."""
    try:
        read_state(odom, 'odometry')
    except UnusableInput:
        return None
    return odom
