"""Reference trajectories for the formation leader's virtual cart (Paper 1 §III-D).

The cart moves by eq 14 with the misprint fixed (ẋ_r = v_r cos θ_r, not sin). A trajectory is a
chain of segments along which the reference speed and yaw rate change linearly in time (constant
linear and angular acceleration), so v_r, ω_r, v̇_r, ω̇_r are exact and the pose is a pure function
of time: closed form on lines and arcs, 8-point Gauss-Legendre panels of at most 0.25 s on ramps.
"""

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from formation_ros.core.geometry import wrap_angle

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)
_PANEL = 0.25  # [s] longest quadrature panel on a ramp


@dataclass(frozen=True)
class Segment:
    """A stretch of constant linear and angular acceleration."""

    duration: float  # [s], math.inf only for the last segment
    v0: float  # [m/s] speed at the segment start
    w0: float  # [rad/s] yaw rate at the segment start
    accel: float = 0.0  # [m/s²]
    alpha: float = 0.0  # [rad/s²]

    def __post_init__(self) -> None:
        if not (self.duration >= 0.0):
            raise ValueError(f'segment duration must be >= 0, got {self.duration}')


@dataclass(frozen=True)
class ReferenceSample:
    """The virtual cart at one instant: pose, velocities and accelerations (eq 14)."""

    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    v: float  # [m/s]
    w: float  # [rad/s]
    v_dot: float  # [m/s²]
    w_dot: float  # [rad/s²]


def _advance(pose: tuple[float, float, float], seg: Segment,
             tau: float) -> tuple[float, float, float]:
    """Integrate eq 14 along one segment from its start for tau seconds."""
    x0, y0, yaw0 = pose
    if seg.accel == 0.0 and seg.alpha == 0.0:
        # chord v0 tau sin(h)/h along the mid heading (h = ω0 tau / 2): exact, and well
        # conditioned for small ω0, where v0/ω0 (sin θ - sin θ0) loses ~ v0 eps / |ω0| metres
        half = 0.5 * seg.w0 * tau
        chord = seg.v0 * tau * (math.sin(half) / half if half != 0.0 else 1.0)
        return (x0 + chord * math.cos(yaw0 + half), y0 + chord * math.sin(yaw0 + half),
                yaw0 + seg.w0 * tau)
    panels = max(1, math.ceil(tau / _PANEL))
    edges = np.linspace(0.0, tau, panels + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])[:, None]
    half = 0.5 * (edges[1:] - edges[:-1])[:, None]
    s = (mid + half * _GL_NODES[None, :]).ravel()
    weights = (half * _GL_WEIGHTS[None, :]).ravel()
    speed = seg.v0 + seg.accel * s
    yaw_s = yaw0 + seg.w0 * s + 0.5 * seg.alpha * s * s
    return (x0 + float(np.dot(weights, speed * np.cos(yaw_s))),
            y0 + float(np.dot(weights, speed * np.sin(yaw_s))),
            yaw0 + seg.w0 * tau + 0.5 * seg.alpha * tau * tau)


class ReferenceTrajectory:
    """A virtual cart starting at `start` and driven through `segments`."""

    def __init__(self, start: tuple[float, float, float], segments: Sequence[Segment]) -> None:
        if not segments:
            raise ValueError('a reference trajectory needs at least one segment')
        if any(math.isinf(seg.duration) for seg in segments[:-1]) or math.isfinite(
                segments[-1].duration):
            raise ValueError('the last segment, and only it, must last forever')
        self.segments = tuple(segments)
        self._starts: list[float] = []
        self._poses: list[tuple[float, float, float]] = []
        t, pose = 0.0, start
        for seg in self.segments:
            self._starts.append(t)
            self._poses.append(pose)
            if math.isfinite(seg.duration):
                pose = _advance(pose, seg, seg.duration)
                t += seg.duration

    def sample(self, t: float) -> ReferenceSample:
        """The cart at time t [s] (t < 0 is clamped to the start)."""
        t = max(t, 0.0)
        index = len(self.segments) - 1
        while index > 0 and t < self._starts[index]:
            index -= 1
        seg = self.segments[index]
        tau = t - self._starts[index]
        x, y, yaw = _advance(self._poses[index], seg, tau)
        return ReferenceSample(x, y, wrap_angle(yaw), seg.v0 + seg.accel * tau,
                               seg.w0 + seg.alpha * tau, seg.accel, seg.alpha)


SpeedProfile = Sequence[tuple[float, float]]  # knots (t [s], v [m/s]) of a piecewise-linear v(t)
MAX_PROFILE_TIME, MAX_PROFILE_SPEED = 1e9, 1e6  # [s], [m/s]: the cart's pose stays finite


def check_speed_profile(profile: SpeedProfile) -> None:
    """Refuse a profile whose knots are not finite, from t = 0, in increasing t, with v >= 0."""
    if not profile:
        raise ValueError('speed: a speed profile needs at least one [t, v] knot')
    for index, knot in enumerate(profile):
        if len(knot) != 2 or not all(math.isfinite(value) for value in knot):
            raise ValueError(f'speed[{index}]: must be a finite [t, v], got {knot}')
        if not 0.0 <= knot[1] <= MAX_PROFILE_SPEED:
            raise ValueError(f'speed[{index}]: v must be >= 0 and <= {MAX_PROFILE_SPEED:g}, '
                             f'got {knot[1]}')
        if knot[0] > MAX_PROFILE_TIME:
            raise ValueError(f'speed[{index}]: t must be <= {MAX_PROFILE_TIME:g}, got {knot[0]}')
    if profile[0][0] != 0.0:
        raise ValueError(f'speed[0]: the profile starts at t = 0, got t = {profile[0][0]}')
    for index in range(1, len(profile)):
        if not profile[index][0] > profile[index - 1][0]:
            raise ValueError(f'speed[{index}]: times must increase, got {profile[index][0]} '
                             f'after {profile[index - 1][0]}')


def profile_segments(profile: SpeedProfile) -> list[Segment]:
    """Constant accelerations between the knots, then the last knot's speed for ever."""
    check_speed_profile(profile)
    segments = [Segment(t1 - t0, v0, 0.0, accel=(v1 - v0) / (t1 - t0))
                for (t0, v0), (t1, v1) in zip(profile[:-1], profile[1:])]
    return segments + [Segment(math.inf, float(profile[-1][1]), 0.0)]


def straight_line(start: tuple[float, float, float],
                  speed: float | SpeedProfile) -> ReferenceTrajectory:
    """Along the start heading at a constant speed, or at v(t) of a speed profile.

    A profile's v(t) is piecewise linear through its knots (t, v), t from 0 increasing, v >= 0
    (the cart may stop and start again), and holds the last knot's v after it.
    """
    if isinstance(speed, (int, float)):
        return ReferenceTrajectory(start, [Segment(math.inf, speed, 0.0)])
    return ReferenceTrajectory(start, profile_segments(speed))


def constant_turn(start: tuple[float, float, float], speed: float,
                  yaw_rate: float) -> ReferenceTrajectory:
    """A circle of radius speed / yaw_rate."""
    return ReferenceTrajectory(start, [Segment(math.inf, speed, yaw_rate)])


def _turn_segments(speed: float, angle: float, alpha: float, max_rate: float) -> list[Segment]:
    """Ramp the yaw rate up at alpha, hold, ramp down: the heading changes by `angle`."""
    sign = math.copysign(1.0, angle)
    angle = abs(angle)
    peak = min(max_rate, math.sqrt(alpha * angle))
    ramp = peak / alpha
    hold = max(0.0, (angle - peak * ramp) / peak)  # rounding can make it -1e-16 at peak < max
    return [Segment(ramp, speed, 0.0, alpha=sign * alpha),
            Segment(hold, speed, sign * peak),
            Segment(ramp, speed, sign * peak, alpha=-sign * alpha)]


def acceleration_turn(start: tuple[float, float, float], speed: float, turn_start: float,
                      turn_angle: float, angular_acceleration: float,
                      max_yaw_rate: float) -> ReferenceTrajectory:
    """Thesis Scenario I: straight, a turn commanded by an angular acceleration, then straight.

    The yaw rate ramps at `angular_acceleration` [rad/s²] to `max_yaw_rate` [rad/s], holds, and
    ramps back to 0 so that the heading has changed by `turn_angle` [rad].
    """
    if angular_acceleration <= 0.0 or max_yaw_rate <= 0.0:
        raise ValueError('angular_acceleration and max_yaw_rate must be > 0')
    segments = [Segment(turn_start, speed, 0.0)]
    if turn_angle != 0.0:
        segments += _turn_segments(speed, turn_angle, angular_acceleration, max_yaw_rate)
    segments.append(Segment(math.inf, speed, 0.0))
    return ReferenceTrajectory(start, segments)


def _stop_segments(length: float, speed: float, deceleration: float) -> list[Segment]:
    """The path's last `length` m: cruise, then brake at `deceleration` to rest at its end."""
    braking = 0.5 * speed * speed / deceleration
    if braking > length + 1e-9:
        raise ValueError(f'stop_deceleration: stopping from {speed:.3g} m/s at {deceleration:.3g} '
                         f'm/s^2 needs {braking:.3g} m, the last leg leaves {length:.3g} m '
                         'after its arc')
    return [Segment(max(length - braking, 0.0) / speed, speed, 0.0),
            Segment(speed / deceleration, speed, 0.0, accel=-deceleration),
            Segment(math.inf, 0.0, 0.0)]


def waypoint_polyline(points: Sequence[tuple[float, float]], speed: float,
                      turn_rate: float, stop_deceleration: float = 0.0) -> ReferenceTrajectory:
    """Straight legs through the waypoints joined by arcs of radius speed / turn_rate.

    The cart starts at the first point heading to the second. It continues straight after the
    last point, or with `stop_deceleration` > 0 [m/s²] it brakes at that rate on the last leg to
    rest on the last point and stays there. Raises ValueError naming the waypoint when a corner's
    arc does not fit between its legs.
    """
    if len(points) < 2:
        raise ValueError('waypoints: need at least two points')
    if speed <= 0.0 or turn_rate <= 0.0:
        raise ValueError('waypoints: speed and turn rate must be > 0')
    if not (math.isfinite(stop_deceleration) and stop_deceleration >= 0.0):
        raise ValueError(f'stop_deceleration: must be >= 0, got {stop_deceleration}')
    legs = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(points[:-1], points[1:])]
    lengths = [math.hypot(dx, dy) for dx, dy in legs]
    for index, length in enumerate(lengths):
        if length < 1e-9:
            raise ValueError(f'waypoints[{index + 1}]: repeats the previous point')
    headings = [math.atan2(dy, dx) for dx, dy in legs]
    radius = speed / turn_rate
    turns = [wrap_angle(b - a) for a, b in zip(headings[:-1], headings[1:])]
    tangents = [0.0] + [radius * math.tan(0.5 * abs(turn)) for turn in turns] + [0.0]
    for corner, turn in enumerate(turns, start=1):
        if abs(turn) > math.radians(179.0):
            raise ValueError(f'waypoints[{corner}]: the path reverses; a cart with v_r > 0 '
                             'cannot turn back on itself')
    segments = []
    for index, length in enumerate(lengths[:-1]):
        straight = length - tangents[index] - tangents[index + 1]
        if straight < -1e-9:
            raise ValueError(f'waypoints[{index}]..[{index + 1}]: the leg is {length:.3g} m but '
                             f'the arcs at its ends need {length - straight:.3g} m at radius '
                             f'{radius:.3g} m (speed / turn rate)')
        segments.append(Segment(max(straight, 0.0) / speed, speed, 0.0))
        turn = turns[index]
        segments.append(Segment(abs(turn) / turn_rate, speed, math.copysign(turn_rate, turn)))
    if lengths[-1] < tangents[-2] - 1e-9:
        raise ValueError(f'waypoints[{len(points) - 1}]: the last leg is shorter than the arc '
                         f'before it needs ({tangents[-2]:.3g} m)')
    if stop_deceleration > 0.0:
        segments += _stop_segments(lengths[-1] - tangents[-2], speed, stop_deceleration)
    else:
        segments.append(Segment(math.inf, speed, 0.0))
    return ReferenceTrajectory((points[0][0], points[0][1], headings[0]), segments)


REFERENCE_TYPES = ('line', 'turn', 'accel_turn', 'waypoints')


def reference_trajectory(kind: str, start: tuple[float, float, float],
                         speed: float | SpeedProfile, yaw_rate: float = 0.2,
                         turn_start: float = 2.0, turn_angle: float = math.pi / 2,
                         angular_acceleration: float = 0.1, max_yaw_rate: float = 0.2,
                         waypoints: Sequence[tuple[float, float]] = (),
                         turn_rate: float = 0.5,
                         stop_deceleration: float = 0.0) -> ReferenceTrajectory:
    """Build a reference of one of REFERENCE_TYPES (waypoints ignore `start`).

    `speed` is a number > 0, or for a line a speed profile: knots (t, v) of v(t).
    """
    if not isinstance(speed, (int, float)):
        if kind != 'line':
            raise ValueError(f'speed: a speed profile is for a line only, not {kind!r}')
        return straight_line(start, speed)
    if not (math.isfinite(speed) and speed > 0.0):
        raise ValueError(f'speed: must be > 0 (Assumption 12), got {speed}')
    if kind == 'line':
        return straight_line(start, speed)
    if kind == 'turn':
        return constant_turn(start, speed, yaw_rate)
    if kind == 'accel_turn':
        return acceleration_turn(start, speed, turn_start, turn_angle, angular_acceleration,
                                 max_yaw_rate)
    if kind == 'waypoints':
        return waypoint_polyline(waypoints, speed, turn_rate, stop_deceleration)
    raise ValueError(f'type: unknown reference {kind!r}; expected one of {REFERENCE_TYPES}')
