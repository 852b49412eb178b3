"""`formation run --layout core`: the pure core steps the team, and writes the graph's bag.

No ROS client at all (rclpy is never imported): core.team.TeamSimulation steps the scenario in
one loop, and each instant's messages are packed by formation_ros.wire exactly as the nodes
pack them, then written to a rosbag2 bag with the recorder's writer, log time = stamp. In
lockstep the graph publishes at instant t_k (k = 0 .. steps - 1):

- /clock t_k (the orchestrator);
- per robot: odom and joint_states (the plant: the state of t_k, as its odometry measures it
  and in its odometry frame, the wheel angles and rates, the effort applied over
  [t_k-1, t_k), clamped as the plant applies it); the command (wheel_torques, or cmd_vel and
  formation/accel), formation/state (the odometry used, in world), formation/target (a leader's
  cart, a follower's slot point q_jr) and, nn mode, formation/nn_weights (Ŵ after the instant's
  tuning step), all from the controller; scan from the robot's obstacle_sensor where a lidar
  runs;
- /formation/obstacles: the obstacles at t_k, moved by the detections of earlier instants;
- what the recorder draws of these (drawing.Drawing, fed the same messages): /tf_static, /tf,
  /formation/scene and each robot's path.

So the bag holds the same topics, and per topic and stamp the same CDR bytes, as a lockstep bag
of the node graph (test_core_run compares them message by message), with one exception:
/diagnostics, each node's report on its own inputs, counters and timeouts (nodes/diagnostics),
which has no node to report here. It differs also in what carries no data: the order of the
messages across topics (the graph's is the order of arrival at the recorder) and so the chunk
boundaries of the MCAP file, the order of the topics in metadata.yaml and the QoS profiles it
lists (here each topic's, topics.py). The metrics, the table, summary.json and the exit codes
are the graph's: the same ScenarioMetrics is fed with the same states. Realtime is a property of
the graph: a realtime scenario runs here in lockstep (the core has no wall clock), and the
result says so (its clock, in the table's first line and summary.json).
"""

import math
import os
from pathlib import Path
import sys
import time

from rosbags.interfaces import (Connection, Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)

from formation_ros import topics
from formation_ros.bag.definitions import type_definition
from formation_ros.bag.writer import BagWriter
from formation_ros.conversions import Frames, WheelJoints
from formation_ros.core.base import CmdVel
from formation_ros.core.geometry import odom_from_world, world_from_odom
from formation_ros.core.model import (Command, PlantState, TorqueCommand, VelocityCommand,
                                      ZERO_TORQUE)
from formation_ros.core.nn import NNTorque
from formation_ros.core.team import StepRecord, TeamMember, TeamSimulation
from formation_ros.core.timing import seconds
from formation_ros.drawing import Drawing, RobotView, SceneParams
from formation_ros.orchestrator.processes import resident_bytes
from formation_ros.orchestrator.results import (check_run_dir, default_run_dir, keep_scenario,
                                                make_run_dir, progress_line, RunOptions,
                                                RunResult, RunSetupError, ScenarioMetrics,
                                                StopFlag, write_summary)
from formation_ros.scenario.model import RobotSpec, Scenario
from formation_ros.topics import (CLOCK, CMD_VEL, DIAGNOSTICS, FORMATION_ACCEL, FORMATION_STATE,
                                  FORMATION_TARGET, JOINT_STATES, NN_WEIGHTS, OBSTACLES, ODOM,
                                  SCAN, Topic, WHEEL_TORQUES)
from formation_ros.wire import (command_values, decode_odometry, decode_pose_stamped,
                                encode_clock, encode_command, JointStateEncoder,
                                LaserScanEncoder, ObstaclesEncoder, OdometryEncoder,
                                PlanarTwistEncoder, PoseStampedEncoder, WeightsEncoder)

_PROGRESS_PERIOD = 0.5  # [s] on a terminal; 10x that otherwise
WORLD_FRAME = 'world'  # the nodes' default frames and joint names (nodes.common)
JOINTS = WheelJoints('left_wheel_joint', 'right_wheel_joint')
# /diagnostics: each node's report on itself; no node runs here (see the module's docstring)
NOT_RECORDED = (DIAGNOSTICS.name,)
_INFINITE = QosTime(9223372036, 854775807)  # rmw's infinite duration, as discovery reports it
Message = tuple[str, bytes]  # (topic, CDR bytes)


def offered_qos(qos: topics.Qos) -> Qos:
    """A topic's QoS as the recorder reads a publisher's from discovery (no history, no depth)."""
    return Qos(QosHistory.UNKNOWN, 0, QosReliability[qos.reliability.upper()],
               QosDurability[qos.durability.upper()], _INFINITE, _INFINITE,
               QosLiveliness.AUTOMATIC, _INFINITE, False)


class _Robot:
    """One robot's plant, controller and sensor nodes, as far as what they publish."""

    def __init__(self, member: TeamMember, spec: RobotSpec) -> None:
        self.member, self.spec = member, spec
        name = member.name
        base = f'{name}/base_link'
        self.origin = spec.odom_origin
        velocity = spec.actuation == 'velocity'
        self.odom = OdometryEncoder(Frames(f'{name}/odom', base)
                                    if not self.origin.is_identity or velocity
                                    else Frames(WORLD_FRAME, base))
        self.state = OdometryEncoder(Frames(WORLD_FRAME, base))  # formation/state in world
        self.joints = JointStateEncoder(JOINTS.names)
        self.target = PoseStampedEncoder(WORLD_FRAME)
        self.twist = PlanarTwistEncoder(base) if velocity else None
        self.stamped_cmd_vel = spec.cmd_vel == CmdVel()  # what the recorder records
        self.scan = LaserScanEncoder(f'{name}/front_point')
        law = member.controller.law
        self.nn = law if isinstance(law, NNTorque) else None
        self.weights = WeightsEncoder(law.weights.shape) if self.nn is not None else None
        # the command the plant integrated last (at first its stop)
        self.applied: Command = VelocityCommand(0.0, 0.0) if velocity else ZERO_TORQUE

    def topic(self, kind: Topic) -> str:
        return f'/{self.member.name}/{kind.name}'

    def plant_messages(self, stamp: int, measured, plant_state: PlantState) -> list[Message]:
        """The plant's odom and joint_states of the state of the instant."""
        plant = self.member.plant
        robot = plant_state.robot
        odom = self.odom.encode(odom_from_world(measured, self.origin), stamp)
        applied = (plant.applied(self.applied) if isinstance(self.applied, TorqueCommand)
                   else ZERO_TORQUE)
        return [(self.topic(ODOM), odom),
                (self.topic(JOINT_STATES), self.joints.encode(
                    stamp, (plant_state.left_angle, plant_state.right_angle),
                    plant.model.wheel_rates(robot.v, robot.w), (applied.left, applied.right)))]

    def controller_messages(self, stamp: int, record: StepRecord, odom: bytes) -> list[Message]:
        """The controller's messages of the instant, in its order (nodes/controller)."""
        output = record.outputs[self.member.name]
        command = output.command
        model = self.member.controller.model
        finite = all(map(math.isfinite, command_values(command, model)))
        if not finite:  # as the controller node: a zero command, and no extras
            command = (VelocityCommand(0.0, 0.0) if self.spec.mode == 'kinematic'
                       or self.twist is not None else ZERO_TORQUE)
        out = self.command_messages(command, stamp)
        out.append((self.topic(FORMATION_STATE), odom if self.origin.is_identity
                    else self.state.encode(world_from_odom(decode_odometry(odom)[1],
                                                           self.origin), stamp)))
        if finite:
            reference = getattr(output, 'reference', None)
            target = ((reference.x, reference.y, reference.yaw) if reference is not None
                      else output.target)
            out.append((self.topic(FORMATION_TARGET), self.target.encode(target, stamp)))
            if self.nn is not None:
                out.append((self.topic(NN_WEIGHTS), self.weights.encode(self.nn.weights, stamp)))
        self.applied = command
        return out

    def command_messages(self, command: Command, stamp: int) -> list[Message]:
        """wheel_torques, or cmd_vel (the default TwistStamped only) and formation/accel."""
        if self.twist is None:
            return [(self.topic(WHEEL_TORQUES), encode_command(
                self.joints, command, stamp, self.member.controller.model))]
        accel = (self.topic(FORMATION_ACCEL), self.twist.encode(command.v_dot, command.w_dot,
                                                                stamp))
        if not self.stamped_cmd_vel:
            return [accel]
        return [(self.topic(CMD_VEL), self.twist.encode(command.v, command.w, stamp)), accel]


class _Bag:
    """The bag of a core run: a connection per topic at its first message, as the recorder."""

    def __init__(self, path: Path, kinds: dict[str, Topic]) -> None:
        self.writer = BagWriter(path)
        self.writer.open()
        self.kinds = kinds
        self.connections: dict[str, Connection] = {}

    def write(self, topic: str, stamp: int, data: bytes) -> None:
        connection = self.connections.get(topic)
        if connection is None:
            kind = self.kinds[topic]
            definition = type_definition(kind.msgtype)
            connection = self.connections[topic] = self.writer.add_connection(
                topic, kind.msgtype, msgdef=definition.msgdef, rihs01=definition.rihs01,
                offered_qos_profiles=[offered_qos(kind.qos)])
        self.writer.write(connection, stamp, data)

    def close(self) -> None:
        self.writer.close()


def recorded_kinds(scenario: Scenario, published: list[str]) -> dict[str, Topic]:
    """Topic name -> Topic of what the recorder writes of the published topics, drawn ones too."""
    robot_kinds = {topic.name: topic for topic in topics.RECORDED_ROBOT_TOPICS}
    kinds = {CLOCK.name: CLOCK, OBSTACLES.name: OBSTACLES, topics.TF.name: topics.TF,
             topics.TF_STATIC.name: topics.TF_STATIC, topics.SCENE.name: topics.SCENE}
    for name in published:
        if name not in kinds and name not in NOT_RECORDED:
            kinds[name] = robot_kinds[name.split('/', 2)[2]]
    kinds.update({f'/{robot.name}/{topics.PATH.name}': topics.PATH for robot in scenario.robots})
    return kinds


def scene_views(scenario: Scenario) -> list[RobotView]:
    """The robots as the recorder's parameters describe them (orchestrator.graph)."""
    return [RobotView(robot.name, robot.model.front_offset, robot.leader or '',
                      (robot.odom_origin.x, robot.odom_origin.y, robot.odom_origin.yaw))
            for robot in scenario.robots]


def run_core(scenario: Scenario, options: RunOptions = RunOptions(layout='core')) -> RunResult:
    """Step the scenario with the pure core to its end, recording the graph's bag.

    Raises RunSetupError (before anything is written), RunInterrupted on SIGINT, SIGTERM or
    SIGHUP (the bag then ends with the last instant written, closed).
    """
    from formation_ros.orchestrator.graph import published_topics  # no rclpy (see graph)
    called = time.monotonic()
    graph_only = [flag for flag, asked in (('--netns', options.netns), ('--hosts-elsewhere',
                  options.hosts_elsewhere), ('--foxglove', options.live is not None),
                  ('--lockstep-window', options.window is not None)) if asked]
    if graph_only:
        raise RunSetupError(f'{", ".join(graph_only)}: a property of the node graph; the core '
                            'layout runs no node (give --layout node, robot or composed)')
    if scenario.clock != 'lockstep':  # the core has no wall clock: its run is the lockstep one
        scenario = scenario.with_overrides(clock='lockstep')
    run_dir = Path(options.run_dir or default_run_dir(scenario))
    bag_path = Path(options.bag or run_dir / 'bag') if options.record else None
    check_run_dir(run_dir)
    if bag_path is not None and bag_path.exists():
        raise RunSetupError(f'{bag_path}: exists already; a bag is never overwritten')
    simulation = scenario.simulation()
    simulation.record_scans = True
    make_run_dir(run_dir)
    collector = ScenarioMetrics(scenario)
    robots = [_Robot(member, scenario.robot(member.name)) for member in simulation.members]
    published = published_topics(scenario)
    bag = _Bag(bag_path, recorded_kinds(scenario, published)) if bag_path is not None else None
    drawing = None
    if bag is not None:
        drawing = Drawing(scene_views(scenario), WORLD_FRAME,
                          SceneParams(body_radius=scenario.body_radius), True, OBSTACLES.name)
        drawing.expect([topic for topic in published if topic not in NOT_RECORDED])
    step = _Instant(simulation, robots, ObstaclesEncoder(WORLD_FRAME) if scenario.obstacles
                    else None, collector, scenario)
    stop = StopFlag()
    step_ends: list[float] = []
    cpu, started = time.process_time(), time.monotonic()
    last_progress = 0.0
    period = _PROGRESS_PERIOD if sys.stderr.isatty() else 10 * _PROGRESS_PERIOD
    try:
        keep_scenario(bag_path, scenario)
        for _ in range(scenario.steps):
            stop.check()
            stamp, messages = step()
            if bag is not None:
                for topic, data in messages:
                    bag.write(topic, stamp, data)
                    for drawn, _, message, _ in drawing.take(topic, stamp, data):
                        bag.write(drawn, stamp, message)
            now = time.monotonic()
            step_ends.append(now)
            if options.progress and now - last_progress >= period:
                last_progress = now
                _show_progress(scenario, simulation, now - started)
    finally:
        stop.restore()
        if bag is not None:
            bag.close()
    wall = time.monotonic() - started
    if options.progress:
        _show_progress(scenario, simulation, wall)
        print(file=sys.stderr)
    result = RunResult(scenario, collector.finish(), collector.history,
                       collector.history[-1][1] if collector.history else {}, scenario.steps,
                       wall, run_dir, bag_path,
                       tuple(b - a for a, b in zip(step_ends, step_ends[1:])),
                       resident_bytes([os.getpid()]), time.process_time() - cpu,
                       started - called, 0.0, layout='core')
    write_summary(result)
    return result


class _Instant:
    """One instant of the team: control, the messages of its stamp, then integration."""

    def __init__(self, simulation: TeamSimulation, robots: list[_Robot],
                 obstacles: ObstaclesEncoder | None, collector: ScenarioMetrics,
                 scenario: Scenario) -> None:
        self.simulation, self.robots, self.obstacles = simulation, robots, obstacles
        self.collector = collector
        self.leaders = {robot.name for robot in scenario.leaders()}
        self.names = [robot.name for robot in scenario.robots]
        self.scanned = {robot.name for robot in scenario.lidar_robots()}

    def __call__(self) -> tuple[int, list[Message]]:
        simulation = self.simulation
        stamp = simulation.step_index * simulation.dt_ns
        messages = [(CLOCK.name, encode_clock(stamp))]
        if self.obstacles is not None:  # before this instant's detections, as the obstacles node
            shapes = simulation.field.shapes(seconds(stamp))
            messages.append((OBSTACLES.name, self.obstacles.encode(shapes, stamp)))
        plants = dict(simulation.plants)
        record = simulation.control()
        for robot in self.robots:
            name = robot.member.name
            plant = robot.plant_messages(stamp, record.measured[name], plants[name])
            messages += plant
            if name in self.scanned:
                messages.append((robot.topic(SCAN), robot.scan.encode(record.scans[name],
                                                                      stamp)))
            controller = robot.controller_messages(stamp, record, plant[0][1])
            messages += controller
            if name in self.leaders:  # the driver reads the leaders' carts off the wire
                target = robot.topic(FORMATION_TARGET)
                for topic, data in controller:
                    if topic == target:
                        self.collector.on_target(name, *decode_pose_stamped(data))
        self.collector.on_states(stamp, record.states, self.names)
        simulation.advance(record)
        return stamp, messages


def _show_progress(scenario: Scenario, simulation: TeamSimulation, elapsed: float) -> None:
    t = simulation.step_index * scenario.dt
    print(progress_line(scenario, 'running', t, t / elapsed if elapsed > 0 else 0.0),
          end='\r' if sys.stderr.isatty() else '\n', file=sys.stderr, flush=True)
