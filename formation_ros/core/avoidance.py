"""Follower obstacle avoidance of Paper 1 §IV-A (eqs 62-80): a time-varying desired slot.

When the nearest obstacle edge is closer than s_d, the desired separation and bearing
(L_ijd, ψ_ijd) of eq 7 become time varying, L_ijd(t) and ψ_ijd(t), and the follower tracks the
moved set point. Both laws write the shift through one scalar "push" q:

    L_ijd(t) = L_ijd - K_L q,    ψ_ijd(t) = ψ_ijd + sgn(ψ_ijd) K_ψ q        (eq 66: q = ½φ²)
    φ = 1/s - 1/s_d  (s < s_d),  0 otherwise

At the wedge slot (L = 2 m, ψ = ±120°) Table II's K_L = 5, K_ψ = 1.5 move the set point 5.83 m
per unit q, almost purely sideways (towards the leader's axis for q > 0).

Conventions
- Scan (core.obstacles.Scan, = sensor_msgs/LaserScan): beams from the robot's FRONT point,
  angles β relative to its heading (CCW positive). The nearest valid return gives s and β
  (`nearest_return`). Ignored beams: NaN, +inf, and finite values outside [range_min,
  range_max] (REP 117: not a measurement). -inf (REP 117 "too close") counts as a return AT
  range_min - the conservative reading, not ignored.
- θ_s (eqs 67-68) is the WORLD-frame angle of the vector from the obstacle point to the front
  point, θ_s = θ_j + β + π (`obstacle_angle`), so that eq 70 holds as printed:
  ṡ = v_j cos(θ_j - θ_s) - d_j ω_j sin(θ_j - θ_s) - v_o cos(θ_o - θ_s)   (`range_rate`).
- sgn(0) = 0 (a follower straight ahead of its leader gets no bearing shift from eq 66).
- s_d is a parameter (AvoidanceParams.s_d, default 1.5 m), measured from the front point.

`paper` - faithful, with only the misprints fixed (docs/theory.md, errata):
- set point eq 66 (q = ½φ², always "inward": L shrinks, |ψ| grows, whatever θ_s is; L_ijd(t) may
  go negative, as printed);
- ṡ by the backward difference of eq 71 DIVIDED by Δt (0 at the first return of an encounter);
- L̇, ψ̇ eq 72, ē̇_jo1, ē̇_jo2 eqs 73-74, velocity eq 75 with e_jo1, e_jo2, L_ijd(t), ψ_ijd(t) and
  the feed-forward [ē̇_jo1, ē̇_jo2 / d_j];
- v̇_jco for the computed torque (eq 42) is analytic (chain rule through eq 75 along eq 63),
  except for s̈, which nothing measures: it is taken as 0 (ṡ̂ is held over the period);
- eq 26 again as soon as s >= s_d. At s = s_d φ = 0, so the set point is continuous; the law
  switch eq 75 <-> eq 26 is not (eq 75 has no k3/kv/γ_ω terms and gain k2/d_j on e2): several
  N·m of torque step at entry and exit.
Guards (departures needed to keep numbers finite): s is floored at s_floor in eqs 66/72; |ṡ̂| is
clamped to max_range_rate (a nearest return jumping between obstacles, or range noise: 1 cm of
noise is ±1.4 m/s of ṡ̂ at 10 ms). Fragility (docs/theory.md): ṡ̂ contains the follower's own
velocity (eq 70), so eq 75 feeds v_j, ω_j back into v_jco with `paper_loop_gain` ≈ ∓5.8 φ/s² for an
obstacle abeam in the wedge; beyond 1 the zero-order-hold loop oscillates period by period at
the torque limit.

`bounded` (the default) - the same potential, made safe:
1. no ṡ at all: the raw push u = σ p_max tanh(½φ²/p_max), slew-limited to max_push_rate (ρ),
   drives a critically damped third-order filter (s + ω_f)³ whose state is (q, q̇, q̈), exactly
   discretised. The feed-forward uses q̇ (the true rate of the set point it tracks, so ε_j = 0 in
   eq 79 w.r.t. that set point) and v̇_jc uses q̈. The follower's own velocity never enters its
   command through a difference quotient, and range noise is slew-limited and low-passed three
   times before it reaches a torque;
2. direction from the scan: σ = ±1 moves the set point sideways AWAY from the side of the
   leader's axis the obstacle is on (the paper always pushes inward, into an obstacle between
   the follower and the formation's axis). The side is that of the middle of the obstacle's
   angular extent (`obstacle_extent`: for a round obstacle the nearest return's side, for a flat
   face met head-on the side where more of it is, so the follower takes the shorter way). It is
   re-evaluated while that middle is more than side_deadband off the leader's heading axis and
   kept otherwise; an encounter that starts dead ahead goes inward, as the paper's;
3. bounded shift: |u| <= p_max = min(max_separation_shift / K_L, max_bearing_shift / K_ψ,
   (L_ijd - min_separation) / K_L); the filter's impulse response is >= 0 with unit gain (also
   sampled), so |q(t)| <= p_max: L_ijd(t) >= min_separation > 0 and |ψ_ijd(t) - ψ_ijd| <=
   max_bearing_shift at all times (defaults: 1 m, 0.5 m, 30°; p_max = 0.2, 1.17 m sideways);
4. one law throughout: eqs 26-28 at the moved slot (L_ijd(t), ψ_ijd(t)) plus the feed-forward
   [ē̇_jo1, ē̇_jo2 / d_j] (eqs 64-65) and the exact extra v̇_jc terms of the moving slot; with
   q = 0 it is eq 26 to the bit. Entering or leaving s < s_d switches nothing: after the last
   obstacle u slews to 0, q decays smoothly and is snapped to exactly 0 once |q|, |q̇|, |q̈| <
   1e-9 (~3 s after the exit), where the command is eq 26's.
Torque bound: q̈ = h' * u̇ with |u̇| <= ρ, so per control period q̈ changes by at most
ρ ω_f² c dt (c = ∫|h''| / ω_f³ = 0.620; 0.062 with the defaults at dt = 10 ms), the set point's
acceleration by 5.83 times that, and the wheel torques of eq 42 by at most (r/2)(m + Ī/(d R))
× 0.36 m/s² ≈ 0.44 N·m for the paper robot, whatever the scan does (flicker, jumps between
obstacles, a side change). At the exit itself the measured steps are < 0.05 N·m (tests: < 0.5).
"""

from dataclasses import dataclass
import math

import numpy as np

from formation_ros.core.formation import (
    FollowerGains, formation_error, Slot, velocity_command, velocity_command_rate)
from formation_ros.core.geometry import RobotState, wrap_angle
from formation_ros.core.obstacles import Scan

AVOIDANCE_LAWS = ('bounded', 'paper')
_SNAP = 1e-9  # |q|, |q̇|, |q̈| below this with no obstacle in range: back to exactly eq 26


def _sign(x: float) -> float:
    return float((x > 0.0) - (x < 0.0))


@dataclass(frozen=True)
class AvoidanceParams:
    """Avoidance law and its gains (Table II) and guards."""

    law: str = 'bounded'  # one of AVOIDANCE_LAWS
    s_d: float = 1.5  # [m] avoid when the nearest return (from the front point) is nearer
    k_l: float = 5.0  # K_L [m³] (Table II)
    k_psi: float = 1.5  # K_ψ [rad·m²] (Table II)
    s_floor: float = 0.02  # [m] s is taken as >= this in eqs 66, 72 (s -> 0 guard)
    max_range_rate: float = 5.0  # [m/s] paper: |ṡ̂| clamp (spike guard)
    max_separation_shift: float = 1.0  # [m] bounded: |L_ijd(t) - L_ijd| <= this
    min_separation: float = 0.5  # [m] bounded: L_ijd(t) >= this
    max_bearing_shift: float = math.radians(30.0)  # [rad] bounded: |ψ_ijd(t) - ψ_ijd| <= this
    filter_rate: float = 10.0  # [rad/s] bounded: ω_f of the set-point filter (s + ω_f)³
    max_push_rate: float = 1.0  # [1/s] bounded: slew limit of the push before the filter
    side_deadband: float = math.radians(2.0)  # [rad] bounded: side kept within this of the axis

    def __post_init__(self) -> None:
        if self.law not in AVOIDANCE_LAWS:
            raise ValueError(f'law: must be one of {", ".join(AVOIDANCE_LAWS)}, '
                             f'got {self.law!r}')
        for name in ('s_d', 'k_l', 'k_psi', 's_floor', 'max_range_rate', 'max_separation_shift',
                     'min_separation', 'max_bearing_shift', 'filter_rate', 'max_push_rate'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name}: must be > 0, got {value!r}')
        if self.s_floor >= self.s_d:
            raise ValueError(f's_floor: must be < s_d = {self.s_d:g}, got {self.s_floor:g}')
        if not (0.0 <= self.side_deadband < 0.5 * math.pi):
            raise ValueError(f'side_deadband: must be in [0, π/2), got {self.side_deadband}')

    def push_limit(self, slot: Slot) -> float:
        """p_max of the bounded law for a follower's slot (> 0)."""
        room = (slot.separation - self.min_separation) / self.k_l
        if room <= 0.0:
            raise ValueError(f'min_separation: must be < the slot separation '
                             f'{slot.separation:g}, got {self.min_separation:g}')
        return min(self.max_separation_shift / self.k_l, self.max_bearing_shift / self.k_psi,
                   room)


# ---- the scan

def nearest_return(scan: Scan) -> tuple[float, float] | None:
    """(s [m], β [rad]) of the nearest valid return, None when no beam has one.

    NaN, +inf and finite ranges outside [range_min, range_max] are ignored; -inf ("too close",
    REP 117) reads as range_min. Ties go to the lowest beam index (Scan.returns, found once per
    scan).
    """
    usable, _, k = scan.returns
    if k < 0:
        return None
    return (float(usable[k]), float(wrap_angle(scan.angle_min + k * scan.angle_increment)))


EXTENT_JUMP = 0.5  # [m] neighbouring beams whose ranges differ more see different obstacles


def obstacle_extent(scan: Scan) -> tuple[float, float]:
    """(β_low, β_high) [rad]: the angles bounding the nearest obstacle as the scan sees it.

    From the nearest valid return, beams are added on each side while they are valid and their
    range differs from their neighbour's by at most EXTENT_JUMP (a full-circle scan wraps). β_high
    may exceed π (the extent is unwrapped from β_low). (nan, nan) with no return.
    """
    usable_array, valid_array, k = scan.returns
    if k < 0:
        return (math.nan, math.nan)
    usable, valid = usable_array.tolist(), valid_array.tolist()
    n = len(usable)
    wraps = abs(n * scan.angle_increment - 2.0 * math.pi) < 1e-9
    low = high = k
    for step in (-1, 1):
        i = k
        for _ in range(n - 1):
            j = i + step
            if wraps:
                j %= n
            elif not 0 <= j < n:
                break
            if j == k or not valid[j] or abs(usable[j] - usable[i]) > EXTENT_JUMP:
                break
            i = j
        if step < 0:
            low = i
        else:
            high = i
    span_low = (k - low) % n if wraps else k - low
    span_high = (high - k) % n if wraps else high - k
    beam = scan.angle_min + k * scan.angle_increment
    return (beam - span_low * scan.angle_increment, beam + span_high * scan.angle_increment)


def obstacle_angle(own_yaw: float, beam: float) -> float:
    """θ_s of eq 67: world angle from the obstacle point to the front point."""
    return wrap_angle(own_yaw + beam + math.pi)


def range_rate(s: float, theta_s: float, own: RobotState, d_j: float,
               obstacle_velocity: tuple[float, float] = (0.0, 0.0)) -> float:
    """ṡ of eq 70 (exact, given the obstacle point's velocity)."""
    rel = own.yaw - theta_s
    v_o_radial = obstacle_velocity[0] * math.cos(theta_s) + obstacle_velocity[1] * math.sin(
        theta_s)  # v_o cos(θ_o - θ_s)
    return own.v * math.cos(rel) - d_j * own.w * math.sin(rel) - v_o_radial


# ---- eq 66 / 72 and the set point

def potential(s: float, params: AvoidanceParams) -> float:
    """φ = 1/s - 1/s_d for s < s_d (s floored at s_floor), else 0."""
    if not s < params.s_d:
        return 0.0
    return 1.0 / max(s, params.s_floor) - 1.0 / params.s_d


def paper_set_point(s: float, slot: Slot, params: AvoidanceParams) -> tuple[float, float]:
    """(L_ijd(t), ψ_ijd(t)) of eq 66."""
    push = 0.5 * potential(s, params) ** 2
    return (slot.separation - params.k_l * push,
            slot.bearing + _sign(slot.bearing) * params.k_psi * push)


def paper_set_point_rate(s: float, s_dot: float, slot: Slot,
                         params: AvoidanceParams) -> tuple[float, float]:
    """(L̇_ijd(t), ψ̇_ijd(t)) of eq 72."""
    phi = potential(s, params)
    s_eff = max(s, params.s_floor)
    common = phi / (s_eff * s_eff) * s_dot
    return (params.k_l * common, -_sign(slot.bearing) * params.k_psi * common)


@dataclass(frozen=True)
class SetPoint:
    """The desired slot of one sampling instant and what it was computed from."""

    separation: float  # L_ijd(t) [m]
    bearing: float  # ψ_ijd(t) [rad]
    separation_rate: float = 0.0  # L̇_ijd(t) [m/s]
    bearing_rate: float = 0.0  # ψ̇_ijd(t) [rad/s]
    separation_accel: float = 0.0  # L̈_ijd(t) [m/s²]
    bearing_accel: float = 0.0  # ψ̈_ijd(t) [rad/s²]
    range: float = math.inf  # noqa: A003  s of the nearest return [m] (inf: none)
    beam: float = math.nan  # β: its angle relative to the heading [rad]
    obstacle_angle: float = math.nan  # θ_s of eq 67 [rad]
    range_rate: float = math.nan  # ṡ̂ used (paper), nan when none
    push: float = 0.0  # q
    law_active: bool = False  # paper: eq 75 in use (s < s_d); bounded: q != 0


def _push_derivatives(slot: Slot, params: AvoidanceParams, q: float, q_dot: float,
                      q_ddot: float, **extra) -> SetPoint:
    s_psi = _sign(slot.bearing)
    return SetPoint(slot.separation - params.k_l * q,
                    slot.bearing + s_psi * params.k_psi * q,
                    -params.k_l * q_dot, s_psi * params.k_psi * q_dot,
                    -params.k_l * q_ddot, s_psi * params.k_psi * q_ddot, push=q, **extra)


def paper_push(s: float, s_dot: float, params: AvoidanceParams) -> tuple[float, float, float]:
    """(q, q̇, q̈) of eq 66 with q = ½φ²: q̇ = -φ ṡ/s² (eq 72), q̈ = ṡ²/s⁴ + 2φṡ²/s³ (s̈ := 0)."""
    phi = potential(s, params)
    s_eff = max(s, params.s_floor)
    s2 = s_eff * s_eff
    return (0.5 * phi * phi, -phi * s_dot / s2,
            s_dot * s_dot / (s2 * s2) + 2.0 * phi * s_dot * s_dot / (s2 * s_eff))


# ---- error and velocity laws with a moving set point

def feed_forward(sp: SetPoint, e3: float) -> tuple[float, float]:
    """(ē̇_jo1, ē̇_jo2) of eqs 64-65 (= eqs 73-74 with the paper's set point)."""
    alpha = sp.bearing + e3
    c, s = math.cos(alpha), math.sin(alpha)
    return (sp.separation_rate * c - sp.bearing_rate * sp.separation * s,
            sp.separation_rate * s + sp.bearing_rate * sp.separation * c)


def feed_forward_rate(sp: SetPoint, e3: float, e3_dot: float) -> tuple[float, float]:
    """d/dt of eqs 64-65 along the set point's (L̈, ψ̈) and θ̄̇_j."""
    alpha = sp.bearing + e3
    alpha_dot = sp.bearing_rate + e3_dot
    c, s = math.cos(alpha), math.sin(alpha)
    L, L_dot, L_ddot = sp.separation, sp.separation_rate, sp.separation_accel
    p_dot, p_ddot = sp.bearing_rate, sp.bearing_accel
    return (L_ddot * c - L_dot * s * alpha_dot - p_ddot * L * s - p_dot * L_dot * s
            - p_dot * L * c * alpha_dot,
            L_ddot * s + L_dot * c * alpha_dot + p_ddot * L * c + p_dot * L_dot * c
            - p_dot * L * s * alpha_dot)


def set_point_error_rate(e: tuple[float, float, float], sp: SetPoint, v_i: float, w_i: float,
                         v_j: float, w_j: float, d_j: float) -> tuple[float, float, float]:
    """ė_jo of eq 63 (ψ_ijd(t) inside sin/cos: erratum), plus ė_j3 = ω_i - ω_j."""
    e1, e2, e3 = e
    f1, f2 = feed_forward(sp, e3)
    alpha = sp.bearing + e3
    return (f1 - v_j + v_i * math.cos(e3) + w_j * e2 - w_i * sp.separation * math.sin(alpha),
            f2 - w_j * e1 + v_i * math.sin(e3) - d_j * w_j
            + w_i * sp.separation * math.cos(alpha),
            w_i - w_j)


def paper_velocity_command(e: tuple[float, float, float], sp: SetPoint, v_i: float, w_i: float,
                           gains: FollowerGains, d_j: float) -> tuple[float, float]:
    """v_jco of eq 75 (typos fixed: e_jo1, e_jo2, L_ijd(t), ψ_ijd(t), ē̇_jo2 / d_j)."""
    e1, e2, e3 = e
    f1, f2 = feed_forward(sp, e3)
    alpha = sp.bearing + e3
    return (v_i * math.cos(e3) + gains.k1 * e1 - w_i * sp.separation * math.sin(alpha) + f1,
            (w_i * sp.separation * math.cos(alpha) + gains.k2 * e2 + v_i * math.sin(e3) + f2)
            / d_j)


def paper_velocity_command_rate(e: tuple[float, float, float],
                                e_dot: tuple[float, float, float], sp: SetPoint, v_i: float,
                                w_i: float, v_i_dot: float, w_i_dot: float, gains: FollowerGains,
                                d_j: float) -> tuple[float, float]:
    """v̇_jco: the chain rule through eq 75 (the set point's rates as given in `sp`)."""
    _, _, e3 = e
    e1_dot, e2_dot, e3_dot = e_dot
    alpha = sp.bearing + e3
    alpha_dot = sp.bearing_rate + e3_dot
    c, s = math.cos(alpha), math.sin(alpha)
    L, L_dot = sp.separation, sp.separation_rate
    f1_dot, f2_dot = feed_forward_rate(sp, e3, e3_dot)
    v_dot = (v_i_dot * math.cos(e3) - v_i * math.sin(e3) * e3_dot + gains.k1 * e1_dot
             - w_i_dot * L * s - w_i * L_dot * s - w_i * L * c * alpha_dot + f1_dot)
    w_dot = (w_i_dot * L * c + w_i * L_dot * c - w_i * L * s * alpha_dot + gains.k2 * e2_dot
             + v_i_dot * math.sin(e3) + v_i * math.cos(e3) * e3_dot + f2_dot) / d_j
    return (v_dot, w_dot)


def lyapunov_jo(e: tuple[float, ...]) -> float:
    """V_jo of eq 76."""
    return 0.5 * (e[0] * e[0] + e[1] * e[1])


def paper_loop_gain(s: float, beam: float, e3: float, sp: SetPoint, slot: Slot,
                    params: AvoidanceParams, d_j: float) -> float:
    """∂(ṡ through v_jco)/∂ṡ: how much of a change in ṡ̂ eq 75 sends back into ṡ (eq 70).

    ṡ_own = -v_j cos β - d_j ω_j sin β (θ_j - θ_s = -β - π); eq 75 is linear in ṡ̂ through eqs
    73-74. With zero-order hold and tight velocity tracking the discrete loop diverges once the
    magnitude exceeds 1.
    """
    unit = SetPoint(sp.separation, sp.bearing, *paper_set_point_rate(s, 1.0, slot, params))
    g1, g2 = feed_forward(unit, e3)  # ∂(v_jco, d_j ω_jco)/∂ṡ̂
    return -math.cos(beam) * g1 - math.sin(beam) * g2


def bounded_velocity_command(e: tuple[float, float, float], sp: SetPoint, v_i: float, w_i: float,
                             gains: FollowerGains, d_j: float) -> tuple[float, float]:
    """Eqs 26-28 at the moved slot plus the feed-forward [ē̇_jo1, ē̇_jo2 / d_j]."""
    v_c, w_c = velocity_command(e, Slot(sp.separation, sp.bearing), v_i, w_i, gains, d_j)
    f1, f2 = feed_forward(sp, e[2])
    return (v_c + f1, w_c + f2 / d_j)


def bounded_velocity_command_rate(e: tuple[float, float, float],
                                  e_dot: tuple[float, float, float], sp: SetPoint, v_i: float,
                                  w_i: float, v_i_dot: float, w_i_dot: float,
                                  gains: FollowerGains, d_j: float) -> tuple[float, float]:
    """d/dt of `bounded_velocity_command`.

    Eq 26-28's rate with ė_jo of eq 63, plus the terms of the moving slot (∂/∂L_ijd, ∂/∂ψ_ijd)
    and the feed-forward's rate.
    """
    slot = Slot(sp.separation, sp.bearing)
    v_dot, w_dot = velocity_command_rate(e, e_dot, slot, v_i, w_i, v_i_dot, w_i_dot, gains, d_j)
    _, e2, e3 = e
    alpha = sp.bearing + e3
    # eq 27 term -ω_i L sin(ψ + e3): ∂/∂L = -ω_i sin α, ∂/∂ψ = -ω_i L cos α
    v_dot += (-w_i * math.sin(alpha) * sp.separation_rate
              - w_i * sp.separation * math.cos(alpha) * sp.bearing_rate)
    # eq 28: γ_ω = -|e2| N / D with N ∋ ω_i (d_j + L): ∂γ/∂L = -|e2| ω_i / D
    denominator = 1.0 / gains.k2 + abs(e2) * d_j
    w_dot += -abs(e2) * w_i / denominator * sp.separation_rate
    f1_dot, f2_dot = feed_forward_rate(sp, e3, e_dot[2])
    return (v_dot + f1_dot, w_dot + f2_dot / d_j)


# ---- the stateful part: one follower's avoidance

def _filter_matrix(rate: float, dt: float) -> np.ndarray:
    """exp(A dt) of the companion matrix of (s + ω)³ (state q - u, q̇, q̈)."""
    w = rate
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-w ** 3, -3.0 * w * w, -3.0 * w]])
    n = a + w * np.eye(3)  # nilpotent: (A + ωI)³ = 0
    return math.exp(-w * dt) * (np.eye(3) + dt * n + 0.5 * dt * dt * (n @ n))


class Avoidance:
    """One follower's avoidance: its parameters and the state a law keeps between instants.

    State: paper - the previous return (t, s) for eq 71; bounded - the filter state (q, q̇, q̈)
    and the latched side σ. Deterministic; `fresh()` gives a copy at rest (a new run).
    """

    def __init__(self, params: AvoidanceParams = AvoidanceParams()) -> None:
        if not isinstance(params, AvoidanceParams):
            raise ValueError(f'avoidance: must be AvoidanceParams, got {type(params).__name__}')
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._previous: tuple[float, float] | None = None  # (t, s) of the last return
        self._t: float | None = None
        self._last: SetPoint | None = None  # the set point of instant _t
        self._filter = [0.0, 0.0, 0.0]  # q, q̇, q̈
        self._idle = True  # the filter state is exactly zero
        self._u = 0.0  # the slew-limited push, the filter's input
        self._side = 0.0  # σ, 0 until the first encounter
        self._matrices: dict[float, np.ndarray] = {}

    def fresh(self) -> 'Avoidance':
        return Avoidance(self.params)

    def __repr__(self) -> str:
        return f'Avoidance({self.params!r})'

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Avoidance) and other.params == self.params

    __hash__ = None  # mutable

    def step(self, t: float, scan: Scan | None, own: RobotState, leader: RobotState,
             slot: Slot) -> SetPoint:
        """The set point of instant t [s] from this instant's scan (None: nothing seen).

        Instants must not go back; the same instant again (a re-sent lockstep step) returns
        the set point already computed for it, without advancing the state.
        """
        if self._t is not None and t == self._t and self._last is not None:
            return self._last
        if self._t is not None and not t > self._t:
            raise ValueError(f't: must not go back, got {t} after {self._t}')
        dt = None if self._t is None else t - self._t
        self._t = t
        found = nearest_return(scan) if scan is not None else None
        if self.params.law == 'paper':
            self._last = self._paper(t, found, own, slot)
        else:
            self._last = self._bounded(dt, scan, found, own, leader, slot)
        return self._last

    def _paper(self, t: float, found: tuple[float, float] | None, own: RobotState,
               slot: Slot) -> SetPoint:
        p = self.params
        if found is None:
            self._previous = None
            return SetPoint(slot.separation, slot.bearing)
        s, beam = found
        s_dot = 0.0
        if self._previous is not None:
            t_prev, s_prev = self._previous
            s_dot = (s - s_prev) / (t - t_prev)  # eq 71, divided by Δt (erratum)
            s_dot = min(max(s_dot, -p.max_range_rate), p.max_range_rate)
        self._previous = (t, s)
        extra = {'range': s, 'beam': beam, 'obstacle_angle': obstacle_angle(own.yaw, beam),
                 'range_rate': s_dot}
        if not s < p.s_d:
            return SetPoint(slot.separation, slot.bearing, **extra)
        q, q_dot, q_ddot = paper_push(s, s_dot, p)
        return _push_derivatives(slot, p, q, q_dot, q_ddot, law_active=True, **extra)

    def _side_of(self, scan: Scan, own: RobotState, leader: RobotState, slot: Slot) -> float:
        """σ: +1 when q > 0 moves the set point away from the obstacle's side, else -1.

        The obstacle's side is that of the middle of its angular extent (`obstacle_extent`)
        relative to the leader's axis through the front point: for a round obstacle the side of
        the nearest return, for a flat face met head-on the side where more of the face is (so
        the follower passes round the shorter way).
        """
        p = self.params
        e3 = wrap_angle(leader.yaw - own.yaw)
        low, high = obstacle_extent(scan)
        lateral = math.sin(0.5 * (low + high) - e3)  # left (+) / right (-) of the leader's axis
        s_psi = _sign(slot.bearing)
        # leader-frame lateral move of the target point per unit q (∂q_jr/∂q · left)
        moves = s_psi * p.k_psi * slot.separation * math.cos(slot.bearing) - p.k_l * math.sin(
            slot.bearing)
        inward = 1.0  # the paper's direction
        if abs(lateral) > math.sin(p.side_deadband):
            return -_sign(lateral) * (_sign(moves) or 1.0)
        return self._side if self._side != 0.0 else inward

    def _bounded(self, dt: float | None, scan: Scan | None, found: tuple[float, float] | None,
                 own: RobotState, leader: RobotState, slot: Slot) -> SetPoint:
        p = self.params
        target = 0.0  # the raw push of this instant
        extra = {}
        if found is not None:
            s, beam = found
            extra = {'range': s, 'beam': beam, 'obstacle_angle': obstacle_angle(own.yaw, beam)}
            if s < p.s_d:
                self._side = self._side_of(scan, own, leader, slot)
                p_max = p.push_limit(slot)
                target = self._side * p_max * math.tanh(0.5 * potential(s, p) ** 2 / p_max)
        if target == 0.0 and self._u == 0.0 and self._idle:
            self._side = 0.0
            return SetPoint(slot.separation, slot.bearing, **extra)
        if dt is not None:
            # the push slews at <= max_push_rate: a return that flickers, jumps between
            # obstacles or changes side moves the filter input continuously
            step = p.max_push_rate * dt
            self._u = self._u + min(max(target - self._u, -step), step)
            key = round(dt, 12)  # stamps k dt in seconds differ in their last bits
            matrix = self._matrices.get(key)
            if matrix is None:
                if len(self._matrices) > 16:
                    self._matrices.clear()
                matrix = self._matrices.setdefault(key, _filter_matrix(p.filter_rate, key))
            # x(t + dt) = exp(A dt) (x - held) + held, held = (u, 0, 0): x - 0 is x, x + 0 is
            # x but for -0
            q, q_dot, q_ddot = self._filter
            q, q_dot, q_ddot = (matrix @ np.array([q - self._u, q_dot, q_ddot])).tolist()
            self._filter = [q + self._u, q_dot + 0.0, q_ddot + 0.0]
            self._idle = not any(self._filter)
        if target == 0.0 and self._u == 0.0 and all(abs(x) < _SNAP for x in self._filter):
            self._filter = [0.0, 0.0, 0.0]
            self._idle = True
            self._side = 0.0
            return SetPoint(slot.separation, slot.bearing, **extra)
        return _push_derivatives(slot, p, *self._filter, law_active=True, **extra)

    def control(self, sp: SetPoint, separation: float, bearing: float, own: RobotState,
                leader: RobotState, leader_accel: tuple[float, float], gains: FollowerGains,
                d_j: float) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                     tuple[float, float, float, float]]:
        """(e_jo, ė_jo, (v_c, ω_c, v̇_c, ω̇_c)) of this law at a shifted set point."""
        return set_point_control(self.params.law, sp, separation, bearing, own, leader,
                                 leader_accel, gains, d_j)


def set_point_control(law: str, sp: SetPoint, separation: float, bearing: float,
                      own: RobotState, leader: RobotState, leader_accel: tuple[float, float],
                      gains: FollowerGains, d_j: float
                      ) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                 tuple[float, float, float, float]]:
    """(e_jo, ė_jo, (v_c, ω_c, v̇_c, ω̇_c)) of a law (AVOIDANCE_LAWS) at a moving set point."""
    e = formation_error(separation, bearing, sp, wrap_angle(leader.yaw - own.yaw))  # eq 62
    e_dot = set_point_error_rate(e, sp, leader.v, leader.w, own.v, own.w, d_j)
    return e, e_dot, avoidance_velocity(law, e, e_dot, sp, leader.v, leader.w, *leader_accel,
                                        gains, d_j)


def avoidance_velocity(law: str, e: tuple[float, float, float],
                       e_dot: tuple[float, float, float], sp: SetPoint, v_i: float, w_i: float,
                       v_i_dot: float, w_i_dot: float, gains: FollowerGains,
                       d_j: float) -> tuple[float, float, float, float]:
    """(v_c, ω_c, v̇_c, ω̇_c) of a law at a shifted set point."""
    if law == 'paper':
        return (*paper_velocity_command(e, sp, v_i, w_i, gains, d_j),
                *paper_velocity_command_rate(e, e_dot, sp, v_i, w_i, v_i_dot, w_i_dot, gains,
                                             d_j))
    return (*bounded_velocity_command(e, sp, v_i, w_i, gains, d_j),
            *bounded_velocity_command_rate(e, e_dot, sp, v_i, w_i, v_i_dot, w_i_dot, gains, d_j))
