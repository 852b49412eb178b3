"""Formation metrics: separation and bearing errors (eqs 21-24) and leader tracking error (eq 49).

The follower errors come from the function the controllers use (formation.separation_bearing),
applied to the states the robots reported; the leader's from the cart pose it reported.
"""

from dataclasses import dataclass, field
import math

from formation_ros.core.formation import separation_bearing, Slot
from formation_ros.core.geometry import RobotState, wrap_angle


def slot_errors(leader: RobotState, follower: RobotState, slot: Slot,
                front_offset: float) -> tuple[float, float]:
    """(L_ij - L_ijd [m], ψ_ij - ψ_ijd [rad]) of a follower."""
    separation, bearing = separation_bearing(leader, follower.front_point(front_offset))
    return (separation - slot.separation, wrap_angle(bearing - slot.bearing))


def leader_tracking_error(cart: tuple[float, float], leader: RobotState,
                          front_offset: float) -> float:
    """|(e_i1, e_i2)| of eq 49 [m]: the leader's front point to its reference cart."""
    front = leader.front_point(front_offset)
    return math.hypot(cart[0] - front[0], cart[1] - front[1])


@dataclass
class ErrorStats:
    """Final, RMS and max |error| of a series over the samples after the transient."""

    count: int = 0
    sum_sq: float = 0.0
    peak: float = 0.0
    final: float = math.nan

    def add(self, value: float) -> None:
        self.count += 1
        self.sum_sq += value * value
        self.peak = max(self.peak, abs(value))
        self.final = value

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_sq / self.count) if self.count else math.nan


@dataclass
class FollowerMetrics:
    """Separation [m] and bearing [rad] error statistics of one follower."""

    separation: ErrorStats = field(default_factory=ErrorStats)
    bearing: ErrorStats = field(default_factory=ErrorStats)


@dataclass
class FormationMetrics:
    """Accumulates the end-of-run table from the states reported at each sampling instant."""

    transient: float  # [s] samples before this time are ignored

    followers: dict[str, FollowerMetrics] = field(default_factory=dict)
    leaders: dict[str, ErrorStats] = field(default_factory=dict)

    def add_follower(self, name: str, t: float, errors: tuple[float, float]) -> None:
        stats = self.followers.setdefault(name, FollowerMetrics())
        if t >= self.transient:
            stats.separation.add(errors[0])
            stats.bearing.add(errors[1])

    def add_leader(self, name: str, t: float, error: float) -> None:
        stats = self.leaders.setdefault(name, ErrorStats())
        if t >= self.transient:
            stats.add(error)

    def table(self) -> str:
        """The end-of-run table as text."""
        lines = [f'after the transient (t >= {self.transient:g} s):',
                 f'{"robot":<12}{"sep final":>11}{"sep rms":>10}{"sep max":>10}'
                 f'{"bear final":>12}{"bear rms":>10}{"bear max":>10}',
                 f'{"":<12}{"[m]":>11}{"[m]":>10}{"[m]":>10}{"[deg]":>12}{"[deg]":>10}'
                 f'{"[deg]":>10}']
        for name, stats in self.followers.items():
            sep, bear = stats.separation, stats.bearing
            lines.append(f'{name:<12}{sep.final:>11.4f}{sep.rms:>10.4f}{sep.peak:>10.4f}'
                         f'{math.degrees(bear.final):>12.3f}{math.degrees(bear.rms):>10.3f}'
                         f'{math.degrees(bear.peak):>10.3f}')
        for name, stats in self.leaders.items():
            lines.append(f'{name:<12}leader tracking error [m]: final {stats.final:.4f}  '
                         f'rms {stats.rms:.4f}  max {stats.peak:.4f}')
        return '\n'.join(lines)

    def as_dict(self) -> dict:
        """JSON-ready figures (SI units, angles in degrees as labelled)."""
        def stats(s: ErrorStats, scale: float = 1.0) -> dict:
            return {'final': s.final * scale, 'rms': s.rms * scale, 'max': s.peak * scale,
                    'samples': s.count}
        return {'transient_s': self.transient,
                'followers': {name: {'separation_m': stats(m.separation),
                                     'bearing_deg': stats(m.bearing, math.degrees(1.0))}
                              for name, m in self.followers.items()},
                'leaders': {name: {'tracking_m': stats(s)} for name, s in self.leaders.items()}}
