"""The node graph of a scenario: which nodes run, with which parameters, in which namespace."""

from dataclasses import dataclass, fields, replace
from pathlib import Path
import tempfile
from typing import Sequence

import yaml

from formation_ros.core.avoidance import AvoidanceParams
from formation_ros.core.base import CmdVel
from formation_ros.core.build import ControllerConfig, FollowerConfig, LeaderConfig, PlantConfig
from formation_ros.core.formation import SlotEvent
from formation_ros.core.limits import Limits
from formation_ros.core.model import RobotModel
from formation_ros.core.nn import NNParams
from formation_ros.core.obstacles import ScanSensor
from formation_ros.core.sensing import LinkSpec, OdometrySpec
from formation_ros.orchestrator.options import LiveOptions
from formation_ros.orchestrator.processes import process_limit
from formation_ros.orchestrator.results import RunSetupError
from formation_ros.scenario.model import ReferenceSpec, RobotSpec, Scenario
from formation_ros.topics import (CMD_VEL, DIAGNOSTICS, FORMATION_ACCEL, JOINT_STATES,
                                  NN_WEIGHTS, OBSTACLES, ODOM, RECORDED_ROBOT_TOPICS, SCAN, STALE,
                                  WHEEL_TORQUES)

MODEL_FIELDS = tuple(f.name for f in fields(RobotModel))
TEAM = 'formation'  # namespace of the team-wide nodes
BASE_STATION = '/'  # NodeSpec.beside of a node in the orchestrator's process in every layout


@dataclass(frozen=True)
class NodeSpec:
    """One node to start: executable, namespace and its ROS parameters."""

    group: str  # the robot it serves, or TEAM for the recorder
    executable: str  # plant | leader | follower | recorder
    parameters: dict
    name: str = ''  # the node's name, if not its executable's
    beside: str = ''  # the fqn of the node whose process it shares, BASE_STATION: the driver's

    @property
    def namespace(self) -> str:
        return '/' + self.group

    @property
    def node_name(self) -> str:
        return self.name or self.executable

    @property
    def fqn(self) -> str:
        """Fully qualified node name."""
        return f'{self.namespace}/{self.node_name}'

    @property
    def module(self) -> str:
        return f'formation_ros.nodes.{self.executable}'


def model_parameters(model: RobotModel, prefix: str = '') -> dict:
    """Node parameters of a RobotModel (see params.declare_model)."""
    values = {name: float(getattr(model, name)) for name in MODEL_FIELDS if name != 'friction'}
    values['friction'] = [float(mu) for mu in model.friction]
    return {prefix + name: value for name, value in values.items()}


def nn_parameters(nn: NNParams) -> dict:
    """nn.* parameters of a controller node (see params.declare_nn)."""
    values = {f.name: getattr(nn, f.name) for f in fields(NNParams)}
    values['weight_bound'] = float(nn.weight_bound or 0.0)
    return {f'nn.{name}': float(value) if type(value) is float else value
            for name, value in values.items()}


def avoidance_parameters(avoidance: AvoidanceParams | None) -> dict:
    """avoidance.* parameters of a follower; law 'none' when it has no lidar."""
    if avoidance is None:
        return {'avoidance.law': 'none'}
    return {f'avoidance.{f.name}': getattr(avoidance, f.name) if f.name == 'law'
            else float(getattr(avoidance, f.name)) for f in fields(AvoidanceParams)}


def reference_parameters(reference: ReferenceSpec, start: tuple[float, float, float]) -> dict:
    """reference.* parameters of the leader node (see nodes.leader)."""
    values: dict = {'type': reference.type, 'start': [float(c) for c in start]}
    for key, value in reference.params.items():
        if key == 'waypoints':  # the loader's pairs, flattened: x0, y0, x1, y1, ...
            values['waypoints'] = [float(c) for point in value for c in point]
        elif key == 'speed' and isinstance(value, tuple):  # a speed profile ((t, v), ...)
            values['speed_profile'] = [float(c) for knot in value for c in knot]
        else:
            values[key] = float(value)
    return {f'reference.{key}': value for key, value in values.items()}


def origin_parameters(robot: RobotSpec) -> dict:
    """odom_origin of a robot's nodes (nodes.sensing): none when its odometry is in world."""
    origin = robot.odom_origin
    return {} if origin.is_identity else {'odom_origin': [origin.x, origin.y, origin.yaw]}


def origins_parameters(robots: Sequence[RobotSpec]) -> dict:
    """odom_origins of the nodes that read several robots' odometry: none when all in world."""
    if all(robot.odom_origin.is_identity for robot in robots):
        return {}
    return {'odom_origins': [float(c) for robot in robots for c in (
        robot.odom_origin.x, robot.odom_origin.y, robot.odom_origin.yaw)]}


def odometry_parameters(odometry: OdometrySpec) -> dict:
    """odometry.* of a simulated plant (nodes.sensing): none when it reports exactly."""
    if odometry.exact:
        return {}
    scale = ({'odometry.wheel_scale': [float(s) for s in odometry.wheel_scale]}
             if odometry.wheel_scale is not None else {})
    return {'odometry.noise': [float(s) for s in odometry.noise], 'odometry.seed': odometry.seed,
            'odometry.stream': odometry.stream, **scale}


def link_parameters(link: LinkSpec) -> dict:
    """link.* of a follower (nodes.sensing): none for a perfect link."""
    if link.perfect:
        return {}
    return {'link.delay_steps': link.delay, 'link.drop_probability': link.drop_probability,
            'link.seed': link.seed, 'link.stream': link.stream}


def clock_parameters(scenario: Scenario) -> dict:
    """Parameters use_sim_time and lockstep, from the scenario's clock mode."""
    lockstep = scenario.clock == 'lockstep'
    return {'use_sim_time': lockstep, 'lockstep': lockstep}


def limits_parameters(limits: Limits) -> dict:
    """limits.* parameters (see params.declare_limits)."""
    return {f'limits.{f.name}': float(getattr(limits, f.name)) for f in fields(Limits)}


def cmd_vel_parameters(cmd_vel: CmdVel) -> dict:
    """cmd_vel_* parameters (see params.declare_cmd_vel)."""
    return {'cmd_vel_stamp': cmd_vel.stamp, 'cmd_vel_stamped': cmd_vel.stamped,
            'cmd_vel_timeout': float(cmd_vel.timeout)}


def gains_parameters(gains: object) -> dict:
    """k1.. parameters of Leader- or FollowerGains."""
    return {f.name: float(getattr(gains, f.name)) for f in fields(gains)}


def controller_parameters(config: ControllerConfig) -> dict:
    """The parameters of a leader or follower node that set its core.build configuration."""
    parameters = {'mode': config.mode, 'actuation': config.actuation, 'dt': float(config.dt),
                  **model_parameters(config.model), **nn_parameters(config.nn),
                  **limits_parameters(config.limits), **cmd_vel_parameters(config.cmd_vel),
                  **gains_parameters(config.gains)}
    if isinstance(config, FollowerConfig):
        parameters.update({'separation': float(config.slot.separation),
                           'bearing': float(config.slot.bearing),
                           'leader_actuation': config.leader_actuation,
                           **model_parameters(config.leader_model, 'leader_model.'),
                           **avoidance_parameters(config.avoidance)})
    return parameters


def controller_node(scenario: Scenario, robot: RobotSpec) -> NodeSpec:
    """The leader or follower node of a robot."""
    parameters = {**clock_parameters(scenario), 'wait_for_start': scenario.clock == 'realtime',
                  **origin_parameters(robot)}
    if robot.role == 'leader':
        config: LeaderConfig | FollowerConfig = scenario.leader_config(robot)
        parameters.update(reference_parameters(robot.reference, scenario.reference_start(robot)))
    else:
        config = scenario.follower_config(robot)
        parameters.update({'leader': robot.leader, **event_parameters(robot.events),
                           **link_parameters(robot.link)})
    return NodeSpec(robot.name, robot.role, {**parameters, **controller_parameters(config)})


def plant_parameters(config: PlantConfig) -> dict:
    """The parameters of a plant node that set its core.build configuration."""
    return {'interface': config.interface, 'physics_substeps': int(config.substeps),
            'disturbance_amplitude': [float(a) for a in config.disturbance.amplitude],
            'disturbance_frequency': float(config.disturbance.frequency),
            'time_constant': float(config.response.time_constant),
            **model_parameters(config.model), **limits_parameters(config.limits),
            **cmd_vel_parameters(config.cmd_vel)}


def event_parameters(events: Sequence[SlotEvent]) -> dict[str, list[float]]:
    """events.t, .separation, .bearing (one entry per event) and .s_d (a follower that avoids)."""
    parameters = {'events.t': [event.t for event in events],
                  'events.separation': [event.slot.separation for event in events],
                  'events.bearing': [event.slot.bearing for event in events]}
    if events and events[0].s_d is not None:
        parameters['events.s_d'] = [event.s_d for event in events]
    return parameters if events else {}


def plant_node(scenario: Scenario, robot: RobotSpec, phase: float = 0.0) -> NodeSpec:
    """The simulated plant of a robot, sampling at `phase` of each period in realtime."""
    pose = robot.pose
    return NodeSpec(robot.name, 'plant', {
        **clock_parameters(scenario), 'dt': float(scenario.dt), 'sampling_phase': phase,
        'initial_pose': [float(pose.x), float(pose.y), float(pose.yaw)],
        **plant_parameters(scenario.plant_config(robot)), **origin_parameters(robot),
        **odometry_parameters(robot.odometry)})


def recorder_node(scenario: Scenario, bag: Path, live: LiveOptions | None = None) -> NodeSpec:
    """The recorder of the topics the scenario publishes (log time = sim time in lockstep)."""
    robots = scenario.robots
    served = {} if live is None else {'foxglove_port': live.port, 'foxglove_host': live.host}
    return NodeSpec(TEAM, 'recorder', {
        **clock_parameters(scenario), 'bag': str(bag), 'robots': [robot.name for robot in robots],
        'topics': published_topics(scenario),
        'front_offsets': [float(robot.model.front_offset) for robot in robots],
        'leaders': [robot.leader or '' for robot in robots],
        'body_radius': float(scenario.body_radius), **origins_parameters(robots), **served})


def published_topics(scenario: Scenario) -> list[str]:
    """Every SPEC topic the scenario's nodes publish.

    scan only where a lidar runs, formation/nn_weights only of NN controllers, formation/stale
    in realtime only, /formation/obstacles only with obstacles, /diagnostics always (every node
    reports); wheel_torques of torque-actuated robots, formation/accel and cmd_vel of
    velocity-actuated ones (cmd_vel only as TwistStamped with the clock's stamp: a lockstep bag
    logs each message at its stamp).
    """
    lidars = {robot.name for robot in scenario.lidar_robots()}
    topics = []
    for robot in scenario.robots:
        velocity = robot.actuation == 'velocity'
        topics += [f'/{robot.name}/{topic.name}' for topic in RECORDED_ROBOT_TOPICS
                   if (topic != SCAN or robot.name in lidars)
                   and (topic != NN_WEIGHTS or robot.mode == 'nn')
                   and (topic != WHEEL_TORQUES or not velocity)
                   and (topic != FORMATION_ACCEL or velocity)
                   and (topic != CMD_VEL or velocity and robot.cmd_vel == CmdVel())
                   and (topic != STALE or scenario.clock == 'realtime')]
    return topics + ([OBSTACLES.name] if scenario.obstacles else []) + [DIAGNOSTICS.name]


def sensor_parameters(sensor: ScanSensor, prefix: str = '') -> dict:
    """The lidar's parameters (see nodes.obstacle_sensor.declare_sensor)."""
    return {f'{prefix}{f.name}': float(getattr(sensor, f.name)) if f.name not in (
        'beams', 'seed') else int(getattr(sensor, f.name)) for f in fields(ScanSensor)}


def obstacle_nodes(scenario: Scenario, directory: Path) -> list[NodeSpec]:
    """The obstacle world and one obstacle_sensor per sensing robot (none without obstacles)."""
    if not scenario.obstacles:
        return []
    obstacles_file = directory / 'obstacles.yaml'
    obstacles_file.write_text(yaml.safe_dump({'obstacles': scenario.data['obstacles']}))
    robots, detecting = scenario.lidar_robots(), scenario.detecting_robots()
    world = NodeSpec(TEAM, 'obstacles', {
        **clock_parameters(scenario), 'obstacles_file': str(obstacles_file),
        'robots': [robot.name for robot in detecting],
        'front_offsets': [float(robot.model.front_offset) for robot in detecting],
        'dt': float(scenario.dt), **sensor_parameters(scenario.sensor, 'sensor.'),
        **origins_parameters(detecting)})
    return [world] + [NodeSpec(robot.name, 'obstacle_sensor', {
        **clock_parameters(scenario), 'front_offset': float(robot.model.front_offset),
        **sensor_parameters(scenario.sensor), **seen_robots(scenario, robot),
        **origin_parameters(robot)}) for robot in robots]


def seen_robots(scenario: Scenario, robot: RobotSpec) -> dict:
    """With sensor.see_robots, the other robots a lidar sees, and their bodies."""
    if not scenario.robots_visible:
        return {}
    others = [other for other in scenario.robots if other.name != robot.name]
    return {'see_robots': True, 'robots': [other.name for other in others],
            'front_offsets': [float(other.model.front_offset) for other in others],
            'body_radius': float(scenario.body_radius), **origins_parameters(others)}


def graph_nodes(scenario: Scenario, directory: Path, bag: Path | None = None,
                live: LiveOptions | None = None) -> list[NodeSpec]:
    """Every node: the recorder (when recording), obstacles and sensors, plants, controllers.

    Plants only of robots whose plant is not external, their sampling phases spread over the
    period (in realtime, plants sampling at once would wait for each other's callbacks on a
    shared CPU). `directory` receives the files nodes read (obstacles.yaml). The recorder
    serves the live view too when `live` says where.
    """
    recorder = [recorder_node(scenario, bag, live)] if bag is not None else []
    simulated = [robot for robot in scenario.robots if robot.plant == 'sim']
    plants = [plant_node(scenario, robot, index / len(simulated))
              for index, robot in enumerate(simulated)]
    return (recorder + obstacle_nodes(scenario, directory) + plants
            + [controller_node(scenario, robot) for robot in scenario.robots])


# executable -> the robot topics its node publishes (those the scenario records, see
# published_topics); the controllers publish the rest
_PUBLISHED = {'plant': (ODOM, JOINT_STATES), 'obstacle_sensor': (SCAN,)}
_CONTROLLER_TOPICS = tuple(topic for topic in RECORDED_ROBOT_TOPICS
                           if topic not in (ODOM, JOINT_STATES, SCAN))


def node_topics(node: NodeSpec) -> set[str]:
    """The recorded topics (fully qualified) that the node publishes."""
    if node.executable == 'obstacles':
        return {OBSTACLES.name}
    if node.executable in ('leader', 'follower'):
        return {f'{node.namespace}/{topic.name}' for topic in _CONTROLLER_TOPICS}
    return {f'{node.namespace}/{topic.name}' for topic in _PUBLISHED.get(node.executable, ())}


def recording_at_hosts(scenario: Scenario, nodes: list[NodeSpec], layout: str,
                       parts: Path) -> list[NodeSpec]:
    """The nodes with the recording split over the processes (`--record-at hosts`).

    Every process that publishes recorded topics, but the base station's, gets a recorder
    `part` of them (robot layout: `<robot>/recorder` in each robot's host; node layout:
    `<node>_recorder` beside each node); the team's recorder (in the base station, with the
    driver: obstacles' world too in the robot layout) keeps /clock, /diagnostics and the rest.
    Each writes its part to `parts`/<its fqn>; the orchestrator merges them (orchestrator/parts).
    """
    recorded = published_topics(scenario)
    if layout == 'robot':
        processes: dict[str, list[NodeSpec]] = {}
        for node in nodes:
            if node.group != TEAM:
                processes.setdefault(node.group, []).append(node)
    else:
        processes = {node.fqn: [node] for node in nodes if node.executable != 'recorder'}
    added, taken = [], set()
    for members in processes.values():
        published = set().union(*map(node_topics, members))
        topics = [topic for topic in recorded if topic in published]
        if not topics:
            continue
        taken.update(topics)
        first = members[0]
        name = 'recorder' if layout == 'robot' else f'{first.node_name}_recorder'
        added.append(NodeSpec(first.group, 'recorder', {
            **clock_parameters(scenario), 'bag': str(part_bag(parts, f'/{first.group}/{name}')),
            'robots': [robot.name for robot in scenario.robots], 'topics': topics,
            'part': True}, name, '' if layout == 'robot' else first.fqn))
    split = [replace(node, beside=BASE_STATION, parameters={
        **node.parameters, 'bag': str(part_bag(parts, node.fqn)),
        'topics': [topic for topic in recorded if topic not in taken]})
        if node.executable == 'recorder' else node for node in nodes]
    return split + added


def part_bag(parts: Path, fqn: str) -> Path:
    """The bag directory of the recorder part `fqn`."""
    return parts / fqn.strip('/').replace('/', '_')


def recorder_parts(nodes: list[NodeSpec]) -> list[Path]:
    """The bag directories of the recorders, the team's first (their parts' merge order)."""
    return [Path(node.parameters['bag']) for node in nodes if node.executable == 'recorder']


def clock_readers(scenario: Scenario, nodes: list[NodeSpec]) -> int:
    """lockstep: the /clock subscribers of a run, each in a process of its own or not.

    Every robot's plant, external ones too, and the recorder (not its parts) and obstacles
    nodes when they run.
    """
    return len(scenario.robots) + sum(
        node.executable == 'obstacles' or node.executable == 'recorder'
        and not node.parameters.get('part') for node in nodes)


def write_params_file(node: NodeSpec, directory: Path) -> Path:
    """Write a ROS 2 parameters file for one node; returns its path."""
    path = directory / f'{node.group}_{node.node_name}.yaml'
    path.write_text(yaml.safe_dump({node.fqn: {'ros__parameters': node.parameters}},
                                   sort_keys=True))
    return path


def node_arguments(node: NodeSpec, params_file: Path) -> list[str]:
    """The --ros-args of one node."""
    renamed = ['-r', f'__node:={node.name}'] if node.name else []
    return ['--ros-args', '-r', f'__ns:={node.namespace}', *renamed, '--params-file',
            str(params_file)]


def process_count(layout: str, nodes: list[NodeSpec]) -> int:
    """How many processes a run starts besides this one."""
    outside = [node for node in nodes if not in_this_process(layout, node)]
    return len({node.beside or node.fqn if layout == 'node' else node.namespace
                for node in outside})


def started_processes(scenario: Scenario, layout: str, recorded: bool = True) -> int:
    """How many processes a run of the scenario in `layout` starts besides this one."""
    if layout == 'composed':
        return 0
    with tempfile.TemporaryDirectory() as scratch:  # for the files nodes read
        bag = Path(scratch) / 'bag' if recorded else None
        return process_count(layout, graph_nodes(scenario, Path(scratch), bag))


def too_many_processes(scenario: Scenario, layout: str, recorded: bool = True) -> str | None:
    """Why a run would start more processes than this machine can, None when it would not."""
    count = started_processes(scenario, layout, recorded)
    limit, reason = process_limit()
    if count <= limit:
        return None
    return (f'{count} processes (--layout {layout}) are more than this machine can start: '
            f'{reason}; choose a layout with fewer processes (robot, composed) or a smaller team')


def check_process_limit(scenario: Scenario, layout: str, recorded: bool = True) -> None:
    """Refuse a run that would start more processes than this machine can (RunSetupError)."""
    refused = too_many_processes(scenario, layout, recorded)
    if refused is not None:
        raise RunSetupError(f'{refused}, or give --ignore-process-limit to start them anyway')


def in_this_process(layout: str, node: NodeSpec) -> bool:
    """Whether the node runs in the orchestrator's process.

    Every node does when composed; the team's (recorder, obstacles) do in the robot layout, where
    this process is the base station; the team's recorder does when the robots' processes record
    their own topics (its `topics` are then this process's and /diagnostics: graph.py).
    """
    return layout == 'composed' or (layout == 'robot' and node.group == TEAM) or (
        node.beside == BASE_STATION)
