"""obstacles: the simulated world's obstacles, published on /formation/obstacles every instant.

Static or moving at constant velocity, possibly only from when any robot's lidar first returns
from them (Paper 1 Figs. 15-20). Positions are a function of sim time and of the first-detection
times, which this node works out from every sensing robot's odometry with the same ray casting as
the obstacle_sensor nodes (core.obstacles.ScanSensor), so the motion is deterministic in lockstep.
An obstacle detected at t_k starts moving after t_k, so the obstacles of t_k depend only on the
detections of earlier instants: lockstep publishes t_k on /clock t_k once the odometry of t_k-1
of every robot of `robots` is in (at once without any: the orchestrator lists the lidar robots
only when an obstacle waits for a detection). realtime publishes on a timer, with time counted
from its first tick.
The message (visualization_msgs/MarkerArray) is what Foxglove or RViz draw, and what the sensors
ray-cast against.
"""

from functools import partial
from pathlib import Path
from typing import Sequence

from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from visualization_msgs.msg import MarkerArray
import yaml

from formation_ros.core.geometry import RobotState, world_from_odom
from formation_ros.core.obstacles import ObstacleField
from formation_ros.core.timing import period_ns, seconds
from formation_ros.nodes import intra
from formation_ros.nodes.barrier import finish_setup
from formation_ros.nodes.common import declare_common, now_ns, run_node, set_sim_time
from formation_ros.nodes.diagnostics import NodeDiagnostics
from formation_ros.nodes.obstacle_sensor import declare_sensor
from formation_ros.nodes.qos import qos_of
from formation_ros.nodes.sensing import declare_odom_origins, WORLD
from formation_ros.params import declare_float, declare_floats, declare_string, declare_strings
from formation_ros.params import ParameterError
from formation_ros.scenario.model import parse_obstacles, ScenarioError
from formation_ros.topics import CLOCK, OBSTACLES, ODOM
from formation_ros.wire import decode_clock, ObstaclesEncoder, odometry_or_unknown


def load_field(path: str) -> ObstacleField:
    """The obstacles of a YAML file with an `obstacles:` list (the scenario format)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
        return ObstacleField(parse_obstacles(data.get('obstacles', []) if isinstance(
            data, dict) else data, f'{path}: obstacles'))
    except (OSError, yaml.YAMLError, ScenarioError) as error:
        raise ParameterError(f'obstacles_file: {error}') from None


class ObstacleWorldNode(Node):
    """The obstacles of a simulated run."""

    def __init__(self, **node_options: object) -> None:
        super().__init__('obstacles', **node_options)
        self.lockstep, self.frames, _ = declare_common(self)
        self.field = load_field(declare_string(
            self, 'obstacles_file', '', 'YAML file with the obstacles (scenario format).'))
        self.robots = declare_strings(self, 'robots', 'Robots with a lidar: their detections '
                                      'start the obstacles that wait for one.')
        offsets = declare_floats(self, 'front_offsets', (), 'Front offset d [m] of each robot '
                                 'of `robots`, where its lidar sits.')
        if len(offsets) != len(self.robots):
            raise ParameterError(f'front_offsets: needs one value per robot of robots '
                                 f'({len(self.robots)}), got {len(offsets)}')
        self.front_offsets = dict(zip(self.robots, offsets))
        self.origins = declare_odom_origins(self, self.robots)
        self.sensor = declare_sensor(self, 'sensor.')
        self.dt_ns = period_ns(declare_float(self, 'dt', 0.01, 'Period of the obstacle '
                                             'updates [s] (the control period).'))
        self.encoder = ObstaclesEncoder(self.frames.world)
        self.sent = b''  # lockstep: the message of the last instant published
        self.pub = intra.create_publisher(self, MarkerArray, OBSTACLES.name, qos_of(OBSTACLES))
        self.odoms: dict[int, dict[str, RobotState]] = {}  # stamp -> robot -> state
        self.detected_through: int | None = None  # last instant whose detections are recorded
        self.published: int | None = None  # last instant published (lockstep)
        self.pending_clocks: list[int] = []  # lockstep: instants waiting for detections
        self.start_ns: int | None = None  # realtime: the first tick
        self.diag = NodeDiagnostics(self, self.lockstep)
        # realtime only: in lockstep the odometry of t_k comes before or after t_k is published
        for robot in self.robots if not self.lockstep else ():
            self.diag.watch(odom_topic(robot))
        for robot in self.robots:
            intra.create_subscription(self, Odometry, odom_topic(robot),
                                      partial(self.on_odom, robot), qos_of(ODOM))
        if self.lockstep:
            intra.create_subscription(self, ClockMsg, CLOCK.name, self.on_clock, qos_of(CLOCK))
        else:
            self.create_timer(seconds(self.dt_ns), self.on_tick)
        finish_setup(self)

    def on_odom(self, robot: str, data: bytes) -> None:
        stamp, state = odometry_or_unknown(data)
        state = world_from_odom(state, self.origins.get(robot.strip('/'), WORLD))
        if self.detected_through is not None and stamp <= self.detected_through:
            return
        if not self.lockstep:
            self.diag.received(odom_topic(robot), now_ns(self))
            since_start = stamp - (self.start_ns if self.start_ns is not None else stamp)
            self.detect(seconds(since_start), stamp, {robot: state})
            return
        states = self.odoms.setdefault(stamp, {})
        states[robot] = state
        if len(states) == len(self.robots):
            del self.odoms[stamp]
            self.detect(seconds(stamp), stamp, states)
            self.detected_through = stamp
            while self.pending_clocks and self.ready_for(self.pending_clocks[0]):
                self.publish(self.pending_clocks.pop(0))

    def detect(self, t: float, stamp: int, states: dict[str, RobotState]) -> None:
        """Record which obstacles the robots' lidars return from at t (if one waits for it)."""
        if not self.field.awaits_detection:
            return
        shapes = self.field.shapes(t)
        for robot, state in states.items():
            if state.is_finite():
                _, index = self.sensor.sense(shapes, state, self.front_offsets[robot], robot,
                                             stamp)
                self.field.record_detections(t, index)

    def on_clock(self, data: bytes) -> None:
        stamp = decode_clock(data)
        set_sim_time(self, stamp)
        if stamp == self.published:
            self.pub.publish(self.sent)  # the orchestrator re-sent this instant
        elif self.published is not None and (stamp < self.published
                                             or stamp in self.pending_clocks):
            return  # a re-sent instant published already, or one waiting
        elif self.published is None or (not self.pending_clocks and self.ready_for(stamp)):
            self.publish(stamp)
        else:
            self.pending_clocks.append(stamp)  # waiting for the odometry of the instant before

    def ready_for(self, stamp: int) -> bool:
        """lockstep: the detections up to the instant before `stamp` are in.

        The odometry of `stamp` itself may already have been processed (it can be taken before
        this node's own /clock message): its detections do not move anything at `stamp`.
        """
        return not self.robots or (self.detected_through is not None
                                   and self.detected_through >= stamp - self.dt_ns)

    def publish(self, stamp: int) -> None:
        self.sent = self.encoder.encode(self.field.shapes(seconds(stamp)), stamp)
        self.pub.publish(self.sent)
        self.published = stamp
        self.diag.instant(stamp)

    def on_tick(self) -> None:
        now = now_ns(self)
        if self.start_ns is None:
            self.start_ns = now
        self.pub.publish(self.encoder.encode(self.field.shapes(seconds(now - self.start_ns)),
                                             now))
        self.diag.instant(now)


def odom_topic(robot: str) -> str:
    """The odometry topic of a robot."""
    return f'/{robot.strip("/")}/odom'


def main(args: Sequence[str] | None = None) -> None:
    """Console script entry point."""
    raise SystemExit(run_node(ObstacleWorldNode, args))


if __name__ == '__main__':
    main()
