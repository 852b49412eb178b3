"""obstacle_sensor: a simulated planar lidar at the robot's front point, publishing `scan`.

It ray-casts the obstacles the `obstacles` node publishes on /formation/obstacles (other robots
are not obstacles) from the robot's front point at each odometry sample, and publishes a
sensor_msgs/LaserScan stamped like that sample (REP 117 ranges: +inf nothing within range_max,
-inf nearer than range_min). lockstep: the scan of t_k is cast once both odom and obstacles of t_k
are in. With `see_robots` it also sees the other robots listed in `robots` (their bodies, from
their odometry of the same instant; obstacles.robot_circles); other robots are not obstacles
otherwise. A real lidar publishing LaserScan on `scan` replaces this node: controllers use only
`scan`. Odometry in a robot's own frame is turned into world with `odom_origin` (its own) and
`odom_origins` (the robots it sees), nodes.sensing.
In a process of several nodes (in-process delivery, nodes.intra) the sensors cast as one team at
the end of each batch of deliveries (nodes.lidars), the same scans; their subscribers in the
process may take the core Scan with the bytes (lidars.SensedScan).
"""

from functools import partial
import math
from typing import Sequence

from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import LaserScan
from visualization_msgs.msg import MarkerArray

from formation_ros.core.geometry import RobotState, world_from_odom
from formation_ros.core.obstacles import (Circle, robot_circles, RobotBody, Scan, ScanSensor,
                                          Shape)
from formation_ros.nodes import intra, lidars
from formation_ros.nodes.barrier import finish_setup
from formation_ros.nodes.common import declare_common, now_ns, robot_name, run_node, set_sim_time
from formation_ros.nodes.controller import WARN_PERIOD
from formation_ros.nodes.diagnostics import NodeDiagnostics
from formation_ros.nodes.qos import qos_of
from formation_ros.nodes.sensing import declare_odom_origin, declare_odom_origins, WORLD
from formation_ros.params import (build, declare_bool, declare_float, declare_floats, declare_int,
                                  declare_strings, ParameterError)
from formation_ros.topics import OBSTACLES, ODOM, SCAN
from formation_ros.wire import decode_obstacles, LaserScanEncoder, odometry_or_unknown


def declare_sensor(node: Node, prefix: str = '') -> ScanSensor:
    """The lidar's parameters (core.obstacles.ScanSensor) under `prefix`."""
    d = ScanSensor()
    return build(prefix, ScanSensor, fov=declare_float(
        node, f'{prefix}fov', d.fov, 'Field of view [rad], centred on the heading; 2 pi: all '
        'around.'), beams=declare_int(
        node, f'{prefix}beams', d.beams, 'Number of beams.'), range_min=declare_float(
        node, f'{prefix}range_min', d.range_min, 'Minimum range [m].'),
        range_max=declare_float(node, f'{prefix}range_max', d.range_max, 'Maximum range [m].'),
        noise_std=declare_float(node, f'{prefix}noise_std', d.noise_std,
                                'Standard deviation of Gaussian range noise [m] (seeded).'),
        seed=declare_int(node, f'{prefix}seed', d.seed, 'Seed of the range noise.'))


class ObstacleSensorNode(Node):
    """Simulated lidar of one robot."""

    def __init__(self, **node_options: object) -> None:
        super().__init__('obstacle_sensor', **node_options)
        self.lockstep, self.frames, _ = declare_common(self)
        self.sensor = declare_sensor(self)
        self.front_offset = declare_float(self, 'front_offset', 0.45, 'Distance d from base_link '
                                          'to the front point, where the lidar sits [m].')
        self.robot = robot_name(self)
        self.origin = declare_odom_origin(self) or WORLD
        self.others = self.declare_seen_robots()
        self.encoder = LaserScanEncoder(f'{self.robot}/front_point' if self.robot
                                        else 'front_point')
        self.sent: bytes | None = b''  # lockstep: the scan of sent_stamp (None: being cast)
        self.scan_pub = intra.create_publisher(self, LaserScan, SCAN.name, qos_of(SCAN))
        self.pending: dict[int, list] = {}  # lockstep: stamp -> [odom, obstacles, others]
        self.obstacles: list[Shape] | None = None  # realtime: the latest
        self.latest_others: dict[str, RobotState] = {}  # realtime
        self.sent_stamp: int | None = None
        self.lidars = lidars.of(self)  # None: cast at once
        self.diag = NodeDiagnostics(self, self.lockstep)
        self.odom_topic = self.resolve_topic_name(ODOM.name)
        for topic in (self.odom_topic, OBSTACLES.name):
            self.diag.watch(topic)
        intra.create_subscription(self, Odometry, ODOM.name, self.on_odom, qos_of(ODOM))
        intra.create_subscription(self, MarkerArray, OBSTACLES.name, self.on_obstacles,
                                  qos_of(OBSTACLES))
        for other in self.others:
            intra.create_subscription(self, Odometry, f'/{other}/{ODOM.name}',
                                      partial(self.on_other, other), qos_of(ODOM))
        finish_setup(self)

    def declare_seen_robots(self) -> dict[str, RobotBody]:
        """see_robots, robots, front_offsets, body_radius: the other robots this lidar sees."""
        see = declare_bool(self, 'see_robots', False, 'Also see the other robots of `robots` '
                           '(their bodies) as obstacles.')
        robots = declare_strings(self, 'robots', 'see_robots: the other robots seen.')
        offsets = declare_floats(self, 'front_offsets', (), 'see_robots: front offset d [m] of '
                                 'each robot of `robots`.')
        radius = declare_float(self, 'body_radius', RobotBody.radius, 'see_robots: body radius '
                               'around base_link -> front point [m].')
        self.origins = declare_odom_origins(self, robots)
        self.body_radius = radius
        if not see:
            return {}
        if len(offsets) != len(robots):
            raise ParameterError(f'front_offsets: needs one value per robot of robots '
                                 f'({len(robots)}), got {len(offsets)}')
        return {name.strip('/'): RobotBody(d, radius) for name, d in zip(robots, offsets)}

    def on_other(self, name: str, data: bytes) -> None:
        stamp, state = odometry_or_unknown(data)
        state = world_from_odom(state, self.origins.get(name, WORLD))
        if self.lockstep:
            self.join(stamp, 2, (name, state))
        else:
            self.latest_others[name] = state

    def on_odom(self, data: bytes) -> None:
        stamp, state = odometry_or_unknown(data)
        self.diag.received(self.odom_topic, stamp if self.lockstep else now_ns(self))
        state = world_from_odom(state, self.origin)
        if self.lockstep:
            set_sim_time(self, stamp)
            self.join(stamp, 0, state)
        elif self.obstacles is not None:
            self.cast(stamp, state, self.obstacles, self.latest_others)

    def on_obstacles(self, data: bytes) -> None:
        try:
            stamp, shapes = decode_obstacles(data)
        except ValueError as error:  # WireError too
            self.get_logger().error(f'{OBSTACLES.name}: not a list of obstacles ({error}): '
                                    'ignored', throttle_duration_sec=WARN_PERIOD)
            return
        if stamp is not None or not self.lockstep:
            self.diag.received(OBSTACLES.name, stamp if self.lockstep else now_ns(self))
        if not self.lockstep:
            self.obstacles = shapes
        elif stamp is not None:
            self.join(stamp, 1, shapes)
        else:
            self.get_logger().error(f'{OBSTACLES.name} carries no marker: no stamp to join by',
                                    throttle_duration_sec=WARN_PERIOD)

    def join(self, stamp: int, slot: int, msg: object) -> None:
        """lockstep: cast the scan of t_k once its odometry and obstacles are both in."""
        if self.sent_stamp is not None and stamp <= self.sent_stamp:
            if stamp == self.sent_stamp and slot == 0 and self.sent is not None:
                self.scan_pub.publish(self.sent)  # the orchestrator re-sent this instant
            return
        inputs = self.pending.setdefault(stamp, [None, None, {}])
        if slot == 2:
            name, state = msg
            inputs[2][name] = state
        else:
            inputs[slot] = msg
        if inputs[0] is not None and inputs[1] is not None and len(inputs[2]) == len(
                self.others):
            for old in [key for key in self.pending if key <= stamp]:
                del self.pending[old]
            self.cast(stamp, *inputs)

    def cast(self, stamp: int, state: RobotState, obstacles: list[Shape],
             others: dict[str, RobotState]) -> None:
        """The scan of `stamp`: cast with the process's other lidars (lidars.Lidars) or at once."""
        self.sent_stamp = stamp
        if not state.is_finite():
            self.get_logger().warning('odometry is not finite: every beam of this scan is NaN '
                                      '(invalid)', throttle_duration_sec=WARN_PERIOD)
            sensor = self.sensor
            self.publish_scan(stamp, Scan(sensor.angle_min, sensor.angle_increment,
                                          (math.nan,) * sensor.beams, sensor.range_min,
                                          sensor.range_max), sensed=False)
            return
        request = lidars.CastRequest(self.sensor, stamp, self.robot, state, self.front_offset,
                                     tuple(obstacles), self.bodies(state, others),
                                     self.publish_scan)
        if self.lidars is None:
            self.publish_scan(stamp, *lidars.cast([request]))
        else:
            self.sent = None
            self.lidars.request(request)

    def bodies(self, state: RobotState, others: dict[str, RobotState]
               ) -> tuple[tuple[str, Circle], ...]:
        """see_robots: the bodies of the robots seen and its own (left out of its own scan)."""
        if not self.others:
            return ()
        own = RobotBody(self.front_offset, self.body_radius)
        return tuple(robot_circles({**others, self.robot: state},
                                   {**self.others, self.robot: own}).items())

    def publish_scan(self, stamp: int, scan: Scan, sensed: bool = True) -> None:
        """Publish the scan; a `sensed` one with itself for the process's subscribers that take it.

        (A sensed scan's fields are float32: it is the scan its bytes decode to.)
        """
        self.sent = self.encoder.encode(scan, stamp)
        intra.publish(self.scan_pub, self.sent,
                      lidars.SensedScan(stamp, scan) if sensed else None)
        self.diag.instant(stamp)


def main(args: Sequence[str] | None = None) -> None:
    """Console script entry point."""
    raise SystemExit(run_node(ObstacleSensorNode, args))


if __name__ == '__main__':
    main()
