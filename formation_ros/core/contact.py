"""Robot-robot clearance: the gap between two robots' bodies, vectorised over pairs.

A body is the capsule of obstacles.RobotBody: a disc of `radius` swept along the core segment
from base_link (rear-axle midpoint) to the front point (eq 8). The gap between two capsules is
the distance between their core segments less both radii; <= 0 means the bodies touch.
"""

from dataclasses import dataclass, field
from typing import Collection, Iterable, Mapping

import numpy as np

from formation_ros.core.geometry import RobotState
from formation_ros.core.obstacles import RobotBody


def point_segment_distances(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point p[k] to the segment a[k] b[k]; all (n, 2) arrays [m]."""
    edge = b - a
    length_sq = np.einsum('ij,ij->i', edge, edge)
    along = np.einsum('ij,ij->i', p - a, edge)
    u = np.clip(np.divide(along, length_sq, out=np.zeros_like(along), where=length_sq > 0.0),
                0.0, 1.0)
    return np.hypot(*(p - a - u[:, None] * edge).T)


def _orientation(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Sign of the turn a -> b -> c per row (+1 left, -1 right, 0 collinear)."""
    ab, ac = b - a, c - a
    return np.sign(ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])


def segment_distances(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance between the closed segments a[k] b[k] and c[k] d[k]; all (n, 2) arrays [m].

    Segments that cross properly are at 0; every other case (apart, touching, collinear and
    overlapping, a segment reduced to a point) is the nearest of the four endpoint-to-segment
    distances, which is 0 when they touch.
    """
    crossing = ((_orientation(a, b, c) * _orientation(a, b, d) < 0.0)
                & (_orientation(c, d, a) * _orientation(c, d, b) < 0.0))
    ends = np.minimum.reduce([point_segment_distances(a, c, d), point_segment_distances(b, c, d),
                              point_segment_distances(c, a, b), point_segment_distances(d, a, b)])
    return np.where(crossing, 0.0, ends)


def body_cores(states: Iterable[RobotState], bodies: Iterable[RobotBody]) -> np.ndarray:
    """(n, 2, 2): each body's core segment, base_link then front point [m]."""
    return np.array([body.core(state) for state, body in zip(states, bodies)], dtype=float)


def capsule_gaps(first: np.ndarray, second: np.ndarray, first_radii: np.ndarray,
                 second_radii: np.ndarray) -> np.ndarray:
    """Gap [m] between capsule k of `first` and of `second` ((n, 2, 2) cores); <= 0: contact."""
    distance = segment_distances(first[:, 0], first[:, 1], second[:, 0], second[:, 1])
    return distance - first_radii - second_radii


@dataclass(frozen=True)
class PairClearance:
    """The gap between two robots' bodies at one instant."""

    distance: float  # [m] <= 0: their bodies touch
    t: float  # [s]
    pair: tuple[str, str]

    @property
    def contact(self) -> bool:
        return self.distance <= 0.0


@dataclass
class RobotClearance:
    """The smallest gap between any two robots' bodies over a run, and their first contact."""

    bodies: dict[str, RobotBody] = field(default_factory=dict)  # the robots measured
    minimum: PairClearance | None = None
    first_contact: PairClearance | None = None
    instants: int = 0  # instants at which any pair was measured

    def add(self, t: float, states: Mapping[str, RobotState],
            reported: Collection[str] | None = None) -> None:
        """Measure, at time t, every pair with a robot in `reported` (default: all).

        Only robots with a body and a finite state in `states` are measured.
        """
        names = [name for name in self.bodies if name in states and states[name].is_finite()]
        fresh = np.array([reported is None or name in reported for name in names], dtype=bool)
        i, j = np.triu_indices(len(names), 1)
        keep = fresh[i] | fresh[j]
        if not keep.any():
            return
        i, j = i[keep], j[keep]
        cores = body_cores((states[name] for name in names), (self.bodies[n] for n in names))
        radii = np.array([self.bodies[name].radius for name in names])
        gaps = capsule_gaps(cores[i], cores[j], radii[i], radii[j])
        self.instants += 1
        nearest = int(np.argmin(gaps))
        found = PairClearance(float(gaps[nearest]), t, (names[i[nearest]], names[j[nearest]]))
        if self.minimum is None or found.distance < self.minimum.distance:
            self.minimum = found
        if self.first_contact is None and found.contact:
            self.first_contact = found

    @property
    def contact(self) -> bool:
        """Whether any two bodies touched."""
        return self.first_contact is not None

    def line(self) -> str:
        """The clearance as one line of text."""
        label = 'robot-robot clearance (body capsules)'
        if self.minimum is None:
            return f'{label}: fewer than two robots measured'
        found = self.minimum
        text = (f'{label}: min {found.distance:.3f} m, {found.pair[0]}-{found.pair[1]} at '
                f't = {found.t:.2f} s')
        if self.first_contact is not None:
            first = self.first_contact
            text += (f'  CONTACT (first: {first.pair[0]}-{first.pair[1]} at '
                     f't = {first.t:.2f} s)')
        return text

    def as_dict(self) -> dict | None:
        """JSON-ready figures; None when no pair was measured."""
        if self.minimum is None:
            return None
        first = self.first_contact
        return {'meaning': "smallest gap between two robots' body capsules [m], <= 0: contact",
                'min_m': self.minimum.distance, 't_s': self.minimum.t,
                'pair': list(self.minimum.pair), 'contact': self.contact,
                'first_contact': None if first is None else {'t_s': first.t,
                                                             'pair': list(first.pair),
                                                             'gap_m': first.distance},
                'instants': self.instants}
