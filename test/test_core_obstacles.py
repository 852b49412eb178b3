"""Obstacles, ray casting and clearance of formation_ros.core.obstacles."""

import math
import pickle

import numpy as np
import pytest

from formation_ros.core.geometry import RobotState
from formation_ros.core.obstacles import (
    body_clearance, check_initial_poses, Circle, clearance, DETECTION, Motion, Obstacle,
    ObstacleField, Polygon, ray_cast, ray_cast_hits, RobotBody, Scan, ScanSensor, Segment)

SQUARE = Polygon(((1.0, -1.0), (3.0, -1.0), (3.0, 1.0), (1.0, 1.0)))
ANGLES = np.linspace(-math.pi, math.pi, 721)


# ---- circles

def test_ray_hits_a_circle_ahead_at_its_near_surface():
    ranges = ray_cast((0.0, 0.0), 0.0, [0.0, math.pi], [Circle((5.0, 0.0), 1.0)])
    assert ranges[0] == pytest.approx(4.0, abs=1e-12)
    assert ranges[1] == math.inf  # behind the origin: a miss


def test_ray_at_any_heading_and_angle_sees_the_same_world_direction():
    circle = Circle((3.0, 4.0), 0.5)
    direct = ray_cast((0.0, 0.0), 0.0, [math.atan2(4.0, 3.0)], [circle])
    turned = ray_cast((0.0, 0.0), 2.0, [math.atan2(4.0, 3.0) - 2.0], [circle])
    assert direct[0] == pytest.approx(4.5, abs=1e-12)
    assert turned[0] == pytest.approx(4.5, abs=1e-12)


def test_tangent_ray_grazes_a_circle_and_a_slightly_outer_ray_misses():
    circle = Circle((5.0, 1.0), 1.0)  # touches the x axis at (5, 0)
    assert ray_cast((0.0, 0.0), 0.0, [0.0], [circle])[0] == pytest.approx(5.0, abs=1e-12)
    assert ray_cast((0.0, 0.0), 0.0, [-1e-6], [circle])[0] == math.inf


def test_rays_miss_a_circle_off_to_the_side():
    ranges = ray_cast((0.0, 0.0), 0.0, np.linspace(-0.1, 0.1, 21), [Circle((5.0, 3.0), 1.0)])
    assert np.all(ranges == math.inf)


@pytest.mark.parametrize('origin', [(5.0, 0.0), (5.5, 0.2), (6.0, 0.0)])  # centre, in, boundary
def test_origin_inside_or_on_a_circle_reads_zero_on_every_beam(origin):
    ranges = ray_cast(origin, 0.3, ANGLES, [Circle((5.0, 0.0), 1.0)])
    assert np.all(ranges == 0.0)


def test_inside_an_obstacle_reads_too_close_when_range_min_is_positive():
    ranges = ray_cast((5.0, 0.0), 0.0, ANGLES, [Circle((5.0, 0.0), 1.0)], range_min=0.05)
    assert np.all(ranges == -math.inf)


def test_range_limits_follow_rep_117():
    circle = Circle((5.0, 0.0), 1.0)
    assert ray_cast((0.0, 0.0), 0.0, [0.0], [circle], range_max=3.9)[0] == math.inf
    assert ray_cast((0.0, 0.0), 0.0, [0.0], [circle], range_max=4.0)[0] == pytest.approx(4.0)
    assert ray_cast((3.5, 0.0), 0.0, [0.0], [circle], range_min=0.6)[0] == -math.inf


def test_ray_cast_over_many_beams_matches_a_scalar_solution():
    rng = np.random.default_rng(3)
    for _ in range(20):
        circle = Circle(tuple(rng.uniform(-4, 4, 2)), rng.uniform(0.2, 1.5))
        origin = tuple(rng.uniform(-6, 6, 2))
        if circle.signed_distance(origin) <= 0.0:
            continue
        heading = rng.uniform(-math.pi, math.pi)
        ranges = ray_cast(origin, heading, ANGLES, [circle])
        for angle, r in zip(ANGLES[::37], ranges[::37]):
            direction = np.array([math.cos(heading + angle), math.sin(heading + angle)])
            rel = np.asarray(origin) - np.asarray(circle.center)
            b = direction @ rel
            disc = b * b - (rel @ rel - circle.radius ** 2)
            expected = -b - math.sqrt(disc) if disc >= 0.0 and b <= 0.0 else math.inf
            assert r == pytest.approx(expected, abs=1e-9)
            if math.isfinite(r):  # the hit point is on the circle
                hit = np.asarray(origin) + r * direction
                assert circle.signed_distance(tuple(hit)) == pytest.approx(0.0, abs=1e-9)


# ---- segments

def test_ray_hits_a_segment_across_its_path():
    wall = Segment((2.0, -1.0), (2.0, 1.0))
    ranges = ray_cast((0.0, 0.0), 0.0, [0.0, math.atan2(1.0, 2.0), math.atan2(1.01, 2.0),
                                        math.pi], [wall])
    assert ranges[0] == pytest.approx(2.0)
    assert ranges[1] == pytest.approx(math.hypot(2.0, 1.0))  # the end point counts
    assert ranges[2] == math.inf and ranges[3] == math.inf


def test_segment_on_the_ray_line_hits_at_its_near_end_and_contains_the_origin():
    wall = Segment((2.0, 0.0), (4.0, 0.0))
    assert ray_cast((0.0, 0.0), 0.0, [0.0], [wall])[0] == pytest.approx(2.0)
    assert ray_cast((0.0, 0.0), 0.0, [math.pi], [wall])[0] == math.inf
    assert ray_cast((3.0, 0.0), 0.0, [0.0, math.pi], [wall]).tolist() == [0.0, 0.0]


def test_segment_parallel_to_the_ray_is_missed():
    assert ray_cast((0.0, 0.0), 0.0, [0.0], [Segment((1.0, 0.5), (3.0, 0.5))])[0] == math.inf


# ---- polygons

def test_ray_hits_the_near_edge_and_corner_of_a_polygon():
    ranges = ray_cast((0.0, 0.0), 0.0, [0.0, math.atan2(1.0, 1.0), math.atan2(1.0, 0.99)],
                      [SQUARE])
    assert ranges[0] == pytest.approx(1.0)
    assert ranges[1] == pytest.approx(math.sqrt(2.0))  # exactly at the corner (1, 1)
    assert ranges[2] == math.inf


def test_origin_inside_a_polygon_reads_zero():
    assert np.all(ray_cast((2.0, 0.0), 1.0, ANGLES, [SQUARE]) == 0.0)
    assert np.all(ray_cast((1.0, 0.0), 1.0, ANGLES, [SQUARE]) == 0.0)  # on an edge


def test_concave_polygon_is_seen_through_its_notch():
    u_shape = Polygon(((0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (2.0, 3.0), (2.0, 1.0), (1.0, 1.0),
                       (1.0, 3.0), (0.0, 3.0)))
    ranges = ray_cast((1.5, 5.0), -math.pi / 2, [0.0], [u_shape])  # straight down the notch
    assert ranges[0] == pytest.approx(4.0)
    assert not u_shape.contains((1.5, 2.0)) and u_shape.contains((0.5, 2.0))


def test_nearest_of_several_obstacles_wins_and_is_named():
    ranges, index = ray_cast_hits((0.0, 0.0), 0.0, [0.0, 0.5 * math.pi],
                                  [Circle((6.0, 0.0), 1.0), SQUARE, Segment((-1, 3), (1, 3))])
    assert ranges.tolist() == pytest.approx([1.0, 3.0])
    assert index.tolist() == [1, 2]


# ---- clearance and bodies

def test_clearance_is_signed_distance_to_the_nearest_surface():
    obstacles = [Circle((0.0, 0.0), 1.0), SQUARE, Segment((-5.0, 5.0), (5.0, 5.0))]
    assert clearance((-3.0, 0.0), obstacles) == pytest.approx(2.0)
    assert clearance((0.5, 0.0), obstacles) == pytest.approx(-0.5)  # inside the circle
    assert clearance((2.0, 0.25), obstacles) == pytest.approx(-0.75)  # inside the square
    assert clearance((0.0, 4.0), obstacles) == pytest.approx(1.0)  # the wall
    assert clearance((0.0, 0.0), []) == math.inf


def test_body_clearance_is_the_gap_of_the_capsule_rear_axle_to_front_point():
    body = RobotBody(front_offset=0.45, radius=0.25)
    circle = [Circle((2.0, 0.0), 0.5)]
    # heading at it: the front point (0.45, 0) is nearest
    assert body_clearance(RobotState(0.0, 0.0, 0.0), body, circle) == pytest.approx(
        2.0 - 0.5 - 0.45 - 0.25)
    # passing it side-on: the capsule's side
    beside = RobotState(1.8, -1.5, 0.0)
    assert body_clearance(beside, body, circle) == pytest.approx(1.5 - 0.5 - 0.25)
    wall = [Segment((-1.0, 1.0), (1.0, 1.0))]
    assert body_clearance(RobotState(0.0, 0.0, math.pi / 2), body, wall) == pytest.approx(
        1.0 - 0.45 - 0.25)
    assert body_clearance(RobotState(-0.5, 0.0, 0.0), body, [SQUARE]) == pytest.approx(
        1.5 - 0.45 - 0.25)
    assert body_clearance(RobotState(2.0, 0.0, 0.0), body, [SQUARE]) < -0.25  # inside


def test_body_clearance_of_a_segment_crossing_a_polygon_is_negative():
    body = RobotBody(front_offset=3.0, radius=0.1)
    assert body_clearance(RobotState(0.5, 0.0, 0.0), body, [SQUARE]) <= -0.1


def test_robot_body_rejects_bad_values():
    with pytest.raises(ValueError, match='radius'):
        RobotBody(radius=0.0)
    with pytest.raises(ValueError, match='front_offset'):
        RobotBody(front_offset=-0.1)


def test_initial_poses_inside_or_touching_an_obstacle_name_the_robot():
    obstacles = [Obstacle(Circle((3.0, 0.0), 0.5), name='rock'), SQUARE]
    clear = {'robot1': RobotState(-2.0, 0.0, 0.0), 'robot2': RobotState(0.0, 3.0, 0.0)}
    check_initial_poses(clear, obstacles)
    with pytest.raises(ValueError, match=r'^robot3: starts touching obstacle rock'):
        check_initial_poses({**clear, 'robot3': RobotState(1.9, 0.0, 0.0)}, obstacles)
    with pytest.raises(ValueError, match=r'^robot4: .*obstacles\[1\]'):
        check_initial_poses({'robot4': RobotState(0.5, 0.0, 0.0)}, obstacles,
                            {'robot4': RobotBody(0.45, 0.1)})


# ---- validation

@pytest.mark.parametrize('radius', [0.0, -1.0, math.nan, math.inf])
def test_circle_rejects_a_non_positive_or_non_finite_radius(radius):
    with pytest.raises(ValueError, match=r'^radius: must be > 0'):
        Circle((0.0, 0.0), radius)


def test_shapes_reject_bad_points():
    with pytest.raises(ValueError, match=r'^center: must be finite'):
        Circle((math.nan, 0.0), 1.0)
    with pytest.raises(ValueError, match=r'^b: segment has zero length'):
        Segment((1.0, 2.0), (1.0, 2.0))
    with pytest.raises(ValueError, match=r'^a: must be a point'):
        Segment((1.0,), (1.0, 2.0))


@pytest.mark.parametrize('vertices, match', [
    (((0, 0), (1, 0)), '>= 3 distinct vertices, got 2'),
    (((0, 0), (1, 0), (0, 0)), '>= 3 distinct vertices, got 2'),
    (((0, 0), (1, 1), (2, 2)), 'zero area'),
    (((0, 0), (1, 0), (1, 0), (0, 1)), r'vertices\[2\]: repeats vertex 1'),
    (((0, 0), (2, 2), (2, 0), (0, 2)), 'self-intersecting'),  # a bow tie
    (((0, 0), (math.inf, 0), (0, 1)), r'vertices\[1\]: must be finite'),
])
def test_degenerate_polygons_are_rejected(vertices, match):
    with pytest.raises(ValueError, match=match):
        Polygon(vertices)


def test_polygon_drops_a_repeated_closing_vertex():
    closed = Polygon(((0, 0), (1, 0), (1, 1), (0, 0)))
    assert closed.vertices == ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0))
    assert closed.area == pytest.approx(0.5)


@pytest.mark.parametrize('kwargs, match', [
    ({'velocity': (math.nan, 0.0)}, 'velocity: must be finite'),
    ({'start': -1.0}, 'start: must be >= 0'),
    ({'start': 'later'}, "start: must be a time >= 0 or 'detection'"),
    ({'duration': 0.0}, 'duration: must be > 0'),
])
def test_motion_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Motion(**kwargs)


# ---- moving obstacles

def test_timed_motion_is_a_function_of_t():
    rock = Obstacle(Circle((0.0, 0.0), 0.5), Motion((1.0, -0.5), start=2.0, duration=3.0))
    assert rock.at(0.0).center == (0.0, 0.0)
    assert rock.at(2.0).center == (0.0, 0.0)
    assert rock.at(3.5).center == pytest.approx((1.5, -0.75))
    assert rock.at(5.0).center == pytest.approx((3.0, -1.5))
    assert rock.at(99.0).center == pytest.approx((3.0, -1.5))  # stopped after `duration`
    assert rock.motion.velocity_at(4.0) == (1.0, -0.5) and rock.motion.velocity_at(6.0) == (0, 0)


def test_motion_on_detection_waits_for_the_detection_time():
    rock = Obstacle(Polygon(((0, 0), (1, 0), (1, 1))), Motion((0.0, 2.0), start=DETECTION))
    assert rock.at(10.0).vertices == rock.shape.vertices  # never detected: at rest
    assert rock.at(4.0, detected_at=3.0).vertices[0] == pytest.approx((0.0, 2.0))
    assert rock.at(2.0, detected_at=3.0).vertices[0] == (0.0, 0.0)


def test_field_records_the_first_detection_only_and_moves_from_it():
    field = ObstacleField((Obstacle(Circle((3.0, 0.0), 0.5), Motion((0.0, 1.0), DETECTION)),
                           Obstacle(Circle((0.0, 9.0), 0.5), Motion((1.0, 0.0), DETECTION))))
    sensor = ScanSensor(range_max=4.0)
    state = RobotState(-1.0, 0.0, 0.0)
    for t in (0.0, 0.5):
        _, index = sensor.sense(field.shapes(t), state, 0.45)
        field.record_detections(t, index)
    assert field.detected_at == [0.0, None]  # the far one is beyond range_max
    assert field.awaits_detection  # the far one (the world's lidars keep casting for it)
    assert field.shapes(1.5)[0].center == pytest.approx((3.0, 1.5))
    assert field.shapes(1.5)[1].center == (0.0, 9.0)
    assert field.velocities(1.0) == [(0.0, 1.0), (0.0, 0.0)]
    field.record_detections(2.0, [1])
    assert not field.awaits_detection
    assert not ObstacleField((Obstacle(Circle((3.0, 0.0), 0.5), Motion((0.0, 1.0), 2.0)),
                              Circle((0.0, 9.0), 0.5))).awaits_detection  # timed, static
    field.reset()
    assert field.detected_at == [None, None] and field.shapes(1.5)[0].center == (3.0, 0.0)


# ---- the simulated sensor

def test_sensor_beams_cover_the_field_of_view_like_a_laser_scan():
    full = ScanSensor(beams=360)
    assert full.angle_min == -math.pi and full.angle_increment == pytest.approx(math.pi / 180)
    assert full.angles[-1] < math.pi  # no beam twice
    front = ScanSensor(fov=math.radians(180), beams=181)
    assert front.angles[0] == pytest.approx(-math.pi / 2)
    assert front.angles[-1] == pytest.approx(math.pi / 2)


def test_sensor_scans_from_the_front_point_and_codes_ranges():
    sensor = ScanSensor(fov=math.pi, beams=3, range_min=0.1, range_max=5.0)
    scan, index = sensor.sense([Circle((3.0, 0.0), 0.5)], RobotState(0.0, 0.0, 0.0), 0.45)
    assert isinstance(scan, Scan)
    assert scan.ranges == pytest.approx((math.inf, 3.0 - 0.5 - 0.45, math.inf))
    assert index.tolist() == [-1, 0, -1]
    assert scan.angles.tolist() == pytest.approx([-math.pi / 2, 0.0, math.pi / 2])


def test_sensor_noise_is_seeded_by_robot_and_instant_only():
    sensor = ScanSensor(beams=90, noise_std=0.02, seed=7)
    shapes = [Circle((2.0, 0.0), 0.5), SQUARE.translated(0.0, 3.0)]
    state = RobotState(0.0, 0.0, 0.1)
    first, _ = sensor.sense(shapes, state, 0.45, 'robot2', 10_000_000)
    again, _ = sensor.sense(shapes, state, 0.45, 'robot2', 10_000_000)
    other, _ = sensor.sense(shapes, state, 0.45, 'robot3', 10_000_000)
    clean, _ = ScanSensor(beams=90).sense(shapes, state, 0.45)
    assert first == again and first != other
    noisy = np.array(first.ranges)
    exact = np.array(clean.ranges)
    hits = np.isfinite(exact)
    assert np.array_equal(np.isfinite(noisy), hits)  # misses stay misses
    assert 0.01 < np.std(noisy[hits] - exact[hits]) < 0.03


@pytest.mark.parametrize('kwargs, match', [
    ({'fov': 0.0}, 'fov'), ({'fov': 7.0}, 'fov'), ({'beams': 0}, 'beams'),
    ({'beams': 2.5}, 'beams'), ({'range_min': -1.0}, 'range_min'),
    ({'range_max': 0.0}, 'range_max'), ({'noise_std': -0.1}, 'noise_std'), ({'seed': -1}, 'seed'),
])
def test_sensor_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=f'^{match}:'):
        ScanSensor(**kwargs)


def test_a_sensed_scan_makes_its_ranges_tuple_when_first_read():
    scan, _ = ScanSensor(beams=8).sense([Circle((2.0, 0.0), 0.5)], RobotState(0.0, 0.0, 0.0),
                                        0.45)
    assert 'ranges' not in vars(scan)  # nothing read it yet
    eager = Scan(scan.angle_min, scan.angle_increment, tuple(scan.values.tolist()),
                 scan.range_min, scan.range_max)
    assert scan == eager and repr(scan) == repr(eager) and hash(scan) == hash(eager)
    assert scan.ranges is scan.ranges and scan.ranges[4] == 1.0499999523162842
    assert pickle.loads(pickle.dumps(scan)) == eager
    with pytest.raises(AttributeError, match='intensities'):
        scan.intensities
