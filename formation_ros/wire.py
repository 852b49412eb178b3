"""CDR bytes <-> core values for the topics that every sampling instant carries.

rclpy turns a taken message into Python objects field by field and back on publish; for
nav_msgs/Odometry (two 36-element covariances) a publish and take cost ~86 us here, against ~8 us
for the same bytes published and taken raw. So the nodes publish odom, joint_states,
wheel_torques, formation/state, formation/target, scan, /formation/obstacles and /clock as CDR
bytes packed here, take them raw (a real lidar's scan too) and read only the fields they use.
The bytes deserialise to the same message as rclpy's serialize_message makes (test_wire checks
it; padding bytes aside, which rclpy leaves uninitialised), so every other ROS tool sees plain
messages; either byte order is read. The decoders of messages that several nodes of a process
take (odometry, obstacles) remember the last message read, so that it is read once. With
conversions.py, this is the only place that knows message fields.
"""

from functools import lru_cache
import math
import struct
import threading
from typing import NamedTuple, Sequence

import numpy as np
from visualization_msgs.msg import Marker

from formation_ros.conversions import (Frames, marker_geometry, OBSTACLE_COLOR, obstacle_shape,
                                       planar_state)
from formation_ros.core.geometry import quaternion_from_yaw, RobotState
from formation_ros.core.model import Command, RobotModel, TorqueCommand, VelocityCommand
from formation_ros.core.obstacles import Scan, Shape
from formation_ros.core.timing import NS_PER_S

CDR_LE = b'\x00\x01\x00\x00'  # encapsulation header: plain CDR, little-endian (rmw_fastrtps)
_BYTE_ORDER = {0: '>', 1: '<'}  # encapsulation id (its second byte) -> struct byte order
_HEADER = 4  # CDR alignment counts from the end of the encapsulation header
_COVARIANCE = 36  # float64 entries of a 6x6 covariance
_STAMP = struct.Struct('<iI')
_POSE = struct.Struct('<7d')  # position x, y, z; orientation x, y, z, w
_TWIST = struct.Struct('<6d')  # linear x, y, z; angular x, y, z


class WireError(ValueError):
    """Bytes that are not a well-formed CDR message of the expected type."""


class JointValues(NamedTuple):
    """The fields of a sensor_msgs/JointState that the nodes read (named as in the message)."""

    stamp_ns: int
    name: list[str]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class _Reader:
    """Walks a CDR message field by field."""

    __slots__ = ('data', 'pos', 'order')

    def __init__(self, data: bytes) -> None:
        if len(data) < _HEADER or data[0] != 0 or data[1] not in _BYTE_ORDER:
            raise WireError(f'not a plain CDR message (encapsulation {bytes(data[:4]).hex()})')
        self.data, self.pos, self.order = data, _HEADER, _BYTE_ORDER[data[1]]

    def unpack(self, fmt: str, size: int, align: int) -> tuple:
        """The values of `fmt` (`size` bytes) at the next multiple of `align`."""
        self.pos += -(self.pos - _HEADER) % align
        try:
            values = struct.unpack_from(self.order + fmt, self.data, self.pos)
        except struct.error:
            raise WireError(f'message ends before byte {self.pos + size}') from None
        self.pos += size
        return values

    def stamp(self) -> int:
        """A builtin_interfaces/Time as integer nanoseconds."""
        sec, nanosec = self.unpack('iI', 8, 4)
        return sec * NS_PER_S + nanosec

    def skip_string(self) -> tuple[int, int]:
        """Move past a string; returns where its characters start and end (before the NUL)."""
        (length,) = self.unpack('I', 4, 4)
        start, self.pos = self.pos, self.pos + length
        if length == 0 or self.pos > len(self.data):
            raise WireError(f'string of {length} bytes at byte {start} does not fit')
        return start, self.pos - 1

    def string(self) -> str:
        start, end = self.skip_string()
        return bytes(self.data[start:end]).decode('utf-8', errors='replace')

    def strings(self) -> list[str]:
        (count,) = self.unpack('I', 4, 4)
        return [self.string() for _ in range(count)]

    def skip_doubles(self, count: int) -> None:
        self.pos += -(self.pos - _HEADER) % 8 + 8 * count
        if self.pos > len(self.data):
            raise WireError(f'message ends before byte {self.pos}')

    def doubles(self, count: int) -> tuple[float, ...]:
        return self.unpack(f'{count}d', 8 * count, 8) if count else ()

    def count(self, item_size: int) -> int:
        """A sequence's length, refused when its items of `item_size` bytes cannot fit."""
        (count,) = self.unpack('I', 4, 4)
        if item_size * count > len(self.data):
            raise WireError(f'sequence of {count} items at byte {self.pos} does not fit')
        return count

    def double_sequence(self) -> tuple[float, ...]:
        return self.doubles(self.count(8))

    def skip_sequence(self, item_size: int, align: int) -> None:
        """Move past a sequence of fixed-size items."""
        count = self.count(item_size)
        if count:
            self.pos += -(self.pos - _HEADER) % align + item_size * count
            if self.pos > len(self.data):
                raise WireError(f'sequence of {count} items ends after the message')


class _Writer:
    """Builds a little-endian CDR message."""

    def __init__(self) -> None:
        self.buffer = bytearray(CDR_LE)

    def pack(self, fmt: str, align: int, *values: object) -> int:
        """Append values at the next multiple of `align`; returns where they start."""
        self.buffer += bytes(-(len(self.buffer) - _HEADER) % align)
        start = len(self.buffer)
        self.buffer += struct.pack('<' + fmt, *values)
        return start

    def string(self, text: str) -> None:
        data = text.encode() + b'\0'
        self.pack('I', 4, len(data))
        self.buffer += data

    def double_sequence(self, values: Sequence[float]) -> None:
        self.pack('I', 4, len(values))
        if values:
            self.pack(f'{len(values)}d', 8, *values)

    def empty(self, count: int) -> None:
        """`count` empty sequences: each a zero length."""
        for _ in range(count):
            self.pack('I', 4, 0)


def stamp_ns(data: bytes, offset: int = _HEADER) -> int:
    """The stamp at `offset` of a CDR message.

    `offset` is 4 for a message that opens with a header or a builtin_interfaces/Time, 8 for an
    array of such (MarkerArray: its first marker's header follows the sequence length).
    """
    order = 'little' if data[1] == 1 else 'big'
    return (int.from_bytes(data[offset:offset + 4], order, signed=True) * NS_PER_S
            + int.from_bytes(data[offset + 4:offset + 8], order))


def _pack_stamp(buffer: bytearray, stamp: int) -> None:
    _STAMP.pack_into(buffer, _HEADER, *divmod(stamp, NS_PER_S))


def encode_clock(stamp: int) -> bytes:
    """rosgraph_msgs/Clock of an integer nanosecond time."""
    return CDR_LE + _STAMP.pack(*divmod(stamp, NS_PER_S))


class OdometryEncoder:
    """nav_msgs/Odometry of one robot: base_link pose, twist (v, ω), zero covariances."""

    def __init__(self, frames: Frames) -> None:
        writer = _Writer()
        writer.pack('iI', 4, 0, 0)
        writer.string(frames.world)
        writer.string(frames.base)
        self._pose_at = writer.pack('7d', 8, *(0.0,) * 6, 1.0)
        writer.pack(f'{_COVARIANCE}d', 8, *(0.0,) * _COVARIANCE)
        self._twist_at = writer.pack('6d', 8, *(0.0,) * 6)
        writer.pack(f'{_COVARIANCE}d', 8, *(0.0,) * _COVARIANCE)
        self._template = bytes(writer.buffer)

    def encode(self, state: RobotState, stamp: int) -> bytes:
        buffer = bytearray(self._template)
        _pack_stamp(buffer, stamp)
        _POSE.pack_into(buffer, self._pose_at, state.x, state.y, 0.0,
                        *quaternion_from_yaw(state.yaw))
        _TWIST.pack_into(buffer, self._twist_at, state.v, 0.0, 0.0, 0.0, 0.0, state.w)
        return bytes(buffer)


_ODOMETRY_KEPT = 32  # messages decode_odometry remembers: a few instants of a large team's
_read_odometries: dict[bytes, tuple[int, RobotState]] = {}  # oldest first
_ODOMETRIES_LOCK = threading.Lock()


def decode_odometry(data: bytes) -> tuple[int, RobotState]:
    """Stamp and planar state of a nav_msgs/Odometry (may be non-finite: check is_finite).

    The last messages read are remembered: the nodes of one process that take the same message
    (a robot's controller, its lidar, the obstacles node, the recorder; a leader's formation/state
    its followers, the orchestrator) read it once.
    """
    decoded = _read_odometries.get(data)
    if decoded is None:
        decoded = _read_odometry(data)
        with _ODOMETRIES_LOCK:  # a Dask worker may run several runs in threads
            if len(_read_odometries) >= _ODOMETRY_KEPT:
                del _read_odometries[next(iter(_read_odometries))]
            _read_odometries[bytes(data)] = decoded
    return decoded


def _read_odometry(data: bytes) -> tuple[int, RobotState]:
    reader = _Reader(data)
    stamp = reader.stamp()
    reader.skip_string()  # header.frame_id
    reader.skip_string()  # child_frame_id
    x, y, _, *quaternion = reader.doubles(7)
    reader.skip_doubles(_COVARIANCE)
    v, _, _, _, _, w = reader.doubles(6)
    reader.skip_doubles(_COVARIANCE)
    return stamp, planar_state(x, y, quaternion, v, w)


UNKNOWN_STATE = RobotState(math.nan, math.nan, math.nan, math.nan, math.nan)


def odometry_or_unknown(data: bytes) -> tuple[int, RobotState]:
    """decode_odometry, with an all-NaN state for bytes it cannot read (sensors skip those)."""
    try:
        return decode_odometry(data)
    except WireError:
        return stamp_ns(data), UNKNOWN_STATE


class JointStateEncoder:
    """sensor_msgs/JointState with fixed joint names (and an empty frame_id)."""

    def __init__(self, names: Sequence[str]) -> None:
        writer = _Writer()
        writer.pack('iI', 4, 0, 0)
        writer.string('')
        writer.pack('I', 4, len(names))
        for name in names:
            writer.string(name)
        self._head = bytes(writer.buffer)

    def encode(self, stamp: int, position: Sequence[float] = (),
               velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> bytes:
        writer = _Writer()
        writer.buffer = bytearray(self._head)
        _pack_stamp(writer.buffer, stamp)
        for values in (position, velocity, effort):
            writer.double_sequence(values)
        return bytes(writer.buffer)


def command_values(command: Command, model: RobotModel) -> tuple[float, ...]:
    """What a command message carries: the efforts, or the wheel rates and the acceleration."""
    if isinstance(command, TorqueCommand):
        return (command.left, command.right)
    return (*model.wheel_rates(command.v, command.w), command.v_dot, command.w_dot)


def encode_command(encoder: JointStateEncoder, command: Command, stamp: int,
                   model: RobotModel) -> bytes:
    """wheel_torques: effort [τ_left, τ_right]; a velocity command fills `velocity` instead."""
    if isinstance(command, TorqueCommand):
        return encoder.encode(stamp, effort=(command.left, command.right))
    return encoder.encode(stamp, velocity=model.wheel_rates(command.v, command.w))


def decode_joint_state(data: bytes) -> JointValues:
    """Stamp, names, positions, velocities and efforts of a sensor_msgs/JointState."""
    reader = _Reader(data)
    stamp = reader.stamp()
    reader.skip_string()  # header.frame_id
    return JointValues(stamp, reader.strings(), reader.double_sequence(),
                       reader.double_sequence(), reader.double_sequence())


class PoseStampedEncoder:
    """geometry_msgs/PoseStamped of a planar pose in one frame."""

    def __init__(self, frame: str) -> None:
        writer = _Writer()
        writer.pack('iI', 4, 0, 0)
        writer.string(frame)
        self._pose_at = writer.pack('7d', 8, *(0.0,) * 6, 1.0)
        self._template = bytes(writer.buffer)

    def encode(self, pose: tuple[float, float, float], stamp: int) -> bytes:
        buffer = bytearray(self._template)
        _pack_stamp(buffer, stamp)
        _POSE.pack_into(buffer, self._pose_at, pose[0], pose[1], 0.0,
                        *quaternion_from_yaw(pose[2]))
        return bytes(buffer)


def decode_pose_stamped(data: bytes) -> tuple[int, tuple[float, float, float]]:
    """Stamp and (x, y, yaw) of a PoseStamped (yaw NaN for a non-finite quaternion)."""
    reader = _Reader(data)
    stamp = reader.stamp()
    reader.skip_string()  # header.frame_id
    x, y, _, *quaternion = reader.doubles(7)
    state = planar_state(x, y, quaternion, 0.0, 0.0)
    return stamp, (state.x, state.y, state.yaw)


class WeightsEncoder:
    """formation/nn_weights: Ŵ as JointState positions named 'W[i][j]', then 'norm' = ‖Ŵ‖_F.

    A stamped type, so that bags log it at its instant and plotting tools pick entries by name.
    """

    def __init__(self, shape: tuple[int, int]) -> None:
        rows, cols = shape
        self.joints = JointStateEncoder([f'W[{i}][{j}]' for i in range(rows)
                                         for j in range(cols)] + ['norm'])

    def encode(self, weights: np.ndarray, stamp: int) -> bytes:
        return self.joints.encode(stamp, weights.ravel().tolist()
                                  + [float(np.linalg.norm(weights))])


class LaserScanEncoder:
    """sensor_msgs/LaserScan of a core Scan in one frame (beam angles from the heading, REP 117).

    No intensities; time_increment and scan_time 0 (a simulated scan is instantaneous).
    """

    def __init__(self, frame: str) -> None:
        writer = _Writer()
        writer.pack('iI', 4, 0, 0)
        writer.string(frame)
        writer.buffer += bytes(-(len(writer.buffer) - _HEADER) % 4)  # the float32s align to 4
        self._head = bytes(writer.buffer)

    def encode(self, scan: Scan, stamp: int) -> bytes:
        buffer = bytearray(self._head)
        _pack_stamp(buffer, stamp)
        beams = len(scan.ranges)
        angle_max = scan.angle_min + scan.angle_increment * max(beams - 1, 0)
        buffer += _scan_struct(beams).pack(scan.angle_min, angle_max, scan.angle_increment, 0.0,
                                           0.0, scan.range_min, scan.range_max, beams,
                                           *scan.ranges, 0)  # no intensities
        return bytes(buffer)


@lru_cache(maxsize=64)
def _scan_struct(beams: int) -> struct.Struct:
    """A LaserScan's fields after its frame_id, `beams` ranges (all 4-aligned from there)."""
    return struct.Struct(f'<7fI{beams}fI')


class LaserScanValues(NamedTuple):
    """The fields of a sensor_msgs/LaserScan that the controllers read (named as in the message).

    The float32 fields widened to float64, exactly.
    """

    stamp_ns: int
    angle_min: float  # [rad]
    angle_increment: float  # [rad]
    ranges: tuple[float, ...]  # [m]
    range_min: float  # [m]
    range_max: float  # [m]

    def scan(self) -> Scan:
        """The core Scan (any lidar's: only angles and ranges are used).

        Raises ValueError when its geometry is not finite or its range limits are inconsistent.
        """
        return Scan(self.angle_min, self.angle_increment, self.ranges, self.range_min,
                    self.range_max)


def decode_laser_scan(data: bytes) -> LaserScanValues:
    """Stamp, beam angles, ranges and range limits of a sensor_msgs/LaserScan (any lidar's)."""
    reader = _Reader(data)
    stamp = reader.stamp()
    reader.skip_string()  # header.frame_id
    angle_min, _, angle_increment, _, _, range_min, range_max = reader.unpack('7f', 28, 4)
    beams = reader.count(4)
    ranges = reader.unpack(f'{beams}f', 4 * beams, 4) if beams else ()
    reader.skip_sequence(4, 4)  # intensities
    return LaserScanValues(stamp, angle_min, angle_increment, ranges, range_min, range_max)


class PlanarTwistEncoder:
    """geometry_msgs/TwistStamped or AccelStamped in one frame: linear.x and angular.z.

    (The two types are alike on the wire: a header, then two Vector3.) cmd_vel carries (v, ω),
    formation/accel (v̇, ω̇).
    """

    def __init__(self, frame: str) -> None:
        writer = _Writer()
        writer.pack('iI', 4, 0, 0)
        writer.string(frame)
        self._at = writer.pack('6d', 8, *(0.0,) * 6)
        self._template = bytes(writer.buffer)

    def encode(self, linear_x: float, angular_z: float, stamp: int) -> bytes:
        buffer = bytearray(self._template)
        _pack_stamp(buffer, stamp)
        _TWIST.pack_into(buffer, self._at, linear_x, 0.0, 0.0, 0.0, 0.0, angular_z)
        return bytes(buffer)


def encode_twist(command: VelocityCommand) -> bytes:
    """geometry_msgs/Twist (cmd_vel unstamped): linear.x = v, angular.z = ω."""
    return CDR_LE + _TWIST.pack(command.v, 0.0, 0.0, 0.0, 0.0, command.w)


def decode_accel(data: bytes) -> tuple[int, tuple[float, float]]:
    """Stamp and (linear.x, angular.z) of a geometry_msgs/AccelStamped (formation/accel)."""
    reader = _Reader(data)
    stamp = reader.stamp()
    reader.skip_string()  # header.frame_id
    linear_x, _, _, _, _, angular_z = reader.doubles(6)
    return stamp, (linear_x, angular_z)


def decode_clock(data: bytes) -> int:
    """The time of a rosgraph_msgs/Clock, in integer nanoseconds."""
    return _Reader(data).stamp()


def _empty_marker_tail() -> bytes:
    """A Marker's fields after `points`, all empty: colors, texture, uv, text, mesh.

    They start 4-aligned (after doubles or a count) and hold nothing that aligns to 8, so these
    bytes are the same wherever they fall.
    """
    writer = _Writer()
    writer.empty(1)  # colors
    writer.string('')  # texture_resource
    writer.pack('iI', 4, 0, 0)  # texture: header.stamp
    writer.string('')  # texture.header.frame_id
    writer.string('')  # texture.format
    writer.empty(2)  # texture.data, uv_coordinates
    writer.string('')  # text
    writer.string('')  # mesh_resource
    writer.string('')  # mesh_file.filename
    writer.empty(1)  # mesh_file.data
    writer.pack('?', 1, False)  # mesh_use_embedded_materials
    return bytes(writer.buffer[_HEADER:])


_MARKER_TAIL = _empty_marker_tail()


class MarkerSpec(NamedTuple):
    """The fields of a visualization_msgs/Marker that the encoders fill (the rest empty)."""

    ns: str
    marker_id: int
    marker_type: int
    position: tuple[float, float, float]  # [m] pose.position
    yaw: float  # [rad] pose.orientation
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float]  # RGBA
    points: Sequence[tuple[float, float]] = ()  # [m] (x, y) at z = 0


def write_markers(writer: '_Writer', markers: Sequence[MarkerSpec], frame: str,
                  stamp: int) -> None:
    """Append a MarkerArray's markers (the count first): ADD, forever, in `frame` at `stamp`.

    Each marker is one pack of a struct made for where it starts (_marker_struct).
    """
    sec, nanosec = divmod(stamp, NS_PER_S)
    frame_bytes = frame.encode() + b'\0'
    writer.pack('I', 4, len(markers))
    buffer = writer.buffer
    for marker in markers:
        ns = marker.ns.encode() + b'\0'
        layout = _marker_struct((len(buffer) - _HEADER) % 8, len(frame_bytes), len(ns),
                                len(marker.points))
        buffer += layout.pack(sec, nanosec, len(frame_bytes), frame_bytes, len(ns), ns,
                              marker.marker_id, marker.marker_type, Marker.ADD,
                              *marker.position, *quaternion_from_yaw(marker.yaw),
                              *marker.scale, *marker.color, 0, 0, False,  # lifetime, locked
                              len(marker.points),
                              *(c for x, y in marker.points for c in (x, y, 0.0)), _MARKER_TAIL)


@lru_cache(maxsize=1024)
def _marker_struct(phase: int, frame: int, ns: int, points: int) -> struct.Struct:
    """The struct of a whole Marker, its padding included.

    For a marker that starts `phase` bytes past a multiple of 8 (from the CDR origin), whose
    frame_id and ns have these lengths (NUL included), with `points` points and the empty tail
    of _empty_marker_tail.
    """
    offset, parts = phase, []
    for code, size, align in (('iI', 8, 4), (f'I{frame}s', 4 + frame, 4),
                              (f'I{ns}s', 4 + ns, 4), ('iii', 12, 4), ('10d', 80, 8),
                              ('4fiI?', 25, 4), ('I', 4, 4),
                              (f'{3 * points}d' if points else '', 24 * points, 8),
                              (f'{len(_MARKER_TAIL)}s', len(_MARKER_TAIL), 4)):
        pad = -offset % align if size else 0
        parts.append(f'{pad}x{code}' if pad else code)
        offset += pad + size
    return struct.Struct('<' + ''.join(parts))


def obstacle_markers(shapes: Sequence[Shape]) -> list[MarkerSpec]:
    """Marker k of obstacle k, as conversions.fill_obstacles makes it."""
    markers = []
    for k, shape in enumerate(shapes):
        geometry = marker_geometry(shape)
        markers.append(MarkerSpec(geometry.ns, k, geometry.marker_type, (*geometry.position, 0.0),
                                  0.0, geometry.scale, OBSTACLE_COLOR, geometry.points))
    return markers


class ObstaclesEncoder:
    """/formation/obstacles: the MarkerArray of conversions.fill_obstacles, marker k obstacle k."""

    def __init__(self, frame: str) -> None:
        self.frame = frame

    def encode(self, shapes: Sequence[Shape], stamp: int) -> bytes:
        writer = _Writer()
        write_markers(writer, obstacle_markers(shapes), self.frame, stamp)
        return bytes(writer.buffer)


def _skip_marker_tail(reader: _Reader) -> None:
    """Move past a Marker's fields after `points` (_empty_marker_tail's, with any content)."""
    if reader.data[reader.pos:reader.pos + len(_MARKER_TAIL)] == _MARKER_TAIL:
        reader.pos += len(_MARKER_TAIL)
        return
    reader.skip_sequence(16, 4)  # colors
    reader.skip_string()  # texture_resource
    reader.stamp()  # texture.header
    for _ in range(2):  # texture.header.frame_id, texture.format
        reader.skip_string()
    reader.skip_sequence(1, 1)  # texture.data
    reader.skip_sequence(8, 4)  # uv_coordinates
    for _ in range(3):  # text, mesh_resource, mesh_file.filename
        reader.skip_string()
    reader.skip_sequence(1, 1)  # mesh_file.data
    reader.unpack('?', 1, 1)  # mesh_use_embedded_materials


class _DecodedObstacles(NamedTuple):
    """A MarkerArray decode_obstacles read, and where its markers' stamps are."""

    data: bytes
    stamps: tuple[int, ...]  # offset of each marker's header.stamp
    shapes: tuple[Shape, ...]

    def same_but_stamps(self, data: bytes) -> bool:
        """Whether `data` holds these bytes but for its markers' stamps."""
        if len(data) != len(self.data):
            return False
        start = 0
        for at in self.stamps:
            if data[start:at] != self.data[start:at]:
                return False
            start = at + _STAMP.size
        return data[start:] == self.data[start:]


_last_obstacles: _DecodedObstacles | None = None  # of this process: see decode_obstacles


def decode_obstacles(data: bytes) -> tuple[int | None, list[Shape]]:
    """The first marker's stamp (None: no marker) and the shapes of /formation/obstacles.

    Any MarkerArray is walked (textures, meshes and all); ValueError names a marker that is not
    an obstacle (conversions.obstacle_shape), WireError bytes that are not a MarkerArray.
    The last message read is remembered: one that differs from it only in its markers' stamps
    (the same message taken by several nodes of a process, or the same obstacles at the next
    instant) gives its shapes without being walked again.
    """
    global _last_obstacles
    last = _last_obstacles
    if last is not None and last.same_but_stamps(data):
        return (stamp_ns(data, last.stamps[0]) if last.stamps else None), list(last.shapes)
    decoded = _walk_obstacles(data)
    _last_obstacles = decoded
    return (stamp_ns(data, decoded.stamps[0]) if decoded.stamps else None), list(decoded.shapes)


def _walk_obstacles(data: bytes) -> _DecodedObstacles:
    """Every marker of a MarkerArray read as an obstacle (decode_obstacles)."""
    reader = _Reader(data)
    (count,) = reader.unpack('I', 4, 4)
    stamps, shapes = [], []
    for k in range(count):
        reader.stamp()
        stamps.append(reader.pos - _STAMP.size)
        reader.skip_string()  # header.frame_id
        ns = reader.string()
        reader.unpack('iii', 12, 4)  # id, type, action
        x, y, *_, scale_x, _, _ = reader.doubles(10)  # pose, scale
        reader.unpack('4fiI?', 25, 4)  # color, lifetime, frame_locked
        corners = reader.doubles(3 * reader.count(3 * 8))  # points: x, y, z each
        _skip_marker_tail(reader)
        shapes.append(obstacle_shape(k, ns, (x, y), scale_x,
                                     list(zip(corners[0::3], corners[1::3]))))
    return _DecodedObstacles(bytes(data), tuple(stamps), tuple(shapes))
