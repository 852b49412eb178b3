"""Obstacles of Paper 1 §IV / §V-B: shapes, constant-velocity motion, ray casting and clearance.

Shapes (world frame, [m]) are immutable: `Circle` (a filled disc), `Segment` (a wall of zero
thickness) and `Polygon` (a filled simple polygon; the edge from the last vertex back to the first
is implied). An `Obstacle` is a shape with a `Motion`: at rest, or translating at a constant
velocity from a start time, which may be "when first detected by any robot" (the thesis' dynamic
scenario, Figs. 15-20). The position is then a deterministic function of the sim time once that
detection time is known; the detection times are the only state, kept by an `ObstacleField`.

Ray casting (`ray_cast`) gives what a planar lidar at the robot's FRONT point sees (SPEC `scan`):
beam angles are relative to the robot heading (CCW positive, REP 103), ranges follow REP 117:

    hit at distance r, range_min <= r <= range_max   -> r
    hit nearer than range_min (also: origin inside)  -> -inf   ("too close")
    no hit within range_max                          -> +inf

A beam that grazes a circle or hits a segment or polygon corner exactly counts as a hit (the tests
pin tangents). The origin inside a filled shape, or on its boundary, is a hit at distance 0 for
every beam, so with range_min = 0 the scan reads all zeros and with range_min > 0 all -inf. A
segment seen exactly edge-on hits at its nearer end. A cast handles every beam of every robot
of a team at once (`ScanSensor.sense_team`; a single scan is the case of one robot): one array
with a row per robot and beam and a column per disc, segment and polygon edge within reach of any
of them. A robot casts a beam on a shape only if the beam lies in the sector of the shape's
bounding circle seen from its origin (widened for rounding; every beam from inside or on that
circle); every other element is a miss. Each element cast is the formula of one beam and one
column, so a robot's ranges are the same whatever else is cast with it.

`Scan` is what sensor_msgs/LaserScan carries; `ScanSensor` is the simulated lidar (field of view,
beams, range limits, seeded Gaussian range noise) that makes one from a robot's pose.

`clearance` is the signed distance from a point to the nearest obstacle surface (negative inside a
circle or polygon). A robot body (`RobotBody`) is the capsule swept by a disc of `radius` along the
segment from base_link (rear-axle midpoint) to the front point: with the default radius 0.25 m it
covers both wheels (half track R = 0.175 m plus the tyre) and the front point. `body_clearance` is
the distance between that capsule and the nearest obstacle (<= 0 means contact); `body_clearances`
gives it for every robot of a team against the same shapes.
"""

from bisect import bisect_left, bisect_right
from contextlib import nullcontext
from dataclasses import dataclass, field
from functools import lru_cache
import math
from typing import Iterable, Mapping, Sequence
import zlib

import numpy as np

from formation_ros.core.geometry import RobotState

Point = tuple[float, float]


def _finite_point(value: Sequence[float], name: str) -> Point:
    if len(value) != 2:
        raise ValueError(f'{name}: must be a point (x, y), got {value!r}')
    x, y = (float(c) for c in value)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f'{name}: must be finite, got ({x}, {y})')
    return (x, y)


def _cross(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


def point_segment_distance(p: Point, a: Point, b: Point) -> float:
    """Distance from point p to segment ab."""
    ex, ey = b[0] - a[0], b[1] - a[1]
    length_sq = ex * ex + ey * ey
    u = 0.0 if length_sq == 0.0 else ((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / length_sq
    u = min(max(u, 0.0), 1.0)
    return math.hypot(p[0] - a[0] - u * ex, p[1] - a[1] - u * ey)


def _orientation(a: Point, b: Point, c: Point) -> float:
    return _cross(b[0] - a[0], b[1] - a[1], c[0] - a[0], c[1] - a[1])


def _on_segment(p: Point, a: Point, b: Point) -> bool:
    return (min(a[0], b[0]) <= p[0] <= max(a[0], b[0])
            and min(a[1], b[1]) <= p[1] <= max(a[1], b[1]))


def segments_intersect(a: Point, b: Point, c: Point, d: Point) -> bool:
    """True when the closed segments ab and cd share a point."""
    o1, o2 = _orientation(a, b, c), _orientation(a, b, d)
    o3, o4 = _orientation(c, d, a), _orientation(c, d, b)
    if ((o1 > 0.0 > o2) or (o1 < 0.0 < o2)) and ((o3 > 0.0 > o4) or (o3 < 0.0 < o4)):
        return True
    return ((o1 == 0.0 and _on_segment(c, a, b)) or (o2 == 0.0 and _on_segment(d, a, b))
            or (o3 == 0.0 and _on_segment(a, c, d)) or (o4 == 0.0 and _on_segment(b, c, d)))


def segment_segment_distance(a: Point, b: Point, c: Point, d: Point) -> float:
    """Distance between the closed segments ab and cd (0 when they touch or cross)."""
    if segments_intersect(a, b, c, d):
        return 0.0
    return min(point_segment_distance(a, c, d), point_segment_distance(b, c, d),
               point_segment_distance(c, a, b), point_segment_distance(d, a, b))


# ---- shapes

@dataclass(frozen=True)
class Circle:
    """A filled disc."""

    center: Point  # [m]
    radius: float  # [m] > 0

    def __post_init__(self) -> None:
        object.__setattr__(self, 'center', _finite_point(self.center, 'center'))
        if not (math.isfinite(self.radius) and self.radius > 0.0):
            raise ValueError(f'radius: must be > 0, got {self.radius}')

    def translated(self, dx: float, dy: float) -> 'Circle':
        return Circle((self.center[0] + dx, self.center[1] + dy), self.radius)

    def signed_distance(self, p: Point) -> float:
        return math.hypot(p[0] - self.center[0], p[1] - self.center[1]) - self.radius

    def contains(self, p: Point) -> bool:
        """True inside or on the boundary."""
        return self.signed_distance(p) <= 0.0

    def segment_distance(self, a: Point, b: Point) -> float:
        """Signed distance from segment ab to the disc (minus the depth of its deepest point)."""
        return point_segment_distance(self.center, a, b) - self.radius


@dataclass(frozen=True)
class Segment:
    """A wall of zero thickness from a to b."""

    a: Point  # [m]
    b: Point  # [m]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'a', _finite_point(self.a, 'a'))
        object.__setattr__(self, 'b', _finite_point(self.b, 'b'))
        if self.a == self.b:
            raise ValueError(f'b: segment has zero length (a = b = {self.a})')
        object.__setattr__(self, '_bounds', _enclosing((self.a, self.b)))

    def translated(self, dx: float, dy: float) -> 'Segment':
        return Segment((self.a[0] + dx, self.a[1] + dy), (self.b[0] + dx, self.b[1] + dy))

    def signed_distance(self, p: Point) -> float:
        return point_segment_distance(p, self.a, self.b)

    def contains(self, p: Point) -> bool:
        return self.signed_distance(p) == 0.0

    def segment_distance(self, a: Point, b: Point) -> float:
        return segment_segment_distance(a, b, self.a, self.b)


@dataclass(frozen=True)
class Polygon:
    """A filled simple polygon; the last vertex joins the first (a repeated one is dropped)."""

    vertices: tuple[Point, ...]  # [m], either winding

    def __post_init__(self) -> None:
        points = [_finite_point(v, f'vertices[{i}]') for i, v in enumerate(self.vertices)]
        if len(points) > 1 and points[-1] == points[0]:
            points.pop()
        distinct = set(points)
        if len(distinct) < 3:
            raise ValueError(f'vertices: a polygon needs >= 3 distinct vertices, got '
                             f'{len(distinct)}')
        for i, p in enumerate(points):
            if p == points[(i + 1) % len(points)]:
                raise ValueError(f'vertices[{(i + 1) % len(points)}]: repeats vertex {i}')
        n = len(points)
        for i in range(n):
            for j in range(i + 1, n):
                if j == i + 1 or (i == 0 and j == n - 1):
                    continue  # adjacent edges share a vertex
                if segments_intersect(points[i], points[(i + 1) % n], points[j],
                                      points[(j + 1) % n]):
                    raise ValueError(f'vertices: polygon is self-intersecting (edge {i} meets '
                                     f'edge {j})')
        area = _shoelace(points)
        scale = max(max(abs(x), abs(y)) for x, y in points) or 1.0
        if abs(area) <= 1e-12 * scale * scale:
            raise ValueError(f'vertices: polygon has zero area (collinear vertices {points})')
        object.__setattr__(self, 'vertices', tuple(points))
        object.__setattr__(self, '_edges', tuple((points[i], points[(i + 1) % n])
                                                 for i in range(n)))
        object.__setattr__(self, '_bounds', _enclosing(points))

    @property
    def edges(self) -> tuple[tuple[Point, Point], ...]:
        """(start, end) of every edge, the closing one last."""
        return self._edges

    @property
    def area(self) -> float:
        return abs(_shoelace(self.vertices))

    def translated(self, dx: float, dy: float) -> 'Polygon':
        """The polygon moved by (dx, dy) (a translation keeps it valid: not re-checked)."""
        moved = object.__new__(Polygon)
        points = tuple((x + dx, y + dy) for x, y in self.vertices)
        n = len(points)
        object.__setattr__(moved, 'vertices', points)
        object.__setattr__(moved, '_edges', tuple((points[i], points[(i + 1) % n])
                                                  for i in range(n)))
        object.__setattr__(moved, '_bounds', _enclosing(points))
        return moved

    def _odd_crossings(self, p: Point) -> bool:
        """Even-odd rule: True when a ray from p crosses the boundary an odd number of times."""
        inside = False
        for a, b in self._edges:
            if (a[1] > p[1]) != (b[1] > p[1]):
                x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
                if x > p[0]:
                    inside = not inside
        return inside

    def contains(self, p: Point) -> bool:
        """True inside or on the boundary."""
        return self.boundary_distance(p) == 0.0 or self._odd_crossings(p)

    def boundary_distance(self, p: Point) -> float:
        return min(point_segment_distance(p, a, b) for a, b in self._edges)

    def signed_distance(self, p: Point) -> float:
        distance = self.boundary_distance(p)
        return -distance if distance > 0.0 and self._odd_crossings(p) else distance

    def segment_distance(self, a: Point, b: Point) -> float:
        """Distance from segment ab to the polygon.

        When they overlap: minus the depth of the deeper end inside (0 when neither end is),
        so <= 0 and a lower bound on the overlap.
        """
        signed_a, signed_b = self.signed_distance(a), self.signed_distance(b)
        depth = max(-signed_a, -signed_b, 0.0)
        if depth > 0.0 or signed_a == 0.0 or signed_b == 0.0:
            return -depth
        if any(segments_intersect(a, b, c, d) for c, d in self._edges):
            return 0.0
        # no contact: the nearest pair involves an end of ab or a vertex
        return min(signed_a, signed_b, *(point_segment_distance(c, a, b) for c in self.vertices))


Shape = Circle | Segment | Polygon


def _shoelace(points: Sequence[Point]) -> float:
    n = len(points)
    return 0.5 * sum(_cross(*points[i], *points[(i + 1) % n]) for i in range(n))


def bounding_circle(shape: Shape) -> tuple[Point, float]:
    """(centre, radius) of a circle that contains the shape."""
    if isinstance(shape, Circle):
        return shape.center, shape.radius
    return shape._bounds  # computed with the shape


def _enclosing(points: Sequence[Point]) -> tuple[Point, float]:
    """(centroid of the points, the largest distance from it to one of them)."""
    cx = sum(p[0] for p in points) / len(points)
    cy = sum(p[1] for p in points) / len(points)
    return ((cx, cy), max(math.hypot(p[0] - cx, p[1] - cy) for p in points))


def _ray_circles(dx: np.ndarray, dy: np.ndarray, ox: np.ndarray, oy: np.ndarray,
                 c: np.ndarray) -> np.ndarray:
    """Distance along beams (dx, dy) to discs the origin is outside of; inf: a miss.

    Disc j seen from the origin at (ox, oy)_j = o - centre_j, with c_j = |o - centre_j|² - r_j²
    > 0: the nearer root of |o + t D - centre| = r, t = -b - sqrt(b² - c) with b = D·(o - centre)
    (both roots share its sign: ahead only if b <= 0). The arrays broadcast.
    """
    b = dx * ox + dy * oy
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0.0) & (b <= 0.0), t, np.inf)


def _ray_segments(dx: np.ndarray, dy: np.ndarray, wx: np.ndarray, wy: np.ndarray,
                  ex: np.ndarray, ey: np.ndarray, w_e: np.ndarray) -> np.ndarray:
    """Distance along beams (dx, dy) to segments start -> start + e; inf: a miss.

    w = start - origin, w_e = w × e (given: it does not depend on the beam); the arrays
    broadcast. A beam parallel to its segment (D × e = 0) gives u = ±inf or nan: a miss unless
    collinear.
    """
    den = dx * ey - dy * ex  # D × e
    w_d = wx * dy - wy * dx  # w × D
    parallel = not den.all()  # a beam parallel to its segment: a division by 0
    with np.errstate(divide='ignore', invalid='ignore') if parallel else nullcontext():
        t = w_e / den  # w × e / D × e
        u = w_d / den
    distances = np.where((t >= 0.0) & (u >= 0.0) & (u <= 1.0), t, np.inf)
    if not parallel:  # none collinear either
        return distances
    # a segment on the ray's own line (D × e = 0 and w × D = 0): its nearer end ahead, or 0
    collinear = (den == 0.0) & (w_d == 0.0)
    if collinear.any():
        t_a = wx * dx + wy * dy  # projections of both ends on the ray
        t_b = (wx + ex) * dx + (wy + ey) * dy
        near = np.where((t_a <= 0.0) != (t_b <= 0.0), 0.0, np.minimum(t_a, t_b))
        near = np.where(near >= 0.0, near, np.inf)
        distances = np.where(collinear, near, distances)
    return distances


@dataclass(frozen=True)
class _Columns:
    """The columns of a team cast: one per disc, per segment and per polygon edge, shape order.

    Per column: its shape's position, and the disc (centre, radius) or the segment (start, end -
    start) it casts on.
    """

    owner: np.ndarray  # (K,) the position of each column's shape in the shapes cast
    spans: tuple[tuple[int, int], ...]  # of each shape: its columns [start, stop)
    pieces: tuple[tuple[Point, float] | tuple[Point, Point], ...]


@lru_cache(maxsize=64)
def _columns(shapes: tuple[Shape, ...]) -> _Columns:
    owner, spans, pieces = [], [], []
    for k, shape in enumerate(shapes):
        first = len(owner)
        if isinstance(shape, Circle):
            pieces.append((shape.center, shape.radius))
        else:
            edges = ((shape.a, shape.b),) if isinstance(shape, Segment) else shape.edges
            pieces.extend((a, (b[0] - a[0], b[1] - a[1])) for a, b in edges)
        owner.extend([k] * (len(pieces) - first))
        spans.append((first, len(owner)))
    return _Columns(np.array(owner), tuple(spans), tuple(pieces))


SECTOR_MARGIN = 1e-6  # [rad] a sector's widening beyond the tangents to its bounding circle
_TURN = 2.0 * math.pi


@lru_cache(maxsize=16)
def _beam_turns(angles: bytes) -> tuple[list[float], np.ndarray, float]:
    """(every beam's angle mod 2π sorted, the beams in that order, the largest |angle|).

    `angles`: the float64 beam angles' bytes.
    """
    values = np.frombuffer(angles, dtype=float)
    with np.errstate(invalid='ignore'):  # an infinite angle: nan, sorted last
        turns = np.mod(values, _TURN)
    order = np.argsort(turns, kind='stable')
    order.setflags(write=False)  # shared by the casts of these angles
    return turns[order].tolist(), order, float(np.abs(values).max(initial=0.0))


def _sector(turns: list[float], widest: float, origin: Point, heading: float,
            bound: tuple[Point, float], gap: float) -> tuple[tuple[int, int], ...]:
    """The beams that can meet a bounding circle: ranges [start, stop) of positions in `turns`.

    The circle's sector seen from the origin, its centre's direction ± asin(radius / distance),
    widened by SECTOR_MARGIN and by the rounding of the angles (`widest`: the largest |beam
    angle|) and of the positions (the radius by 1e-9 of the coordinates' size), split in two
    where it wraps at 2π. Every beam when the origin is in, on or within that rounding of the
    circle (gap: its distance from the origin less the radius) or the sector is not a number.
    """
    (cx, cy), radius = bound
    ox, oy = origin
    margin = 1e-9 * (1.0 + abs(ox) + abs(oy) + abs(cx) + abs(cy) + radius)
    if not gap > margin:
        return ((0, len(turns)),)
    half = (math.asin(min((radius + margin) / math.hypot(cx - ox, cy - oy), 1.0))
            + SECTOR_MARGIN + 1e-12 * (abs(heading) + widest))
    low = (math.atan2(cy - oy, cx - ox) - heading - half) % _TURN
    high = low + 2.0 * half  # < low + 2π: half <= π/2 + the margins
    if not math.isfinite(high):
        return ((0, len(turns)),)
    start, stop = bisect_left(turns, low), bisect_right(turns, min(high, _TURN))
    wrapped = bisect_right(turns, high - _TURN)  # [0, high - 2π]
    return ((start, stop), (0, wrapped)) if wrapped else ((start, stop),)


def _team_hits(origins: Sequence[Point], headings: Sequence[float], angles: np.ndarray,
               shapes: Sequence[Shape], reach: float,
               unseen: Sequence[int | None] | None = None, with_index: bool = True
               ) -> tuple[list[int], np.ndarray, np.ndarray | None]:
    """(rows, distance, shape index) of every beam's nearest hit of every robot at once.

    Robot r casts from origins[r] at headings[r] + angles on the shapes whose bounding circle
    comes within `reach` of its origin, except shapes[unseen[r]] (its own body); `rows` lists the
    robots with at least one (the others have no hit), distance and index are (len(rows), N):
    inf, or the nearest hit and its shape (of equally near hits, the first shape's; with no hit
    the robot's first shape; None unless with_index). All rows share one array with a column per
    disc, segment and polygon edge of any row's shapes; of a row and a shape it casts on, only
    the beams of the shape's sector (`_sector`) are cast, each on every column of the shape
    (`_Cells`): every other element reads inf (a miss), a row whose origin is in or on a
    shape reads 0 for every beam in its columns.
    """
    skip = unseen if unseen is not None else [None] * len(origins)
    bounds = [bounding_circle(shape) for shape in shapes]
    gaps = [[math.hypot(ox - cx, oy - cy) - radius for (cx, cy), radius in bounds]
            for ox, oy in origins]  # lower bounds of the distance to each shape
    near = [[k for k, gap in enumerate(row) if gap <= reach and k != skip[r]]
            for r, row in enumerate(gaps)]
    rows = [r for r, ks in enumerate(near) if ks]
    n = len(angles)
    if not rows:
        return rows, np.empty((0, n)), np.empty((0, n), dtype=int)
    used = sorted({k for r in rows for k in near[r]})
    columns = _columns(tuple(shapes[k] for k in used))
    place = {k: j for j, k in enumerate(used)}
    turns, order, widest = _beam_turns(np.asarray(angles, dtype=float).tobytes())
    cells = _Cells(columns, len(rows), n)
    inside = []  # (row, shape) of an origin in or on a polygon
    for i, r in enumerate(rows):
        origin = origins[r]
        for k in near[r]:
            shape = shapes[k]
            add = cells.disc if isinstance(shape, Circle) else cells.segments
            # an origin in a polygon is in its bounding circle (the margin covers rounding)
            if (isinstance(shape, Polygon)
                    and gaps[r][k] <= 1e-9 * (1.0 + abs(origin[0]) + abs(origin[1]))
                    and shape.contains(origin)):
                inside.append((i, place[k]))
            for first, last in _sector(turns, widest, origin, headings[r], bounds[k],
                                       gaps[r][k]):
                if last > first:
                    add(i, origin, place[k], first, last - first)
    world = np.array([headings[r] for r in rows], dtype=float)[:, None] + angles  # (R, N)
    distances = cells.cast(np.cos(world), np.sin(world), order)  # (K, R, N)
    for i, j in inside:  # every beam at 0
        start, stop = columns.spans[j]
        distances[start:stop, i] = 0.0
    found = distances.min(axis=0)  # the nearest hit's distance, unless 0 and -0 tie
    if (found == 0.0).any():  # as one (R, N, K) array gives them, its rows reduced in order
        return _ties_at_zero(distances.transpose(1, 2, 0).copy(), rows, near, place, columns,
                             used, with_index)
    if not with_index:
        return rows, found, None
    first = np.array([near[r][0] for r in rows])[:, None]
    owner = np.array(used)[columns.owner]
    return rows, found, np.where(found == np.inf, first, owner[np.argmin(distances, axis=0)])


def _ties_at_zero(distances: np.ndarray, rows: list[int], near: list[list[int]],
                  place: dict[int, int], columns: _Columns, used: list[int], with_index: bool
                  ) -> tuple[list[int], np.ndarray, np.ndarray | None]:
    """`_team_hits` from its (R, N, K) array when some beam's nearest hit is at distance 0.

    Of 0 and -0 the first column's; a row casting on one polygon only: the min of its edges.
    """
    nearest = np.argmin(distances, axis=2)
    found = np.take_along_axis(distances, nearest[:, :, None], axis=2)[:, :, 0]
    for i, r in enumerate(rows):
        start, stop = columns.spans[place[near[r][0]]]
        if len(near[r]) == 1 and stop - start > 1:  # one polygon: np.min of its edges
            found[i] = distances[i, :, start:stop].min(axis=1)
    if not with_index:
        return rows, found, None
    first = np.array([near[r][0] for r in rows])[:, None]
    owner = np.array(used)[columns.owner]
    return rows, found, np.where(found == np.inf, first, owner[nearest])


class _Cells:
    """The cells of a team cast: one row's beams (consecutive in `_sector`'s order) on a column.

    Each cell keeps what does not depend on the beam, computed once with the same operations as
    for each element: o - centre and c of a disc (`_ray_circles`); w = start - origin, e and
    w × e of a segment or polygon edge (`_ray_segments`).
    """

    def __init__(self, columns: _Columns, rows: int, beams: int) -> None:
        self.columns, self.rows, self.beams, self.size = columns, rows, beams, rows * beams
        self.ints = ([], [])  # of discs, of segments: (first position - offset, ray, element)
        self.floats = ([], [])  # five of each cell
        self.counts = ([], [])  # its beams
        self.offsets = [0, 0]  # the beams of each kind so far
        self.inside = False  # an origin in or on a disc

    def disc(self, row: int, origin: Point, shape: int, first: int, count: int) -> None:
        """Row `row`'s beams [first, first + count) (positions in `_sector`'s order) on a disc."""
        column = self.columns.spans[shape][0]
        (cx, cy), radius = self.columns.pieces[column]
        x, y = origin[0] - cx, origin[1] - cy  # o - centre
        c = x * x + y * y - radius * radius
        self.inside = self.inside or c <= 0.0
        self._add(0, row, column, first, count, (x, y, c, 0.0, 0.0))

    def segments(self, row: int, origin: Point, shape: int, first: int, count: int) -> None:
        """The same beams on every segment column of a segment or polygon."""
        start, stop = self.columns.spans[shape]
        for column in range(start, stop):
            (sx, sy), (ex, ey) = self.columns.pieces[column]
            wx, wy = sx - origin[0], sy - origin[1]  # w = start - origin
            self._add(1, row, column, first, count, (wx, wy, ex, ey, wx * ey - wy * ex))

    def _add(self, kind: int, row: int, column: int, first: int, count: int,
             values: tuple[float, ...]) -> None:
        ray = row * self.beams
        self.ints[kind].extend((first - self.offsets[kind], ray, column * self.size + ray))
        self.floats[kind].extend(values)
        self.counts[kind].append(count)
        self.offsets[kind] += count

    def cast(self, dx: np.ndarray, dy: np.ndarray, order: np.ndarray) -> np.ndarray:
        """(K, R, N) distances: every cell's, inf elsewhere (dx, dy: (R, N); `_sector`'s order)."""
        split = self.offsets[0]
        total = split + self.offsets[1]
        width = len(self.columns.owner)
        distances = np.full(width * self.size, np.inf)
        if total:
            shift, ray, cell = np.repeat(np.array(self.ints[0] + self.ints[1]).reshape(-1, 3),
                                         self.counts[0] + self.counts[1], axis=0).T
            shift[split:] -= split  # the segments' offsets start after the discs'
            beam = order[np.arange(total) + shift]
            ray += beam
            cell += beam
            f = np.repeat(np.array(self.floats[0] + self.floats[1]).reshape(-1, 5),
                          self.counts[0] + self.counts[1], axis=0).T
            bx, by = dx.ravel()[ray], dy.ravel()[ray]
            if split:
                hits = _ray_circles(bx[:split], by[:split], f[0, :split], f[1, :split],
                                    f[2, :split])
                distances[cell[:split]] = (np.where(f[2, :split] <= 0.0, 0.0, hits)
                                           if self.inside else hits)
            if split < total:
                distances[cell[split:]] = _ray_segments(bx[split:], by[split:], *f[:, split:])
        return distances.reshape(width, self.rows, self.beams)


# ---- motion

DETECTION = 'detection'  # Motion.start: start moving when first detected by any robot


@dataclass(frozen=True)
class Motion:
    """Constant-velocity translation from a start time, for `duration` seconds.

    start is a time [s] >= 0, or DETECTION: the first instant at which any robot's scan returns
    a range from this obstacle. Before the start the obstacle is at rest; after start + duration
    it stops where it is.
    """

    velocity: Point = (0.0, 0.0)  # [m/s] world frame
    start: float | str = 0.0  # [s] or DETECTION
    duration: float = math.inf  # [s] > 0

    def __post_init__(self) -> None:
        object.__setattr__(self, 'velocity', _finite_point(self.velocity, 'velocity'))
        if isinstance(self.start, str):
            if self.start != DETECTION:
                raise ValueError(f'start: must be a time >= 0 or {DETECTION!r}, '
                                 f'got {self.start!r}')
        elif not (math.isfinite(self.start) and self.start >= 0.0):
            raise ValueError(f'start: must be >= 0, got {self.start}')
        if not (self.duration > 0.0 and not math.isnan(self.duration)):
            raise ValueError(f'duration: must be > 0, got {self.duration}')

    @property
    def moves(self) -> bool:
        return self.velocity != (0.0, 0.0)

    def start_time(self, detected_at: float | None) -> float | None:
        """When it starts moving (None: not yet, it waits for a detection)."""
        return detected_at if self.start == DETECTION else float(self.start)

    def displacement(self, t: float, detected_at: float | None = None) -> Point:
        """Offset [m] from the initial position at time t."""
        start = self.start_time(detected_at)
        if start is None or not self.moves:
            return (0.0, 0.0)
        moving = min(max(t - start, 0.0), self.duration)
        return (self.velocity[0] * moving, self.velocity[1] * moving)

    def velocity_at(self, t: float, detected_at: float | None = None) -> Point:
        """Velocity [m/s] at time t (that of the interval [t, t+) at the start and stop)."""
        start = self.start_time(detected_at)
        if start is None or not (start <= t < start + self.duration):
            return (0.0, 0.0)
        return self.velocity


STATIC = Motion()


@dataclass(frozen=True)
class Obstacle:
    """A shape (its pose at t = 0) and its motion."""

    shape: Shape
    motion: Motion = STATIC
    name: str = ''

    def __post_init__(self) -> None:
        if not isinstance(self.shape, (Circle, Segment, Polygon)):
            raise ValueError(f'shape: must be a Circle, Segment or Polygon, got '
                             f'{type(self.shape).__name__}')
        if not isinstance(self.motion, Motion):
            raise ValueError(f'motion: must be a Motion, got {type(self.motion).__name__}')

    def at(self, t: float, detected_at: float | None = None) -> Shape:
        """The shape where it is at time t."""
        dx, dy = self.motion.displacement(t, detected_at)
        if dx == 0.0 and dy == 0.0:
            return self.shape
        return self.shape.translated(dx, dy)


def _as_obstacle(item: 'Obstacle | Shape') -> Obstacle:
    return item if isinstance(item, Obstacle) else Obstacle(item)


def shapes_at(obstacles: Iterable['Obstacle | Shape'], t: float = 0.0,
              detected_at: Sequence[float | None] | None = None) -> list[Shape]:
    """Every obstacle's shape at time t (detected_at[k]: obstacle k's first detection)."""
    items = list(obstacles)
    times = detected_at if detected_at is not None else [None] * len(items)
    return [item if isinstance(item, (Circle, Segment, Polygon))  # a bare shape stands still
            else _as_obstacle(item).at(t, when) for item, when in zip(items, times)]


# ---- ray casting and clearance

def ray_cast_hits(origin: Point, heading: float, angles: Sequence[float] | np.ndarray,
                  obstacles: Sequence['Obstacle | Shape'], t: float = 0.0,
                  range_min: float = 0.0, range_max: float = math.inf,
                  detected_at: Sequence[float | None] | None = None,
                  cull: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(ranges, index): `ray_cast` and, per beam, the obstacle it returns from (-1: none).

    Shapes whose bounding circle lies wholly beyond `cull` [m] (default: range_max) from the
    origin are not cast (they could only give misses).
    """
    if not (range_min >= 0.0 and range_max > range_min):
        raise ValueError(f'range_max: need 0 <= range_min < range_max, got '
                         f'[{range_min}, {range_max}]')
    angles = np.asarray(angles, dtype=float)
    rows, found, hit = _team_hits([origin], [heading], angles,
                                  shapes_at(obstacles, t, detected_at),
                                  range_max if cull is None else cull)
    if not rows:
        return np.full(len(angles), np.inf), np.full(len(angles), -1)
    distances, index = found[0], hit[0]
    index = np.where(distances <= range_max, index, -1)
    ranges = np.where(distances <= range_max, distances, np.inf)
    ranges = np.where(ranges < range_min, -np.inf, ranges)
    return ranges, index


def ray_cast(origin: Point, heading: float, angles: Sequence[float] | np.ndarray,
             obstacles: Sequence['Obstacle | Shape'], t: float = 0.0, range_min: float = 0.0,
             range_max: float = math.inf,
             detected_at: Sequence[float | None] | None = None) -> np.ndarray:
    """Ranges [m] of beams from `origin` at `angles` relative to `heading` (REP 117 coding)."""
    return ray_cast_hits(origin, heading, angles, obstacles, t, range_min, range_max,
                         detected_at)[0]


def clearance(point: Point, obstacles: Sequence['Obstacle | Shape'], t: float = 0.0,
              detected_at: Sequence[float | None] | None = None) -> float:
    """Signed distance [m] from `point` to the nearest obstacle surface (< 0 inside; inf: none)."""
    return min((shape.signed_distance(point) for shape in shapes_at(obstacles, t, detected_at)),
               default=math.inf)


@dataclass(frozen=True)
class RobotBody:
    """The capsule a robot occupies: radius around the segment base_link -> front point."""

    front_offset: float = 0.45  # d [m]
    radius: float = 0.25  # [m] covers the wheels (R = 0.175 m) and the front point

    def __post_init__(self) -> None:
        if not (math.isfinite(self.front_offset) and self.front_offset >= 0.0):
            raise ValueError(f'front_offset: must be >= 0, got {self.front_offset}')
        if not (math.isfinite(self.radius) and self.radius > 0.0):
            raise ValueError(f'radius: must be > 0, got {self.radius}')

    def core(self, state: RobotState) -> tuple[Point, Point]:
        """The capsule's core segment: base_link to the front point."""
        return ((state.x, state.y), state.front_point(self.front_offset))


def body_clearance(state: RobotState, body: RobotBody, obstacles: Sequence['Obstacle | Shape'],
                   t: float = 0.0, detected_at: Sequence[float | None] | None = None) -> float:
    """Gap [m] between the robot's capsule and the nearest obstacle (<= 0: contact; inf: none)."""
    return body_clearances([state], [body], shapes_at(obstacles, t, detected_at))[0]


def body_clearances(states: Sequence[RobotState], bodies: Sequence[RobotBody],
                    shapes: Sequence[Shape]) -> list[float]:
    """`body_clearance` of every robot (states[r], bodies[r]) against the same shapes.

    Bounding circles give lower bounds: only the shapes that could be the nearest are measured
    (in the order of their bounds, until a bound reaches the nearest gap found).
    """
    bounds = [bounding_circle(shape) for shape in shapes]
    gaps = []
    for state, body in zip(states, bodies):
        a, b = body.core(state)
        order = sorted((point_segment_distance(centre, a, b) - radius, k)
                       for k, (centre, radius) in enumerate(bounds))
        best = math.inf
        for bound, k in order:
            if bound >= best:
                break
            best = min(best, shapes[k].segment_distance(a, b))
        gaps.append(best - body.radius)
    return gaps


def robot_circles(states: Mapping[str, RobotState], bodies: Mapping[str, RobotBody]
                  ) -> dict[str, Circle]:
    """Every robot with a finite state as an obstacle for a lidar, by name in sorted order.

    The circle is centred on the middle of base_link -> front point, with radius body radius
    + d/2, so it contains the whole capsule (a slightly larger, conservative outline).
    """
    circles = {}
    for name, state in sorted(states.items()):
        if not state.is_finite():
            continue
        body = bodies[name]
        (ax, ay), (bx, by) = body.core(state)
        circles[name] = Circle((0.5 * (ax + bx), 0.5 * (ay + by)),
                               body.radius + 0.5 * body.front_offset)
    return circles


def check_initial_poses(poses: Mapping[str, RobotState], obstacles: Sequence['Obstacle | Shape'],
                        bodies: RobotBody | Mapping[str, RobotBody] = RobotBody(),
                        t: float = 0.0) -> None:
    """Raise ValueError naming the first robot whose body touches an obstacle at time t."""
    items = [_as_obstacle(item) for item in obstacles]
    for name, state in poses.items():
        body = bodies if isinstance(bodies, RobotBody) else bodies[name]
        a, b = body.core(state)
        for k, item in enumerate(items):
            gap = item.at(t).segment_distance(a, b) - body.radius
            if gap <= 0.0:
                label = item.name or f'obstacles[{k}]'
                raise ValueError(f'{name}: starts touching obstacle {label} (body clearance '
                                 f'{gap:.3f} m, body radius {body.radius:g} m)')


# ---- the field: obstacles plus their first-detection times

@dataclass
class ObstacleField:
    """The obstacles of a run and the only state they carry: when each was first detected.

    Deterministic in lockstep: positions at t depend only on detections recorded at instants
    <= t, and `record_detections` is called with the scans of instant t after every robot's
    scan of t has been cast (an obstacle detected at t starts moving over (t, t+dt]).
    """

    obstacles: tuple[Obstacle, ...]
    detected_at: list[float | None] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.obstacles = tuple(_as_obstacle(item) for item in self.obstacles)
        if not self.detected_at:
            self.detected_at = [None] * len(self.obstacles)
        if len(self.detected_at) != len(self.obstacles):
            raise ValueError(f'detected_at: needs one entry per obstacle '
                             f'({len(self.obstacles)}), got {len(self.detected_at)}')

    def reset(self) -> None:
        """Forget every detection (a new run)."""
        self.detected_at = [None] * len(self.obstacles)

    def shapes(self, t: float) -> list[Shape]:
        """Every obstacle where it is at time t."""
        if not any(item.motion.moves for item in self.obstacles):
            return [item.shape for item in self.obstacles]  # all at rest: where they start
        return shapes_at(self.obstacles, t, self.detected_at)

    def velocities(self, t: float) -> list[Point]:
        return [item.motion.velocity_at(t, when)
                for item, when in zip(self.obstacles, self.detected_at)]

    def scan(self, origin: Point, heading: float, angles: np.ndarray, t: float,
             range_min: float = 0.0, range_max: float = math.inf
             ) -> tuple[np.ndarray, np.ndarray]:
        """(ranges, obstacle index per beam) at time t; does not record detections."""
        return ray_cast_hits(origin, heading, angles, self.shapes(t), 0.0, range_min, range_max)

    @property
    def awaits_detection(self) -> bool:
        """Whether an obstacle still waits for its first detection to start moving."""
        return any(item.motion.start == DETECTION and when is None
                   for item, when in zip(self.obstacles, self.detected_at))

    def record_detections(self, t: float, indices: Iterable[int]) -> None:
        """Obstacles `indices` (-1 ignored) were seen at t: the first time is kept."""
        if all(when is not None for when in self.detected_at):
            return
        indices = np.asarray(indices, dtype=int)
        for k in set(indices[indices >= 0].tolist()):
            if self.detected_at[k] is None:
                self.detected_at[k] = t

    def clearance(self, point: Point, t: float) -> float:
        return clearance(point, self.shapes(t))

    def body_clearance(self, state: RobotState, body: RobotBody, t: float) -> float:
        return body_clearance(state, body, self.shapes(t))


# ---- scans (what sensor_msgs/LaserScan carries) and the simulated sensor

def _measurements(values: np.ndarray, range_min: float, range_max: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`Scan.returns` of scans of these ranges (beams along the last axis), read-only."""
    usable = values
    if (usable == -np.inf).any():
        usable = np.where(usable == -np.inf, range_min, usable)
    with np.errstate(invalid='ignore') if np.isnan(usable).any() else nullcontext():
        valid = (usable >= range_min) & (usable <= range_max)  # False for NaN
    if range_max == math.inf:
        valid &= usable != math.inf
    if not valid.shape[-1]:  # no beams
        nearest = np.full(valid.shape[:-1], -1)
    else:
        nearest = np.where(valid.any(axis=-1),
                           np.argmin(np.where(valid, usable, np.inf), axis=-1), -1)
    usable.setflags(write=False)
    valid.setflags(write=False)
    return usable, valid, nearest


@dataclass(frozen=True)
class Scan:
    """A planar scan from the robot's front point (what sensor_msgs/LaserScan carries).

    Beam k is at angle_min + k angle_increment [rad] relative to the heading (CCW positive);
    ranges [m] are coded as in REP 117 (see the module doc). `values` holds the same ranges as a
    read-only float64 array and `returns` its measurements, both made with the scan (ranges may
    be given as any sequence or array; a scan made by `with_ranges` makes its ranges tuple when
    it is first read).
    """

    angle_min: float  # [rad]
    angle_increment: float  # [rad]
    ranges: tuple[float, ...]  # [m]
    range_min: float = 0.0  # [m]
    range_max: float = math.inf  # [m]

    def __post_init__(self) -> None:
        for name in ('angle_min', 'angle_increment'):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f'{name}: must be finite, got {getattr(self, name)}')
        if not (self.range_min >= 0.0 and self.range_max > self.range_min):
            raise ValueError(f'range_max: need 0 <= range_min < range_max, got '
                             f'[{self.range_min}, {self.range_max}]')
        values = np.array(self.ranges, dtype=float)
        values.flags.writeable = False
        object.__setattr__(self, 'values', values)
        if not isinstance(self.ranges, tuple):
            object.__setattr__(self, 'ranges', tuple(values.tolist()))
        usable, valid, nearest = _measurements(values, self.range_min, self.range_max)
        object.__setattr__(self, '_returns', (usable, valid, int(nearest)))

    @property
    def angles(self) -> np.ndarray:
        """Beam angles [rad] relative to the heading."""
        return self.angle_min + self.angle_increment * np.arange(len(self.values))

    def with_ranges(self, values: np.ndarray,
                    returns: tuple[np.ndarray, np.ndarray, int] | None = None) -> 'Scan':
        """This scan's geometry with other ranges (float64, as many; taken as they are).

        `returns`: their `returns`, when already found.
        """
        values = np.asarray(values, dtype=float)
        if values.flags.writeable:
            values = values.copy()
            values.flags.writeable = False
        if returns is None:
            usable, valid, nearest = _measurements(values, self.range_min, self.range_max)
            returns = (usable, valid, int(nearest))
        scan = object.__new__(Scan)
        vars(scan).update(angle_min=self.angle_min, angle_increment=self.angle_increment,
                          range_min=self.range_min, range_max=self.range_max, values=values,
                          _returns=returns)  # ranges: made when first read (__getattr__)
        return scan

    def __getattr__(self, name: str) -> tuple[float, ...]:
        """`ranges` of a scan made by `with_ranges`: `values` as a tuple, made when first read."""
        if name != 'ranges' or 'values' not in vars(self):
            raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')
        ranges = tuple(self.values.tolist())
        object.__setattr__(self, 'ranges', ranges)
        return ranges

    @property
    def returns(self) -> tuple[np.ndarray, np.ndarray, int]:
        """(ranges, valid, nearest): the measurements of the scan, found with it (read-only).

        ranges: `values` with -inf ("too close", REP 117) read as range_min, the conservative
        reading; valid: the beams that carry a return, finite and within [range_min, range_max]
        (NaN, +inf and finite ranges outside are no measurement); nearest: the beam of the
        nearest valid return (ties: the lowest index), -1 when none.
        """
        return self._returns


def _float32(value: float) -> float:
    return float(np.float32(value))


def as_laser_scan(angle_min: float, angle_increment: float, ranges: np.ndarray,
                  range_min: float, range_max: float) -> Scan:
    """The scan as sensor_msgs/LaserScan carries it: every field rounded to float32.

    The simulated lidar reports this, so that a controller fed by the pure core sees exactly
    what one fed over ROS topics sees.
    """
    return Scan(_float32(angle_min), _float32(angle_increment),
                np.asarray(ranges).astype(np.float32).astype(float),
                _float32(range_min), _float32(range_max))


def _stable_key(name: str) -> int:
    """A robot name as a seed component that is the same in every process (no hash salt)."""
    return zlib.crc32(name.encode('utf-8'))


@dataclass(frozen=True)
class ScanSensor:
    """A simulated lidar at the front point: field of view, beams, range limits, seeded noise.

    A full circle (fov = 2π) has beams at -π + k 2π/beams (no beam twice); a smaller fov spreads
    `beams` beams evenly over [-fov/2, fov/2]. Gaussian range noise of `noise_std` is drawn from
    numpy's default_rng([seed, crc32(robot name), stamp_ns]): the same for the same robot and
    instant in every run and process, independent of the order robots are scanned in.
    """

    fov: float = 2.0 * math.pi  # [rad] in (0, 2π]
    beams: int = 180
    range_min: float = 0.0  # [m]
    range_max: float = 5.0  # [m]
    noise_std: float = 0.0  # [m]
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fov) and 0.0 < self.fov <= 2.0 * math.pi + 1e-12):
            raise ValueError(f'fov: must be in (0, 2π], got {self.fov}')
        if isinstance(self.beams, bool) or not isinstance(self.beams, int) or self.beams < 1:
            raise ValueError(f'beams: must be an integer >= 1, got {self.beams!r}')
        if not (math.isfinite(self.range_min) and self.range_min >= 0.0):
            raise ValueError(f'range_min: must be >= 0, got {self.range_min}')
        if not (self.range_max > self.range_min and not math.isnan(self.range_max)):
            raise ValueError(f'range_max: must be > range_min = {self.range_min}, '
                             f'got {self.range_max}')
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0.0):
            raise ValueError(f'noise_std: must be >= 0, got {self.noise_std}')
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f'seed: must be an integer >= 0, got {self.seed!r}')
        angles = self.angle_min + self.angle_increment * np.arange(self.beams)
        angles.flags.writeable = False
        object.__setattr__(self, 'angles', angles)  # beam angles [rad] from the heading, read-only
        object.__setattr__(self, '_clear', as_laser_scan(  # the scan with nothing within reach
            self.angle_min, self.angle_increment, np.full(self.beams, np.inf), self.range_min,
            self.range_max))

    @property
    def full_circle(self) -> bool:
        return self.fov >= 2.0 * math.pi - 1e-12

    @property
    def angle_min(self) -> float:
        if self.full_circle:
            return -math.pi
        return 0.0 if self.beams == 1 else -0.5 * self.fov

    @property
    def angle_increment(self) -> float:
        if self.full_circle:
            return 2.0 * math.pi / self.beams
        return 0.0 if self.beams == 1 else self.fov / (self.beams - 1)

    def sense(self, shapes: Sequence[Shape], state: RobotState, front_offset: float,
              robot: str = '', stamp_ns: int = 0) -> tuple[Scan, np.ndarray]:
        """(the scan, the obstacle index each beam returns from or -1) of a robot at `state`."""
        return self.sense_team(shapes, [state], [front_offset], [robot], stamp_ns)[0]

    def sense_team(self, shapes: Sequence[Shape], states: Sequence[RobotState],
                   front_offsets: Sequence[float], robots: Sequence[str], stamp_ns: int = 0,
                   unseen: Sequence[int | None] | None = None, with_index: bool = True
                   ) -> list[tuple[Scan, np.ndarray | None]]:
        """`sense` of every robot (states[r], front_offsets[r], robots[r]) in one cast.

        unseen[r]: the index of a shape robot r does not see (its own body), or None. Each
        result is the one `sense` gives that robot alone with that shape left out (the index
        None unless with_index).
        """
        origins = [state.front_point(d) for state, d in zip(states, front_offsets)]
        # noise can bring a return from just beyond range_max into it: cull 10 σ further out
        rows, distances, index = _team_hits(origins, [state.yaw for state in states],
                                            self.angles, shapes,
                                            self.range_max + 10.0 * self.noise_std, unseen,
                                            with_index)
        sensed = [(self._clear, np.full(self.beams, -1) if with_index else None)
                  for _ in states]
        if not rows:
            return sensed
        if self.noise_std > 0.0:
            noise = np.array([
                np.random.default_rng([self.seed, _stable_key(robots[r]), int(stamp_ns)])
                .normal(0.0, self.noise_std, self.beams) for r in rows])
            distances = np.where(np.isfinite(distances),
                                 np.maximum(distances + noise, 0.0), distances)
        seen = distances <= self.range_max
        if with_index:
            index = np.where(seen, index, -1)
        ranges = np.where(seen, distances, np.inf)
        if self.range_min > 0.0:
            ranges = np.where(ranges < self.range_min, -np.inf, ranges)
        rounded = ranges.astype(np.float32).astype(float)  # as sensor_msgs/LaserScan carries it
        rounded.setflags(write=False)  # each scan's values: a row of it
        usable, valid, nearest = _measurements(rounded, self._clear.range_min,
                                               self._clear.range_max)
        for i, r in enumerate(rows):
            scan = self._clear.with_ranges(rounded[i], (usable[i], valid[i], int(nearest[i])))
            sensed[r] = (scan, index[i] if with_index else None)
        return sensed

    def sense_among(self, shapes: Sequence[Shape], bodies: Mapping[str, Circle],
                    states: Sequence[RobotState], front_offsets: Sequence[float],
                    robots: Sequence[str], stamp_ns: int = 0, with_index: bool = True
                    ) -> list[tuple[Scan, np.ndarray | None]]:
        """`sense_team` with the robots' `bodies` (robot_circles) as obstacles, each not its own.

        Each robot named in `bodies` leaves its own body out; the shape indices count the bodies
        after `shapes`, in their order.
        """
        own = {name: len(shapes) + k for k, name in enumerate(bodies)}
        return self.sense_team([*shapes, *bodies.values()], states, front_offsets, robots,
                               stamp_ns, [own.get(name) for name in robots], with_index)
