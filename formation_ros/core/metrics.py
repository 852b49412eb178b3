"""Formation metrics: separation and bearing errors (eqs 21-24) and leader tracking error (eq 49).

The follower errors come from the function the controllers use (formation.separation_bearing),
applied to the states the robots reported; the leader's from the cart pose it reported.

The verdict of a run: a follower is *in its slot* from the first instant both its errors are
within the settle band (0.05 m / 2°, or the tolerance where that is tighter); from then on
neither may exceed the tolerance (default 0.5 m / 30°). A follower never in its slot is judged
after the transient. Two robots' bodies touching (core.contact) fails it too.
"""

from dataclasses import dataclass, field
import math

from formation_ros.core.contact import RobotClearance
from formation_ros.core.formation import separation_bearing, Slot
from formation_ros.core.geometry import RobotState, wrap_angle

DEFAULT_SEPARATION_TOLERANCE = 0.5  # [m]
DEFAULT_BEARING_TOLERANCE = math.radians(30.0)  # [rad]
SETTLE_SEPARATION = 0.05  # [m] the band a follower is in its slot within
SETTLE_BEARING = math.radians(2.0)  # [rad]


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


@dataclass(frozen=True)
class Tolerance:
    """How far off its slot a follower may be once it has reached it."""

    separation: float = DEFAULT_SEPARATION_TOLERANCE  # [m] on |L_ij - L_ijd|
    bearing: float = DEFAULT_BEARING_TOLERANCE  # [rad] on |ψ_ij - ψ_ijd|

    def __post_init__(self) -> None:
        for name, value in (('separation', self.separation), ('bearing', self.bearing)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name}: must be a finite number > 0, got {value}')

    def within(self, errors: tuple[float, float]) -> bool:
        """Whether both |errors| (separation [m], bearing [rad]) are within the tolerance."""
        return abs(errors[0]) <= self.separation and abs(errors[1]) <= self.bearing

    def in_slot(self, errors: tuple[float, float]) -> bool:
        """Whether both |errors| are within the settle band, or the tolerance where tighter."""
        return (abs(errors[0]) <= min(SETTLE_SEPARATION, self.separation)
                and abs(errors[1]) <= min(SETTLE_BEARING, self.bearing))

    def __str__(self) -> str:
        return f'{self.separation:g} m / {math.degrees(self.bearing):g}°'


@dataclass
class ErrorStats:
    """Final, RMS and max |error| of a series over the samples after the transient."""

    count: int = 0
    sum_sq: float = 0.0
    peak: float = 0.0
    final: float = math.nan
    peak_t: float = math.nan  # [s] when |error| was largest (the first such sample)

    def add(self, value: float, t: float = math.nan) -> None:
        self.count += 1
        self.sum_sq += value * value
        if self.count == 1 or abs(value) > self.peak:
            self.peak_t = t
        self.peak = max(self.peak, abs(value))
        self.final = value

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_sq / self.count) if self.count else math.nan


@dataclass
class FollowerMetrics:
    """Separation [m] and bearing [rad] error statistics of one follower.

    `separation` and `bearing` cover the samples after the transient; `held_separation` and
    `held_bearing` those from `in_slot`, its first sample within the settle band.
    """

    separation: ErrorStats = field(default_factory=ErrorStats)
    bearing: ErrorStats = field(default_factory=ErrorStats)
    in_slot: float | None = None  # [s]
    held_separation: ErrorStats = field(default_factory=ErrorStats)
    held_bearing: ErrorStats = field(default_factory=ErrorStats)

    def judged(self) -> tuple[ErrorStats, ErrorStats]:
        """What the verdict judges: the held statistics; never in its slot, the transient's."""
        if self.in_slot is None:
            return self.separation, self.bearing
        return self.held_separation, self.held_bearing


@dataclass(frozen=True)
class Violation:
    """A follower's error over the tolerance: its largest while judged."""

    robot: str
    error: str  # separation | bearing
    value: float  # [m] or [rad]
    t: float  # [s]

    def __str__(self) -> str:
        value = (f'{self.value:.3f} m' if self.error == 'separation'
                 else f'{math.degrees(self.value):.2f}°')
        return f'{self.robot} {self.error} error {value} at t = {self.t:.2f} s'


@dataclass
class FormationMetrics:
    """Accumulates the end-of-run table from the states reported at each sampling instant."""

    transient: float  # [s] samples before this time are ignored

    followers: dict[str, FollowerMetrics] = field(default_factory=dict)
    leaders: dict[str, ErrorStats] = field(default_factory=dict)
    tolerance: Tolerance = Tolerance()
    clearance: RobotClearance = field(default_factory=RobotClearance)  # its bodies: who counts

    def add_follower(self, name: str, t: float, errors: tuple[float, float]) -> None:
        stats = self.followers.setdefault(name, FollowerMetrics())
        if t >= self.transient:
            stats.separation.add(errors[0], t)
            stats.bearing.add(errors[1], t)
        if stats.in_slot is None and self.tolerance.in_slot(errors):
            stats.in_slot = t
        if stats.in_slot is not None:
            stats.held_separation.add(errors[0], t)
            stats.held_bearing.add(errors[1], t)

    def violations(self) -> list[Violation]:
        """Each follower error that exceeded the tolerance while judged, in team order."""
        found = []
        for name, stats in self.followers.items():
            separation, bearing = stats.judged()
            for error, held, limit in (('separation', separation, self.tolerance.separation),
                                       ('bearing', bearing, self.tolerance.bearing)):
                if held.count and held.peak > limit:
                    found.append(Violation(name, error, held.peak, held.peak_t))
        return found

    @property
    def within_tolerance(self) -> bool:
        """No follower out of tolerance and no two bodies touched."""
        return not self.violations() and not self.clearance.contact

    def verdict(self) -> str:
        """One line: within tolerance, or what was out of it and when."""
        faults = [str(violation) for violation in self.violations()]
        first, nearest = self.clearance.first_contact, self.clearance.minimum
        if first is not None:
            faults.append(f'bodies of {first.pair[0]} and {first.pair[1]} touch at '
                          f't = {first.t:.2f} s (min clearance {nearest.distance:.3f} m, '
                          f'{"-".join(nearest.pair)} at t = {nearest.t:.2f} s)')
        if not faults:
            return f'verdict: within tolerance ({self.tolerance}), no robots touched'
        return f'verdict: OUT OF TOLERANCE ({self.tolerance}): ' + '; '.join(faults)

    def held_table(self) -> list[str]:
        """Per follower: when it reached its slot and its largest errors from then on."""
        band = Tolerance(min(SETTLE_SEPARATION, self.tolerance.separation),
                         min(SETTLE_BEARING, self.tolerance.bearing))
        lines = [f'in slot: first t within {band}; max from then on (never in it: from '
                 'the transient on):',
                 f'{"robot":<12}{"in slot":>9}{"sep max":>10}{"at":>8}{"bear max":>10}{"at":>8}',
                 f'{"":<12}{"[s]":>9}{"[m]":>10}{"[s]":>8}{"[deg]":>10}{"[s]":>8}']
        for name, stats in self.followers.items():
            sep, bear = stats.judged()
            reached = 'never' if stats.in_slot is None else f'{stats.in_slot:.2f}'
            lines.append(f'{name:<12}{reached:>9}{sep.peak:>10.4f}{sep.peak_t:>8.2f}'
                         f'{math.degrees(bear.peak):>10.3f}{bear.peak_t:>8.2f}')
        return lines

    def add_leader(self, name: str, t: float, error: float) -> None:
        stats = self.leaders.setdefault(name, ErrorStats())
        if t >= self.transient:
            stats.add(error, t)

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
        if self.followers:
            lines += self.held_table()
        lines += [self.clearance.line(), self.verdict()]
        return '\n'.join(lines)

    def as_dict(self) -> dict:
        """JSON-ready figures (SI units, angles in degrees as labelled)."""
        def stats(s: ErrorStats, scale: float = 1.0) -> dict:
            return {'final': s.final * scale, 'rms': s.rms * scale, 'max': s.peak * scale,
                    'samples': s.count, 't_max_s': s.peak_t}
        degrees = math.degrees(1.0)
        return {'transient_s': self.transient,
                'followers': {name: {'separation_m': stats(m.separation),
                                     'bearing_deg': stats(m.bearing, degrees)}
                              for name, m in self.followers.items()},
                'held': {name: {'in_slot_s': m.in_slot,
                                'from_s': self.transient if m.in_slot is None else m.in_slot,
                                'separation_m': stats(m.judged()[0]),
                                'bearing_deg': stats(m.judged()[1], degrees)}
                         for name, m in self.followers.items()},
                'leaders': {name: {'tracking_m': stats(s)} for name, s in self.leaders.items()},
                'tolerance': {'separation_m': self.tolerance.separation,
                              'bearing_deg': math.degrees(self.tolerance.bearing)},
                'robot_clearance': self.clearance.as_dict(),
                'verdict': {'within_tolerance': self.within_tolerance,
                            'contact': self.clearance.contact,
                            'violations': [{'robot': v.robot, 'error': v.error,
                                            'value': v.value * (degrees if v.error == 'bearing'
                                                                else 1.0),
                                            'unit': 'deg' if v.error == 'bearing' else 'm',
                                            't_s': v.t} for v in self.violations()]}}
