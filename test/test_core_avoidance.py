"""Follower obstacle avoidance (Paper 1 eqs 62-80) of formation_ros.core.avoidance."""

import dataclasses
import math

import numpy as np
import pytest

from formation_ros.core.avoidance import (
    Avoidance, AvoidanceParams, bounded_velocity_command, bounded_velocity_command_rate,
    feed_forward, feed_forward_rate, lyapunov_jo, nearest_return, obstacle_angle,
    obstacle_extent, paper_loop_gain, paper_push, paper_set_point, paper_set_point_rate,
    paper_velocity_command, paper_velocity_command_rate, potential, range_rate, set_point_error,
    set_point_error_rate, SetPoint)
from formation_ros.core.control import ComputedTorque
from formation_ros.core.follower import (
    FollowerController, FollowerGains, separation_bearing, Slot, target_point)
from formation_ros.core.geometry import rear_from_front, RobotState, wrap_angle
from formation_ros.core.model import RobotModel, TorqueCommand
from formation_ros.core.obstacles import Circle, Scan, ScanSensor

GAINS = FollowerGains()
MODEL = RobotModel()
D = MODEL.front_offset
WEDGE_LEFT = Slot(2.0, math.radians(120.0))
PAPER_2M = AvoidanceParams(law='paper', s_d=2.0)
BOUNDED = AvoidanceParams()


def scan_of(ranges, angle_min=-math.pi / 2, increment=math.pi / 2, range_min=0.1,
            range_max=5.0):
    return Scan(angle_min, increment, tuple(ranges), range_min, range_max)


def circle_range(state: RobotState, circle: Circle, t_offset=(0.0, 0.0)):
    """(s, θ_s) of eqs 67-68 for the nearest point of a circle to the front point."""
    fx, fy = state.front_point(D)
    cx, cy = circle.center[0] + t_offset[0], circle.center[1] + t_offset[1]
    return math.hypot(fx - cx, fy - cy) - circle.radius, math.atan2(fy - cy, fx - cx)


# ---- the scan: nearest return, NaN / inf, frames

def test_nearest_return_is_the_smallest_valid_range_and_its_beam():
    assert nearest_return(scan_of([3.0, 2.0, 2.5])) == (2.0, 0.0)
    assert nearest_return(scan_of([1.0, 2.0, 2.5])) == (1.0, -math.pi / 2)


def test_nan_inf_and_out_of_range_beams_are_ignored():
    scan = scan_of([math.nan, math.inf, 7.0, 0.05], angle_min=0.0, increment=0.1)
    assert nearest_return(scan) is None  # 7 > range_max, 0.05 < range_min: not measurements
    scan = scan_of([math.nan, 4.0, math.inf, 0.05, 3.0], angle_min=0.0, increment=0.1)
    assert nearest_return(scan) == (3.0, pytest.approx(0.4))
    assert nearest_return(scan_of([])) is None


def test_too_close_minus_inf_reads_as_range_min_not_ignored():
    assert nearest_return(scan_of([2.0, -math.inf, 3.0])) == (0.1, 0.0)


def test_a_scan_of_nan_and_inf_leaves_the_slot_alone():
    own, leader = RobotState(-1.0, 1.7, 0.0, 1.0), RobotState(0.0, 0.0, 0.0, 1.0)
    for params in (BOUNDED, PAPER_2M):
        avoidance = Avoidance(params)
        for k, ranges in enumerate(([math.nan] * 3, [math.inf] * 3, [math.nan, math.inf, 9.0])):
            sp = avoidance.step(0.01 * k, scan_of(ranges), own, leader, WEDGE_LEFT)
            assert (sp.separation, sp.bearing, sp.law_active) == (2.0, WEDGE_LEFT.bearing, False)


def test_obstacle_angle_is_from_the_obstacle_point_to_the_front_point():
    """θ_s = θ_j + β + π: the frame in which eq 70 holds as printed."""
    own = RobotState(0.0, 0.0, math.radians(30.0))
    circle = Circle((3.0, 4.0), 0.5)
    front = own.front_point(D)
    world = math.atan2(circle.center[1] - front[1], circle.center[0] - front[0])
    beam = wrap_angle(world - own.yaw)  # what the scan reports
    s, theta_s = circle_range(own, circle)
    assert obstacle_angle(own.yaw, beam) == pytest.approx(theta_s, abs=1e-12)


def test_extent_of_a_flat_face_met_off_centre_leans_to_its_wider_side():
    sensor = ScanSensor(beams=360, range_max=4.0)
    face = Circle((0.0, 0.0), 1.0)  # round: symmetric about its centre
    scan, _ = sensor.sense([face], RobotState(-3.0, 0.5, 0.0), D)
    low, high = obstacle_extent(scan)
    centre = math.atan2(-0.5, 3.0 - D)
    assert 0.5 * (low + high) == pytest.approx(centre, abs=sensor.angle_increment)
    from formation_ros.core.obstacles import Polygon
    wall = Polygon(((0.0, -1.5), (0.3, -1.5), (0.3, 0.3), (0.0, 0.3)))  # mostly to the right
    scan, _ = sensor.sense([wall], RobotState(-1.5, 0.0, 0.0), D)
    assert nearest_return(scan)[1] == pytest.approx(0.0, abs=sensor.angle_increment)
    low, high = obstacle_extent(scan)
    assert 0.5 * (low + high) < -0.1
    assert math.isnan(obstacle_extent(scan_of([math.inf] * 3))[0])


# ---- eq 66, 70, 72 against numerical derivatives (exact ṡ)

@pytest.mark.parametrize('seed', range(6))
def test_eq_70_is_the_rate_of_the_range_to_a_static_or_moving_obstacle(seed, random_path):
    rng = np.random.default_rng(seed)
    path = random_path(rng, start=(0.0, 0.0, rng.uniform(-0.5, 0.5)))
    circle = Circle((rng.uniform(2.0, 4.0), rng.uniform(-1.5, 1.5)), rng.uniform(0.2, 0.6))
    v_o = (0.0, 0.0) if seed % 2 == 0 else tuple(rng.uniform(-0.5, 0.5, 2))
    h = 1e-5

    def s_of(t):
        return circle_range(path.state(t), circle, (v_o[0] * t, v_o[1] * t))

    for t in np.linspace(0.0, 1.5, 12):
        s, theta_s = s_of(t)
        numeric = (s_of(t + h)[0] - s_of(t - h)[0]) / (2.0 * h)
        assert range_rate(s, theta_s, path.state(t), D, v_o) == pytest.approx(numeric,
                                                                               abs=1e-7)


@pytest.mark.parametrize('slot', [WEDGE_LEFT, Slot(2.0, -math.radians(120.0)), Slot(1.5, 3.0)])
def test_eq_72_is_the_derivative_of_eq_66_along_a_pass(slot, random_path):
    rng = np.random.default_rng(11)
    path = random_path(rng, start=(0.0, 0.0, 0.0), v0=1.0)
    circle = Circle((2.5, 0.9), 0.4)
    h = 1e-5
    checked = 0
    for t in np.linspace(0.0, 2.5, 40):
        s, theta_s = circle_range(path.state(t), circle)
        if not PAPER_2M.s_floor < s < PAPER_2M.s_d - 1e-3:
            continue
        s_dot = range_rate(s, theta_s, path.state(t), D)  # exact, eq 70

        def sp(t_):
            return paper_set_point(circle_range(path.state(t_), circle)[0], slot, PAPER_2M)

        numeric = (np.asarray(sp(t + h)) - np.asarray(sp(t - h))) / (2.0 * h)
        np.testing.assert_allclose(paper_set_point_rate(s, s_dot, slot, PAPER_2M), numeric,
                                   rtol=1e-6, atol=1e-8)
        q, q_dot, q_ddot = paper_push(s, s_dot, PAPER_2M)
        assert q == pytest.approx(0.5 * potential(s, PAPER_2M) ** 2)
        # q̈ omits s̈: with it added back it is the second derivative of q
        s_ddot = (circle_range(path.state(t + h), circle)[0] - 2.0 * s
                  + circle_range(path.state(t - h), circle)[0]) / (h * h)
        q_of = [0.5 * potential(circle_range(path.state(t_), circle)[0], PAPER_2M) ** 2
                for t_ in (t - h, t, t + h)]
        numeric_q_ddot = (q_of[0] - 2.0 * q_of[1] + q_of[2]) / (h * h)
        phi = potential(s, PAPER_2M)
        assert q_ddot - phi * s_ddot / s ** 2 == pytest.approx(numeric_q_ddot, rel=1e-3,
                                                               abs=1e-3)
        checked += 1
    assert checked >= 10


def test_eq_66_is_continuous_at_s_d_and_shifts_inward_whatever_the_side():
    slot = WEDGE_LEFT
    assert paper_set_point(PAPER_2M.s_d, slot, PAPER_2M) == (2.0, slot.bearing)
    below = paper_set_point(PAPER_2M.s_d - 1e-6, slot, PAPER_2M)
    assert below == pytest.approx((2.0, slot.bearing), abs=1e-9)
    L_t, psi_t = paper_set_point(1.0, slot, PAPER_2M)  # φ = 0.5
    assert L_t == pytest.approx(2.0 - 0.5 * 5.0 * 0.25)
    assert psi_t == pytest.approx(slot.bearing + 0.5 * 1.5 * 0.25)
    right = Slot(2.0, -slot.bearing)
    assert paper_set_point(1.0, right, PAPER_2M)[1] == pytest.approx(-psi_t)
    assert paper_set_point(1.0, Slot(2.0, 0.0), PAPER_2M)[1] == 0.0  # sgn(0) = 0
    # without bound: L_ijd(t) < 0 near the obstacle (ERRATA)
    assert paper_set_point(0.3, slot, PAPER_2M)[0] < 0.0


# ---- eqs 62-65 with a moving set point, eq 75 and its derivative

def moving_set_point(t, base=WEDGE_LEFT):
    """A smooth set point with exact rates: L = L_d + 0.3 sin(1.1 t), ψ = ψ_d + 0.2 cos(1.7 t)."""
    return SetPoint(base.separation + 0.3 * math.sin(1.1 * t),
                    base.bearing + 0.2 * math.cos(1.7 * t),
                    0.33 * math.cos(1.1 * t), -0.34 * math.sin(1.7 * t),
                    -0.363 * math.sin(1.1 * t), -0.578 * math.cos(1.7 * t))


def pair(rng, random_path, slot=WEDGE_LEFT):
    leader_path = random_path(rng)
    start = leader_path.state(0.0)
    tx, ty = target_point(start, slot)
    yaw = start.yaw + rng.uniform(-0.5, 0.5)
    rear = rear_from_front(tx + rng.uniform(-0.8, 0.8), ty + rng.uniform(-0.8, 0.8), yaw, D)
    return leader_path, random_path(rng, start=(rear[0], rear[1], yaw))


def measured(leader, own, sp):
    separation, bearing = separation_bearing(leader, own.front_point(D))
    return set_point_error(separation, bearing, sp, wrap_angle(leader.yaw - own.yaw))


@pytest.mark.parametrize('seed', range(6))
def test_eq_63_with_eqs_64_65_is_the_rate_of_eq_62(seed, random_path):
    rng = np.random.default_rng(20 + seed)
    leader_path, follower_path = pair(rng, random_path)
    h = 1e-5

    def error(t):
        return np.asarray(measured(leader_path.state(t), follower_path.state(t),
                                   moving_set_point(t)))

    for t in np.linspace(0.1, 3.0, 15):
        leader, own = leader_path.state(t), follower_path.state(t)
        sp = moving_set_point(t)
        rate = set_point_error_rate(tuple(error(t)), sp, leader.v, leader.w, own.v, own.w, D)
        numeric = (error(t + h) - error(t - h)) / (2.0 * h)
        numeric[2] = wrap_angle(error(t + h)[2] - error(t - h)[2]) / (2.0 * h)
        np.testing.assert_allclose(rate, numeric, atol=2e-7)
        # eqs 64-65 are the part of it due to the set point alone
        e3 = error(t)[2]
        ff_numeric = [(np.asarray(_desired(moving_set_point(t + h), e3))
                       - np.asarray(_desired(moving_set_point(t - h), e3))) / (2.0 * h)]
        np.testing.assert_allclose(feed_forward(sp, e3), ff_numeric[0], atol=1e-8)
        ff_rate = (np.asarray(feed_forward(moving_set_point(t + h), e3 + h * (leader.w - own.w)))
                   - np.asarray(feed_forward(moving_set_point(t - h),
                                             e3 - h * (leader.w - own.w)))) / (2.0 * h)
        np.testing.assert_allclose(feed_forward_rate(sp, e3, leader.w - own.w), ff_rate,
                                   atol=1e-6)


def _desired(sp, e3):
    return (sp.separation * math.cos(sp.bearing + e3), sp.separation * math.sin(sp.bearing + e3))


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('law', ['paper', 'bounded'])
def test_velocity_command_rates_match_finite_differences(seed, law, random_path):
    """v̇_jco of eq 75 and of the bounded law (eq 26-28 at the moved slot + feed-forward)."""
    rng = np.random.default_rng(40 + seed)
    leader_path, follower_path = pair(rng, random_path)
    command, command_rate = ((paper_velocity_command, paper_velocity_command_rate)
                             if law == 'paper' else
                             (bounded_velocity_command, bounded_velocity_command_rate))
    h = 1e-6

    def v_c(t):
        leader = leader_path.state(t)
        sp = moving_set_point(t)
        return np.asarray(command(measured(leader, follower_path.state(t), sp), sp, leader.v,
                                  leader.w, GAINS, D))

    checked = 0
    for t in np.linspace(0.1, 3.0, 30):
        leader, own = leader_path.state(t), follower_path.state(t)
        sp = moving_set_point(t)
        e = measured(leader, own, sp)
        e2s = [measured(leader_path.state(s), follower_path.state(s), moving_set_point(s))[1]
               for s in (t - h, t + h)]
        if law == 'bounded' and (min(e2s) * max(e2s) <= 0.0 or abs(e[1]) < 1e-4):
            continue  # the |e2| kink of eq 28 (see test_core_follower)
        e_dot = set_point_error_rate(e, sp, leader.v, leader.w, own.v, own.w, D)
        analytic = command_rate(e, e_dot, sp, leader.v, leader.w, leader_path.v_dot(t),
                                leader_path.w_dot(t), GAINS, D)
        numeric = (v_c(t + h) - v_c(t - h)) / (2.0 * h)
        np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=5e-5)
        checked += 1
    assert checked >= 20


def test_eq_75_as_corrected():
    e, sp = (0.2, -0.1, 0.15), SetPoint(1.8, 2.2, 0.3, -0.2)
    v_i, w_i = 1.2, 0.3
    alpha = 2.2 + 0.15
    f1 = 0.3 * math.cos(alpha) + 0.2 * 1.8 * math.sin(alpha)
    f2 = 0.3 * math.sin(alpha) - 0.2 * 1.8 * math.cos(alpha)
    assert paper_velocity_command(e, sp, v_i, w_i, GAINS, D) == pytest.approx((
        v_i * math.cos(0.15) + 7.0 * 0.2 - w_i * 1.8 * math.sin(alpha) + f1,
        (w_i * 1.8 * math.cos(alpha) + 20.0 * -0.1 + v_i * math.sin(0.15) + f2) / D), rel=1e-13)


# ---- Theorem 5: eq 75 with exact ṡ drives V_jo of eq 76 down

def leader_line(t):
    return RobotState(1.0 * t, 0.0, 0.0, 1.0, 0.0)


def exact_eq_75(t, s, params, circle, slot):
    """Follower axle state s -> (v, ω) of eq 75 with the ṡ its own motion really produces.

    ṡ enters eq 75 linearly (eqs 72-74) and depends linearly on (v_j, ω_j) (eq 70): solving the
    two together gives the exact, consistent ṡ (finite while the loop gain is < 1).
    """
    leader = leader_line(t)
    own = RobotState(s[0], s[1], s[2])
    rng_s, theta_s = circle_range(own, circle)
    separation, bearing = separation_bearing(leader, own.front_point(D))

    def command(s_dot):
        q, q_dot, _ = paper_push(rng_s, s_dot, params)
        sp = SetPoint(slot.separation - params.k_l * q, slot.bearing + params.k_psi * q,
                      -params.k_l * q_dot, params.k_psi * q_dot)
        e = set_point_error(separation, bearing, sp, wrap_angle(leader.yaw - own.yaw))
        return np.asarray(paper_velocity_command(e, sp, leader.v, leader.w, GAINS, D)), e

    base, e = command(0.0)
    slope = command(1.0)[0] - base
    rel = own.yaw - theta_s
    c = np.array([math.cos(rel), -D * math.sin(rel)])  # eq 70: ṡ = c · (v, ω)
    s_dot = float(c @ base) / (1.0 - float(c @ slope))
    return base + slope * s_dot, e, rng_s


def test_theorem_5_eq_75_drives_the_lyapunov_function_of_eq_76_down():
    """Kinematic follower (Assumption 9) passing an obstacle with s < s_d throughout, RK4."""
    slot, params = WEDGE_LEFT, PAPER_2M
    circle = Circle((1.2, 2.6), 0.4)
    tx, ty = target_point(leader_line(0.0), slot)
    start = rear_from_front(tx + 0.3, ty - 0.4, 0.2, D)
    state = np.array([start[0], start[1], 0.2])
    dt = 1e-3

    def rate(t, s):
        (v, w), _, _ = exact_eq_75(t, s, params, circle, slot)
        return np.array([v * math.cos(s[2]), v * math.sin(s[2]), w])

    values, ranges = [], []
    for k in range(1500):
        t = k * dt
        _, e, rng_s = exact_eq_75(t, state, params, circle, slot)
        values.append(lyapunov_jo(e))
        ranges.append(rng_s)
        k1 = rate(t, state)
        k2 = rate(t + 0.5 * dt, state + 0.5 * dt * k1)
        k3 = rate(t + 0.5 * dt, state + 0.5 * dt * k2)
        k4 = rate(t + dt, state + dt * k3)
        state = state + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    values = np.array(values)
    assert max(ranges) < params.s_d and min(ranges) > 0.5  # avoiding all along, no contact
    assert values[0] > 0.1
    assert np.all(np.diff(values) < 0.0) or np.all(np.diff(values)[values[1:] > 1e-12] < 0.0)
    t = dt * np.arange(len(values))
    bound = values[0] * np.exp(-2.0 * min(GAINS.k1, GAINS.k2) * t)  # V̇ <= -2 min(k1, k2) V
    assert np.all(values <= bound * (1.0 + 1e-6) + 1e-15)


def test_loop_gain_of_the_paper_law_is_5_8_phi_over_s_squared_in_the_wedge():
    """ERRATA: |gain| ≈ 5.8 φ/s² at the wedge slot (the set point moves 5.83 m per unit q,
    nearly sideways) for an obstacle abeam, where ω_j changes s through d_j ω_j; > 1 once
    s < 0.8 m with s_d = 1 m. Dead ahead only the small longitudinal part loops back."""
    slot, e3 = WEDGE_LEFT, 0.0
    nominal = SetPoint(slot.separation, slot.bearing)
    for s, params in ((0.5, AvoidanceParams(law='paper', s_d=1.0)), (1.0, PAPER_2M),
                      (0.7, AvoidanceParams(law='paper', s_d=1.0))):
        expected = 5.83 * potential(s, params) / s ** 2
        left = paper_loop_gain(s, math.pi / 2, e3, nominal, slot, params, D)
        right = paper_loop_gain(s, -math.pi / 2, e3, nominal, slot, params, D)
        assert (left, right) == pytest.approx((-expected, expected), rel=0.01)
        assert expected > 1.0
        ahead = paper_loop_gain(s, 0.0, e3, nominal, slot, params, D)
        assert abs(ahead) < 0.02 * expected
    assert abs(paper_loop_gain(1.9, math.pi / 2, e3, nominal, slot, PAPER_2M, D)) < 0.1
