"""The ray casting of core.obstacles (all beams and shapes at once) against a per-shape reference.

`reference_*` below is the algorithm the package used before it cast every shape at once: each
shape cast on its own (all beams), the nearest shape per beam taken with argmin. The package must
give bit-identical ranges and the same obstacle indices over random and degenerate scenes.
"""

import math
import zlib

import numpy as np
import pytest

from formation_ros.core.geometry import RobotState
from formation_ros.core.obstacles import (
    _beam_turns, _sector, bounding_circle, Circle, Polygon, ray_cast_hits, ScanSensor, Segment,
    Shape)


# ---- the reference: one shape at a time

def reference_segments(origin, directions, starts, ends):
    """Nearest hit of every ray on any of the segments starts -> ends; inf when none."""
    dx, dy = directions[:, 0:1], directions[:, 1:2]
    ex, ey = (ends - starts)[:, 0][None, :], (ends - starts)[:, 1][None, :]
    wx, wy = (starts[:, 0] - origin[0])[None, :], (starts[:, 1] - origin[1])[None, :]
    den = dx * ey - dy * ex
    with np.errstate(divide='ignore', invalid='ignore'):
        t = (wx * ey - wy * ex) / den
        u = (wx * dy - wy * dx) / den
    hit = (den != 0.0) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
    distances = np.where(hit, t, np.inf)
    collinear = (den == 0.0) & (wx * dy - wy * dx == 0.0)
    if np.any(collinear):
        t_a = wx * dx + wy * dy
        t_b = (wx + ex) * dx + (wy + ey) * dy
        near = np.where((t_a <= 0.0) != (t_b <= 0.0), 0.0, np.minimum(t_a, t_b))
        near = np.where(near >= 0.0, near, np.inf)
        distances = np.where(collinear, near, distances)
    return distances.min(axis=1)


def reference_shape(shape, origin, directions):
    """Distance along each direction to the first hit on one shape, inf when it misses."""
    if isinstance(shape, Circle):
        ox, oy = origin[0] - shape.center[0], origin[1] - shape.center[1]
        c = ox * ox + oy * oy - shape.radius * shape.radius
        if c <= 0.0:
            return np.zeros(len(directions))
        b = directions[:, 0] * ox + directions[:, 1] * oy
        disc = b * b - c
        t = -b - np.sqrt(np.maximum(disc, 0.0))
        return np.where((disc >= 0.0) & (b <= 0.0), t, np.inf)
    if isinstance(shape, Segment):
        return reference_segments(origin, directions, np.array([shape.a]), np.array([shape.b]))
    if shape.contains(origin):
        return np.zeros(len(directions))
    starts = np.array(shape.vertices)
    return reference_segments(origin, directions, starts, np.roll(starts, -1, axis=0))


def reference_ray_cast_hits(origin, heading, angles, shapes, range_min=0.0, range_max=math.inf,
                            cull=None):
    world = heading + np.asarray(angles, dtype=float)
    directions = np.stack((np.cos(world), np.sin(world)), axis=1)
    reach = range_max if cull is None else cull

    def bound(shape):
        centre, radius = bounding_circle(shape)
        return math.hypot(origin[0] - centre[0], origin[1] - centre[1]) - radius

    near = [(k, shape) for k, shape in enumerate(shapes) if bound(shape) <= reach]
    if not near:
        return np.full(len(directions), np.inf), np.full(len(directions), -1)
    if len(near) == 1:
        (k, shape), = near
        distances, index = reference_shape(shape, origin, directions), np.full(len(directions), k)
    else:
        all_hits = np.stack([reference_shape(shape, origin, directions) for _, shape in near])
        nearest = np.argmin(all_hits, axis=0)
        distances = all_hits[nearest, np.arange(len(directions))]
        index = np.array([k for k, _ in near])[nearest]
    index = np.where(distances <= range_max, index, -1)
    ranges = np.where(distances <= range_max, distances, np.inf)
    ranges = np.where(ranges < range_min, -np.inf, ranges)
    return ranges, index


# ---- scenes

def random_shape(rng: np.random.Generator, grid: bool) -> Shape:
    """A circle, segment or convex/concave polygon; on a 0.5 m grid when `grid` (exact ties)."""
    def point():
        p = rng.uniform(-4.0, 4.0, 2)
        return tuple((np.round(2.0 * p) / 2.0 if grid else p).tolist())

    kind = rng.integers(4)
    if kind == 0:
        radius = 0.5 * rng.integers(1, 4) if grid else rng.uniform(0.05, 2.0)
        return Circle(point(), radius)
    if kind == 1:
        a = point()
        b = a
        while b == a:
            b = point() if rng.random() < 0.8 else (a[0] + 1e-9, a[1])  # nearly zero length
        return Segment(a, b)
    if kind == 2 or grid:  # an axis-aligned rectangle: edges parallel to beams at 0, π/2
        x, y = point()
        w, h = (0.5 * rng.integers(1, 5, 2)).tolist()
        return Polygon(((x, y), (x + w, y), (x + w, y + h), (x, y + h)))
    centre = rng.uniform(-4.0, 4.0, 2)
    count = rng.integers(3, 8)
    phases = np.sort(rng.uniform(0.0, 2.0 * math.pi, count))
    radii = rng.uniform(0.3, 2.0, count)  # star-shaped about its centre: simple, maybe concave
    vertices = [(float(centre[0] + r * math.cos(a)), float(centre[1] + r * math.sin(a)))
                for r, a in zip(radii, phases)]
    try:
        return Polygon(vertices)
    except ValueError:  # collinear or nearly coincident vertices
        return random_shape(rng, grid)


def boundary_point(rng: np.random.Generator, shape: Shape) -> tuple[float, float]:
    """A point on the shape's boundary (a vertex, an end, or a point of the circle)."""
    if isinstance(shape, Circle):
        return (shape.center[0] + shape.radius, shape.center[1])
    if isinstance(shape, Segment):
        return shape.a if rng.random() < 0.5 else (0.5 * (shape.a[0] + shape.b[0]),
                                                   0.5 * (shape.a[1] + shape.b[1]))
    return shape.vertices[rng.integers(len(shape.vertices))]


def random_scene(seed: int):
    rng = np.random.default_rng(seed)
    grid = rng.random() < 0.4
    shapes = [random_shape(rng, grid) for _ in range(rng.integers(0, 7))]
    if shapes and rng.random() < 0.25:
        origin = boundary_point(rng, shapes[rng.integers(len(shapes))])
    elif grid:
        origin = tuple((np.round(rng.uniform(-5.0, 5.0, 2) * 2.0) / 2.0).tolist())
    else:
        origin = tuple(rng.uniform(-5.0, 5.0, 2).tolist())
    heading = 0.0 if grid else float(rng.uniform(-math.pi, math.pi))
    beams = int(rng.choice([1, 2, 8, 45, 180, 360]))
    angles = -math.pi + 2.0 * math.pi / beams * np.arange(beams)
    if grid:  # beams along the grid's lines and diagonals
        angles = np.arange(beams) * (math.pi / 4.0)
    range_min = float(rng.choice([0.0, 0.0, 0.1, 1.0]))
    range_max = float(rng.choice([math.inf, 4.0, 2.5, rng.uniform(range_min + 0.01, 6.0)]))
    return shapes, origin, heading, angles, range_min, range_max


def assert_same(got, want):
    (ranges, index), (ref_ranges, ref_index) = got, want
    assert ranges.dtype == ref_ranges.dtype and ranges.tobytes() == ref_ranges.tobytes()
    assert index.tolist() == ref_index.tolist()


@pytest.mark.parametrize('seed', range(600))
def test_ray_cast_hits_equals_the_per_shape_reference(seed):
    shapes, origin, heading, angles, range_min, range_max = random_scene(seed)
    assert_same(ray_cast_hits(origin, heading, angles, shapes, range_min=range_min,
                              range_max=range_max),
                reference_ray_cast_hits(origin, heading, angles, shapes, range_min, range_max))
    # no culling at all: every shape is cast
    assert_same(ray_cast_hits(origin, heading, angles, shapes, range_min=range_min,
                              range_max=range_max, cull=math.inf),
                reference_ray_cast_hits(origin, heading, angles, shapes, range_min, range_max,
                                        cull=math.inf))


DEGENERATE = [
    # tangent: the beam at 0 grazes the circle's bottom
    ([Circle((3.0, 1.0), 1.0)], (0.0, 0.0)),
    # origin on a circle, on a polygon's vertex and edge, on a segment's end and middle
    ([Circle((1.0, 0.0), 1.0)], (0.0, 0.0)),
    ([Polygon(((0.0, 0.0), (2.0, 0.0), (2.0, 2.0)))], (0.0, 0.0)),
    ([Polygon(((-1.0, 0.0), (2.0, 0.0), (2.0, 2.0)))], (0.0, 0.0)),
    ([Segment((0.0, 0.0), (2.0, 0.0))], (0.0, 0.0)),
    ([Segment((-1.0, 0.0), (2.0, 0.0))], (0.0, 0.0)),
    # segments on the beam's line (edge-on), before, behind and around the origin
    ([Segment((1.0, 0.0), (3.0, 0.0)), Segment((-3.0, 0.0), (-1.0, 0.0))], (0.0, 0.0)),
    # parallel walls and a tiny one, overlapping shapes with equal hits (first shape wins)
    ([Segment((1.0, 1.0), (3.0, 1.0)), Segment((1.0, -1.0), (3.0, -1.0)),
      Segment((2.0, 0.0), (2.0 + 1e-12, 0.0))], (0.0, 0.0)),
    ([Polygon(((1.0, -1.0), (3.0, -1.0), (3.0, 1.0), (1.0, 1.0))), Segment((1.0, -2.0),
      (1.0, 2.0)), Circle((2.0, 0.0), 1.0)], (0.0, 0.0)),
    ([Circle((2.0, 0.0), 1.0), Polygon(((1.0, -1.0), (3.0, -1.0), (3.0, 1.0), (1.0, 1.0)))],
     (1.0, 0.0)),
    # a hit at exactly range_max, and nothing at all
    ([Circle((5.0, 0.0), 1.0)], (0.0, 0.0)),
    ([], (0.0, 0.0)),
]


@pytest.mark.parametrize('shapes, origin', DEGENERATE)
@pytest.mark.parametrize('range_min, range_max', [(0.0, math.inf), (0.0, 4.0), (0.5, 4.0)])
def test_degenerate_scenes_equal_the_reference(shapes, origin, range_min, range_max):
    for beams in (1, 4, 8, 360):
        angles = np.arange(beams) * (2.0 * math.pi / beams)
        for heading in (0.0, math.pi / 2.0, -math.pi, 0.3):
            assert_same(ray_cast_hits(origin, heading, angles, shapes, range_min=range_min,
                                      range_max=range_max),
                        reference_ray_cast_hits(origin, heading, angles, shapes, range_min,
                                                range_max))


def reference_sense(sensor, shapes, state, robot, stamp_ns):
    """ScanSensor.sense over the reference cast: (float32-rounded ranges, obstacle indices)."""
    distances, index = reference_ray_cast_hits(state.front_point(0.45), state.yaw, sensor.angles,
                                               shapes, cull=sensor.range_max
                                               + 10.0 * sensor.noise_std)
    if sensor.noise_std > 0.0:
        rng = np.random.default_rng([sensor.seed, zlib.crc32(robot.encode()), stamp_ns])
        noise = rng.normal(0.0, sensor.noise_std, len(distances))
        distances = np.where(np.isfinite(distances), np.maximum(distances + noise, 0.0),
                             distances)
    seen = distances <= sensor.range_max
    ranges = np.where(seen, distances, np.inf)
    ranges = np.where(ranges < sensor.range_min, -np.inf, ranges)
    return tuple(ranges.astype(np.float32).astype(float).tolist()), np.where(seen, index, -1)


@pytest.mark.parametrize('seed', range(200))
def test_noisy_scans_equal_the_reference(seed):
    """ScanSensor.sense (culling 10 σ beyond range_max, seeded noise, float32) on random scenes."""
    shapes, origin, heading, _, range_min, range_max = random_scene(seed)
    sensor = ScanSensor(beams=180, range_min=range_min, range_max=min(range_max, 5.0),
                        noise_std=0.05 * (seed % 3), seed=seed)
    state = RobotState(origin[0] - 0.45 * math.cos(heading), origin[1] - 0.45 * math.sin(heading),
                       heading)
    scan, index = sensor.sense(shapes, state, 0.45, 'robot2', 10_000_000 * seed)
    ranges, ref_index = reference_sense(sensor, shapes, state, 'robot2', 10_000_000 * seed)
    assert scan.ranges == ranges
    assert np.array(scan.ranges).tobytes() == np.array(ranges).tobytes()  # signed zeros too
    assert index.tolist() == ref_index.tolist()


# ---- sectors: each beam is cast only on the shapes whose bounding circle it can meet

def sector_beams(origin, heading, angles, shape):
    """The beams `_sector` casts on a shape, as a set of beam indices."""
    turns, order, widest = _beam_turns(np.asarray(angles, dtype=float).tobytes())
    centre, radius = bounding_circle(shape)
    gap = math.hypot(origin[0] - centre[0], origin[1] - centre[1]) - radius
    return {int(order[p]) for start, stop in _sector(turns, widest, origin, heading,
                                                     (centre, radius), gap)
            for p in range(start, stop)}


TWELVE = -math.pi + np.arange(12) * (math.pi / 6.0)  # beam k at -π + k π/6


def test_a_sector_holds_the_beams_between_the_tangents_and_wraps():
    # seen from the origin the disc spans ±π/6 about 0: beams 5-7, the tangents included,
    # a sector that wraps at 0 = 2π (the beams' angles mod 2π)
    assert sector_beams((0.0, 0.0), 0.0, TWELVE, Circle((2.0, 0.0), 1.0)) == {5, 6, 7}
    # behind the robot (about ±π) and turned: the same three beams about the centre's direction
    assert sector_beams((0.0, 0.0), 0.0, TWELVE, Circle((-2.0, 0.0), 1.0)) == {11, 0, 1}
    assert sector_beams((1.0, 1.0), math.pi / 2.0, TWELVE, Circle((1.0, 3.0), 1.0)) == {5, 6, 7}
    # a polygon: the sector of its bounding circle (centroid (2, 0), radius √2: ±45°)
    assert sector_beams((0.0, 0.0), 0.0, TWELVE, Polygon(
        ((1.0, -1.0), (3.0, -1.0), (3.0, 1.0), (1.0, 1.0)))) == {5, 6, 7}


def test_a_sector_is_every_beam_from_inside_or_on_the_bounding_circle():
    every = set(range(12))
    assert sector_beams((0.0, 0.0), 0.3, TWELVE, Circle((1.0, 0.0), 1.0)) == every  # on it
    assert sector_beams((0.5, 0.0), 0.3, TWELVE, Circle((1.0, 0.0), 1.0)) == every  # in it
    wall = Segment((-1.0, 0.0), (1.0, 0.0))  # bounding circle: centre (0, 0), radius 1
    assert sector_beams((0.0, 1.0), 0.0, TWELVE, wall) == every


def stress_scene(seed: int):
    """Shapes about the ±π wrap, behind, exactly tangent to beams, origins on bounding circles."""
    rng = np.random.default_rng(1000 + seed)
    heading = float(rng.choice([0.0, math.pi, -math.pi, math.pi / 2.0,
                                rng.uniform(-math.pi, math.pi)]))
    beams = int(rng.choice([1, 2, 12, 180]))
    fov = float(rng.choice([2.0 * math.pi, 2.0 * math.pi, 1.0, 3.0]))
    angles = (-math.pi + 2.0 * math.pi / beams * np.arange(beams) if fov > 6.0
              else np.linspace(-0.5 * fov, 0.5 * fov, beams))
    origin = tuple(rng.uniform(-2.0, 2.0, 2).tolist())
    shapes = []
    for _ in range(rng.integers(1, 6)):
        # towards a beam (often the one at ±π), at a distance that puts a beam on a tangent
        beam = float(angles[rng.integers(beams)] if rng.random() < 0.5 else math.pi)
        distance = float(rng.uniform(0.5, 4.0))
        direction = heading + beam + float(rng.choice([0.0, 0.5, -0.5])) * (
            2.0 * math.pi / max(beams, 2))
        centre = (origin[0] + distance * math.cos(direction),
                  origin[1] + distance * math.sin(direction))
        if rng.random() < 0.5:  # a disc tangent to the beam at `beam` + one increment
            offset = 2.0 * math.pi / max(beams, 2)
            radius = distance * abs(math.sin(offset)) or 0.3
            shapes.append(Circle(centre, min(radius, 0.9 * distance)))
        else:
            shape = random_shape(rng, False)
            (cx, cy), _ = bounding_circle(shape)
            shapes.append(shape.translated(centre[0] - cx, centre[1] - cy)
                          if not isinstance(shape, Circle)
                          else Circle(centre, min(shape.radius, 0.9 * distance)))
    if rng.random() < 0.3:  # the origin on one shape's bounding circle
        (cx, cy), radius = bounding_circle(shapes[rng.integers(len(shapes))])
        phase = float(rng.choice([0.0, math.pi / 2.0, rng.uniform(0.0, 2.0 * math.pi)]))
        origin = (cx + radius * math.cos(phase), cy + radius * math.sin(phase))
    return shapes, origin, heading, angles


@pytest.mark.parametrize('seed', range(300))
def test_scenes_that_stress_the_sectors_equal_the_reference(seed):
    shapes, origin, heading, angles = stress_scene(seed)
    for range_min, range_max in ((0.0, math.inf), (0.1, 3.0)):
        assert_same(ray_cast_hits(origin, heading, angles, shapes, range_min=range_min,
                                  range_max=range_max, cull=math.inf),
                    reference_ray_cast_hits(origin, heading, angles, shapes, range_min,
                                            range_max, cull=math.inf))
    fov = float(angles[-1] - angles[0]) if len(angles) > 1 else 0.5
    sensor = ScanSensor(fov=2.0 * math.pi if len(angles) > 1 and fov > 6.0 else fov,
                        beams=len(angles), range_min=0.05, range_max=3.5,
                        noise_std=0.03 * (seed % 2), seed=seed)
    state = RobotState(origin[0] - 0.45 * math.cos(heading),
                       origin[1] - 0.45 * math.sin(heading), heading)
    scan, index = sensor.sense(shapes, state, 0.45, 'robot3', 20_000_000 * seed)
    ranges, ref_index = reference_sense(sensor, shapes, state, 'robot3', 20_000_000 * seed)
    assert np.array(scan.ranges).tobytes() == np.array(ranges).tobytes()
    assert index.tolist() == ref_index.tolist()


def test_no_beams_and_beams_that_are_not_numbers_equal_the_reference():
    shapes = [Circle((1.0, 0.0), 0.5), Polygon(((2.0, 2.0), (3.0, 2.0), (3.0, 3.0))),
              Segment((-1.0, -1.0), (-2.0, -1.0))]
    ranges, index = ray_cast_hits((0.0, 0.0), 0.3, [], shapes)
    assert ranges.shape == index.shape == (0,)
    with np.errstate(invalid='ignore'):
        for angles in ([math.nan, 0.0], [math.inf, 1.0], [0.0, 2.0 * math.pi + 1.0, -40.0]):
            for origin in ((0.0, 0.0), (1.0, 0.0)):  # outside every shape, on the disc
                assert_same(ray_cast_hits(origin, 0.3, angles, shapes, range_max=10.0),
                            reference_ray_cast_hits(origin, 0.3, angles, shapes, 0.0, 10.0))
