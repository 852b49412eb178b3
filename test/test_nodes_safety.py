"""Realtime safety of the nodes (lockstep false, use_sim_time false), at the ROS level.

Non-finite inputs, stale or missing data and large errors must never turn into an unsafe command:
the controllers brake (publish exactly zero effort for that instant) and saturate at
max_wheel_torque; the plant applies zero torque for a refused or stale command. Huge finite inputs
(±1e308, whose products overflow) and tiny ones (1e-308) in every field a node reads never make
it publish anything non-finite, and whenever a node brakes for them a warning names the input.
"""

import math
import re
import time
from typing import Iterator

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
import pytest
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState, LaserScan
from visualization_msgs.msg import MarkerArray

from formation_ros.conversions import (command_message, fill_obstacles, fill_scan, Frames,
                                       ns_from_time, odometry_message, WheelJoints)
from formation_ros.core.geometry import RobotState
from formation_ros.core.model import MAX_SPEED, MAX_YAW_RATE, RobotModel, TorqueCommand
from formation_ros.core.obstacles import Circle, Scan
from formation_ros.nodes.follower import FollowerNode
from formation_ros.nodes.leader import LeaderNode
from formation_ros.nodes.obstacle_sensor import ObstacleSensorNode
from formation_ros.nodes.plant import PlantNode
from formation_ros.nodes.qos import scan_qos
from formation_ros.wire import decode_laser_scan
from run_support import all_finite

pytestmark = pytest.mark.ros

NAN, INF = math.nan, math.inf
JOINTS = WheelJoints()
MODEL = RobotModel()
LEADER_FRAMES = Frames('world', 'robot1/base_link')
FOLLOWER_FRAMES = Frames('world', 'robot2/base_link')
QUIET = {'odom_timeout': 60.0, 'leader_timeout': 60.0}  # no timing effects unless tested
T0 = 1_000_000_000_000  # [ns] stamps of the synthetic odometry (far from the wall clock)
DT = 10_000_000  # [ns]
REPLY_TIMEOUT = 5.0  # [s]
LEADER = RobotState(0.0, 0.0, 0.0, 1.0, 0.1)
LEADER_TORQUE = (0.3, 0.2)
# near its slot (2 m directly behind the leader's axle, front point at (-2, 0)), but not on it
FOLLOWER = RobotState(-2.6, 0.1, 0.05, 0.9, 0.0)

# (field path, value) that make an Odometry message non-finite
BAD_ODOMETRY = [
    ('pose.pose.position.x', NAN), ('pose.pose.position.y', INF),
    ('pose.pose.orientation.z', NAN), ('pose.pose.orientation.w', INF),
    ('pose.pose.orientation.x', -INF), ('twist.twist.linear.x', NAN),
    ('twist.twist.angular.z', -INF),
]
BAD_ODOMETRY_IDS = [f'{path.split(".")[-2]}.{path.split(".")[-1]}={value}'
                    for path, value in BAD_ODOMETRY]
# values put into every field a node reads: overflow, underflow (subnormal) and NaN
EXTREMES = (1e308, -1e308, 1e-308, NAN)
# (Odometry field path, what a warning about it names: the planar state's field)
ODOMETRY_FIELDS = [
    ('pose.pose.position.x', 'x'), ('pose.pose.position.y', 'y'),
    ('pose.pose.orientation.x', 'orientation'), ('pose.pose.orientation.y', 'orientation'),
    ('pose.pose.orientation.z', 'orientation'), ('pose.pose.orientation.w', 'orientation'),
    ('twist.twist.linear.x', 'v'), ('twist.twist.angular.z', 'w'),
]
ODOMETRY_FIELD_IDS = [path.split('.', 2)[-1] for path, _ in ODOMETRY_FIELDS]


def corrupt(msg: Odometry, path: str, value: float) -> Odometry:
    *parents, field = path.split('.')
    target = msg
    for name in parents:
        target = getattr(target, name)
    setattr(target, field, value)
    return msg


def torque_message(left: float, right: float, stamp_ns: int) -> JointState:
    return command_message(TorqueCommand(left, right), stamp_ns, JOINTS, MODEL)


def is_zero(msg: JointState) -> bool:
    return list(msg.effort) == [0.0, 0.0] and all(
        math.copysign(1.0, value) == 1.0 for value in msg.effort)


def is_brake(msg: JointState) -> bool:
    """Zero effort, or (kinematic mode) zero wheel velocities and no effort."""
    values = msg.effort if msg.effort else msg.velocity
    return list(values) == [0.0, 0.0] and all(
        math.copysign(1.0, value) == 1.0 for value in values)


def assert_extreme_reply(reply: JointState, err: str, value: float, source: str,
                         field: str) -> None:
    """The reply to an input field holding `value` (one of EXTREMES).

    Finite; a brake for NaN; a controlled (non-zero) command for 1e-308 outside a quaternion
    (where a tiny component makes it no unit quaternion); a brake only with a warning naming the
    input and, by the regular expression `field`, its field.
    """
    assert all_finite(reply.effort) and all_finite(reply.velocity), reply
    if math.isnan(value):
        assert is_brake(reply), reply
    if value == 1e-308 and field != 'orientation':
        assert not is_brake(reply), reply
    if is_brake(reply):
        assert any(re.search(rf'{re.escape(source)}\W.*\b({field})\b', line)
                   for line in err.splitlines() if 'braking' in line), err


def odometry_finite(msg: Odometry) -> bool:
    pose, twist = msg.pose.pose, msg.twist.twist
    return all_finite((pose.position.x, pose.position.y, pose.position.z, pose.orientation.x,
                       pose.orientation.y, pose.orientation.z, pose.orientation.w,
                       twist.linear.x, twist.angular.z))


def pose_finite(msg: PoseStamped) -> bool:
    pose = msg.pose
    return all_finite((pose.position.x, pose.position.y, pose.orientation.z, pose.orientation.w))


def reset_throttle(node) -> None:
    """Forget the node's throttled warnings, so that its next one is printed.

    rclpy keeps one throttle state per call site in the node's logger.
    """
    node.get_logger().contexts.clear()


class ControllerRig:
    """A leader or follower node under test, fed and watched by the tester node."""

    def __init__(self, graph, node, namespace: str, frames: Frames) -> None:
        self.graph, self.node, self.frames = graph, node, frames
        self.odom = graph.publisher(Odometry, f'{namespace}/odom')
        self.torques = graph.timed_recorder(JointState, f'{namespace}/wheel_torques')
        self.states = graph.recorder(Odometry, f'{namespace}/formation/state')
        self.targets = graph.recorder(PoseStamped, f'{namespace}/formation/target')
        self.stamp = T0

    def next_odometry(self, state: RobotState) -> Odometry:
        self.stamp += DT
        return odometry_message(state, self.stamp, self.frames)

    def reply(self, odom: Odometry) -> JointState:
        """Publish odom and return the wheel_torques computed for its stamp."""
        stamp = ns_from_time(odom.header.stamp)

        def replies() -> list:
            return [msg for _, msg, _ in self.torques if ns_from_time(msg.header.stamp) == stamp]
        self.odom.publish(odom)
        self.graph.spin_until(replies, REPLY_TIMEOUT, f'wheel_torques stamped {stamp}')
        (reply,) = replies()
        assert reply.name == JOINTS.names
        return reply

    def assert_never_non_finite(self) -> None:
        """Every wheel_torques, formation/state and formation/target published was finite."""
        assert self.torques, 'no wheel_torques at all'
        self.graph.spin_for(0.05)  # formation/state and target follow the last wheel_torques
        for _, msg, _ in self.torques:
            assert all_finite(msg.effort) and all_finite(msg.velocity), msg
        assert all(map(odometry_finite, self.states)), self.states
        assert all(map(pose_finite, self.targets)), self.targets


class FollowerRig(ControllerRig):
    def __init__(self, graph, **parameters: object) -> None:
        node = graph.start(FollowerNode, '/robot2', leader='robot1', **parameters)
        super().__init__(graph, node, '/robot2', FOLLOWER_FRAMES)
        self.leader_state = graph.publisher(Odometry, '/robot1/formation/state')
        self.leader_torque = graph.publisher(JointState, '/robot1/wheel_torques')
        self.state_probe = graph.probe(node, Odometry, '/robot1/formation/state')
        self.torque_probe = graph.probe(node, JointState, '/robot1/wheel_torques')
        graph.wait_matched()

    def lead(self, state: Odometry | RobotState = LEADER,
             torque: JointState | tuple = LEADER_TORQUE) -> None:
        """Leader data of the current instant, handled by the follower before anything else."""
        if isinstance(state, RobotState):
            state = odometry_message(state, self.stamp, LEADER_FRAMES)
        if isinstance(torque, tuple):
            torque = torque_message(*torque, self.stamp)
        self.graph.deliver(self.leader_state, state, self.state_probe)
        self.graph.deliver(self.leader_torque, torque, self.torque_probe)

    def controlled_reply(self, state: RobotState = FOLLOWER) -> JointState:
        """A reply with good inputs: finite and not zero (the follower is off its slot)."""
        reply = self.reply(self.next_odometry(state))
        assert all_finite(reply.effort) and not is_zero(reply), reply
        return reply


# --- follower ------------------------------------------------------------------------------------
@pytest.mark.parametrize('path, value', BAD_ODOMETRY, ids=BAD_ODOMETRY_IDS)
def test_follower_brakes_on_non_finite_odometry(graph, path, value):
    rig = FollowerRig(graph, **QUIET)
    rig.lead()
    rig.controlled_reply()
    bad = corrupt(rig.next_odometry(FOLLOWER), path, value)
    assert is_zero(rig.reply(bad))
    rig.controlled_reply()  # and controls again on the next good sample
    rig.assert_never_non_finite()


@pytest.mark.parametrize('path, value', BAD_ODOMETRY, ids=BAD_ODOMETRY_IDS)
def test_follower_brakes_on_non_finite_leader_state(graph, path, value):
    rig = FollowerRig(graph, **QUIET)
    rig.lead()
    rig.controlled_reply()
    rig.lead(corrupt(odometry_message(LEADER, rig.stamp, LEADER_FRAMES), path, value))
    assert is_zero(rig.reply(rig.next_odometry(FOLLOWER)))
    assert is_zero(rig.reply(rig.next_odometry(FOLLOWER)))  # it stays the latest leader data
    rig.lead()
    rig.controlled_reply()
    rig.assert_never_non_finite()


@pytest.mark.parametrize('effort', [(NAN, 0.2), (0.3, INF), (-INF, NAN)])
def test_follower_brakes_on_non_finite_leader_torque(graph, effort):
    rig = FollowerRig(graph, **QUIET)
    rig.lead()
    rig.controlled_reply()
    rig.lead(torque=effort)
    assert is_zero(rig.reply(rig.next_odometry(FOLLOWER)))
    rig.lead()
    rig.controlled_reply()
    rig.assert_never_non_finite()


def test_follower_brakes_on_unusable_leader_torque_message(graph):
    rig = FollowerRig(graph, **QUIET)
    rig.lead(torque=JointState(name=['left_wheel_joint', 'right_wheel_joint'],
                               velocity=[NAN, 1.0]))  # velocity command with a NaN
    assert is_zero(rig.reply(rig.next_odometry(FOLLOWER)))
    rig.lead(torque=JointState(name=['left_wheel_joint'], effort=[0.1]))  # a wheel missing
    assert is_zero(rig.reply(rig.next_odometry(FOLLOWER)))
    rig.assert_never_non_finite()


@pytest.mark.parametrize('state', [
    RobotState(-7.45, 0.0, 0.0),  # 5 m behind its slot
    RobotState(3.0, 4.0, 2.0, -1.0, 0.5),  # far ahead, facing away, reversing
    RobotState(-2.45, 5.0, -1.5, 2.0, -1.0),  # 5 m to the side, fast
    RobotState(-2.45, -5.0, math.pi, 0.0, 2.0),  # 5 m to the other side, spinning
], ids=['behind', 'ahead', 'left', 'right'])
def test_follower_torque_saturates_at_max_wheel_torque(graph, state):
    rig = FollowerRig(graph, max_wheel_torque=2.0, **QUIET)
    rig.lead()
    reply = rig.controlled_reply(state)
    assert max(abs(value) for value in reply.effort) <= 2.0
    # the limit was needed: the larger wheel torque sits at it (scaling keeps the ratio)
    assert max(abs(value) for value in reply.effort) == pytest.approx(2.0, rel=1e-12)
    rig.assert_never_non_finite()


def test_follower_brakes_without_leader_data(graph):
    rig = FollowerRig(graph, **QUIET)
    for _ in range(3):
        assert is_zero(rig.reply(rig.next_odometry(FOLLOWER)))
    rig.lead()
    rig.controlled_reply()
    rig.assert_never_non_finite()


def test_follower_brakes_with_only_half_the_leader_data(graph):
    rig = FollowerRig(graph, **QUIET)
    state = odometry_message(LEADER, rig.stamp, LEADER_FRAMES)
    graph.deliver(rig.leader_state, state, rig.state_probe)  # formation/state, no wheel_torques
    assert is_zero(rig.reply(rig.next_odometry(FOLLOWER)))
    rig.assert_never_non_finite()


def test_follower_brakes_when_leader_data_is_older_than_leader_timeout(graph):
    timeout = 1.0
    rig = FollowerRig(graph, odom_timeout=60.0, leader_timeout=timeout)
    rig.lead()
    handled = time.monotonic()  # the follower received the leader data before this
    rig.controlled_reply()
    graph.spin_for(timeout - (time.monotonic() - handled) + 0.05)
    assert is_zero(rig.reply(rig.next_odometry(FOLLOWER)))
    assert is_zero(rig.reply(rig.next_odometry(FOLLOWER)))
    rig.lead()  # fresh leader data: controlling again
    rig.controlled_reply()
    rig.assert_never_non_finite()


def test_follower_watchdog_brakes_on_stale_odometry(graph, capfd):
    timeout = 0.2
    rig = FollowerRig(graph, odom_timeout=timeout, leader_timeout=60.0)
    rig.lead()
    sent = time.monotonic()  # the follower notes the odometry's arrival after this
    rig.controlled_reply()
    stamps = {rig.stamp}

    def watchdog_messages() -> list:
        return [(arrival, msg) for arrival, msg, _ in rig.torques
                if ns_from_time(msg.header.stamp) not in stamps]
    graph.spin_until(watchdog_messages, 5.0, 'the watchdog to publish')
    arrival, msg = watchdog_messages()[0]
    assert is_zero(msg)
    assert timeout <= arrival - sent <= timeout + 0.8  # timer period is timeout / 2
    assert abs(ns_from_time(msg.header.stamp) - time.time_ns()) < 5e9  # stamped with its clock
    graph.spin_for(3 * timeout)  # it keeps braking
    assert len(watchdog_messages()) >= 2 and all(is_zero(m) for _, m in watchdog_messages())
    rig.controlled_reply()  # odometry back: controlling again
    rig.assert_never_non_finite()
    err = capfd.readouterr().err
    assert 'no odometry for' in err and 'braking' in err, err
    assert 'odometry is back' in err, err


@pytest.mark.parametrize('mode', ['computed_torque', 'kinematic', 'nn', 'case1'])
@pytest.mark.parametrize('path, field', ODOMETRY_FIELDS, ids=ODOMETRY_FIELD_IDS)
def test_follower_outputs_stay_finite_for_extreme_odometry(graph, capfd, path, field, mode):
    rig = FollowerRig(graph, mode=mode, **QUIET)
    rig.lead()
    for value in EXTREMES:
        assert not is_brake(rig.reply(rig.next_odometry(FOLLOWER)))
        reset_throttle(rig.node)
        capfd.readouterr()
        reply = rig.reply(corrupt(rig.next_odometry(FOLLOWER), path, value))
        assert_extreme_reply(reply, capfd.readouterr().err, value, 'odometry', field)
    assert not is_brake(rig.reply(rig.next_odometry(FOLLOWER)))
    rig.assert_never_non_finite()


@pytest.mark.parametrize('path, field', ODOMETRY_FIELDS, ids=ODOMETRY_FIELD_IDS)
def test_follower_outputs_stay_finite_for_extreme_leader_state(graph, capfd, path, field):
    rig = FollowerRig(graph, **QUIET)
    for value in EXTREMES:
        rig.lead()
        rig.controlled_reply()
        reset_throttle(rig.node)
        capfd.readouterr()
        rig.lead(corrupt(odometry_message(LEADER, rig.stamp, LEADER_FRAMES), path, value))
        reply = rig.reply(rig.next_odometry(FOLLOWER))
        assert_extreme_reply(reply, capfd.readouterr().err, value, 'leader /robot1 state', field)
    rig.lead()
    rig.controlled_reply()
    rig.assert_never_non_finite()


@pytest.mark.parametrize('kind', ['effort', 'velocity'])
@pytest.mark.parametrize('wheel', [0, 1], ids=['left', 'right'])
def test_follower_outputs_stay_finite_for_extreme_leader_torque(graph, capfd, kind, wheel):
    rig = FollowerRig(graph, **QUIET)
    for value in EXTREMES:
        rig.lead()
        rig.controlled_reply()
        reset_throttle(rig.node)
        capfd.readouterr()
        values = list(LEADER_TORQUE)
        values[wheel] = value
        rig.lead(torque=JointState(name=JOINTS.names, **{kind: values}))
        reply = rig.reply(rig.next_odometry(FOLLOWER))
        assert_extreme_reply(reply, capfd.readouterr().err, value,
                             'leader /robot1 wheel_torques', f'{kind}|left|right')
    rig.assert_never_non_finite()


# a LaserScan's fields are float32: 1e308 arrives as inf, 1e-308 as 0
SCAN_FIELDS = ['ranges', 'angle_min', 'angle_increment', 'range_min', 'range_max']


def scan_message(stamp_ns: int, **values: float) -> LaserScan:
    """A 90-beam scan around the follower's heading that sees its leader's body 2.5 m ahead."""
    ranges = [2.5 if abs(k - 45) < 5 else INF for k in range(90)]
    msg = fill_scan(LaserScan(), Scan(-math.pi / 4, math.pi / 180, tuple(ranges), 0.05, 10.0),
                    stamp_ns)
    for name, value in values.items():
        setattr(msg, name, [value] * len(msg.ranges) if name == 'ranges' else value)
    return msg


@pytest.mark.parametrize('field', SCAN_FIELDS)
def test_follower_outputs_stay_finite_for_extreme_scan(graph, capfd, field):
    rig = FollowerRig(graph, avoidance__law='bounded', **QUIET)
    scan = graph.publisher(LaserScan, '/robot2/scan')
    scan_probe = graph.probe(rig.node, LaserScan, '/robot2/scan')
    graph.wait_matched()
    rig.lead()
    for value in EXTREMES:
        graph.deliver(scan, scan_message(rig.stamp), scan_probe)
        rig.controlled_reply()
        graph.deliver(scan, scan_message(rig.stamp, **{field: value}), scan_probe)
        reply = rig.reply(rig.next_odometry(FOLLOWER))
        assert all_finite(reply.effort) and not is_brake(reply), reply  # a scan never brakes
    rig.assert_never_non_finite()


def test_follower_takes_a_lidars_scan_and_refuses_bytes_that_are_no_laser_scan(graph, capfd):
    rig = FollowerRig(graph, avoidance__law='bounded', **QUIET)
    lidar = graph.tester.create_publisher(LaserScan, '/robot2/scan', qos_profile_sensor_data)
    scan_probe: list = []  # raw: rclpy could not make a LaserScan of the bad bytes
    rig.node.create_subscription(LaserScan, '/robot2/scan', scan_probe.append, scan_qos(False),
                                 raw=True)
    graph.wait_matched()
    rig.lead()
    good = scan_message(rig.stamp)
    graph.deliver(lidar, good, scan_probe)
    assert rig.node.latest[2] == decode_laser_scan(serialize_message(good))  # the scan seen
    rig.controlled_reply()
    data = serialize_message(good)
    for bad in (data[:len(data) // 2], b'\x00\x07\x00\x00' + data[4:], data[:12]):
        reset_throttle(rig.node)
        capfd.readouterr()
        graph.deliver(lidar, bad, scan_probe)
        reply = rig.reply(rig.next_odometry(FOLLOWER))
        assert all_finite(reply.effort) and not is_brake(reply), reply
        assert '/robot2/scan: not a LaserScan' in capfd.readouterr().err
        assert rig.node.latest[2].stamp_ns == ns_from_time(good.header.stamp)  # still the last
    rig.assert_never_non_finite()


# --- leader -------------------------------------------------------------------------------------
class LeaderRig(ControllerRig):
    def __init__(self, graph, **parameters: object) -> None:
        node = graph.start(LeaderNode, '/robot1', **parameters)
        super().__init__(graph, node, '/robot1', LEADER_FRAMES)
        graph.wait_matched()


@pytest.mark.parametrize('path, value', BAD_ODOMETRY, ids=BAD_ODOMETRY_IDS)
def test_leader_brakes_on_non_finite_odometry(graph, path, value):
    rig = LeaderRig(graph, odom_timeout=60.0)
    # first sample non-finite: no reference cart may start from it
    assert is_zero(rig.reply(corrupt(rig.next_odometry(LEADER), path, value)))
    good = rig.next_odometry(RobotState(0.0, 0.0, 0.0, 0.0, 0.0))
    reply = rig.reply(good)
    assert all_finite(reply.effort)
    assert is_zero(rig.reply(corrupt(rig.next_odometry(LEADER), path, value)))
    rig.assert_never_non_finite()


@pytest.mark.parametrize('mode', ['computed_torque', 'kinematic', 'nn', 'case1'])
@pytest.mark.parametrize('path, field', ODOMETRY_FIELDS, ids=ODOMETRY_FIELD_IDS)
def test_leader_outputs_stay_finite_for_extreme_odometry(graph, capfd, path, field, mode):
    rig = LeaderRig(graph, mode=mode, odom_timeout=60.0)
    for value in EXTREMES:
        assert not is_brake(rig.reply(rig.next_odometry(LEADER)))
        reset_throttle(rig.node)
        capfd.readouterr()
        reply = rig.reply(corrupt(rig.next_odometry(LEADER), path, value))
        assert_extreme_reply(reply, capfd.readouterr().err, value, 'odometry', field)
    rig.assert_never_non_finite()


def test_leader_finite_torque_and_state_republished_with_its_stamp(graph):
    rig = LeaderRig(graph, odom_timeout=60.0)
    sent = []
    for k in range(3):
        odom = rig.next_odometry(RobotState(0.1 * k, 0.02, 0.01, 0.5, 0.0))
        sent.append(odom)
        reply = rig.reply(odom)
        assert all_finite(reply.effort) and not is_zero(reply)
        assert reply.header.stamp == odom.header.stamp
    graph.spin_until(lambda: len(rig.states) >= len(sent), REPLY_TIMEOUT, 'formation/state')
    assert rig.states == sent  # the odometry it used, field for field, with the same stamp
    rig.assert_never_non_finite()


# --- plant --------------------------------------------------------------------------------------
class PlantRig:
    def __init__(self, graph, **parameters: object) -> None:
        self.graph = graph
        self.node = graph.start(PlantNode, '/robot1', **parameters)
        self.command = graph.publisher(JointState, '/robot1/wheel_torques')
        self.command_probe = graph.probe(self.node, JointState, '/robot1/wheel_torques')
        self.odom = graph.recorder(Odometry, '/robot1/odom')
        self.joints = graph.timed_recorder(JointState, '/robot1/joint_states')
        graph.wait_matched()

    def wait_effort(self, effort: list[float], after: int = 0, what: str = '') -> int:
        """Index of the first joint_states (from index `after`) reporting `effort`."""
        def found():
            return next((i for i in range(after, len(self.joints))
                         if list(self.joints[i][1].effort) == effort), None)
        self.graph.spin_until(lambda: found() is not None, REPLY_TIMEOUT,
                              what or f'joint_states effort {effort}')
        return found()

    def wait_twist(self, twist: tuple[float, float], after: int) -> None:
        """Wait for an odom (from index `after`) reporting (v, ω) = twist, exactly."""
        def found() -> bool:
            return any((msg.twist.twist.linear.x, msg.twist.twist.angular.z) == twist
                       for msg in self.odom[after:])
        self.graph.spin_until(found, REPLY_TIMEOUT, f'odom twist {twist}')

    def velocity_command(self, rates: list[float], twist: tuple[float, float]) -> None:
        """Deliver a wheel velocity command; wait for the plant to move at `twist`."""
        after = len(self.odom)
        self.graph.deliver(self.command, JointState(name=JOINTS.names, velocity=rates),
                           self.command_probe)
        self.wait_twist(twist, after)

    def assert_finite(self) -> None:
        assert self.odom and self.joints
        for msg in self.odom:
            pose, twist = msg.pose.pose, msg.twist.twist
            assert all_finite((pose.position.x, pose.position.y, pose.orientation.z,
                               pose.orientation.w, twist.linear.x, twist.angular.z)), msg
        for _, msg, _ in self.joints:
            assert all_finite((*msg.position, *msg.velocity, *msg.effort)), msg


@pytest.mark.parametrize('effort', [(NAN, 0.5), (1.0, INF), (-INF, -INF)])
def test_plant_applies_zero_torque_for_non_finite_command(graph, effort):
    rig = PlantRig(graph, command_timeout=60.0)
    rig.command.publish(torque_message(1.0, 0.5, 0))
    moving = rig.wait_effort([1.0, 0.5])
    rig.command.publish(torque_message(*effort, 0))
    stopped = rig.wait_effort([0.0, 0.0], moving, 'zero effort after the non-finite command')
    graph.spin_for(0.1)
    assert all(list(msg.effort) == [0.0, 0.0] for _, msg, _ in rig.joints[stopped:])
    rig.assert_finite()


def test_realtime_plant_samples_once_per_period_at_its_phase(graph):
    dt_ns, phase = 20_000_000, 0.5
    rig = PlantRig(graph, dt=dt_ns / 1e9, sampling_phase=phase)
    graph.spin_until(lambda: len(rig.odom) >= 25, REPLY_TIMEOUT, '25 odom samples')
    stamps = [ns_from_time(msg.header.stamp) for msg in rig.odom]
    assert min(b - a for a, b in zip(stamps, stamps[1:])) > dt_ns / 2  # one timer, not two
    offsets = sorted((stamp - phase * dt_ns) % dt_ns for stamp in stamps)
    late = offsets[len(offsets) // 2]  # the median tick: after its instant, by far less than dt
    assert late < dt_ns / 4, offsets


def test_plant_applies_zero_torque_once_command_is_older_than_command_timeout(graph):
    timeout = 0.2
    rig = PlantRig(graph, command_timeout=timeout)
    sent = time.monotonic()  # the plant receives the command after this
    rig.command.publish(torque_message(1.0, 0.5, 0))
    moving = rig.wait_effort([1.0, 0.5])
    stopped = rig.wait_effort([0.0, 0.0], moving, 'zero effort after command_timeout')
    assert timeout <= rig.joints[stopped][0] - sent <= timeout + 1.0
    assert all(list(msg.effort) == [1.0, 0.5] for _, msg, _ in rig.joints[moving:stopped])
    rig.command.publish(torque_message(-0.5, 0.5, 0))  # a new command is applied again
    rig.wait_effort([-0.5, 0.5], stopped)
    rig.assert_finite()


def with_extreme(rig: PlantRig, capfd, wheel: int,
                 pair: tuple[float, float]) -> Iterator[tuple[float, list[float]]]:
    """Each extreme value, and `pair` with it on `wheel`; log throttle and stderr reset."""
    for value in EXTREMES:
        reset_throttle(rig.node)
        capfd.readouterr()
        values = list(pair)
        values[wheel] = value
        yield value, values


@pytest.mark.parametrize('wheel', [0, 1], ids=['left', 'right'])
def test_plant_stays_finite_for_extreme_torque(graph, capfd, wheel):
    rig = PlantRig(graph, command_timeout=60.0)
    for value, effort in with_extreme(rig, capfd, wheel, (0.5, 0.5)):
        after = len(rig.joints)
        graph.deliver(rig.command, JointState(name=JOINTS.names, effort=effort),
                      rig.command_probe)
        if math.isnan(value):  # refused: zero torque
            rig.wait_effort([0.0, 0.0], after)
            assert 'wheel_torques refused (effort' in capfd.readouterr().err
        else:  # saturated at max_wheel_torque, wheel by wheel
            effort[wheel] = min(max(value, -MODEL.max_wheel_torque), MODEL.max_wheel_torque)
            rig.wait_effort(effort, after)
    rig.assert_finite()


@pytest.mark.parametrize('wheel', [0, 1], ids=['left', 'right'])
def test_plant_stays_finite_for_extreme_velocity_and_comes_to_rest(graph, capfd, wheel):
    rig = PlantRig(graph, command_timeout=60.0)
    for value, rates in with_extreme(rig, capfd, wheel, (1.0, 1.0)):
        v, w = MODEL.body_rates(*rates)
        if math.isnan(value):  # refused: zero torque, from rest
            rig.velocity_command(rates, (0.0, 0.0))
            assert 'wheel_torques refused (velocity' in capfd.readouterr().err
        elif abs(value) > 1.0:  # |v| and |ω| limited
            rig.velocity_command(rates, (min(max(v, -MAX_SPEED), MAX_SPEED),
                                         min(max(w, -MAX_YAW_RATE), MAX_YAW_RATE)))
            err = capfd.readouterr().err
            assert 'beyond the bound of this plant' in err and 'limited' in err, err
        else:
            rig.velocity_command(rates, (v, w))
        rig.velocity_command([0.0, 0.0], (0.0, 0.0))  # at rest again
    rig.assert_finite()


def test_plant_refuses_a_step_that_would_not_be_finite(graph, capfd):
    # RK4 over one 0.1 s step with friction 1e6 N s/m on 1 g is unstable: |v| grows ~1e30-fold
    # per step and overflows within a dozen
    rig = PlantRig(graph, command_timeout=60.0, dt=0.1, physics_substeps=1, mass=1e-3,
                   friction=[0.0, 1e6, 0.0, 0.0])
    rig.command.publish(torque_message(1.0, 1.0, 0))
    graph.spin_until(lambda: 'would not be finite: step refused' in capfd.readouterr().err,
                     REPLY_TIMEOUT + 30 * 0.1, 'the refused step')
    count = len(rig.odom) + 3
    graph.spin_until(lambda: len(rig.odom) >= count, REPLY_TIMEOUT, 'odom after the refusal')
    rig.assert_finite()


# --- obstacle sensor -----------------------------------------------------------------------------
def scan_valid(msg: LaserScan) -> bool:
    """Finite geometry; each range NaN (invalid), ±inf or in [range_min, range_max] (REP 117)."""
    return all_finite((msg.angle_min, msg.angle_max, msg.angle_increment, msg.range_min,
                       msg.range_max)) and all(
        math.isnan(r) or math.isinf(r) or msg.range_min <= r <= msg.range_max for r in msg.ranges)


@pytest.mark.parametrize('path, field', ODOMETRY_FIELDS, ids=ODOMETRY_FIELD_IDS)
def test_obstacle_sensor_scan_stays_valid_for_extreme_odometry(graph, capfd, path, field):
    node = graph.start(ObstacleSensorNode, '/robot1')
    odom = graph.publisher(Odometry, '/robot1/odom')
    obstacles = graph.publisher(MarkerArray, '/formation/obstacles')
    obstacles_probe = graph.probe(node, MarkerArray, '/formation/obstacles')
    scans = graph.recorder(LaserScan, '/robot1/scan')
    graph.wait_matched()
    graph.deliver(obstacles, fill_obstacles(MarkerArray(), [Circle((3.0, 0.0), 0.5)], T0,
                                            'world'), obstacles_probe)
    stamp = T0
    for value in EXTREMES:
        reset_throttle(node)
        capfd.readouterr()
        stamp += DT
        count = len(scans)
        odom.publish(corrupt(odometry_message(LEADER, stamp, LEADER_FRAMES), path, value))
        graph.spin_until(lambda: len(scans) > count, REPLY_TIMEOUT, 'a scan')
        scan = scans[-1]
        assert scan_valid(scan), scan
        if all(map(math.isnan, scan.ranges)):
            assert 'odometry is not finite' in capfd.readouterr().err
        assert not math.isnan(value) or all(map(math.isnan, scan.ranges)), scan
