"""Robot-robot clearance between body capsules, against hand-computed cases."""

import math

import numpy as np
import pytest

from formation_ros.core.contact import body_cores, capsule_gaps, RobotClearance, segment_distances
from formation_ros.core.geometry import RobotState
from formation_ros.core.obstacles import RobotBody, segment_segment_distance

# (a, b, c, d, distance between segments ab and cd), worked out by hand
SEGMENTS = [
    ((0, 0), (1, 0), (0, 2), (1, 2), 2.0),  # parallel, one above the other
    ((0, 0), (1, 0), (3, 0), (4, 0), 2.0),  # collinear, end to end
    ((0, 0), (2, 0), (1, 0), (3, 0), 0.0),  # collinear, overlapping
    ((0, 0), (2, 2), (0, 2), (2, 0), 0.0),  # crossing in the middle
    ((0, 0), (2, 0), (1, 0), (1, 5), 0.0),  # T: an end on the other segment
    ((0, 0), (2, 0), (1, 1), (1, 5), 1.0),  # T, apart
    ((0, 0), (1, 0), (4, 4), (4, 4), 5.0),  # a segment reduced to a point: 3-4-5
    ((0, 0), (0, 0), (3, 4), (3, 4), 5.0),  # two points
    ((0, 0), (1, 1), (2, 0), (3, -1), math.sqrt(2.0)),  # nearest: endpoint to endpoint
]


def test_segment_distances_match_hand_computed_cases_in_one_call() -> None:
    a, b, c, d, expected = (np.array(column, dtype=float) for column in zip(*SEGMENTS))
    assert segment_distances(a, b, c, d) == pytest.approx(expected, abs=1e-12)
    assert segment_distances(c, d, a, b) == pytest.approx(expected, abs=1e-12)  # symmetric


def test_segment_distances_agree_with_the_scalar_obstacle_code() -> None:
    points = np.random.default_rng(7).uniform(-3.0, 3.0, (500, 4, 2))
    scalar = [segment_segment_distance(*map(tuple, row)) for row in points]
    vector = segment_distances(points[:, 0], points[:, 1], points[:, 2], points[:, 3])
    assert vector == pytest.approx(scalar, abs=1e-12)


def test_capsule_gap_is_the_core_distance_less_both_radii() -> None:
    cores = np.array([[[0.0, 0.0], [0.45, 0.0]]])
    beside = np.array([[[0.0, 1.0], [0.45, 1.0]]])  # 1 m to the left, parallel
    assert capsule_gaps(cores, beside, np.array([0.5])) == pytest.approx(0.5)
    assert capsule_gaps(cores, beside, np.array([1.0])) == pytest.approx(0.0)


def test_body_cores_run_from_base_link_to_the_front_point() -> None:
    states = [RobotState(1.0, 2.0, math.pi / 2), RobotState(0.0, 0.0, 0.0)]
    cores = body_cores(states, np.array([0.45, 0.3]))
    assert cores == pytest.approx(np.array([[[1.0, 2.0], [1.0, 2.45]], [[0, 0], [0.3, 0]]]))


def test_clearance_tracks_the_minimum_its_pair_and_time_and_the_first_contact() -> None:
    body = RobotBody(0.45, 0.25)
    clearance = RobotClearance({'a': body, 'b': body, 'c': body})
    # b is 2 m ahead of a's base_link (gap 2 - 0.45 - 0.5 = 1.05 m); c far off
    clearance.add(0.0, {'a': RobotState(0, 0, 0), 'b': RobotState(2, 0, 0),
                        'c': RobotState(0, 10, 0)})
    assert clearance.minimum.distance == pytest.approx(1.05)
    assert clearance.minimum.pair == ('a', 'b') and not clearance.contact
    # c comes alongside a, 0.4 m to its left: the capsules overlap by 0.1 m
    clearance.add(1.5, {'a': RobotState(0, 0, 0), 'b': RobotState(2, 0, 0),
                        'c': RobotState(0, 0.4, 0)})
    # then right on top of it
    clearance.add(2.0, {'a': RobotState(0, 0, 0), 'b': RobotState(2, 0, 0),
                        'c': RobotState(0, 0, 0)})
    assert clearance.contact
    assert clearance.first_contact.t == 1.5 and clearance.first_contact.pair == ('a', 'c')
    assert clearance.first_contact.distance == pytest.approx(-0.1)
    assert clearance.minimum.distance == pytest.approx(-0.5) and clearance.minimum.t == 2.0
    assert 'CONTACT' in clearance.line() and 'a-c at t = 1.50 s' in clearance.line()
    data = clearance.as_dict()
    assert data['contact'] and data['pair'] == ['a', 'c'] and data['min_m'] == pytest.approx(-0.5)


def test_clearance_measures_only_the_pairs_of_robots_that_reported() -> None:
    body = RobotBody(0.45, 0.25)
    clearance = RobotClearance({'a': body, 'b': body, 'c': body})
    states = {'a': RobotState(0, 0, 0), 'b': RobotState(0, 0, 0), 'c': RobotState(5, 0, 0)}
    clearance.add(0.0, states, ['c'])  # a and b overlap, but only c's pairs are measured
    assert not clearance.contact and clearance.minimum.pair in (('a', 'c'), ('b', 'c'))
    clearance.add(0.1, {'a': RobotState(0, 0, 0), 'b': RobotState(math.nan, 0, 0)}, None)
    assert not clearance.contact  # a non-finite state is not measured; one robot has no pair
    assert clearance.instants == 1
    assert RobotClearance({'a': body}).as_dict() is None
