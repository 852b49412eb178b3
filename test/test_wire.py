"""The hand-packed CDR of formation_ros.wire against rclpy's own (de)serialisation."""

import math
import random
import struct

from geometry_msgs.msg import AccelStamped, PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, LaserScan
from visualization_msgs.msg import MarkerArray, UVCoordinate

from formation_ros import wire
from formation_ros.conversions import (accel_message, command_message, fill_obstacles, fill_scan,
                                       Frames,
                                       obstacles_from_message, odometry_message, robot_state,
                                       set_stamp, target_message, target_pose, time_from_ns,
                                       WheelJoints)
from formation_ros.core.geometry import RobotState
from formation_ros.core.model import RobotModel, TorqueCommand, VelocityCommand
from formation_ros.core.obstacles import Circle, Polygon, Scan, Segment
from formation_ros.wire import (decode_accel, decode_clock, decode_joint_state, decode_laser_scan,
                                decode_obstacles, decode_odometry, decode_pose_stamped,
                                encode_clock,
                                encode_command, encode_twist, JointStateEncoder,
                                LaserScanEncoder, ObstaclesEncoder, odometry_or_unknown,
                                OdometryEncoder, PlanarTwistEncoder, PoseStampedEncoder,
                                stamp_ns, WeightsEncoder, WireError)

# Frame names of every length modulo 8, so that each alignment case of the doubles occurs.
FRAME_NAMES = ['', 'w', 'ab', 'abc', 'odom', 'world', 'robot1/base_link', 'r12/base_linkx']
STAMPS = [0, 1, 999_999_999, 1_000_000_000, 12_345_678_901_234, 2 ** 31 * 1_000_000_000 - 1]


def random_state(rng: random.Random) -> RobotState:
    return RobotState(*(rng.uniform(-1e4, 1e4) for _ in range(2)), rng.uniform(-3.1, 3.1),
                      rng.uniform(-10, 10), rng.uniform(-5, 5))


@pytest.mark.parametrize('world', FRAME_NAMES)
@pytest.mark.parametrize('base', FRAME_NAMES[::3])
def test_odometry_encoder_makes_the_message_rclpy_reads(world: str, base: str) -> None:
    rng = random.Random(f'{world}/{base}')
    frames = Frames(world, base)
    encoder = OdometryEncoder(frames)
    for stamp in STAMPS:
        state = random_state(rng)
        assert deserialize_message(encoder.encode(state, stamp), Odometry) == (
            odometry_message(state, stamp, frames))


@pytest.mark.parametrize('world', FRAME_NAMES)
def test_decode_odometry_reads_what_rclpy_writes(world: str) -> None:
    rng = random.Random(world)
    for stamp in STAMPS:
        msg = odometry_message(random_state(rng), stamp, Frames(world, world + '/base'))
        msg.pose.covariance = [rng.random() for _ in range(36)]
        msg.twist.covariance = [rng.random() for _ in range(36)]
        msg.twist.twist.linear.y = 7.0  # fields the planar state ignores
        msg.pose.pose.position.z = -3.0
        assert decode_odometry(serialize_message(msg)) == (stamp, robot_state(msg))


def test_decode_odometry_reads_the_same_message_once(monkeypatch) -> None:
    reads = []
    read = wire._read_odometry
    monkeypatch.setattr(wire, '_read_odometry', lambda data: reads.append(data) or read(data))
    encoder = OdometryEncoder(Frames('world', 'robot1/base_link'))
    first = encoder.encode(RobotState(1.0, 2.0, 0.5, 0.25, -0.125), 5)
    later = encoder.encode(RobotState(1.0, 2.0, 0.5, 0.25, -0.125), 6)
    moved = encoder.encode(RobotState(1.0, 2.5, 0.5, 0.25, -0.125), 5)
    for data, expected_reads in [(first, 1), (first, 0), (bytes(bytearray(first)), 0),
                                 (later, 1), (moved, 1), (first, 0), (first[:-8], 1)]:
        count = len(reads)
        try:
            assert decode_odometry(data) == read(data)
        except WireError:
            with pytest.raises(WireError):
                read(data)
        assert len(reads) - count == expected_reads, data
    assert decode_odometry(moved)[1].y == 2.5 and decode_odometry(later)[0] == 6
    for stamp in range(100, 100 + 2 * wire._ODOMETRY_KEPT):  # a bounded memory
        assert decode_odometry(encoder.encode(RobotState(1.0, 2.0, 0.5), stamp))[0] == stamp
    assert len(wire._read_odometries) == wire._ODOMETRY_KEPT
    count = len(reads)
    assert decode_odometry(first) == read(first) and len(reads) == count + 1  # forgotten


def test_decode_odometry_keeps_non_finite_values_for_the_nodes_to_refuse() -> None:
    msg = odometry_message(RobotState(1.0, 2.0, 0.3, 4.0, 5.0), 10, Frames('world', 'b'))
    msg.pose.pose.orientation.z = math.inf
    msg.twist.twist.linear.x = math.nan
    _, state = decode_odometry(serialize_message(msg))
    assert math.isnan(state.yaw) and math.isnan(state.v) and not state.is_finite()
    assert (state.x, state.y, state.w) == (1.0, 2.0, 5.0)


@pytest.mark.parametrize('names', [['left_wheel_joint', 'right_wheel_joint'], ['r', 'l'], [],
                                   ['a', 'bb', 'ccc']])
def test_joint_state_round_trips_through_rclpy(names: list[str]) -> None:
    rng = random.Random(len(names))
    for stamp in STAMPS:
        position, velocity, effort = ([rng.uniform(-9, 9) for _ in names] for _ in range(3))
        for fields in ({'position': position, 'velocity': velocity, 'effort': effort},
                       {'effort': effort}, {'velocity': velocity}, {}):
            msg = JointState(name=names, **fields)
            set_stamp(msg.header, stamp)
            data = JointStateEncoder(names).encode(stamp, **fields)
            assert deserialize_message(data, JointState) == msg
            decoded = decode_joint_state(serialize_message(msg))
            assert decoded == (stamp, names, tuple(fields.get('position', ())),
                               tuple(fields.get('velocity', ())), tuple(fields.get('effort', ())))


def test_decode_joint_state_reads_a_frame_id() -> None:
    msg = JointState(name=['left_wheel_joint', 'right_wheel_joint'], effort=[1.5, -2.5])
    msg.header.frame_id = 'base_link'
    set_stamp(msg.header, 42)
    assert decode_joint_state(serialize_message(msg)).effort == (1.5, -2.5)


@pytest.mark.parametrize('command', [TorqueCommand(1.25, -3.5), VelocityCommand(0.7, -0.2)])
def test_encode_command_is_the_wheel_torques_message(command) -> None:
    joints, model = WheelJoints(), RobotModel()
    data = encode_command(JointStateEncoder(joints.names), command, 77, model)
    assert deserialize_message(data, JointState) == command_message(command, 77, joints, model)


@pytest.mark.parametrize('frame', FRAME_NAMES)
def test_pose_stamped_round_trips_through_rclpy(frame: str) -> None:
    rng = random.Random(frame)
    for stamp in STAMPS:
        pose = (rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-3.1, 3.1))
        msg = target_message(pose, stamp, frame)
        assert deserialize_message(PoseStampedEncoder(frame).encode(pose, stamp),
                                   PoseStamped) == msg
        assert decode_pose_stamped(serialize_message(msg)) == (stamp, target_pose(msg))


@pytest.mark.parametrize('stamp', STAMPS)
def test_clock_round_trips_through_rclpy(stamp: int) -> None:
    msg = Clock(clock=time_from_ns(stamp))
    assert deserialize_message(encode_clock(stamp), Clock) == msg
    assert decode_clock(serialize_message(msg)) == stamp == stamp_ns(serialize_message(msg))


SHAPES = [Circle((6.55, -10.0), 0.4), Polygon(((10.1, 12.7), (10.7, 12.7), (10.7, 13.3))),
          Segment((4.62, 14.0), (5.32, 14.4))]


@pytest.mark.parametrize('frame', FRAME_NAMES)
def test_obstacles_round_trip_through_rclpy(frame: str) -> None:
    for stamp in STAMPS:
        for shapes in (SHAPES, SHAPES[::-1], SHAPES[1:2], SHAPES[2:], []):
            msg = fill_obstacles(MarkerArray(), shapes, stamp, frame)
            assert deserialize_message(ObstaclesEncoder(frame).encode(shapes, stamp),
                                       MarkerArray) == msg
            assert decode_obstacles(serialize_message(msg)) == (
                stamp if shapes else None, shapes)
            assert obstacles_from_message(msg) == shapes


def test_decode_obstacles_walks_any_marker_content() -> None:
    msg = fill_obstacles(MarkerArray(), SHAPES, 5, 'world')
    first, last = msg.markers[0], msg.markers[-1]
    first.text, first.colors, first.frame_locked = 'rock', [first.color] * 3, True
    first.texture.data, first.texture.format = b'\x01\x02\x03', 'png'
    last.mesh_file.data, last.mesh_resource = b'\x07' * 5, 'package://m.dae'
    msg.markers[1].uv_coordinates = [UVCoordinate(u=0.5, v=0.25)] * 2
    assert decode_obstacles(serialize_message(msg)) == (5, SHAPES)


@pytest.mark.parametrize('change, match', [
    (lambda m: setattr(m, 'ns', 'tree'), r"markers\[0\]: unknown obstacle kind 'tree'"),
    (lambda m: setattr(m.scale, 'x', 0.0), r'markers\[0\]: not a circle: radius'),
])
def test_a_marker_that_is_no_obstacle_is_named(change, match: str) -> None:
    msg = fill_obstacles(MarkerArray(), SHAPES, 5, 'world')
    change(msg.markers[0])
    with pytest.raises(ValueError, match=match):
        decode_obstacles(serialize_message(msg))
    with pytest.raises(ValueError, match=match):
        obstacles_from_message(msg)


def obstacle_bytes(shapes: list, stamps: list[int]) -> bytes:
    """The /formation/obstacles bytes of rclpy for the shapes, marker k stamped stamps[k]."""
    msg = fill_obstacles(MarkerArray(), shapes, 0, 'world')
    for marker, stamp in zip(msg.markers, stamps):
        marker.header.stamp = time_from_ns(stamp)
    return serialize_message(msg)


def test_decode_obstacles_reads_again_only_what_changed_beyond_the_stamps(monkeypatch) -> None:
    walked = []
    walk = wire._walk_obstacles
    monkeypatch.setattr(wire, '_walk_obstacles', lambda data: walked.append(data) or walk(data))
    moved = [Circle((6.55, -10.0), 0.41), *SHAPES[1:]]
    for shapes, stamps, walks in [
            (SHAPES, [5, 5, 5], 1), (SHAPES, [5, 5, 5], 0),  # the same bytes again
            (SHAPES, [7, 7, 7], 0), (SHAPES, [9, 3, 2 ** 40], 0),  # other stamps only
            (moved, [9, 9, 9], 1),  # one radius changed
            (SHAPES[:2], [9, 9], 1), ([], [], 1), ([], [], 0), (SHAPES, [1, 1, 1], 1)]:
        count = len(walked)
        assert decode_obstacles(obstacle_bytes(shapes, stamps)) == (
            stamps[0] if stamps else None, shapes)
        assert len(walked) - count == walks, (shapes, stamps)
    first = decode_obstacles(obstacle_bytes(SHAPES, [1, 1, 1]))[1]
    first.clear()  # a caller's list is its own
    assert decode_obstacles(obstacle_bytes(SHAPES, [2, 2, 2]))[1] == SHAPES


def test_decode_obstacles_reads_every_changed_byte_but_the_stamps() -> None:
    data = ObstaclesEncoder('world').encode(SHAPES, 5)
    stamps = wire._walk_obstacles(data).stamps
    assert decode_obstacles(data) == (5, SHAPES)
    for at in range(4, len(data)):
        changed = bytearray(data)
        changed[at] ^= 0x40
        try:
            expected = wire._walk_obstacles(bytes(changed))
        except ValueError:  # WireError too
            with pytest.raises(ValueError):
                decode_obstacles(bytes(changed))
            continue
        assert decode_obstacles(bytes(changed)) == (
            stamp_ns(changed, stamps[0]), list(expected.shapes)), at
        assert decode_obstacles(data) == (5, SHAPES), at


def lidar_scan(frame: str, stamp: int, ranges: list[float],
               intensities: tuple[float, ...] = ()) -> LaserScan:
    """A LaserScan as a real lidar publishes it: every field set, float32 values."""
    msg = LaserScan(angle_min=-2.356194, angle_max=2.356194, angle_increment=0.0065540,
                    time_increment=1.7e-5, scan_time=0.025, range_min=0.02, range_max=30.0,
                    ranges=ranges, intensities=list(intensities))
    msg.header.frame_id, msg.header.stamp = frame, time_from_ns(stamp)
    return msg


@pytest.mark.parametrize('frame', FRAME_NAMES)
def test_decode_laser_scan_reads_what_rclpy_writes(frame: str) -> None:
    for stamp in STAMPS:
        for ranges, intensities in [([], ()), ([1.25], ()), ([0.1, 3.3], (7.0, 8.0, 9.0)),
                                    ([0.5, math.inf, -math.inf, math.nan, 1e-3, 29.99], ())]:
            msg = lidar_scan(frame, stamp, ranges, intensities)
            data = serialize_message(msg)
            values = decode_laser_scan(data)
            read = deserialize_message(data, LaserScan)
            assert values.stamp_ns == stamp
            for name in ('angle_min', 'angle_increment', 'range_min', 'range_max'):
                assert getattr(values, name) == getattr(read, name), name
            assert len(values.ranges) == len(read.ranges)
            assert all(type(r) is float for r in values.ranges)
            assert np.array_equal(values.ranges, np.asarray(read.ranges, dtype=float),
                                  equal_nan=True)
            scan = values.scan()
            assert (scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max) == (
                read.angle_min, read.angle_increment, read.range_min, read.range_max)


def test_the_simulated_scan_is_read_back_as_the_scan_it_packs() -> None:
    scan = Scan(-math.pi, 2 * math.pi / 180, (0.5, math.inf, -math.inf, 3.999, 1e-3), 0.05, 4.0)
    values = decode_laser_scan(LaserScanEncoder('robot2/front_point').encode(scan, STAMPS[4]))
    assert values.stamp_ns == STAMPS[4]
    assert values.scan() == Scan(*(float(np.float32(x)) for x in (
        scan.angle_min, scan.angle_increment)), tuple(float(np.float32(r)) for r in scan.ranges),
        float(np.float32(scan.range_min)), scan.range_max)


def test_a_laser_scan_with_unusable_geometry_is_read_then_refused_as_a_scan() -> None:
    msg = lidar_scan('laser', 5, [1.0])
    msg.angle_increment = math.nan
    values = decode_laser_scan(serialize_message(msg))
    assert values.stamp_ns == 5
    with pytest.raises(ValueError, match='angle_increment'):
        values.scan()


def test_big_endian_messages_are_read() -> None:
    clock = b'\x00\x00\x00\x00' + struct.pack('>iI', 3, 250)
    assert decode_clock(clock) == stamp_ns(clock) == 3_000_000_250
    pose = (b'\x00\x00\x00\x00' + struct.pack('>iII', 1, 2, 2) + b'w\x00' + b'\x00' * 2
            + struct.pack('>7d', 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0))
    assert decode_pose_stamped(pose) == (1_000_000_002, (1.0, 2.0, 0.0))


@pytest.mark.parametrize('decode', [decode_odometry, decode_joint_state, decode_pose_stamped,
                                    decode_clock, decode_obstacles, decode_laser_scan])
def test_truncated_or_foreign_bytes_raise_wire_error(decode) -> None:
    whole = {decode_odometry: OdometryEncoder(Frames('w', 'b')).encode(RobotState(1, 2, 3), 5),
             decode_joint_state: JointStateEncoder(['a', 'b']).encode(5, effort=(1.0, 2.0)),
             decode_pose_stamped: PoseStampedEncoder('world').encode((1.0, 2.0, 0.5), 5),
             decode_clock: encode_clock(5),
             decode_obstacles: ObstaclesEncoder('world').encode(SHAPES, 5),
             decode_laser_scan: serialize_message(lidar_scan('laser', 5, [1.0, 2.0]))}[decode]
    decode(whole)
    for cut in range(len(whole)):
        with pytest.raises(WireError):
            decode(whole[:cut])
    with pytest.raises(WireError, match='not a plain CDR message'):
        decode(b'\x00\x07\x00\x00' + whole[4:])


def test_a_sequence_longer_than_the_message_is_refused() -> None:
    data = bytearray(serialize_message(JointState(name=[], effort=[1.0])))
    struct.pack_into('<I', data, 24, 2 ** 30)  # position count: after stamp, frame, names
    with pytest.raises(WireError, match='does not fit'):
        decode_joint_state(bytes(data))


def test_sensors_take_unreadable_odometry_as_an_unknown_state() -> None:
    data = serialize_message(odometry_message(RobotState(1, 2, 3), 123, Frames('w', 'b')))
    stamp, state = odometry_or_unknown(data[:40])
    assert stamp == 123 and not state.is_finite()


def test_formation_accel_is_read_from_rclpys_bytes_for_every_frame_length() -> None:
    for frame in FRAME_NAMES:
        for stamp in STAMPS:
            msg = accel_message(VelocityCommand(1.0, -0.5, 0.25, -3.5), stamp, frame)
            assert decode_accel(serialize_message(msg)) == (stamp, (0.25, -3.5))


def test_scans_are_packed_as_the_laser_scan_of_their_fields() -> None:
    for frame in FRAME_NAMES:
        for ranges in ((), (1.25,), (0.5, math.inf, -math.inf, 3.999, 1e-3)):
            scan = Scan(-math.pi, 2 * math.pi / 180, ranges, 0.05, 4.0)
            msg = LaserScan()
            msg.header.frame_id = frame
            assert deserialize_message(LaserScanEncoder(frame).encode(scan, STAMPS[3]),
                                       LaserScan) == deserialize_message(serialize_message(
                                           fill_scan(msg, scan, STAMPS[3])), LaserScan)


def test_nn_weights_are_named_entries_then_their_norm() -> None:
    weights = np.arange(-3.0, 3.0).reshape(3, 2) / 7.0
    msg = deserialize_message(WeightsEncoder(weights.shape).encode(weights, STAMPS[4]),
                              JointState)
    assert list(msg.name) == ['W[0][0]', 'W[0][1]', 'W[1][0]', 'W[1][1]', 'W[2][0]', 'W[2][1]',
                              'norm']
    assert list(msg.position) == weights.ravel().tolist() + [float(np.linalg.norm(weights))]


def test_cmd_vel_and_formation_accel_are_the_twist_and_accel_rclpy_reads() -> None:
    command = VelocityCommand(1.0, -0.5, 0.25, -3.5)
    twist = deserialize_message(encode_twist(command), Twist)
    assert (twist.linear.x, twist.angular.z, twist.linear.y, twist.angular.x) == (
        1.0, -0.5, 0.0, 0.0)
    for frame in FRAME_NAMES:
        for stamp in STAMPS:
            # (not the bytes of serialize_message: rclpy leaves its padding uninitialised)
            data = PlanarTwistEncoder(frame).encode(command.v_dot, command.w_dot, stamp)
            stamped = deserialize_message(PlanarTwistEncoder(frame).encode(1.0, -0.5, stamp),
                                          TwistStamped)
            assert (stamped.header.frame_id, stamped.twist.linear.x,
                    stamped.twist.angular.z) == (frame, 1.0, -0.5)
            assert deserialize_message(data, AccelStamped) == accel_message(command, stamp, frame)
