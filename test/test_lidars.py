"""The lidars of one process cast as one team (nodes.lidars), and hand their Scan in-process.

Each scan must be the bytes the sensor cast alone gives (ScanSensor.sense of its robot with the
other robots' bodies as shapes, the NaN scan of odometry that is not finite), whatever the batch:
sensors of other parameters, robots seen or not, a re-sent instant. A subscriber of the process
that takes the sensor's core Scan (the follower) gets the scan the bytes decode to.
"""

import math

from nav_msgs.msg import Odometry
import numpy as np
import pytest
from sensor_msgs.msg import LaserScan
from visualization_msgs.msg import MarkerArray

from formation_ros.conversions import Frames
from formation_ros.core.geometry import RobotState
from formation_ros.core.obstacles import (Circle, Polygon, robot_circles, RobotBody, Scan,
                                          ScanSensor, Segment)
from formation_ros.nodes import intra, lidars
from formation_ros.nodes.obstacle_sensor import ObstacleSensorNode
from formation_ros.nodes.qos import qos_of, scan_qos
from formation_ros.topics import OBSTACLES, ODOM
from formation_ros.wire import (decode_laser_scan, decode_obstacles, decode_odometry,
                                LaserScanEncoder, LaserScanValues, ObstaclesEncoder,
                                OdometryEncoder)
from run_support import poll

pytestmark = pytest.mark.ros
T0 = 1_000_000_000_000  # [ns]
DT = 50_000_000  # [ns]
SHAPES = [Circle((1.2, 0.4), 0.3), Segment((-1.0, 1.5), (2.0, 1.6)),
          Polygon(((0.5, -1.5), (1.5, -1.4), (1.0, -0.8)))]
ROBOTS = ('robot1', 'robot2', 'robot3', 'robot4', 'robot5')
NEAR = {'beams': 90, 'range_min': 0.3, 'range_max': 4.0}
SENSORS = {  # robot1 and robot2 alike (noisy); robot3 and robot4 see every other robot, robot5
    'robot1': {'noise_std': 0.02, 'seed': 3},  # the same lidar sees none
    'robot2': {'noise_std': 0.02, 'seed': 3},
    'robot3': {**NEAR, 'see_robots': True, 'robots': ['robot1', 'robot2', 'robot4', 'robot5'],
               'front_offsets': [0.45] * 4},
    'robot4': {**NEAR, 'see_robots': True, 'robots': ['robot1', 'robot2', 'robot3', 'robot5'],
               'front_offsets': [0.45] * 4},
    'robot5': NEAR,
}
SENSOR_FIELDS = ('fov', 'beams', 'range_min', 'range_max', 'noise_std', 'seed')


def poses(k: int) -> dict[str, RobotState]:
    """The robots at instant k: robot4 right ahead of robot3; robot2 not finite at instant 2."""
    states = {'robot1': RobotState(0.1 * k, 0.0, 0.1, 1.0, 0.0),
              'robot2': RobotState(-1.0, -0.6 + 0.05 * k, 0.3, 1.0, 0.0),
              'robot3': RobotState(-0.5, 0.9, 0.0, 1.0, 0.0),
              'robot4': RobotState(0.45, 0.9 + 0.01 * k, 0.2, 1.0, 0.0),
              'robot5': RobotState(2.6, 0.9, 3.0, 1.0, 0.0)}
    if k == 2:
        states['robot2'] = RobotState(math.nan, 0.0, 0.0, 0.0, 0.0)
    return states


def alone(robot: str, stamp: int, odometry: dict[str, bytes], obstacles: bytes) -> bytes:
    """The scan the robot's sensor cast alone gives (ScanSensor.sense), or the NaN scan."""
    params = SENSORS[robot]
    sensor = ScanSensor(**{name: params[name] for name in SENSOR_FIELDS if name in params})
    states = {name: decode_odometry(data)[1] for name, data in odometry.items()}
    state = states[robot]
    if not state.is_finite():
        scan = Scan(sensor.angle_min, sensor.angle_increment, (math.nan,) * sensor.beams,
                    sensor.range_min, sensor.range_max)
    else:
        seen = params.get('robots', ())
        bodies = {name: RobotBody(0.45) for name in seen}
        shapes = decode_obstacles(obstacles)[1] + list(robot_circles(
            {name: states[name] for name in seen}, bodies).values())
        scan, _ = sensor.sense(shapes, state, 0.45, robot, stamp)
    return LaserScanEncoder(f'{robot}/front_point').encode(scan, stamp)


class Team:
    """The five sensors of SENSORS in one process (in-process delivery), a tester feeding them."""

    def __init__(self, graph, monkeypatch: pytest.MonkeyPatch) -> None:
        self.process = intra.enable(graph.context)
        for robot in ROBOTS:
            graph.start(ObstacleSensorNode, f'/{robot}', use_sim_time=True, lockstep=True,
                        **SENSORS[robot])
        tester = graph.tester
        self.odom = {robot: intra.create_publisher(tester, Odometry, f'/{robot}/odom',
                                                   qos_of(ODOM)) for robot in ROBOTS}
        self.obstacles = intra.create_publisher(tester, MarkerArray, OBSTACLES.name,
                                                qos_of(OBSTACLES))
        self.scans: dict[str, list[bytes]] = {robot: [] for robot in ROBOTS}
        # as the follower takes them: the sensor's Scan, else decoded
        self.taken: dict[str, list[lidars.SensedScan | LaserScanValues]] = {
            robot: [] for robot in ROBOTS}
        for robot in ROBOTS:
            intra.create_subscription(tester, LaserScan, f'/{robot}/scan',
                                      self.scans[robot].append, scan_qos(True))
            taken = self.taken[robot]
            intra.create_subscription(tester, LaserScan, f'/{robot}/scan',
                                      lambda data, taken=taken: taken.append(
                                          decode_laser_scan(data)),
                                      scan_qos(True), local_callback=taken.append)
        self.process.connect()
        self.casts = []  # the robots of each sense_team call
        cast = ScanSensor.sense_team

        def counted(sensor, shapes, states, offsets, robots, *args, **kwargs):
            self.casts.append(list(robots))
            return cast(sensor, shapes, states, offsets, robots, *args, **kwargs)
        monkeypatch.setattr(ScanSensor, 'sense_team', counted)

    def instant(self, k: int) -> tuple[dict[str, bytes], bytes]:
        """Publish instant k's odometry and obstacles, deliver until all is done."""
        stamp = T0 + k * DT
        odometry = {robot: OdometryEncoder(Frames('world', f'{robot}/base_link')).encode(
            state, stamp) for robot, state in poses(k).items()}
        obstacles = ObstaclesEncoder('world').encode(SHAPES, stamp)
        for robot in ROBOTS:
            self.odom[robot].publish(odometry[robot])
        self.obstacles.publish(obstacles)
        self.deliver()
        return odometry, obstacles

    def deliver(self) -> None:
        while self.process.deliver_pending():
            pass


def same_scan(decoded: Scan, sensed: Scan) -> bool:
    """Every field and measurement bit for bit (NaN ranges included)."""
    fields = ('angle_min', 'angle_increment', 'range_min', 'range_max')
    return ([getattr(decoded, name) for name in fields]
            == [getattr(sensed, name) for name in fields]
            and np.array(decoded.ranges).tobytes() == np.array(sensed.ranges).tobytes()
            and decoded.values.tobytes() == sensed.values.tobytes()
            and all(a.tobytes() == b.tobytes()
                    for a, b in zip(decoded.returns[:2], sensed.returns[:2]))
            and decoded.returns[2] == sensed.returns[2])


def test_a_process_casts_its_lidars_together_and_each_gets_the_scan_it_cast_alone(
        graph, monkeypatch) -> None:
    team = Team(graph, monkeypatch)
    for k in (1, 2):
        odometry, obstacles = team.instant(k)
        # one cast of the alike lidars, one of those that see the robots, robot5's alone (its
        # lidar is theirs, its world not); robot2's odometry of instant 2 is not finite: its
        # NaN scan is not cast
        assert team.casts == [['robot1', 'robot2'] if k == 1 else ['robot1'],
                              ['robot3', 'robot4'], ['robot5']], k
        for robot in ROBOTS:
            assert team.scans[robot] == [alone(robot, T0 + k * DT, odometry, obstacles)], (
                k, robot)
            team.scans[robot].clear()
        team.casts.clear()
    assert all(math.isnan(r) for r in decode_laser_scan(
        alone('robot2', T0 + 2 * DT, odometry, obstacles)).ranges)
    ranges = np.array(team.taken['robot3'][-1].value.ranges)
    assert (ranges == -np.inf).any() and (ranges == np.inf).any()  # robot4 within range_min

    team.odom['robot1'].publish(odometry['robot1'])  # the orchestrator re-sends instant 2
    team.deliver()
    assert not team.casts and not any(team.scans[robot] for robot in ROBOTS[1:])
    assert team.scans['robot1'] == [alone('robot1', T0 + 2 * DT, odometry, obstacles)]


def test_a_subscriber_in_the_process_gets_the_scan_its_bytes_decode_to(
        graph, monkeypatch) -> None:
    team = Team(graph, monkeypatch)
    for k in (1, 2, 3):
        team.instant(k)
    for robot in ROBOTS:
        assert len(team.taken[robot]) == len(team.scans[robot]) == 3, robot
        for k, (data, taken) in enumerate(zip(team.scans[robot], team.taken[robot]), 1):
            # the NaN scan of odometry that is not finite is not cast: it is decoded
            cast = robot != 'robot2' or k != 2
            assert isinstance(taken, lidars.SensedScan if cast else LaserScanValues)
            decoded = decode_laser_scan(data)
            assert taken.stamp_ns == decoded.stamp_ns
            assert same_scan(decoded.scan(), taken.scan()), (robot, k)


def test_a_sensor_without_in_process_delivery_casts_at_once(graph) -> None:
    robot = 'robot1'
    graph.start(ObstacleSensorNode, f'/{robot}', use_sim_time=True, lockstep=True,
                **SENSORS[robot])
    odom = graph.tester.create_publisher(Odometry, f'/{robot}/odom', qos_of(ODOM))
    obstacles_pub = graph.tester.create_publisher(MarkerArray, OBSTACLES.name,
                                                  qos_of(OBSTACLES))
    scans: list[bytes] = []
    graph.tester.create_subscription(LaserScan, f'/{robot}/scan', scans.append, scan_qos(True),
                                     raw=True)
    graph.wait_matched()
    stamp = T0 + DT
    odometry = {robot: OdometryEncoder(Frames('world', f'{robot}/base_link')).encode(
        poses(1)[robot], stamp)}
    obstacles = ObstaclesEncoder('world').encode(SHAPES, stamp)
    obstacles_pub.publish(obstacles)
    odom.publish(odometry[robot])
    poll(lambda: scans, 10.0, 'the scan',
         lambda left: graph.executor.spin_once(timeout_sec=min(0.05, left)))
    assert scans == [alone(robot, stamp, odometry, obstacles)]
