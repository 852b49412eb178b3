"""Leader tracking of a virtual cart (Paper 1 eqs 49-52) in formation_ros.core.leader."""

import math

import numpy as np
import pytest

from formation_ros.core.control import ComputedTorque, PerfectVelocityTracking, torque_law
from formation_ros.core.geometry import rear_from_front, RobotState, wrap_angle
from formation_ros.core.law import Demand
from formation_ros.core.leader import (
    LeaderController, LeaderGains, tracking_error, tracking_error_rate, velocity_command,
    velocity_command_rate)
from formation_ros.core.model import (
    Plant, PlantState, RobotModel, TorqueCommand, VelocityCommand)
from formation_ros.core.trajectory import (
    acceleration_turn, constant_turn, ReferenceTrajectory, Segment, straight_line)

MODEL = RobotModel()
GAINS = LeaderGains()
D = MODEL.front_offset

CARTS = {
    'turn': lambda: constant_turn((0.5, -0.3, 0.2), 1.0, 0.3),
    'accel_turn': lambda: acceleration_turn((0.0, 0.0, 0.0), 1.5, 1.0, math.pi / 2, 0.5, 0.4),
    # speed and yaw rate ramping, so the v̇_r and ω̇_r terms of d/dt eq 51 are exercised
    'ramps': lambda: ReferenceTrajectory((0.2, 0.1, -0.4), [
        Segment(2.0, 0.8, -0.2, accel=0.4, alpha=0.3),
        Segment(math.inf, 1.6, 0.4, accel=-0.2, alpha=-0.15)]),
}


def cart_joints(traj):
    return np.cumsum([seg.duration for seg in traj.segments[:-1]])


def error_along(cart, path, t):
    state = path.state(t)
    return tracking_error(cart.sample(t), state.front_point(D), state.yaw)


def central_difference(f, t, h):
    return (np.asarray(f(t + h)) - np.asarray(f(t - h))) / (2.0 * h)


def sample_times(cart, rng, count=40):
    kinks = cart_joints(cart)
    times = []
    while len(times) < count:
        t = rng.uniform(0.2, 6.0)
        if kinks.size == 0 or np.min(np.abs(kinks - t)) > 1e-3:
            times.append(t)
    return times


@pytest.mark.parametrize('cart_name', sorted(CARTS))
@pytest.mark.parametrize('seed', range(4))
def test_error_dynamics_eq_50_with_front_point_term_match_finite_differences(
        cart_name, seed, random_path):
    rng = np.random.default_rng(seed)
    cart = CARTS[cart_name]()
    path = random_path(rng, start=(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)))
    h = 1e-5
    verbatim_off = 0.0
    for t in sample_times(cart, rng):
        ref, state = cart.sample(t), path.state(t)
        e = tracking_error(ref, state.front_point(D), state.yaw)
        rate = tracking_error_rate(ref, e, state.v, state.w, D)
        numeric = central_difference(lambda s: error_along(cart, path, s), t, h)
        numeric[2] = wrap_angle(error_along(cart, path, t + h)[2]
                                - error_along(cart, path, t - h)[2]) / (2.0 * h)
        np.testing.assert_allclose(rate, numeric, atol=1e-7)
        # eq 50 as printed lacks -d ω in ė2: it would miss by d |ω|
        verbatim_e2 = -state.w * e[0] + ref.v * math.sin(e[2])
        verbatim_off = max(verbatim_off, abs(verbatim_e2 - numeric[1]))
    assert verbatim_off > 0.05


def test_tracking_error_is_eq_49_at_the_front_point():
    ref = constant_turn((3.0, 1.0, 0.8), 1.0, 0.0).sample(0.0)
    state = RobotState(1.0, -0.5, 0.3)
    front = state.front_point(D)
    t_e = np.array([[math.cos(0.3), math.sin(0.3)], [-math.sin(0.3), math.cos(0.3)]])
    e12 = t_e @ np.array([ref.x - front[0], ref.y - front[1]])
    assert tracking_error(ref, front, state.yaw) == pytest.approx((*e12, 0.5), abs=1e-12)


def test_tracking_error_is_zero_when_the_front_point_sits_on_the_cart():
    cart = acceleration_turn((0.0, 0.0, 0.0), 1.0, 1.0, 1.0, 0.5, 0.4)
    for t in (0.0, 1.7, 3.2, 9.0):
        ref = cart.sample(t)
        rear = rear_from_front(ref.x, ref.y, ref.yaw, D)
        state = RobotState(rear[0], rear[1], ref.yaw)
        assert tracking_error(ref, state.front_point(D), state.yaw) == pytest.approx(
            (0.0, 0.0, 0.0), abs=1e-12)
        assert velocity_command(ref, (0.0, 0.0, 0.0), GAINS) == pytest.approx((ref.v, ref.w))


@pytest.mark.parametrize('cart_name', sorted(CARTS))
@pytest.mark.parametrize('seed', range(4))
def test_velocity_command_rate_matches_finite_differences(cart_name, seed, random_path):
    rng = np.random.default_rng(100 + seed)
    cart = CARTS[cart_name]()
    path = random_path(rng, start=(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)))
    h = 1e-5

    def command(s):
        return velocity_command(cart.sample(s), error_along(cart, path, s), GAINS)

    for t in sample_times(cart, rng):
        ref, state = cart.sample(t), path.state(t)
        e = tracking_error(ref, state.front_point(D), state.yaw)
        e_dot = tracking_error_rate(ref, e, state.v, state.w, D)
        analytic = velocity_command_rate(ref, e, e_dot, GAINS)
        np.testing.assert_allclose(analytic, central_difference(command, t, h), atol=2e-6)


def test_velocity_command_is_eq_51():
    ref = constant_turn((0.0, 0.0, 0.0), 2.0, 0.5).sample(0.0)
    e = (0.3, -0.2, 0.1)
    gains = LeaderGains(k1=3.0, k2=2.0, k3=1.5, k4=9.0)
    assert velocity_command(ref, e, gains) == pytest.approx((
        2.0 * math.cos(0.1) + 3.0 * 0.3,
        0.5 + 2.0 * 2.0 * -0.2 + 1.5 * 2.0 * math.sin(0.1)))


# ---- closed loop

def run_leader(cart, law, offset, dyaw, v0, seconds=6.0, dt=0.01):
    controller = LeaderController(MODEL, GAINS, cart, law)
    ref = cart.sample(0.0)
    yaw = ref.yaw + dyaw
    rear = rear_from_front(ref.x + offset[0], ref.y + offset[1], yaw, D)
    state = PlantState(RobotState(rear[0], rear[1], yaw, v0, 0.0))
    plant = Plant(MODEL)
    outputs = []
    for k in range(round(seconds / dt)):
        out = controller.update(k * dt, state.robot)
        outputs.append(out)
        state = plant.step(state, out.command, k * dt, dt)
    return outputs, state


OFFSETS = [((dx, dy), dyaw) for dx in (-0.5, 0.0, 0.4) for dy in (-0.4, 0.3)
           for dyaw in (-0.35, 0.3)]


@pytest.mark.parametrize('index', range(len(OFFSETS)))
@pytest.mark.parametrize('v0', [0.0, 1.0])
def test_leader_with_computed_torque_converges_to_the_cart_on_a_line(index, v0):
    """The slow mode is ~0.94/s.

    On a line, the linearised front-point loop is
    v_r [[-d k2, 1 - d k3], [-k2, -k3]] on (e2, e3), eigenvalues -0.94 and -5.3 at v_r = 1.
    """
    offset, dyaw = OFFSETS[index]
    cart = straight_line((1.0, 2.0, 0.6), 1.0)
    outputs, _ = run_leader(cart, torque_law('computed_torque', MODEL, GAINS.k4), offset, dyaw,
                            v0, seconds=8.0)

    def size(out):
        return max(abs(c) for c in out.error)

    assert math.hypot(*outputs[0].error[:2]) == pytest.approx(math.hypot(*offset), abs=1e-12)
    for out in outputs:
        assert isinstance(out.command, TorqueCommand)
        assert max(abs(out.command.left), abs(out.command.right)) <= MODEL.max_wheel_torque
    assert size(outputs[400]) < 0.05 * size(outputs[0])
    assert size(outputs[-1]) < 0.05 * size(outputs[400])
    assert size(outputs[-1]) < 1e-3
    assert abs(outputs[-1].v_c - 1.0) < 1e-3 and abs(outputs[-1].w_c) < 1e-3


@pytest.mark.parametrize('speed, yaw_rate', [(1.0, 0.2), (1.0, -0.5), (5.0, 0.2)])
def test_leader_in_a_constant_turn_settles_off_the_cart_where_eq_50_predicts(speed, yaw_rate):
    """With the front point, e = 0 is no equilibrium in a turn (ė2 = -d ω_r there).

    Eq 51 has no term for it. Setting ė = 0, ω = ω_r in eqs 50-51 gives the steady state
    sin e3 = d ω_r / (v_r + ω_r² k3 / (k1 k2)),  e2 = -k3 sin e3 / k2,  e1 = ω_r e2 / k1:
    7.2 cm and 5.1° at 1 m/s and 0.2 rad/s.
    """
    cart = constant_turn((0.0, 0.0, 0.0), speed, yaw_rate)
    outputs, _ = run_leader(cart, torque_law('computed_torque', MODEL, GAINS.k4), (0.2, 0.1),
                            0.1, speed, seconds=15.0)
    k1, k2, k3 = GAINS.k1, GAINS.k2, GAINS.k3
    sin_e3 = D * yaw_rate / (speed + yaw_rate ** 2 * k3 / (k1 * k2))
    e2 = -k3 * sin_e3 / k2
    expected = (yaw_rate * e2 / k1, e2, math.asin(sin_e3))
    assert outputs[-1].error == pytest.approx(expected, abs=1e-5)
    # eq 51 at the steady state: the axle turns at ω_r, at speed v_r cos e3 + k1 e1
    assert (outputs[-1].v_c, outputs[-1].w_c) == pytest.approx(
        (speed * math.cos(expected[2]) + k1 * expected[0], yaw_rate), abs=1e-5)


@pytest.mark.parametrize('offset, dyaw', OFFSETS[::3])
def test_kinematic_leader_converges_to_the_cart_on_a_line(offset, dyaw):
    cart = straight_line((0.0, 0.0, -1.0), 1.0)
    outputs, _ = run_leader(cart, torque_law('kinematic', MODEL, GAINS.k4), offset, dyaw, 0.0,
                            seconds=8.0)
    assert all(isinstance(out.command, VelocityCommand) for out in outputs)
    assert max(abs(c) for c in outputs[-1].error) < 1e-3


def test_leader_output_is_what_the_equations_give():
    cart = CARTS['ramps']()
    law = ComputedTorque(MODEL, GAINS.k4)
    controller = LeaderController(MODEL, GAINS, cart, law)
    state = RobotState(0.1, -0.2, -0.3, 0.7, 0.1)
    out = controller.update(1.3, state)
    ref = cart.sample(1.3)
    e = tracking_error(ref, state.front_point(D), state.yaw)
    v_c, w_c = velocity_command(ref, e, GAINS)
    rate = velocity_command_rate(ref, e, tracking_error_rate(ref, e, 0.7, 0.1, D), GAINS)
    assert out.reference == ref and out.error == e and (out.v_c, out.w_c) == (v_c, w_c)
    assert out.command == law.command(Demand(v_c, w_c, *rate, 0.7, 0.1))
    kinematic = LeaderController(MODEL, GAINS, cart, PerfectVelocityTracking()).update(1.3, state)
    assert kinematic.command == VelocityCommand(v_c, w_c)


def test_computed_torque_gives_u_of_eq_41_when_unsaturated():
    law = ComputedTorque(MODEL, 40.0)
    command = law.command(Demand(1.0, 0.2, 0.1, -0.05, 0.98, 0.21))
    u = (0.1 + 40.0 * 0.02, -0.05 + 40.0 * -0.01)
    assert MODEL.accelerations(0.98, 0.21, command.left, command.right) == pytest.approx(u)


def test_computed_torque_is_limited():
    command = ComputedTorque(MODEL, 40.0).command(Demand(5.0, 3.0, 0.0, 0.0, 0.0, 0.0))
    assert max(abs(command.left), abs(command.right)) == pytest.approx(MODEL.max_wheel_torque)
    assert command.right > command.left  # still turning left


@pytest.mark.parametrize('k4', [0.0, -1.0, math.nan])
def test_computed_torque_rejects_bad_gain(k4):
    with pytest.raises(ValueError, match='^k4: must be > 0'):
        ComputedTorque(MODEL, k4)


def test_torque_law_rejects_unknown_mode():
    with pytest.raises(ValueError, match="^mode: unknown controller mode 'neural'"):
        torque_law('neural', MODEL, 40.0)


@pytest.mark.parametrize('name', ['k1', 'k2', 'k3', 'k4'])
@pytest.mark.parametrize('value', [0.0, -2.0, math.inf])
def test_leader_gains_reject_bad_values(name, value):
    with pytest.raises(ValueError, match=f'^gains.{name}: must be > 0'):
        LeaderGains(**{name: value})
