"""Robot-robot clearance: the gap between two robots' bodies, vectorised over pairs.

A body is the capsule of obstacles.RobotBody: a disc of `radius` swept along the core segment
from base_link (rear-axle midpoint) to the front point (eq 8). The gap between two capsules is
the distance between their core segments less both radii; <= 0 means the bodies touch.
"""

from dataclasses import dataclass, field
from typing import Collection, Mapping, Sequence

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
    ends = point_segment_distances(np.concatenate((a, b, c, d)), np.concatenate((c, c, a, a)),
                                   np.concatenate((d, d, b, b))).reshape(4, -1).min(axis=0)
    return np.where(crossing, 0.0, ends)


def body_cores(states: Sequence[RobotState], front_offsets: np.ndarray) -> np.ndarray:
    """(n, 2, 2): each body's core segment, base_link then the front point (eq 8) [m]."""
    pose = np.array([(state.x, state.y, state.yaw) for state in states], dtype=float)
    heading = np.column_stack((np.cos(pose[:, 2]), np.sin(pose[:, 2])))
    return np.stack((pose[:, :2], pose[:, :2] + front_offsets[:, None] * heading), axis=1)


def capsule_gaps(first: np.ndarray, second: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Gap [m] between capsules k of two (n, 2, 2) core arrays, radii[k] their radii's sum.

    <= 0: contact.
    """
    return segment_distances(first[:, 0], first[:, 1], second[:, 0], second[:, 1]) - radii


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
    _layouts: dict = field(default_factory=dict, repr=False, compare=False)  # of self._pairs

    def add(self, t: float, states: Mapping[str, RobotState],
            reported: Collection[str] | None = None) -> None:
        """Measure, at time t, every pair with a robot in `reported` (default: all).

        Only robots with a body and a finite state in `states` are measured.
        """
        names = tuple(name for name in self.bodies
                      if name in states and states[name].is_finite())
        i, j, radii, offsets = self._pairs(names)
        if reported is not None:
            fresh = np.array([name in reported for name in names], dtype=bool)
            keep = fresh[i] | fresh[j]
            i, j, radii = i[keep], j[keep], radii[keep]
        if not i.size:
            return
        cores = body_cores([states[name] for name in names], offsets)
        gaps = capsule_gaps(cores[i], cores[j], radii)
        nearest = int(np.argmin(gaps))
        self._keep(PairClearance(float(gaps[nearest]), t, (names[i[nearest]], names[j[nearest]])))

    def add_all(self, instants: Sequence[tuple[float, Mapping[str, RobotState]]]) -> None:
        """add(t, states) of each instant in order, every pair measured: one array pass a team.

        The same figures as add instant by instant (~25 numpy calls in all instead of each).
        """
        measured = [tuple(name for name in self.bodies
                          if name in states and states[name].is_finite())
                    for _, states in instants]
        found: list[PairClearance | None] = [None] * len(instants)
        for names in set(measured):
            if len(names) > 1:
                rows = [k for k, robots in enumerate(measured) if robots == names]
                for k, nearest in zip(rows, self._nearest([instants[k] for k in rows], names)):
                    found[k] = nearest
        for nearest in found:
            if nearest is not None:
                self._keep(nearest)

    def _nearest(self, instants: Sequence[tuple[float, Mapping[str, RobotState]]],
                 names: tuple[str, ...]) -> list[PairClearance]:
        """The nearest pair of `names` (all measured) at each instant."""
        i, j, radii, offsets = self._pairs(names)
        cores = body_cores([states[name] for _, states in instants for name in names],
                           np.tile(offsets, len(instants))).reshape(len(instants), len(names),
                                                                    2, 2)
        gaps = capsule_gaps(cores[:, i].reshape(-1, 2, 2), cores[:, j].reshape(-1, 2, 2),
                            np.tile(radii, len(instants))).reshape(len(instants), -1)
        nearest = np.argmin(gaps, axis=1)
        return [PairClearance(float(row[k]), t, (names[i[k]], names[j[k]]))
                for (t, _), row, k in zip(instants, gaps, nearest.tolist())]

    def _keep(self, found: PairClearance) -> None:
        """One measured instant's nearest pair: the smallest so far, the first contact."""
        self.instants += 1
        if self.minimum is None or found.distance < self.minimum.distance:
            self.minimum = found
        if self.first_contact is None and found.contact:
            self.first_contact = found

    def _pairs(self, names: tuple[str, ...]) -> tuple[np.ndarray, ...]:
        """Indices (i < j) of every pair of `names`, their radii summed, and each front offset."""
        if names not in self._layouts:
            i, j = np.triu_indices(len(names), 1)
            radius = np.array([self.bodies[name].radius for name in names], dtype=float)
            offsets = np.array([self.bodies[name].front_offset for name in names], dtype=float)
            self._layouts[names] = (i, j, radius[i] + radius[j], offsets)
        return self._layouts[names]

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
