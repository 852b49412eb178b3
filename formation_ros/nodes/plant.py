"""plant: simulates one robot (Paper 1 eq 8 + eq 10), publishing odom and joint_states.

`interface: torque` (default) takes wheel_torques; `interface: velocity` is a velocity base
(core.base, the shape of a ros2_control diff_drive robot): it takes cmd_vel (TwistStamped, or
Twist with cmd_vel_stamped false) within its limits, and reports odometry in its own frame
(`odom_frame`, default <robot>/odom, from `initial_pose` in that frame).
realtime: integrates on a wall-clock timer with the latest command (zero torque once
wheel_torques is older than command_timeout; a stop once cmd_vel is older than cmd_vel_timeout,
by its stamp, or by its receipt when unstamped or stamped zero), ticking at the wall-clock
times (k + sampling_phase) dt.
lockstep: on /clock t_k it publishes the state of t_k, reached by integrating over [t_k-1, t_k)
exactly the command stamped t_k-1 (zero-order hold; a cmd_vel without stamp or stamped zero
counts as the command of the instant the base is at); a re-sent /clock t_k re-publishes the cached
state, or, while the command of t_k-1 is missing, the state of t_k-1, so that the controller
re-sends that command. Where tf2_msgs is installed it also publishes /tf_static and, with each
state, /tf (nodes/scene.LiveTf).

Odometry is ground truth in world, unless given `odom_origin` (then in `odom_frame`, the pose
relative to that origin) or an imperfect odometry (`odometry.*`: drift, noise; nodes.sensing).
"""

import math
from typing import Sequence

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from formation_ros.conversions import (command_from_message, CommandError, Frames,
                                       ns_from_time, velocity_from_twist)
from formation_ros.core.base import BaseResponse
from formation_ros.core.build import plant, PLANT_INTERFACES, PlantConfig
from formation_ros.core.geometry import FramePose, odom_from_world, RobotState
from formation_ros.core.model import (Command, Disturbance, MAX_SPEED, MAX_YAW_RATE, PlantState,
                                      TorqueCommand, VelocityCommand, ZERO_TORQUE)
from formation_ros.core.sensing import OdometrySensor
from formation_ros.core.timing import period_ns, seconds
from formation_ros.drawing import RobotView
from formation_ros.nodes import intra
from formation_ros.nodes.barrier import finish_setup
from formation_ros.nodes.common import declare_common, now_ns, robot_name, run_node, set_sim_time
from formation_ros.nodes.diagnostics import at_limit, NodeDiagnostics
from formation_ros.nodes.qos import qos_of
from formation_ros.nodes.scene import LiveTf
from formation_ros.nodes.sensing import declare_odom_origin, declare_odometry
from formation_ros.params import (build, declare_cmd_vel, declare_float, declare_floats,
                                  declare_int, declare_limits, declare_model, declare_string,
                                  ParameterError)
from formation_ros.topics import CLOCK, CMD_VEL, JOINT_STATES, MAX_WINDOW, ODOM, WHEEL_TORQUES
from formation_ros.wire import (decode_clock, decode_joint_state, JointStateEncoder,
                                OdometryEncoder, WireError)

_WARN_PERIOD = 2.0  # [s] between repeats of one warning
_PHASE_TOLERANCE = 0.1  # [fraction of dt] how late the sampling timer may start on its phase
_PHASE_ATTEMPTS = 10  # then the timer starts however late (a busy start-up)


class PlantNode(Node):
    """One simulated robot."""

    def __init__(self, **node_options: object) -> None:
        super().__init__('plant', **node_options)
        self.lockstep, self.frames, self.joints = declare_common(self)
        dt = declare_float(self, 'dt', 0.01, 'Control period = integration period [s].')
        self.dt_ns = period_ns(dt)
        self.config = self.declare_config(PlantConfig())
        self.velocity = self.config.interface == 'velocity'
        self.plant = build('', plant, config=self.config)
        self.stop = VelocityCommand(0.0, 0.0) if self.velocity else ZERO_TORQUE
        x, y, yaw = declare_floats(self, 'initial_pose', (0.0, 0.0, 0.0),
                                   'Initial base_link pose [x m, y m, yaw rad].', (3,))
        self.command_timeout = declare_float(
            self, 'command_timeout', 0.5, 'realtime: apply zero torque once the latest '
            'wheel_torques is older than this [s].')
        self.sampling_phase = declare_float(
            self, 'sampling_phase', 0.0, 'realtime: tick at the wall-clock times '
            '(k + sampling_phase) dt, k integer: the plants of one computer sample out of phase '
            'when given different phases [fraction of dt].')
        if not all(map(math.isfinite, (x, y, yaw))):
            raise ParameterError(f'initial_pose: must be finite, got {[x, y, yaw]}')
        self.state = PlantState(RobotState(x, y, yaw))
        self.applied = self.stop
        self.declare_odometry()
        self.joint_encoder = JointStateEncoder(self.joints.names)
        self.odom_pub = intra.create_publisher(self, Odometry, ODOM.name, qos_of(ODOM))
        self.joint_pub = intra.create_publisher(self, JointState, JOINT_STATES.name,
                                                qos_of(JOINT_STATES))
        self.live_tf = LiveTf(self, RobotView(robot_name(self), self.config.model.front_offset),
                              self.frames.world, now_ns(self))
        self.diag = NodeDiagnostics(self, self.lockstep)
        self.command_topic = self.resolve_topic_name('cmd_vel' if self.velocity
                                                     else 'wheel_torques')
        self.diag.watch(self.command_topic, None if self.lockstep else (
            self.config.cmd_vel.timeout if self.velocity else self.command_timeout))
        if self.velocity:
            intra.create_subscription(
                self, TwistStamped if self.config.cmd_vel.stamped else Twist, CMD_VEL.name,
                self.on_cmd_vel, qos_of(CMD_VEL), raw=False)
        else:
            intra.create_subscription(self, JointState, WHEEL_TORQUES.name, self.on_command,
                                      qos_of(WHEEL_TORQUES))
        if self.lockstep:
            self.stamp_ns: int | None = None  # stamp of the state last published
            self.next_state: PlantState | None = None  # state of stamp_ns + dt, once integrated
            self.pending_clocks: list[int] = []  # instants published ahead of this plant's
            intra.create_subscription(self, ClockMsg, CLOCK.name, self.on_clock, qos_of(CLOCK))
        else:
            self.command: Command = self.stop
            self.command_time = self.last_tick = now_ns(self)
            self.phase_attempts = 0
            self.alignment: Timer | None = None
            self.schedule_sampling_start(self.until_phase())
        finish_setup(self)

    def declare_odometry(self) -> None:
        """The frame and the imperfections of the odometry this plant publishes."""
        origin = declare_odom_origin(self)
        robot = robot_name(self)
        frame = declare_string(self, 'odom_frame', f'{robot}/odom' if robot else 'odom',
                               'The frame odometry is published in with odom_origin, or by a '
                               'velocity base (a torque plant without origin: world_frame).')
        self.origin = origin or FramePose()
        self.odom_encoder = OdometryEncoder(
            Frames(frame, self.frames.base) if origin or self.velocity else self.frames)
        spec = declare_odometry(self)
        self.sensor = (None if spec.exact
                       else OdometrySensor(spec, self.plant.model, self.state))
        self.measured: tuple[int, bytes] | None = None  # (stamp, odometry) last published

    def odometry(self, stamp_ns: int) -> bytes:
        """The odometry message of the state of stamp_ns (measured once per stamp)."""
        if self.measured is None or self.measured[0] != stamp_ns:
            robot = self.state.robot if self.sensor is None else self.sensor.report(
                self.state, stamp_ns // self.dt_ns)
            self.measured = (stamp_ns, self.odom_encoder.encode(
                odom_from_world(robot, self.origin), stamp_ns))
        return self.measured[1]

    def declare_config(self, d: PlantConfig) -> PlantConfig:
        """The plant's parameters (defaults: core.build.PlantConfig's)."""
        disturbance = build('disturbance_', Disturbance, amplitude=tuple(declare_floats(
            self, 'disturbance_amplitude', d.disturbance.amplitude,
            'Amplitudes of the disturbance [a_v sin(2 pi f t), a_w cos(2 pi f t)] [N, N m].',
            (2,))), frequency=declare_float(self, 'disturbance_frequency',
                                            d.disturbance.frequency,
                                            'Disturbance frequency f [Hz].'))
        interface = declare_string(self, 'interface', d.interface, 'What the robot takes: wheel '
                                   'torques (wheel_torques) or velocities (cmd_vel, a velocity '
                                   'base).', PLANT_INTERFACES)
        return build(
            '', PlantConfig, model=declare_model(self, '', d.model), interface=interface,
            substeps=declare_int(self, 'physics_substeps', d.substeps,
                                 'Integration substeps per control period (RK4 for torque).'),
            disturbance=disturbance, limits=declare_limits(self, d.limits),
            response=build('', BaseResponse, time_constant=declare_float(
                self, 'time_constant', d.response.time_constant, 'velocity base: time '
                'constant T of its first-order response to cmd_vel [s].')),
            cmd_vel=declare_cmd_vel(self, d.cmd_vel))

    def decode(self, data: bytes) -> tuple[int | None, Command]:
        """Stamp and command of a wheel_torques message.

        Zero torque (with a warning) when it is unusable; no stamp when it cannot be read.
        """
        try:
            msg = decode_joint_state(data)
        except WireError as error:
            self.get_logger().warning(f'wheel_torques unreadable ({error}): applying zero torque',
                                      throttle_duration_sec=_WARN_PERIOD)
            return None, ZERO_TORQUE
        try:
            command = command_from_message(msg, self.joints, self.plant.model)
        except CommandError as error:
            self.get_logger().warning(f'wheel_torques refused ({error}): applying zero torque',
                                      throttle_duration_sec=_WARN_PERIOD)
            return msg.stamp_ns, ZERO_TORQUE
        if isinstance(command, VelocityCommand) and self.plant.applied(command) != command:
            self.get_logger().warning(
                f'wheel_torques velocity {list(msg.velocity)} beyond the bound of this plant '
                f'(|v| <= {MAX_SPEED:g} m/s, |ω| <= {MAX_YAW_RATE:g} rad/s): limited',
                throttle_duration_sec=_WARN_PERIOD)
        return msg.stamp_ns, command

    def on_cmd_vel(self, msg: Twist | TwistStamped) -> None:
        """A velocity command: stamp (None: unstamped or zero, i.e. now) and (v, ω)."""
        stamp = ns_from_time(msg.header.stamp) if isinstance(msg, TwistStamped) else 0
        try:
            command = velocity_from_twist(msg)
        except CommandError as error:
            self.get_logger().warning(f'cmd_vel refused ({error}): stopping',
                                      throttle_duration_sec=_WARN_PERIOD)
            command = self.stop
        limits = self.plant.limits
        if limits.exceeded(command.v, command.w, self.plant.model.wheel_radius,
                           self.plant.model.half_track):
            self.get_logger().warning(
                f'cmd_vel (v {command.v:.4g}, ω {command.w:.4g}) beyond the limits of this base '
                f'(|v| <= {limits.max_speed:g} m/s, |ω| <= {limits.max_yaw_rate:g} rad/s, '
                f'wheels <= {limits.max_wheel_speed:g} rad/s): limited',
                throttle_duration_sec=_WARN_PERIOD)
        self.take_command(stamp or None, command)

    def on_command(self, data: bytes) -> None:
        self.take_command(*self.decode(data))

    def take_command(self, stamp: int | None, command: Command) -> None:
        """realtime: the latest command; lockstep: the command of the instant it is at.

        realtime: a torque command ages from its receipt, a velocity command from its stamp
        (diff_drive_controller's rule), or from its receipt without one. lockstep: a velocity
        command without a stamp counts for the instant the base is at.
        """
        if stamp is not None:
            self.diag.received(self.command_topic, stamp if self.lockstep else now_ns(self))
        if not self.lockstep:
            self.command = command
            self.command_time = (stamp if self.velocity and stamp is not None
                                 else now_ns(self))
            return
        if stamp is None and self.velocity:
            stamp = self.stamp_ns
        if stamp != self.stamp_ns or self.next_state is not None:
            return  # a re-sent command, or one for an instant this plant is not at
        self.next_state = self.stepped(command, stamp, self.dt_ns)
        self.applied = command
        if self.pending_clocks:
            self.advance()

    def on_clock(self, data: bytes) -> None:
        stamp = decode_clock(data)
        set_sim_time(self, stamp)
        if self.stamp_ns is None:
            self.stamp_ns = stamp
            self.publish(stamp)
        elif stamp == self.stamp_ns:
            self.publish(stamp)  # idempotent re-send
        elif self.stamp_ns - MAX_WINDOW * self.dt_ns <= stamp < self.stamp_ns or (
                stamp in self.pending_clocks[1:]):
            return  # a re-sent instant this plant has passed, or one it will come to
        elif self.pending_clocks and stamp == self.pending_clocks[0]:
            if self.next_state is None:
                # re-sent while the command of stamp_ns is still missing (lost before every
                # publisher had matched this plant): the state of stamp_ns again makes the
                # controller re-send that instant's outputs
                self.publish(self.stamp_ns)
        elif stamp == (self.pending_clocks[-1] if self.pending_clocks
                       else self.stamp_ns) + self.dt_ns:
            self.pending_clocks.append(stamp)
            if self.next_state is not None and len(self.pending_clocks) == 1:
                self.advance()
        else:
            self.get_logger().error(f'/clock jumped to {seconds(stamp):.6f} s while the plant is '
                                    f'at {seconds(self.stamp_ns):.6f} s (dt mismatch?)')

    def advance(self) -> None:
        """Move to the integrated state and publish it for the first pending clock instant."""
        self.state, self.next_state = self.next_state, None
        self.stamp_ns = self.pending_clocks.pop(0)
        self.publish(self.stamp_ns)
        self.diag.instant(self.stamp_ns, at_limit(self.applied, self.plant.model))

    def until_phase(self) -> int:
        """Time from now to the next sampling instant of this plant's phase [ns]."""
        phase = round(self.sampling_phase * self.dt_ns)
        return (phase - now_ns(self)) % self.dt_ns

    def schedule_sampling_start(self, delay_ns: int) -> None:
        """A one-shot timer that calls start_sampling in delay_ns."""
        timer = self.create_timer(seconds(delay_ns), lambda: self.start_sampling(timer))
        self.alignment = timer

    def start_sampling(self, alignment: Timer) -> None:
        """Start the sampling timer on the phase, or try again at the next one if this is late."""
        if alignment is not self.alignment:
            return  # an event the executor had queued before the one-shot timer was destroyed
        self.alignment = None
        self.destroy_timer(alignment)
        wait = self.until_phase()
        self.phase_attempts += 1
        late = 0 < wait < (1 - _PHASE_TOLERANCE) * self.dt_ns
        if late and self.phase_attempts < _PHASE_ATTEMPTS:
            self.schedule_sampling_start(wait)
            return
        self.last_tick = now_ns(self)
        self.create_timer(seconds(self.dt_ns), self.on_tick)

    def on_tick(self) -> None:
        now = now_ns(self)
        if now - self.last_tick > 1.5 * self.dt_ns:
            self.diag.missed()
        elapsed = min(max(now - self.last_tick, 0), 5 * self.dt_ns)
        self.last_tick = now
        command = self.command
        timeout = self.config.cmd_vel.timeout if self.velocity else self.command_timeout
        if now - self.command_time > timeout * 1e9:
            if command != self.stop:
                self.get_logger().warning(
                    f'no cmd_vel for {timeout} s: stopping' if self.velocity else
                    f'no wheel_torques for {timeout} s: applying zero torque',
                    throttle_duration_sec=_WARN_PERIOD)
            command = self.stop
            if self.diag.heard(self.command_topic):  # before the first command: waiting
                self.diag.timed_out(f'no {self.command_topic} for {timeout} s')
        else:
            self.diag.braking(None)
        self.state = self.stepped(command, now, elapsed)
        self.applied = command
        self.publish(now)
        self.diag.instant(now, at_limit(self.applied, self.plant.model))

    def stepped(self, command: Command, t_ns: int, dt_ns: int) -> PlantState:
        """The state after `command` held over dt from t; the current one if that is not finite.

        The plant limits what it applies (Plant.applied), so only a state or parameters far out
        of range can overflow; that step is refused with a throttled warning.
        """
        state = self.plant.step(self.state, command, seconds(t_ns), seconds(dt_ns))
        if state.robot.is_finite() and math.isfinite(state.left_angle) and math.isfinite(
                state.right_angle):
            return state
        self.get_logger().warning(f'the state after {command} would not be finite: step '
                                  'refused, the state is held', throttle_duration_sec=_WARN_PERIOD)
        return self.state

    def publish(self, stamp_ns: int) -> None:
        robot = self.state.robot
        self.odom_pub.publish(self.odometry(stamp_ns))
        self.live_tf.publish(stamp_ns, robot)
        efforts = (0.0, 0.0)
        if isinstance(self.applied, TorqueCommand):
            applied = self.plant.applied(self.applied)
            efforts = (applied.left, applied.right)
        self.joint_pub.publish(self.joint_encoder.encode(
            stamp_ns, (self.state.left_angle, self.state.right_angle),
            self.plant.model.wheel_rates(robot.v, robot.w), efforts))


def main(args: Sequence[str] | None = None) -> None:
    """Console script entry point."""
    raise SystemExit(run_node(PlantNode, args))


if __name__ == '__main__':
    main()
