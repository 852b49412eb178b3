"""Separation-bearing follower of Paper 1 §III-B/C.

Separation L_ij and bearing ψ_ij run from the leader's rear axle to the follower's front point
(eqs 22-24). Error eq 21, error dynamics eq 25, velocity law eqs 26-28, computed torque eq 42 whose
v̇_jc carries the leader's acceleration, obtained from the leader's torque through its dynamics
(eqs 39-40). v̇_jc is analytic: the chain rule through eq 26-28 with ė from eq 25.
"""

from dataclasses import dataclass, field
import math
from typing import TYPE_CHECKING

from formation_ros.core.control import Demand, FollowerRest, TorqueLaw
from formation_ros.core.geometry import RobotState, wrap_angle
from formation_ros.core.model import Command, RobotModel, TorqueCommand

if TYPE_CHECKING:  # avoidance imports this module
    from formation_ros.core.avoidance import Avoidance
    from formation_ros.core.obstacles import Scan


@dataclass(frozen=True)
class FollowerGains:
    """Table I follower gains."""

    k1: float = 7.0  # [1/s]
    k2: float = 20.0  # [1/m²]
    k3: float = 0.01  # [1/m]
    k4: float = 40.0  # K4 = k4 I [1/s]
    kv: float = 1.0  # [m/s] keeps the ω gain alive when v_i = 0

    def __post_init__(self) -> None:
        for name in ('k1', 'k2', 'k3', 'k4', 'kv'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'gains.{name}: must be > 0, got {value}')


@dataclass(frozen=True)
class Slot:
    """Desired separation L_ijd [m] and bearing ψ_ijd [rad] relative to the leader (eq 7)."""

    separation: float = 2.0
    bearing: float = math.pi

    def __post_init__(self) -> None:
        if not (math.isfinite(self.separation) and self.separation > 0.0):
            raise ValueError(f'separation: must be > 0, got {self.separation}')
        if not math.isfinite(self.bearing):
            raise ValueError(f'bearing: must be finite, got {self.bearing}')


def separation_bearing(leader: RobotState, front: tuple[float, float]) -> tuple[float, float]:
    """(L_ij, ψ_ij): eq 22 from the leader's rear axle to the follower's front point."""
    l_x = leader.x - front[0]  # eq 22
    l_y = leader.y - front[1]
    return (math.hypot(l_x, l_y), wrap_angle(math.atan2(l_y, l_x) - leader.yaw + math.pi))


def target_point(leader: RobotState, slot: Slot) -> tuple[float, float]:
    """q_jr of eq 17: where the follower's front point should be."""
    angle = slot.bearing + leader.yaw
    return (leader.x + slot.separation * math.cos(angle),
            leader.y + slot.separation * math.sin(angle))


def formation_error(separation: float, bearing: float, slot: Slot,
                    e3: float) -> tuple[float, float, float]:
    """e_j of eq 21 (e3 = θ_i - θ_j)."""
    return (slot.separation * math.cos(slot.bearing + e3) - separation * math.cos(bearing + e3),
            slot.separation * math.sin(slot.bearing + e3) - separation * math.sin(bearing + e3),
            e3)


def formation_error_rate(e: tuple[float, float, float], slot: Slot, v_i: float, w_i: float,
                         v_j: float, w_j: float, d_j: float) -> tuple[float, float, float]:
    """ė_j of eq 25."""
    e1, e2, e3 = e
    angle = slot.bearing + e3
    return (-v_j + v_i * math.cos(e3) + w_j * e2 - w_i * slot.separation * math.sin(angle),
            -w_j * e1 + v_i * math.sin(e3) - d_j * w_j + w_i * slot.separation * math.cos(angle),
            w_i - w_j)


def _omega_auxiliary(e2: float, v_i: float, w_i: float, slot: Slot, gains: FollowerGains,
                     d_j: float) -> tuple[float, float, float]:
    """γ_ωjc of eq 28 (as printed) with its numerator N and denominator D."""
    numerator = (w_i * (d_j + slot.separation) + (v_i + gains.kv) * gains.k3 * d_j + gains.kv)
    denominator = 1.0 / gains.k2 + abs(e2) * d_j
    return (-abs(e2) * numerator / denominator, numerator, denominator)


def velocity_command(e: tuple[float, float, float], slot: Slot, v_i: float, w_i: float,
                     gains: FollowerGains, d_j: float) -> tuple[float, float]:
    """v_jc of eqs 26-28."""
    e1, e2, e3 = e
    a = v_i + gains.kv
    gamma_v = -w_i * slot.separation * math.sin(slot.bearing + e3)  # eq 27
    gamma_w, _, _ = _omega_auxiliary(e2, v_i, w_i, slot, gains, d_j)  # eq 28
    return (v_i * math.cos(e3) + gains.k1 * e1 + gamma_v,  # eq 26
            w_i + a * gains.k2 * e2 + a * gains.k3 * math.sin(e3) + gamma_w)


def velocity_command_rate(e: tuple[float, float, float], e_dot: tuple[float, float, float],
                          slot: Slot, v_i: float, w_i: float, v_i_dot: float, w_i_dot: float,
                          gains: FollowerGains, d_j: float) -> tuple[float, float]:
    """v̇_jc (eq 38, 40): chain rule through eqs 26-28 (the |e2| kink takes sgn(e2))."""
    _, e2, e3 = e
    e1_dot, e2_dot, e3_dot = e_dot
    angle = slot.bearing + e3
    a = v_i + gains.kv
    # eq 26-27, v channel: v_i cos e3 + k1 e1 - ω_i L_d sin(ψ_d + e3)
    v_dot = (v_i_dot * math.cos(e3) - w_i_dot * slot.separation * math.sin(angle)
             + gains.k1 * e1_dot
             - (v_i * math.sin(e3) + w_i * slot.separation * math.cos(angle)) * e3_dot)
    # eq 26, 28, ω channel
    _, numerator, denominator = _omega_auxiliary(e2, v_i, w_i, slot, gains, d_j)
    abs_e2 = abs(e2)
    sign_e2 = float((e2 > 0.0) - (e2 < 0.0))
    d_gamma_d_v = -abs_e2 * gains.k3 * d_j / denominator
    d_gamma_d_w = -abs_e2 * (d_j + slot.separation) / denominator
    d_gamma_d_e2 = -sign_e2 * numerator / (gains.k2 * denominator * denominator)
    w_dot = (w_i_dot * (1.0 + d_gamma_d_w)
             + v_i_dot * (gains.k2 * e2 + gains.k3 * math.sin(e3) + d_gamma_d_v)
             + (a * gains.k2 + d_gamma_d_e2) * e2_dot
             + a * gains.k3 * math.cos(e3) * e3_dot)
    return (v_dot, w_dot)


def lyapunov(e: tuple[float, float, float], k2: float) -> float:
    """V_j of eq 29."""
    return 0.5 * (e[0] * e[0] + e[1] * e[1]) + (1.0 - math.cos(e[2])) / k2


@dataclass(frozen=True)
class FollowerOutput:
    """What a follower computed for one sampling instant."""

    command: Command
    v_c: float  # [m/s]
    w_c: float  # [rad/s]
    error: tuple[float, float, float]  # e_j of eq 21 [m, m, rad]
    separation: float  # L_ij [m]
    bearing: float  # ψ_ij [rad]
    target: tuple[float, float, float]  # q_jr of eq 17 (x, y, θ_i), at L_ijd(t), ψ_ijd(t)
    desired_separation: float = math.nan  # L_ijd(t) of eq 66 [m] (the slot's when not avoiding)
    desired_bearing: float = math.nan  # ψ_ijd(t) of eq 66 [rad]
    obstacle_range: float = math.inf  # s of eq 67: nearest return from the front point [m]
    obstacle_angle: float = math.nan  # θ_s of eq 67: world angle, obstacle point -> front point
    avoiding: bool = False  # the set point is shifted (paper: eq 75 is in use)


@dataclass(frozen=True)
class FollowerController:
    """Eqs 21-28 and 39-42 around a torque law, with optional obstacle avoidance (§IV).

    `leader_model` is what the follower knows of its leader's dynamics (Assumption 2).
    `avoidance` (core.avoidance.Avoidance) holds the avoidance law and its state between
    instants; None (the default) is the obstacle-free controller, unchanged to the bit.
    During avoidance `error` is e_jo of eq 62 (eq 21 at the moved set point). Without it, once
    the leader has come to rest and the slot is reached the follower holds still (`rest`,
    control.FollowerRest: state between instants, like `avoidance`).
    """

    model: RobotModel
    leader_model: RobotModel
    gains: FollowerGains
    slot: Slot
    law: TorqueLaw
    avoidance: 'Avoidance | None' = None
    rest: FollowerRest | None = field(default_factory=FollowerRest)  # None: thesis law

    def leader_acceleration(self, leader: RobotState,
                            torque: TorqueCommand | None) -> tuple[float, float]:
        """(v̇_i, ω̇_i) from the leader's torque through its dynamics, eq 39 with τ̄_d = 0.

        A leader that commands velocities (kinematic mode) reports no torque: its velocity is
        held over the period, so its acceleration is taken as zero. Each wheel's torque counts
        as its actuator delivers it, at most the leader's max_wheel_torque.
        """
        if torque is None:
            return (0.0, 0.0)
        return self.leader_model.accelerations(
            leader.v, leader.w, *self.leader_model.saturated(torque.left, torque.right))

    def nn_input(self, e: tuple[float, float, float], e_dot: tuple[float, float, float],
                 own: RobotState, leader: RobotState, leader_torque: TorqueCommand | None,
                 v_c: tuple[float, float]) -> tuple[float, ...]:
        """P2 eq 32: [v_jr, θ_i, τ_i, e_j, ė_j, v_j, v_jc, v̇_jc].

        v̇_jc is taken with the leader's acceleration 0.
        """
        tau = (leader_torque.left, leader_torque.right) if leader_torque else (0.0, 0.0)
        v_c_dot_0 = velocity_command_rate(e, e_dot, self.slot, leader.v, leader.w, 0.0, 0.0,
                                          self.gains, self.model.front_offset)
        return (abs(leader.v), abs(leader.w), leader.yaw, *tau, *e, *e_dot, own.v, own.w, *v_c,
                *v_c_dot_0)

    def update(self, own: RobotState, leader: RobotState,
               leader_torque: TorqueCommand | None, scan: 'Scan | None' = None,
               t: float | None = None) -> FollowerOutput:
        """Control for one sampling instant from own odometry and the leader's report.

        With avoidance, `t` [s] is the sampling instant (it must increase from call to call)
        and `scan` this instant's scan from the front point (None: nothing seen). Without
        avoidance both are ignored.
        """
        d_j = self.model.front_offset
        front = own.front_point(d_j)
        separation, bearing = separation_bearing(leader, front)
        set_point = None
        if self.avoidance is not None:
            if t is None:
                raise ValueError('t: the sampling instant is required with avoidance')
            set_point = self.avoidance.step(t, scan, own, leader, self.slot)
        if set_point is None or not set_point.law_active:
            e = formation_error(separation, bearing, self.slot,
                                wrap_angle(leader.yaw - own.yaw))
            e_dot = formation_error_rate(e, self.slot, leader.v, leader.w, own.v, own.w, d_j)
            v_i_dot, w_i_dot = self.leader_acceleration(leader, leader_torque)
            if self.rest is not None and self.rest.holds(
                    leader.v, leader.w, v_i_dot, w_i_dot, e[0], e[1]):
                v_c = w_c = v_c_dot = w_c_dot = 0.0
            else:
                v_c, w_c = velocity_command(e, self.slot, leader.v, leader.w, self.gains, d_j)
                v_c_dot, w_c_dot = velocity_command_rate(
                    e, e_dot, self.slot, leader.v, leader.w, v_i_dot, w_i_dot, self.gains, d_j)
            target = target_point(leader, self.slot)
            desired = (self.slot.separation, self.slot.bearing)
        else:
            accel = self.leader_acceleration(leader, leader_torque)
            e, e_dot, (v_c, w_c, v_c_dot, w_c_dot) = self.avoidance.control(
                set_point, separation, bearing, own, leader, accel, self.gains, d_j)
            desired = (set_point.separation, set_point.bearing)
            angle = set_point.bearing + leader.yaw  # eq 17 at L_ijd(t), ψ_ijd(t)
            target = (leader.x + set_point.separation * math.cos(angle),
                      leader.y + set_point.separation * math.sin(angle))
        features = (self.nn_input(e, e_dot, own, leader, leader_torque, (v_c, w_c))
                    if self.law.needs_features else ())
        command = self.law.command(Demand(v_c, w_c, v_c_dot, w_c_dot, own.v, own.w, features))
        if set_point is None:
            return FollowerOutput(command, v_c, w_c, e, separation, bearing,
                                  (target[0], target[1], leader.yaw), *desired)
        return FollowerOutput(command, v_c, w_c, e, separation, bearing,
                              (target[0], target[1], leader.yaw), *desired, set_point.range,
                              set_point.obstacle_angle, set_point.law_active)
