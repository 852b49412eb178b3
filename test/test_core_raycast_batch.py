"""One cast for a whole team (ScanSensor.sense_team, body_clearances) against robot by robot.

Every robot's scan of a team cast must be bit-identical to its own `sense` and to the per-shape
reference of test_core_raycast, whatever the other robots see: random poses and scenes (circles,
segments, polygons, origins on and in shapes, grid-aligned tangents and edge-on walls), noise,
range_min > 0, a small field of view, other robots' bodies as obstacles (each robot's own left
out). The team's body clearances must equal the nearest shape's segment_distance less the radius.
"""

import math

import numpy as np
import pytest
from test_core_raycast import boundary_point, random_shape, reference_sense

from formation_ros.core.geometry import RobotState
from formation_ros.core.obstacles import (
    body_clearance, body_clearances, robot_circles, RobotBody, ScanSensor)

SENSORS = [ScanSensor(range_max=4.0), ScanSensor(beams=90, range_min=0.3, range_max=3.0,
                                                 noise_std=0.05, seed=4),
           ScanSensor(fov=1.0, beams=15, range_min=0.1, range_max=5.0, noise_std=0.02),
           ScanSensor(beams=8, range_max=math.inf)]


def random_team(seed: int):
    """(shapes, states, names): 1-6 robots, some with their front point on or in a shape."""
    rng = np.random.default_rng(seed)
    grid = rng.random() < 0.3
    shapes = [random_shape(rng, grid) for _ in range(rng.integers(0, 6))]
    states = []
    for _ in range(rng.integers(1, 7)):
        heading = (float(rng.integers(8)) * math.pi / 4.0 if grid
                   else float(rng.uniform(-math.pi, math.pi)))
        if shapes and rng.random() < 0.3:
            front = boundary_point(rng, shapes[rng.integers(len(shapes))])
        else:
            front = tuple(rng.uniform(-5.0, 5.0, 2).tolist())
        states.append(RobotState(front[0] - 0.45 * math.cos(heading),
                                 front[1] - 0.45 * math.sin(heading), heading))
    return shapes, states, [f'robot{k + 1}' for k in range(len(states))]


def assert_scan_equal(got, want):
    (scan, index), (ref_scan, ref_index) = got, want
    assert scan == ref_scan
    assert scan.values.tobytes() == ref_scan.values.tobytes()  # signed zeros too
    assert not scan.values.flags.writeable
    assert index.tolist() == ref_index.tolist()


@pytest.mark.parametrize('sensor', SENSORS, ids=['plain', 'noisy', 'small_fov', 'no_max'])
def test_a_team_cast_equals_each_robot_cast_alone(sensor):
    for seed in range(150):
        shapes, states, names = random_team(seed)
        stamp = 10_000_000 * seed
        team = sensor.sense_team(shapes, states, [0.45] * len(states), names, stamp)
        assert len(team) == len(states)
        for got, state, name in zip(team, states, names):
            alone = sensor.sense(shapes, state, 0.45, name, stamp)
            assert_scan_equal(got, alone)
            ranges, index = reference_sense(sensor, shapes, state, name, stamp)
            assert got[0].ranges == ranges and got[1].tolist() == index.tolist()


@pytest.mark.parametrize('sensor', SENSORS[:2], ids=['plain', 'noisy'])
def test_a_team_cast_with_robot_bodies_leaves_each_robot_its_own_out(sensor):
    bodies = {}
    for seed in range(150):
        shapes, states, names = random_team(seed)
        bodies = {name: RobotBody() for name in names}
        by_name = dict(zip(names, states))
        circles = robot_circles(by_name, bodies)
        team = sensor.sense_among(shapes, circles, states, [0.45] * len(states), names, seed,
                                  with_index=False)
        for (scan, index), state, name in zip(team, states, names):
            assert index is None
            others = [circle for robot, circle in circles.items() if robot != name]
            alone, _ = sensor.sense(shapes + others, state, 0.45, name, seed)
            assert scan == alone and scan.values.tobytes() == alone.values.tobytes()


def test_a_robot_sees_exactly_what_it_sees_alone_in_a_crowded_scene():
    """Robots of one team seeing different shapes: their columns stay their own."""
    shapes, states, names = random_team(7)
    sensor = SENSORS[0]
    rng = np.random.default_rng(3)
    for _ in range(200):
        states = [RobotState(*rng.uniform(-6.0, 6.0, 2), float(rng.uniform(-math.pi, math.pi)))
                  for _ in range(5)]
        team = sensor.sense_team(shapes, states, [0.45] * 5, names[:1] * 5)
        for got, state in zip(team, states):
            assert_scan_equal(got, sensor.sense(shapes, state, 0.45, names[0]))


def test_team_clearances_equal_the_nearest_shape_gap():
    for seed in range(300):
        shapes, states, _ = random_team(seed)
        bodies = [RobotBody(0.45, 0.1 + 0.05 * (k % 4)) for k in range(len(states))]
        gaps = body_clearances(states, bodies, shapes)
        for gap, state, body in zip(gaps, states, bodies):
            a, b = body.core(state)
            nearest = min((shape.segment_distance(a, b) for shape in shapes), default=math.inf)
            assert gap == nearest - body.radius
            assert gap == body_clearance(state, body, shapes)
