"""The virtual cart of formation_ros.core.trajectory against eq 14 (ẋ = v cos θ, ẏ = v sin θ)."""

import math

import numpy as np
import pytest

from formation_ros.core.geometry import to_body_frame, wrap_angle
from formation_ros.core.trajectory import (
    acceleration_turn, constant_turn, reference_trajectory, ReferenceTrajectory, Segment,
    straight_line, waypoint_polyline)

WAYPOINTS = [(0.0, 0.0), (6.0, 0.0), (8.0, 5.0), (2.0, 7.0), (-1.0, 3.0)]
STOP_AND_GO = [(0.0, 0.0), (2.0, 1.0), (3.5, 1.0), (4.5, 0.0), (5.5, 0.0), (6.0, 0.4)]


def ramps() -> ReferenceTrajectory:
    """Speed and yaw rate both ramping, segments longer than one quadrature panel."""
    return ReferenceTrajectory((1.0, -2.0, 0.3), [
        Segment(0.7, 0.5, 0.0, accel=1.0, alpha=0.4),
        Segment(1.3, 1.2, 0.28, accel=-0.3, alpha=-0.5),
        Segment(0.9, 0.81, -0.37),
        Segment(math.inf, 0.81, -0.37, accel=0.05, alpha=0.1),
    ])


BUILDERS = {
    'line': lambda: straight_line((1.0, 2.0, 0.7), 1.5),
    'turn': lambda: constant_turn((-1.0, 0.5, -2.0), 1.0, 0.4),
    'turn_right': lambda: constant_turn((0.0, 0.0, 3.0), 2.0, -0.8),
    'accel_turn': lambda: acceleration_turn((0.0, 0.0, 0.0), 1.0, 1.0, math.pi / 2, 0.5, 0.4),
    'accel_turn_triangle': lambda: acceleration_turn((2.0, 1.0, 2.5), 1.5, 0.5, -0.6, 1.0, 2.0),
    'waypoints': lambda: waypoint_polyline(WAYPOINTS, 1.0, 0.8),
    'waypoints_stop': lambda: waypoint_polyline(WAYPOINTS, 1.0, 0.8, stop_deceleration=0.5),
    'speed_profile': lambda: straight_line((1.0, 2.0, 0.7), STOP_AND_GO),
    'ramps': ramps,
}


def joints(traj: ReferenceTrajectory) -> np.ndarray:
    return np.cumsum([seg.duration for seg in traj.segments[:-1]])


@pytest.mark.parametrize('name', sorted(BUILDERS))
def test_sample_pose_integrates_eq_14(name):
    """RK4 of eq 14 driven by the sampled v, ω reproduces the sampled pose.

    Steps end on the segment joints (ω may jump there, e.g. where a waypoint arc starts), and v, ω
    are sampled just inside each segment, so that RK4 keeps its order.
    """
    traj = BUILDERS[name]()
    end = 8.0
    edges = [0.0] + [float(t) for t in joints(traj) if t < end] + [end]
    first = traj.sample(0.0)
    x, y, yaw = first.x, first.y, first.yaw
    worst = 0.0
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi - lo < 1e-12:
            continue
        steps = max(1, math.ceil((hi - lo) / 4e-3))
        dt = (hi - lo) / steps

        def rate(t, yaw_t, lo=lo, hi=hi):
            ref = traj.sample(min(max(t, lo + 1e-12), hi - 1e-12))
            return ref.v * math.cos(yaw_t), ref.v * math.sin(yaw_t), ref.w

        for k in range(steps):
            t = lo + k * dt
            k1 = rate(t, yaw)
            k2 = rate(t + 0.5 * dt, yaw + 0.5 * dt * k1[2])
            k3 = rate(t + 0.5 * dt, yaw + 0.5 * dt * k2[2])
            k4 = rate(t + dt, yaw + dt * k3[2])
            x += dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            y += dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            yaw += dt / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            if k % 25 == 24 or k == steps - 1:
                ref = traj.sample(t + dt)
                worst = max(worst, math.hypot(ref.x - x, ref.y - y),
                            abs(wrap_angle(ref.yaw - yaw)))
    assert worst < 1e-9


@pytest.mark.parametrize('name', sorted(BUILDERS))
def test_finite_differences_of_v_w_match_the_accelerations(name):
    traj = BUILDERS[name]()
    h = 1e-4
    kinks = joints(traj)
    checked = 0
    for t in np.linspace(0.01, 12.0, 400):
        if kinks.size and np.min(np.abs(kinks - t)) < 2.0 * h:
            continue
        before, now, after = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
        assert (after.v - before.v) / (2 * h) == pytest.approx(now.v_dot, abs=1e-8)
        assert (after.w - before.w) / (2 * h) == pytest.approx(now.w_dot, abs=1e-8)
        # and the pose moves along the heading at speed v, turning at ω (eq 14)
        assert (after.x - before.x) / (2 * h) == pytest.approx(now.v * math.cos(now.yaw),
                                                               abs=1e-6)
        assert (after.y - before.y) / (2 * h) == pytest.approx(now.v * math.sin(now.yaw),
                                                               abs=1e-6)
        assert wrap_angle(after.yaw - before.yaw) / (2 * h) == pytest.approx(now.w, abs=1e-6)
        checked += 1
    assert checked > 390


@pytest.mark.parametrize('name', sorted(BUILDERS))
def test_sample_is_continuous_across_segment_joints(name):
    traj = BUILDERS[name]()
    for joint in joints(traj):
        before, after = traj.sample(joint - 1e-9), traj.sample(joint + 1e-9)
        assert math.hypot(after.x - before.x, after.y - before.y) < 1e-8
        assert abs(wrap_angle(after.yaw - before.yaw)) < 1e-8


def test_sample_before_the_start_is_clamped():
    traj = ramps()
    assert traj.sample(-5.0) == traj.sample(0.0)
    first = traj.sample(0.0)
    assert (first.x, first.y, first.v, first.w) == (1.0, -2.0, 0.5, 0.0)
    assert first.yaw == pytest.approx(0.3, abs=1e-15)


def test_sample_yaw_is_wrapped():
    traj = constant_turn((0.0, 0.0, 0.0), 1.0, 1.0)
    for t in np.linspace(0.0, 50.0, 301):
        assert -math.pi < traj.sample(float(t)).yaw <= math.pi


@pytest.mark.parametrize('speed, yaw_rate', [(1.0, 0.5), (2.0, -0.25), (5.0, 0.2)])
def test_constant_turn_is_a_circle(speed, yaw_rate):
    start = (1.0, -1.0, 0.4)
    traj = constant_turn(start, speed, yaw_rate)
    radius = speed / yaw_rate
    center = (start[0] - radius * math.sin(start[2]), start[1] + radius * math.cos(start[2]))
    for t in np.linspace(0.0, 40.0, 81):
        ref = traj.sample(float(t))
        assert math.hypot(ref.x - center[0], ref.y - center[1]) == pytest.approx(abs(radius),
                                                                                 abs=1e-9)
        assert (ref.v, ref.w, ref.v_dot, ref.w_dot) == (speed, yaw_rate, 0.0, 0.0)


@pytest.mark.parametrize('yaw_rate', [1e-14, 2e-12, 1e-11, 1e-9, 1e-7, -5e-12])
def test_constant_turn_is_accurate_at_tiny_yaw_rates(yaw_rate):
    """Regression: v/ω (sin θ - sin θ0) lost ~v eps/|ω| (34 µm at ω = 2e-12 after 10 s)."""
    start, t = (0.3, -0.2, 0.4), 10.0
    ref = constant_turn(start, 1.0, yaw_rate).sample(t)
    ahead, left = to_body_frame(ref.x - start[0], ref.y - start[1], start[2])
    turn = yaw_rate * t  # sin(turn) / ω ahead, (1 - cos(turn)) / ω to the left, as series
    assert ahead == pytest.approx(t * (1.0 - turn * turn / 6.0), abs=1e-13)
    assert left == pytest.approx(0.5 * t * turn * (1.0 - turn * turn / 12.0), abs=1e-13)


def test_straight_line_moves_along_the_start_heading():
    traj = straight_line((1.0, 2.0, -0.5), 2.0)
    ref = traj.sample(3.0)
    assert (ref.x, ref.y, ref.yaw) == pytest.approx(
        (1.0 + 6.0 * math.cos(-0.5), 2.0 + 6.0 * math.sin(-0.5), -0.5), abs=1e-12)


@pytest.mark.parametrize('turn_angle', [math.pi / 2, -math.pi / 2, 0.3, -2.5, math.pi,
                                        2.0 * math.pi])
@pytest.mark.parametrize('alpha, max_rate', [(0.5, 0.4), (1.0, 5.0), (0.1, 0.2)])
def test_acceleration_turn_turns_by_exactly_turn_angle_and_ends_straight(turn_angle, alpha,
                                                                         max_rate):
    start = (0.5, -1.0, 0.2)
    traj = acceleration_turn(start, 1.0, 1.0, turn_angle, alpha, max_rate)
    end_turn = float(joints(traj)[-1])
    for t in (end_turn, end_turn + 0.5, end_turn + 10.0):
        ref = traj.sample(t)
        assert wrap_angle(ref.yaw - start[2] - turn_angle) == pytest.approx(0.0, abs=1e-12)
        assert (ref.w, ref.w_dot, ref.v, ref.v_dot) == pytest.approx((0.0, 0.0, 1.0, 0.0),
                                                                     abs=1e-12)
    # straight before the turn, and the yaw rate is continuous, bounded, ramped at alpha
    before = traj.sample(0.999)
    assert before.w == 0.0 and before.yaw == pytest.approx(start[2])
    times = np.linspace(0.0, end_turn + 1.0, 2001)
    rates = np.array([traj.sample(float(t)).w for t in times])
    assert np.max(np.abs(rates)) <= max_rate + 1e-12
    assert np.max(np.abs(np.diff(rates))) <= alpha * (times[1] - times[0]) + 1e-12
    assert np.all(rates * turn_angle >= -1e-15)  # never turns the other way


def test_acceleration_turn_triangle_profiles_never_fail_on_rounding():
    """Regression: triangle profiles (peak = sqrt(alpha angle) < max rate) never fail on rounding.

    The hold time rounded to -1e-16 and Segment() raised 'segment duration must be >= 0' for about
    half of all angles.
    """
    for angle in np.linspace(0.05, 3.0, 60):
        for sign in (1.0, -1.0):
            traj = acceleration_turn((0.0, 0.0, 0.0), 1.0, 0.5, sign * angle, 1.0, 10.0)
            assert traj.sample(100.0).yaw == pytest.approx(wrap_angle(sign * angle), abs=1e-12)


def test_acceleration_turn_limits_the_yaw_rate_when_the_turn_is_long():
    traj = acceleration_turn((0.0, 0.0, 0.0), 1.0, 0.0, math.pi / 2, 0.5, 0.4)
    peak = max(traj.sample(float(t)).w for t in np.linspace(0.0, 10.0, 1001))
    assert peak == pytest.approx(0.4)


def test_acceleration_turn_of_zero_angle_is_a_straight_line():
    traj = acceleration_turn((0.0, 0.0, 1.0), 2.0, 1.0, 0.0, 0.5, 0.4)
    line = straight_line((0.0, 0.0, 1.0), 2.0)
    for t in (0.5, 3.0, 20.0):
        a, b = traj.sample(t), line.sample(t)
        assert (a.x, a.y, a.yaw, a.w) == pytest.approx((b.x, b.y, b.yaw, b.w), abs=1e-12)


@pytest.mark.parametrize('alpha, max_rate', [(0.0, 0.4), (-1.0, 0.4), (0.5, 0.0), (0.5, -0.1)])
def test_acceleration_turn_rejects_non_positive_limits(alpha, max_rate):
    with pytest.raises(ValueError, match='angular_acceleration and max_yaw_rate must be > 0'):
        acceleration_turn((0.0, 0.0, 0.0), 1.0, 1.0, 1.0, alpha, max_rate)


# ---- waypoints

def dense(traj: ReferenceTrajectory, end: float, step: float = 2e-3) -> np.ndarray:
    return np.array([(s.x, s.y, s.yaw) for s in (traj.sample(float(t))
                                                 for t in np.arange(0.0, end, step))])


def distance_to_line(points: np.ndarray, a, b) -> np.ndarray:
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.abs(dx * (points[:, 1] - a[1]) - dy * (points[:, 0] - a[0])) / math.hypot(dx, dy)


@pytest.mark.parametrize('speed, turn_rate', [(1.0, 0.8), (2.0, 1.0), (0.5, 2.0)])
def test_waypoint_polyline_rounds_each_corner_with_a_fillet(speed, turn_rate):
    traj = waypoint_polyline(WAYPOINTS, speed, turn_rate)
    radius = speed / turn_rate
    total = sum(math.dist(a, b) for a, b in zip(WAYPOINTS[:-1], WAYPOINTS[1:]))
    path = dense(traj, total / speed + 2.0, step=1e-3 / speed)
    headings = [math.atan2(b[1] - a[1], b[0] - a[0])
                for a, b in zip(WAYPOINTS[:-1], WAYPOINTS[1:])]
    for corner in range(1, len(WAYPOINTS) - 1):
        turn = wrap_angle(headings[corner] - headings[corner - 1])
        # closest point of a fillet of radius r to its corner: r (1 / cos(turn / 2) - 1)
        expected = radius * (1.0 / math.cos(0.5 * turn) - 1.0)
        gaps = np.hypot(path[:, 0] - WAYPOINTS[corner][0], path[:, 1] - WAYPOINTS[corner][1])
        assert np.min(gaps) == pytest.approx(expected, abs=2e-3)
    # the cart starts on the first point heading to the second
    assert tuple(path[0]) == pytest.approx((0.0, 0.0, headings[0]), abs=1e-15)


@pytest.mark.parametrize('speed, turn_rate', [(1.0, 0.8), (2.0, 1.0)])
def test_waypoint_polyline_is_straight_on_the_legs_and_ends_on_the_last_leg(speed, turn_rate):
    traj = waypoint_polyline(WAYPOINTS, speed, turn_rate)
    segments = traj.segments
    starts = np.concatenate([[0.0], joints(traj)])
    lines = list(zip(WAYPOINTS[:-1], WAYPOINTS[1:]))
    straight = [i for i, seg in enumerate(segments) if seg.w0 == 0.0]
    assert len(straight) == len(lines)
    for leg, index in enumerate(straight):
        end = starts[index] + (segments[index].duration if index + 1 < len(segments) else 5.0)
        samples = np.array([(s.x, s.y, s.yaw) for s in (
            traj.sample(float(t)) for t in np.linspace(starts[index], end, 50))])
        a, b = lines[leg]
        assert np.max(distance_to_line(samples, a, b)) < 1e-9
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        assert np.max(np.abs([wrap_angle(yaw - heading) for yaw in samples[:, 2]])) < 1e-9
    # after the last arc the cart drives through the last waypoint and on along that line
    last = traj.sample(starts[-1])
    along, across = to_body_frame(WAYPOINTS[-1][0] - last.x, WAYPOINTS[-1][1] - last.y, last.yaw)
    assert along > 0.0 and across == pytest.approx(0.0, abs=1e-9)
    passed = traj.sample(starts[-1] + along / speed)
    assert (passed.x, passed.y) == pytest.approx(WAYPOINTS[-1], abs=1e-9)


def test_waypoint_polyline_two_points_is_a_straight_line():
    traj = waypoint_polyline([(1.0, 1.0), (4.0, 5.0)], 1.0, 0.5)
    ref = traj.sample(5.0)
    assert (ref.x, ref.y, ref.w) == pytest.approx((4.0, 5.0, 0.0), abs=1e-12)


def test_waypoint_polyline_turns_left_and_right():
    traj = waypoint_polyline([(0.0, 0.0), (5.0, 0.0), (5.0, 5.0), (10.0, 5.0)], 1.0, 1.0)
    rates = [seg.w0 for seg in traj.segments if seg.w0 != 0.0]
    assert rates == [1.0, -1.0]


@pytest.mark.parametrize('points, match', [
    ([(0.0, 0.0), (0.0, 0.0), (1.0, 0.0)], r'^waypoints\[1\]: repeats the previous point'),
    ([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (2.0, 0.0)], r'^waypoints\[3\]: repeats'),
    ([(0.0, 0.0), (5.0, 0.0), (0.0, 0.0)], r'^waypoints\[1\]: the path reverses'),
    ([(0.0, 0.0), (5.0, 0.0), (5.0, 5.0), (5.0, -3.0)], r'^waypoints\[2\]: the path reverses'),
    # radius 1 m: a 90° corner needs 1 m on each side, leg 1..2 is 1.5 m with two such corners
    ([(0.0, 0.0), (5.0, 0.0), (5.0, 1.5), (10.0, 1.5)], r'^waypoints\[1\]\.\.\[2\]: the leg'),
    ([(0.0, 0.0), (0.5, 0.0), (0.5, 5.0)], r'^waypoints\[0\]\.\.\[1\]: the leg'),
    ([(0.0, 0.0), (5.0, 0.0), (5.0, 0.5)], r'^waypoints\[2\]: the last leg is shorter'),
    ([(0.0, 0.0)], 'need at least two points'),
])
def test_waypoint_polyline_errors_name_the_waypoint(points, match):
    with pytest.raises(ValueError, match=match):
        waypoint_polyline(points, 1.0, 1.0)


@pytest.mark.parametrize('speed, turn_rate', [(0.0, 1.0), (-1.0, 1.0), (1.0, 0.0)])
def test_waypoint_polyline_rejects_non_positive_speed_or_rate(speed, turn_rate):
    with pytest.raises(ValueError, match='speed and turn rate must be > 0'):
        waypoint_polyline(WAYPOINTS, speed, turn_rate)


def test_waypoint_polyline_accepts_arcs_that_exactly_fill_a_leg():
    # radius 1 m, 90° corners: 1 m of tangent each side, the 2 m middle leg has no straight part
    traj = waypoint_polyline([(0.0, 0.0), (5.0, 0.0), (5.0, 2.0), (10.0, 2.0)], 1.0, 1.0)
    assert any(seg.duration == pytest.approx(0.0, abs=1e-12) for seg in traj.segments[:-1])


@pytest.mark.parametrize('segments, match', [
    ([], 'at least one segment'),
    ([Segment(1.0, 1.0, 0.0)], 'the last segment, and only it, must last forever'),
    ([Segment(math.inf, 1.0, 0.0), Segment(math.inf, 1.0, 0.0)], 'the last segment, and only'),
])
def test_reference_trajectory_rejects_bad_segment_chains(segments, match):
    with pytest.raises(ValueError, match=match):
        ReferenceTrajectory((0.0, 0.0, 0.0), segments)


@pytest.mark.parametrize('duration', [-1.0, math.nan])
def test_segment_rejects_negative_or_nan_duration(duration):
    with pytest.raises(ValueError, match='segment duration must be >= 0'):
        Segment(duration, 1.0, 0.0)


@pytest.mark.parametrize('kind, builder', [
    ('line', lambda: straight_line((0.0, 1.0, 0.5), 1.5)),
    ('turn', lambda: constant_turn((0.0, 1.0, 0.5), 1.5, 0.3)),
    ('accel_turn', lambda: acceleration_turn((0.0, 1.0, 0.5), 1.5, 2.0, 1.0, 0.1, 0.2)),
])
def test_reference_trajectory_factory_builds_the_named_reference(kind, builder):
    made = reference_trajectory(kind, (0.0, 1.0, 0.5), 1.5, yaw_rate=0.3, turn_start=2.0,
                                turn_angle=1.0, angular_acceleration=0.1, max_yaw_rate=0.2)
    expected = builder()
    for t in (0.0, 1.0, 7.5, 30.0):
        assert made.sample(t) == expected.sample(t)


@pytest.mark.parametrize('kind, speed, match', [
    ('line', 0.0, '^speed: '), ('line', math.nan, '^speed: '), ('zigzag', 1.0, '^type: ')])
def test_reference_trajectory_factory_rejects_bad_input(kind, speed, match):
    with pytest.raises(ValueError, match=match):
        reference_trajectory(kind, (0.0, 0.0, 0.0), speed)


def test_a_speed_profile_is_piecewise_linear_with_exact_accelerations():
    traj = straight_line((1.0, 2.0, 0.7), STOP_AND_GO)
    knots_t, knots_v = np.array(STOP_AND_GO).T
    times = np.linspace(0.0, 9.0, 901)
    speeds = [traj.sample(t).v for t in times]
    np.testing.assert_allclose(speeds, np.interp(times, knots_t, knots_v), atol=1e-12)
    slopes = np.diff(knots_v) / np.diff(knots_t)
    for t, slope in zip(0.5 * (knots_t[1:] + knots_t[:-1]), slopes):
        assert traj.sample(t).v_dot == pytest.approx(slope, abs=1e-12)
    assert traj.sample(20.0).v_dot == 0.0
    # the distance along the heading is the integral of the piecewise-linear v (trapezoids)
    distance = float(np.trapezoid(np.interp(np.linspace(0.0, 5.0, 5001), knots_t, knots_v),
                                  dx=1e-3))
    end = traj.sample(5.0)
    assert math.hypot(end.x - 1.0, end.y - 2.0) == pytest.approx(distance, abs=1e-9)
    assert (end.v, end.w, end.v_dot, end.w_dot) == (0.0, 0.0, 0.0, 0.0)  # at rest, exactly


@pytest.mark.parametrize('profile, match', [
    ([], r'^speed: a speed profile needs'),
    ([(1.0, 0.5)], r'^speed\[0\]: the profile starts at t = 0'),
    ([(0.0, 0.5), (2.0, -0.1)], r'^speed\[1\]: v must be >= 0'),
    ([(0.0, 0.5), (2.0, 1.0), (2.0, 0.0)], r'^speed\[2\]: times must increase'),
    ([(0.0, 0.5), (math.nan, 1.0)], r'^speed\[1\]: must be a finite'),
    ([(0.0, math.inf)], r'^speed\[0\]: must be a finite'),
    ([(0.0, 0.0), (1.0, 1e308)], r'^speed\[1\]: v must be >= 0 and <= 1e\+06'),
    ([(0.0, 0.0), (1e300, 1.0)], r'^speed\[1\]: t must be <= 1e\+09'),
])
def test_a_bad_speed_profile_is_refused_naming_the_knot(profile, match):
    with pytest.raises(ValueError, match=match):
        reference_trajectory('line', (0.0, 0.0, 0.0), profile)


def test_a_speed_profile_is_for_a_line_only():
    with pytest.raises(ValueError, match='^speed: a speed profile is for a line only'):
        reference_trajectory('turn', (0.0, 0.0, 0.0), [(0.0, 1.0)], yaw_rate=0.2)


def test_a_waypoint_path_with_stop_deceleration_brakes_to_rest_on_its_last_point():
    free = waypoint_polyline(WAYPOINTS, 1.0, 0.8)
    stop = waypoint_polyline(WAYPOINTS, 1.0, 0.8, stop_deceleration=0.5)
    braking_starts = sum(seg.duration for seg in stop.segments[:-2])
    for t in np.linspace(0.0, braking_starts, 50, endpoint=False):  # the same path until it brakes
        assert stop.sample(t) == free.sample(t)
    end = sum(seg.duration for seg in stop.segments[:-1])
    assert end - braking_starts == pytest.approx(2.0)  # 1 m/s at 0.5 m/s²
    decelerations = [-stop.sample(t).v_dot for t in np.linspace(0.0, end + 5.0, 4001)]
    assert max(decelerations) == 0.5  # bounded by stop_deceleration
    for t in (end, end + 0.5, end + 100.0):
        rest = stop.sample(t)
        assert (rest.x, rest.y) == pytest.approx(WAYPOINTS[-1], abs=1e-9)
        assert rest.v == pytest.approx(0.0, abs=1e-15)
        assert (rest.w, rest.w_dot) == (0.0, 0.0)
    assert stop.sample(end + 100.0).v_dot == 0.0


@pytest.mark.parametrize('deceleration, match', [
    (0.05, r'^stop_deceleration: stopping from 1 m/s at 0.05 m/s\^2 needs 10 m, the last leg'),
    (-1.0, r'^stop_deceleration: must be >= 0'), (math.nan, r'^stop_deceleration: must be')])
def test_a_stop_that_does_not_fit_the_last_leg_is_refused(deceleration, match):
    with pytest.raises(ValueError, match=match):
        waypoint_polyline(WAYPOINTS, 1.0, 0.8, stop_deceleration=deceleration)
