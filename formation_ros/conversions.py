"""Message <-> core conversions: the only place that reads or fills message fields."""

from dataclasses import dataclass
import math
from typing import NamedTuple, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import AccelStamped, Point, PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState, LaserScan
from std_msgs.msg import Float64MultiArray, Header
from visualization_msgs.msg import Marker, MarkerArray

from formation_ros.core.geometry import quaternion_from_yaw, RobotState, yaw_from_quaternion
from formation_ros.core.model import (Acceleration, Command, RobotModel, TorqueCommand,
                                      VelocityCommand)
from formation_ros.core.obstacles import Circle, Point as Point2, Polygon, Scan, Segment, Shape
from formation_ros.core.timing import NS_PER_S


@dataclass(frozen=True)
class Frames:
    """Frame ids a robot's messages carry (SPEC: world and <robot>/base_link)."""

    world: str
    base: str


@dataclass(frozen=True)
class WheelJoints:
    """Joint names of the two wheels, left first as in the wheel_torques message."""

    left: str = 'left_wheel_joint'
    right: str = 'right_wheel_joint'

    @property
    def names(self) -> list[str]:
        return [self.left, self.right]


def time_from_ns(stamp_ns: int) -> Time:
    """builtin_interfaces/Time of an integer nanosecond stamp."""
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def ns_from_time(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def set_stamp(header: Header, stamp_ns: int) -> None:
    """Set a header's stamp from integer nanoseconds."""
    header.stamp.sec, header.stamp.nanosec = divmod(stamp_ns, NS_PER_S)


# Typed messages of the hot topics: the reference that wire.py's packed bytes are tested against,
# and what Python code that wants message objects uses (the nodes publish wire.py's bytes).

def odometry_message(state: RobotState, stamp_ns: int, frames: Frames) -> Odometry:
    """nav_msgs/Odometry of base_link: pose in the world frame, twist (v, ω) in the child frame."""
    msg = Odometry()
    msg.header.frame_id = frames.world
    msg.child_frame_id = frames.base
    set_stamp(msg.header, stamp_ns)
    pose = msg.pose.pose
    pose.position.x = state.x
    pose.position.y = state.y
    q = pose.orientation
    q.x, q.y, q.z, q.w = quaternion_from_yaw(state.yaw)
    msg.twist.twist.linear.x = state.v
    msg.twist.twist.angular.z = state.w
    return msg


QUATERNION_TOLERANCE = 0.01  # how far |q|² of an orientation may be from 1


def planar_state(x: float, y: float, quaternion: Sequence[float], v: float,
                 w: float) -> RobotState:
    """The planar state of a pose and twist; the yaw is NaN unless q is a finite unit quaternion.

    (|q|² within QUATERNION_TOLERANCE of 1.)
    """
    # atan2 turns an infinite component into a finite angle, and the yaw formula holds for unit
    # quaternions only: (0, 0, 1e308, 1) would give 3π/4
    unit = (all(map(math.isfinite, quaternion))
            and abs(sum(c * c for c in quaternion) - 1.0) <= QUATERNION_TOLERANCE)
    return RobotState(x, y, yaw_from_quaternion(*quaternion) if unit else math.nan, v, w)


def robot_state(msg: Odometry) -> RobotState:
    """The planar state an Odometry message reports (may be non-finite: check is_finite)."""
    pose = msg.pose.pose
    q = pose.orientation
    return planar_state(pose.position.x, pose.position.y, (q.x, q.y, q.z, q.w),
                        msg.twist.twist.linear.x, msg.twist.twist.angular.z)


def joint_state_message(stamp_ns: int, joints: WheelJoints, angles: tuple[float, float],
                        rates: tuple[float, float], efforts: tuple[float, float]) -> JointState:
    """joint_states of the wheels: angle, rate and applied effort, left first."""
    msg = JointState(name=joints.names, position=angles, velocity=rates, effort=efforts)
    set_stamp(msg.header, stamp_ns)
    return msg


def command_message(command: Command, stamp_ns: int, joints: WheelJoints,
                    model: RobotModel) -> JointState:
    """wheel_torques: effort [τ_left, τ_right]; a velocity command fills `velocity` instead."""
    msg = JointState(name=joints.names)
    set_stamp(msg.header, stamp_ns)
    if isinstance(command, TorqueCommand):
        msg.effort = (command.left, command.right)
    else:
        msg.velocity = model.wheel_rates(command.v, command.w)
    return msg


def effort_array_message(command: TorqueCommand) -> Float64MultiArray:
    """Float64MultiArray [τ_left, τ_right] for a ros2_control JointGroupEffortController."""
    return Float64MultiArray(data=[command.left, command.right])


class CommandError(ValueError):
    """A command message (wheel_torques, cmd_vel, formation/accel) that cannot be used."""


def command_from_message(msg: JointState, joints: WheelJoints, model: RobotModel) -> Command:
    """The command a wheel_torques message carries, matched to the wheels by joint name.

    Raises CommandError when a wheel is missing or a value is not finite.
    """
    try:
        order = [list(msg.name).index(joints.left), list(msg.name).index(joints.right)]
    except ValueError:
        raise CommandError(f'names {list(msg.name)} lack {joints.names}') from None
    if len(msg.effort) == len(msg.name):
        left, right = (float(msg.effort[i]) for i in order)
        _require_finite('effort', left, right)
        return TorqueCommand(left, right)
    if len(msg.velocity) == len(msg.name):
        left, right = (float(msg.velocity[i]) for i in order)
        _require_finite('velocity', left, right)
        return VelocityCommand(*model.body_rates(left, right))
    raise CommandError('neither effort nor velocity has one value per joint')


def torque_from_message(msg: JointState, joints: WheelJoints,
                        model: RobotModel) -> TorqueCommand | None:
    """The leader's torque τ_i (Assumption 5); None when it commands velocities."""
    command = command_from_message(msg, joints, model)
    return command if isinstance(command, TorqueCommand) else None


def velocity_from_twist(msg: Twist | TwistStamped) -> VelocityCommand:
    """The (v, ω) of a cmd_vel message; raises CommandError unless both are finite."""
    twist = msg.twist if isinstance(msg, TwistStamped) else msg
    v, w = twist.linear.x, twist.angular.z
    _require_finite('twist', v, w)
    return VelocityCommand(v, w)


def accel_message(command: VelocityCommand, stamp_ns: int, frame: str) -> AccelStamped:
    """formation/accel: the commanded v̇ (linear.x) and ω̇ (angular.z) of the instant."""
    msg = AccelStamped()
    msg.header.frame_id = frame
    set_stamp(msg.header, stamp_ns)
    msg.accel.linear.x, msg.accel.angular.z = command.v_dot, command.w_dot
    return msg


def acceleration_from_message(msg: AccelStamped) -> Acceleration:
    """A leader's commanded acceleration; raises CommandError unless it is finite."""
    v_dot, w_dot = msg.accel.linear.x, msg.accel.angular.z
    _require_finite('accel', v_dot, w_dot)
    return Acceleration(v_dot, w_dot)


def target_message(target: tuple[float, float, float], stamp_ns: int, frame: str) -> PoseStamped:
    """formation/target: q_jr of eq 17 (or a leader's cart) as a pose in the world frame."""
    msg = PoseStamped()
    msg.header.frame_id = frame
    set_stamp(msg.header, stamp_ns)
    msg.pose.position.x = target[0]
    msg.pose.position.y = target[1]
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = quaternion_from_yaw(target[2])
    return msg


def target_pose(msg: PoseStamped) -> tuple[float, float, float]:
    """(x, y, yaw) of a formation/target message."""
    pose = msg.pose
    q = pose.orientation
    return (pose.position.x, pose.position.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))


def _require_finite(field: str, *values: float) -> None:
    if not all(math.isfinite(value) for value in values):
        raise CommandError(f'{field} {list(values)} is not finite')


def fill_scan(msg: LaserScan, scan: Scan, stamp_ns: int) -> LaserScan:
    """sensor_msgs/LaserScan of a core Scan (beam angles relative to the heading, REP 117)."""
    set_stamp(msg.header, stamp_ns)
    msg.angle_min = scan.angle_min
    msg.angle_increment = scan.angle_increment
    msg.angle_max = scan.angle_min + scan.angle_increment * max(len(scan.ranges) - 1, 0)
    msg.range_min, msg.range_max = scan.range_min, scan.range_max
    msg.ranges = scan.ranges
    return msg


MARKER_KINDS = {Circle: 'circle', Segment: 'segment', Polygon: 'polygon'}
OBSTACLE_COLOR = (0.5, 0.5, 0.5, 1.0)  # RGBA of every obstacle marker
_OBSTACLE_HEIGHT = 0.5  # [m] drawn height of the obstacles (they are planar)
_LINE_WIDTH = 0.05  # [m] of a segment's or polygon's LINE_STRIP


class MarkerGeometry(NamedTuple):
    """What marker k of /formation/obstacles carries of obstacle k."""

    ns: str  # the kind: MARKER_KINDS
    marker_type: int  # Marker.CYLINDER or LINE_STRIP
    position: Point2  # [m] pose.position (x, y)
    scale: tuple[float, float, float]  # [m]
    points: tuple[Point2, ...]  # [m] (x, y) of the strip, closed for a polygon


def marker_geometry(shape: Shape) -> MarkerGeometry:
    """Circles are CYLINDERs (diameter in scale.x), segments and polygons LINE_STRIPs."""
    if isinstance(shape, Circle):
        diameter = 2.0 * shape.radius
        return MarkerGeometry('circle', Marker.CYLINDER, shape.center,
                              (diameter, diameter, _OBSTACLE_HEIGHT), ())
    corners = ((shape.a, shape.b) if isinstance(shape, Segment)
               else shape.vertices + shape.vertices[:1])
    return MarkerGeometry(MARKER_KINDS[type(shape)], Marker.LINE_STRIP, (0.0, 0.0),
                          (_LINE_WIDTH, 0.0, 0.0), corners)


def obstacle_shape(index: int, ns: str, position: Point2, diameter: float,
                   points: Sequence[Point2]) -> Shape:
    """The shape of marker `index` (the inverse of marker_geometry); ValueError naming it."""
    if ns not in MARKER_KINDS.values():
        raise ValueError(f'markers[{index}]: unknown obstacle kind {ns!r}')
    if ns == 'segment' and len(points) != 2:
        raise ValueError(f'markers[{index}]: a segment has 2 points, got {len(points)}')
    try:
        if ns == 'circle':
            return Circle(position, 0.5 * diameter)
        return Segment(*points) if ns == 'segment' else Polygon(tuple(points[:-1]))
    except ValueError as error:
        raise ValueError(f'markers[{index}]: not a {ns}: {error}') from None


def fill_obstacles(msg: MarkerArray, shapes: Sequence[Shape], stamp_ns: int,
                   frame: str) -> MarkerArray:
    """/formation/obstacles: marker k is obstacle k where it is at the stamp (marker_geometry).

    `ns` names the kind, so that obstacles_from_message reads them back exactly.
    """
    if len(msg.markers) != len(shapes):
        msg.markers = [Marker(id=k, action=Marker.ADD) for k in range(len(shapes))]
    for marker, shape in zip(msg.markers, shapes):
        geometry = marker_geometry(shape)
        set_stamp(marker.header, stamp_ns)
        marker.header.frame_id = frame
        marker.ns, marker.type = geometry.ns, geometry.marker_type
        marker.pose.position.x, marker.pose.position.y = geometry.position
        marker.pose.orientation.w = 1.0
        marker.scale.x, marker.scale.y, marker.scale.z = geometry.scale
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = OBSTACLE_COLOR
        marker.points = [Point(x=x, y=y) for x, y in geometry.points]
    return msg


def obstacles_from_message(msg: MarkerArray) -> list[Shape]:
    """The obstacle shapes of a /formation/obstacles message (see fill_obstacles)."""
    return [obstacle_shape(k, marker.ns, (marker.pose.position.x, marker.pose.position.y),
                           marker.scale.x, [(p.x, p.y) for p in marker.points])
            for k, marker in enumerate(msg.markers)]
