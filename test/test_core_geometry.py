"""Angle wrapping, quaternions and frame changes of formation_ros.core.geometry."""

import math

import numpy as np
import pytest

from formation_ros.core.geometry import (
    quaternion_from_yaw, rear_from_front, RobotState, to_body_frame, wrap_angle,
    yaw_from_quaternion)

PI = math.pi


@pytest.mark.parametrize('angle, expected', [
    (0.0, 0.0),
    (PI, PI),
    (-PI, PI),  # -pi is outside (-pi, pi]: it maps onto +pi
    (PI / 2, PI / 2),
    (-PI / 2, -PI / 2),
    (3 * PI / 2, -PI / 2),
    (-3 * PI / 2, PI / 2),
    (2 * PI, 0.0),
    (-2 * PI, 0.0),
    (1.0 + 2 * PI, 1.0),
    (-1.0 - 4 * PI, -1.0),
])
def test_wrap_angle_known_values(angle, expected):
    assert wrap_angle(angle) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_keeps_values_inside_the_range_up_to_rounding():
    # (a + pi) - pi is not always a: in-range values may move by an ulp of pi, never more
    rng = np.random.default_rng(3)
    for angle in np.concatenate([rng.uniform(-PI, PI, 2000), np.linspace(-PI, PI, 101)[1:]]):
        assert abs(wrap_angle(float(angle)) - float(angle)) <= 2.0 ** -51


@pytest.mark.parametrize('angle', [
    math.nextafter(-PI, -math.inf), -PI - 1e-15, -PI - 1e-9, -PI + 1e-9,
    math.nextafter(PI, math.inf), PI + 1e-15, PI + 1e-9, PI - 1e-9])
def test_wrap_angle_at_the_seam_stays_in_range_and_congruent(angle):
    wrapped = wrap_angle(angle)
    assert -PI < wrapped <= PI
    assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-15)
    assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-15)


def test_wrap_angle_just_past_the_seam_switches_side():
    assert wrap_angle(-PI - 1e-9) == pytest.approx(PI - 1e-9, abs=1e-15)
    assert wrap_angle(PI + 1e-9) == pytest.approx(-PI + 1e-9, abs=1e-15)


@pytest.mark.parametrize('turns', [1, 3, 10, 1000, 10 ** 6, -1, -7, -10 ** 6])
@pytest.mark.parametrize('base', [-3.0, -1.0, 0.0, 0.5, 2.5, 3.1])
def test_wrap_angle_removes_large_multiples_of_two_pi(turns, base):
    angle = base + turns * 2.0 * PI
    wrapped = wrap_angle(angle)
    assert -PI < wrapped <= PI
    # rounding of base + 2πk grows with |angle|
    assert wrapped == pytest.approx(base, abs=4.0 * abs(angle) * 2.0 ** -52 + 1e-15)


@pytest.mark.parametrize('odd', [1, 3, 5, 101, -1, -3, -101])
def test_wrap_angle_of_odd_multiples_of_pi_stays_in_range_at_the_seam(odd):
    wrapped = wrap_angle(odd * PI)
    assert -PI < wrapped <= PI
    assert abs(abs(wrapped) - PI) < 1e-12


def test_wrap_angle_random_sweep_range_and_congruence():
    rng = np.random.default_rng(0)
    for angle in rng.uniform(-1e4, 1e4, 2000):
        wrapped = wrap_angle(float(angle))
        assert -PI < wrapped <= PI
        turns = (angle - wrapped) / (2.0 * PI)
        assert turns == pytest.approx(round(turns), abs=1e-9)


@pytest.mark.parametrize('yaw', np.linspace(-3 * PI, 3 * PI, 37))
def test_quaternion_round_trip(yaw):
    q = quaternion_from_yaw(float(yaw))
    assert q[0] == 0.0 and q[1] == 0.0
    assert math.fsum(c * c for c in q) == pytest.approx(1.0, abs=1e-15)
    back = yaw_from_quaternion(*q)
    assert -PI <= back <= PI  # atan2's range: yaw = -pi may come back as -pi
    assert wrap_angle(back - float(yaw)) == pytest.approx(0.0, abs=1e-12)


def test_quaternion_and_its_negative_give_the_same_yaw():
    for yaw in (-2.0, -0.3, 0.0, 1.0, 3.0):
        q = quaternion_from_yaw(yaw)
        assert yaw_from_quaternion(*(-c for c in q)) == pytest.approx(yaw, abs=1e-12)


def test_observed_state_keeps_position_and_velocities_and_wraps_yaw():
    state = RobotState(1.5, -2.0, 7.0, 0.8, -0.3)
    seen = state.observed()
    assert (seen.x, seen.y, seen.v, seen.w) == (1.5, -2.0, 0.8, -0.3)
    assert seen.yaw == pytest.approx(wrap_angle(7.0), abs=1e-12)


@pytest.mark.parametrize('yaw', [0.0, PI / 2, -PI / 2, PI, 0.7, -2.4])
def test_to_body_frame_maps_the_heading_onto_x_and_its_normal_onto_y(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    assert to_body_frame(c, s, yaw) == pytest.approx((1.0, 0.0), abs=1e-15)
    assert to_body_frame(-s, c, yaw) == pytest.approx((0.0, 1.0), abs=1e-15)


def test_to_body_frame_is_a_rotation_and_inverted_by_the_opposite_yaw():
    rng = np.random.default_rng(1)
    for dx, dy, yaw in rng.uniform(-5.0, 5.0, (200, 3)):
        bx, by = to_body_frame(dx, dy, yaw)
        assert math.hypot(bx, by) == pytest.approx(math.hypot(dx, dy), rel=1e-14)
        assert to_body_frame(bx, by, -yaw) == pytest.approx((dx, dy), abs=1e-13)
        # composition: rotating by a then b is rotating by a + b
        cx, cy = to_body_frame(bx, by, 0.4)
        assert (cx, cy) == pytest.approx(to_body_frame(dx, dy, yaw + 0.4), abs=1e-13)


def test_to_body_frame_matches_the_t_e_matrix_of_eq_13():
    yaw = 0.9
    t_e = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])
    vec = np.array([0.3, -1.7])
    assert to_body_frame(*vec, yaw) == pytest.approx(tuple(t_e @ vec), abs=1e-15)


def test_front_point_and_rear_from_front_are_inverse():
    rng = np.random.default_rng(2)
    for x, y, yaw, d in zip(*rng.uniform(-5.0, 5.0, (3, 100)), rng.uniform(0.1, 1.0, 100)):
        state = RobotState(x, y, yaw)
        fx, fy = state.front_point(d)
        assert math.hypot(fx - x, fy - y) == pytest.approx(d, rel=1e-12)
        # the front point lies ahead along the heading
        assert to_body_frame(fx - x, fy - y, yaw) == pytest.approx((d, 0.0), abs=1e-12)
        assert rear_from_front(fx, fy, yaw, d) == pytest.approx((x, y), abs=1e-12)


def test_is_finite():
    assert RobotState(0.0, 1.0, 2.0, 3.0, 4.0).is_finite()
    assert not RobotState(0.0, math.nan, 0.0).is_finite()
    assert not RobotState(0.0, 0.0, 0.0, w=math.inf).is_finite()
