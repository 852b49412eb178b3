"""Neural-network adaptive torque law of Paper 2 §II-C/D, and the thesis' "case 1" baseline.

When mass, inertia and friction are unknown, each robot learns f(x) = M̄ v̇_c + V̄m v_c + F̄(v)
(P2 eq 26) online with a two-layer network and applies

    τ̄ = Ŵᵀ σ(Vᵀ x̄) + K4 e_c,  e_c = v_c - v,  τ = B̄⁻¹ τ̄    (P2 eq 31 follower, eq 48 leader)
    Ŵ̇ = F σ e_cᵀ - κ F ‖e_c‖ Ŵ,  F = f I                    (P2 eq 36 follower, eq 49 leader)

Only B̄ (wheel radius r, half track R) and the actuator limit are used: NNTorque never reads the
model's mass, inertia or friction, nor Demand.v_c_dot / w_c_dot (the follower computes those with
its leader's dynamics); v̇_c enters only through the features, with the leader's acceleration 0.

Design choices (deterministic, tested in test/test_core_nn.py):

- Input x̄: the controllers' Demand.features in the layout FOLLOWER_LAYOUT (P2 eq 32, 17 values)
  or LEADER_LAYOUT (P2 eq 48, 6 values), told apart by their length. Each value is divided by a
  fixed scale of its kind (NNParams.*_scale) so that typical values are O(1); the leader's heading
  θ_i (an angle in (-π, π] that jumps by 2π) enters as cos θ_i, sin θ_i, so the network sees a
  continuous function of the heading (it makes the law depend on the world frame's orientation,
  as P2 eq 32 does). Angle errors e3 are in rad and not scaled. With `bias` a constant 1 is
  appended, so V carries one bias row.
- First layer V (n_in × L): fixed, drawn once from numpy.random.default_rng(seed), uniformly in
  [-s, s] or normal N(0, s²) with s = first_layer_scale; sigmoid activations σ(z) = 1/(1 + e^-z).
- Output weights Ŵ (L × 2) start at zero: the first torques are the pure K4 e_c feedback and the
  network learns from there (P2 gives no initial weights; zero is the only choice that needs no
  prior knowledge of the dynamics).
- Integration over a control period dt: with σ and e_c held over [t_k, t_k + dt) (they are sampled
  at t_k, as the torque is held), eq 36 is the linear ODE Ŵ̇ = -κ f ‖e_c‖ (Ŵ - W*) with the fixed
  point W* = σ e_cᵀ / (κ ‖e_c‖). Its exact solution (exponential Euler) is

      Ŵ_k+1 = a Ŵ_k + f dt φ(x) σ e_cᵀ,   x = κ f ‖e_c‖ dt,   a = e^-x,   φ(x) = (1 - e^-x) / x,

  with φ from expm1 and φ → 1 - x/2 as ‖e_c‖ → 0 (then the step is forward Euler's, f dt σ e_cᵀ).
  Forward Euler, Ŵ_k+1 = (1 - x) Ŵ_k + f dt σ e_cᵀ, is unstable once x > 2 (docs/theory.md); the
  exponential step is a convex combination of Ŵ_k and W*, so for any dt and error
  ‖Ŵ_k‖ <= max(‖Ŵ_0‖, max ‖σ‖ / κ) < sqrt(L) / κ (σ in (0, 1)): the monitored bound.
- Order within an instant: the torque uses Ŵ_k (the weights learned up to t_k), then Ŵ is advanced
  to t_k+1 with σ and e_c of t_k. τ(t_k) is thus eq 31 evaluated exactly at t_k.
- A non-finite feature, velocity or command leaves the weights unchanged and commands zero torque.

Case 1 (P2 §IV): τ = B̄⁻¹ (M̄ v̇_c + V̄m v_c) with V̄m ≡ 0: the inertia is known, there is no
velocity feedback and no friction compensation.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from formation_ros.core.law import Demand
from formation_ros.core.model import RobotModel, TorqueCommand, ZERO_TORQUE

FIRST_LAYER_DISTRIBUTIONS = ('uniform', 'normal')

# Feature kinds: each is divided by the NNParams scale of its kind; 'heading' becomes cos, sin;
# 'angle' (rad) is passed as is.
SPEED, RATE, HEADING, ANGLE, TORQUE, DISTANCE, ACCEL = (
    'speed', 'rate', 'heading', 'angle', 'torque', 'distance', 'accel')


@dataclass(frozen=True)
class FeatureLayout:
    """Names and kinds of the raw features a controller fills into Demand.features."""

    name: str
    features: tuple[str, ...]
    kinds: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.features) != len(self.kinds):
            raise ValueError(f'layout {self.name}: {len(self.features)} features but '
                             f'{len(self.kinds)} kinds')

    @property
    def size(self) -> int:
        """Raw feature count."""
        return len(self.features)

    @property
    def inputs(self) -> int:
        """Network inputs after preprocessing, without the bias (a heading becomes two)."""
        return self.size + self.kinds.count(HEADING)


# FollowerController.nn_input, P2 eq 32: [v_ir, θ_i, τ_i, e_j, ė_j, v_j, v_jc, v̇_jc | v̇_i = 0]
FOLLOWER_LAYOUT = FeatureLayout(
    'follower',
    ('abs_v_i', 'abs_w_i', 'theta_i', 'tau_i_left', 'tau_i_right', 'e1', 'e2', 'e3',
     'e1_dot', 'e2_dot', 'e3_dot', 'v_j', 'w_j', 'v_jc', 'w_jc', 'v_jc_dot0', 'w_jc_dot0'),
    (SPEED, RATE, HEADING, TORQUE, TORQUE, DISTANCE, DISTANCE, ANGLE,
     SPEED, SPEED, RATE, SPEED, RATE, SPEED, RATE, ACCEL, ACCEL))
# LeaderController, P2 eq 48: x̄_i = [v_i, v_ic, v̇_ic]
LEADER_LAYOUT = FeatureLayout(
    'leader', ('v_i', 'w_i', 'v_ic', 'w_ic', 'v_ic_dot', 'w_ic_dot'),
    (SPEED, RATE, SPEED, RATE, ACCEL, ACCEL))
LAYOUTS = {layout.size: layout for layout in (FOLLOWER_LAYOUT, LEADER_LAYOUT)}


def _positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and value > 0.0):
        raise ValueError(f'nn.{name}: must be a finite number > 0, got {value!r}')


@dataclass(frozen=True)
class NNParams:
    """The network and its tuning law (P2 §II-C, §IV: F = 40 I, κ = 0.1)."""

    # L = 10: the network learns two smooth, slowly varying functions (friction and the inertial
    # term M̄ v̇_c). Eq 36 acts like an integral of e_c with gain f ‖σ‖² ~ f L / 4 (σ ≈ 1/2), in
    # a loop closed by K4 = 40 on a 5 kg robot: it is well damped for small L and oscillates for
    # large L. On wedge_nn, L = 5, 10 and 20 all hold the wedge (worst error in the turn 2.4, 2.5,
    # 3.8 cm), L = 40 loses it. The cost hardly depends on L (numpy call overhead dominates).
    hidden: int = 10  # L, hidden neurons
    seed: int = 0  # of the first layer V (robots with the same seed and layout share V)
    gain: float = 40.0  # f, F = f I
    kappa: float = 0.1  # κ of the e-modification term
    first_layer: str = 'uniform'  # V entries: 'uniform' in [-s, s] or 'normal' N(0, s²)
    first_layer_scale: float = 1.0  # s
    bias: bool = True  # append a constant 1 input (a bias row in V)
    # fixed input scales, each raw feature divided by that of its kind: magnitudes of P2 §IV's
    # 5 m/s wedge in formation. wedge_nn is insensitive to them (all scales 1: same errors).
    speed_scale: float = 5.0  # [m/s] v, v_c, ė1, ė2
    rate_scale: float = 1.0  # [rad/s] ω, ω_c, ė3
    torque_scale: float = 30.0  # [N·m] the leader's wheel torques
    distance_scale: float = 0.5  # [m] e1, e2
    accel_scale: float = 10.0  # [m/s², rad/s²] v̇_c, ω̇_c
    weight_bound: float | None = None  # ‖Ŵ‖_F to monitor; None: sqrt(L) / κ, never exceeded

    def __post_init__(self) -> None:
        if isinstance(self.hidden, bool) or not isinstance(self.hidden, int) or not (
                1 <= self.hidden <= 10_000):
            raise ValueError(f'nn.hidden: must be an integer in [1, 10000], got {self.hidden!r}')
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f'nn.seed: must be an integer >= 0, got {self.seed!r}')
        for name in ('gain', 'kappa', 'first_layer_scale', 'speed_scale', 'rate_scale',
                     'torque_scale', 'distance_scale', 'accel_scale'):
            _positive(name, getattr(self, name))
        if self.first_layer not in FIRST_LAYER_DISTRIBUTIONS:
            raise ValueError(f'nn.first_layer: must be one of '
                             f'{", ".join(FIRST_LAYER_DISTRIBUTIONS)}, got {self.first_layer!r}')
        if not isinstance(self.bias, bool):
            raise ValueError(f'nn.bias: must be true or false, got {self.bias!r}')
        if self.weight_bound is not None:
            _positive('weight_bound', self.weight_bound)

    @property
    def bound(self) -> float:
        """The ‖Ŵ‖_F bound monitored: weight_bound, or sqrt(L) / κ that Ŵ_0 = 0 never reaches."""
        return self.weight_bound if self.weight_bound is not None else (
            math.sqrt(self.hidden) / self.kappa)

    def scales(self, layout: FeatureLayout) -> np.ndarray:
        """The divisor of each network input (without the bias)."""
        by_kind = {SPEED: self.speed_scale, RATE: self.rate_scale, TORQUE: self.torque_scale,
                   DISTANCE: self.distance_scale, ACCEL: self.accel_scale, ANGLE: 1.0}
        scales: list[float] = []
        for kind in layout.kinds:
            scales.extend((1.0, 1.0) if kind == HEADING else (by_kind[kind],))
        return np.array(scales)


def first_layer(params: NNParams, inputs: int) -> np.ndarray:
    """V (inputs × L), a pure function of the seed (the bias row, if any, is the last)."""
    rng = np.random.default_rng(params.seed)
    shape = (inputs + (1 if params.bias else 0), params.hidden)
    s = params.first_layer_scale
    if params.first_layer == 'normal':
        return rng.normal(0.0, s, shape)
    return rng.uniform(-s, s, shape)


def sigmoid(z: np.ndarray) -> np.ndarray:
    """1 / (1 + e^-z), without overflow warnings for large |z|."""
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def tuning_step(weights: np.ndarray, sigma: np.ndarray, e_c: np.ndarray, gain: float,
                kappa: float, dt: float) -> np.ndarray:
    """P2 eq 36 / 49 over dt with σ and e_c held: exact (exponential Euler) for F = gain·I.

    Ŵ(t + dt) = e^-x Ŵ + gain dt φ(x) σ e_cᵀ with x = κ gain ‖e_c‖ dt, φ(x) = (1 - e^-x) / x.
    """
    x = kappa * gain * math.sqrt(float(e_c @ e_c)) * dt
    if x > 1e-8:
        decay = math.exp(-x)
        phi = -math.expm1(-x) / x
    else:  # ‖e_c‖ -> 0: φ = 1 - x/2 + O(x²), and e^-x = 1 - x to the same order
        decay = 1.0 - x
        phi = 1.0 - 0.5 * x
    return decay * weights + (gain * dt * phi) * np.outer(sigma, e_c)


class NNTorque:
    """P2 eq 31 (follower) / eq 48 (leader) with the tuning law eq 36 / 49; keeps Ŵ as state."""

    needs_features = True

    def __init__(self, model: RobotModel, k4: float, dt: float,
                 params: NNParams = NNParams()) -> None:
        if not (math.isfinite(k4) and k4 > 0.0):
            raise ValueError(f'k4: must be > 0, got {k4}')
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt: must be > 0, got {dt}')
        self.model = model  # only B̄ (wheel_radius, half_track) and max_wheel_torque are used
        self.k4 = k4  # [N·s/m], [N·m·s/rad] K4 = k4 I
        self.dt = dt  # [s] control period: the tuning law is integrated over it
        self.params = params
        self.layout: FeatureLayout | None = None  # fixed by the first features seen
        self._heading: int | None = None
        self._inverse_scales: np.ndarray | None = None
        self._v: np.ndarray | None = None
        self._weights = np.zeros((params.hidden, 2))  # Ŵ_0 = 0
        self.peak_weight_norm = 0.0  # max ‖Ŵ‖_F so far
        self.updates = 0  # tuning steps taken
        self.rejected = 0  # instants with a non-finite input (zero torque, Ŵ unchanged)

    @property
    def weights(self) -> np.ndarray:
        """A copy of Ŵ (L × 2; columns: v and ω channels)."""
        return self._weights.copy()

    @property
    def weight_norm(self) -> float:
        """‖Ŵ‖_F."""
        return math.sqrt(float(np.vdot(self._weights, self._weights)))

    @property
    def weight_bound(self) -> float:
        """The monitored bound on ‖Ŵ‖_F (NNParams.bound)."""
        return self.params.bound

    @property
    def bound_exceeded(self) -> bool:
        """Whether ‖Ŵ‖_F ever exceeded the monitored bound."""
        return self.peak_weight_norm > self.weight_bound

    def _prepare(self, size: int) -> None:
        layout = LAYOUTS.get(size)
        if layout is None:
            known = ', '.join(f'{item.name} {item.size}' for item in LAYOUTS.values())
            raise ValueError(f'features: {size} values match no NN input layout ({known})')
        self.layout = layout
        self._heading = layout.kinds.index(HEADING) if HEADING in layout.kinds else None
        self._inverse_scales = 1.0 / self.params.scales(layout)
        self._v = first_layer(self.params, layout.inputs)

    def _scaled(self, raw: np.ndarray) -> np.ndarray:
        """The scaled inputs (θ_i as cos, sin), without the bias."""
        if self.layout is None or raw.size != self.layout.size:
            self._prepare(raw.size)
        h = self._heading
        if h is not None:
            theta = raw[h]
            raw = np.concatenate((raw[:h], (math.cos(theta), math.sin(theta)), raw[h + 1:]))
        return raw * self._inverse_scales

    def inputs(self, features: tuple[float, ...]) -> np.ndarray:
        """The preprocessed network input: scaled features (θ_i as cos, sin), then the bias."""
        x = self._scaled(np.asarray(features, dtype=float))
        return np.append(x, 1.0) if self.params.bias else x

    def hidden(self, features: tuple[float, ...]) -> np.ndarray:
        """σ(Vᵀ x̄) for raw features."""
        return self._hidden(self._scaled(np.asarray(features, dtype=float)))

    def _hidden(self, x: np.ndarray) -> np.ndarray:
        if self.params.bias:  # Vᵀ [x; 1] = V[:-1]ᵀ x + V[-1]
            return sigmoid(x @ self._v[:-1] + self._v[-1])
        return sigmoid(x @ self._v)

    def command(self, demand: Demand) -> TorqueCommand:
        e_c = np.array((demand.v_c - demand.v, demand.w_c - demand.w))  # P2 eq 24
        raw = np.asarray(demand.features, dtype=float)
        if not (np.isfinite(e_c).all() and np.isfinite(raw).all()):
            self.rejected += 1
            return ZERO_TORQUE
        sigma = self._hidden(self._scaled(raw))
        f_hat = sigma @ self._weights  # f̂ = Ŵᵀ σ
        force = float(f_hat[0]) + self.k4 * float(e_c[0])  # eq 31 / 48: τ̄ = f̂ + K4 e_c
        torque = float(f_hat[1]) + self.k4 * float(e_c[1])
        weights = tuning_step(self._weights, sigma, e_c, self.params.gain, self.params.kappa,
                              self.dt)  # eq 36 / 49 over [t_k, t_k + dt), after τ(t_k)
        if not (math.isfinite(force) and math.isfinite(torque) and np.isfinite(weights).all()):
            self.rejected += 1
            return ZERO_TORQUE
        self._weights = weights
        self.updates += 1
        self.peak_weight_norm = max(self.peak_weight_norm, self.weight_norm)
        left, right = self.model.limit_torques(*self.model.wheel_torques(force, torque))
        return TorqueCommand(left, right)


@dataclass
class Case1:
    """The thesis' case 1 (P2 §IV): τ = B̄⁻¹ (M̄ v̇_c + V̄m v_c), V̄m ≡ 0, limited."""

    model: RobotModel  # M̄ and B̄ are known; friction is not compensated
    rejected: int = field(default=0, init=False, compare=False)  # instants with v̇_c not finite
    needs_features = False

    def command(self, demand: Demand) -> TorqueCommand:
        if not (math.isfinite(demand.v_c_dot) and math.isfinite(demand.w_c_dot)):
            self.rejected += 1
            return ZERO_TORQUE
        left, right = self.model.limit_torques(*self.model.wheel_torques(
            self.model.mass * demand.v_c_dot, self.model.axle_inertia * demand.w_c_dot))
        return TorqueCommand(left, right)
