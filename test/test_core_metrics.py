"""The end-of-run verdict: tolerance, the errors once in the slot, robot-robot contact."""

import math

import pytest

from formation_ros.core.contact import RobotClearance
from formation_ros.core.geometry import RobotState
from formation_ros.core.metrics import FormationMetrics, Tolerance
from formation_ros.core.obstacles import RobotBody

DEG = math.radians(1.0)


def test_tolerance_defaults_and_refuses_non_positive_or_non_finite_values() -> None:
    assert (Tolerance().separation, Tolerance().bearing) == (0.5, math.radians(30.0))
    assert str(Tolerance()) == '0.5 m / 30°'
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match='separation: must be a finite number > 0'):
            Tolerance(separation=bad)
        with pytest.raises(ValueError, match='bearing: must be a finite number > 0'):
            Tolerance(bearing=bad)


def test_a_follower_far_off_before_the_transient_is_out_of_tolerance() -> None:
    # in its slot at 1 s, 1.3 m off at 2 s, back at 3 s: all before the transient (10 s), so the
    # post-transient columns are perfect; the held ones are not
    metrics = FormationMetrics(10.0)
    for t, errors in ((0.0, (0.8, 0.0)), (1.0, (0.01, 0.5 * DEG)), (2.0, (1.3, 5 * DEG)),
                      (3.0, (0.0, 0.0)), (10.0, (0.0, 0.0)), (12.0, (0.0, 0.0))):
        metrics.add_follower('robot2', t, errors)
    stats = metrics.followers['robot2']
    assert stats.separation.peak == 0.0 and stats.separation.count == 2
    assert stats.in_slot == 1.0
    assert stats.held_separation.peak == 1.3 and stats.held_separation.peak_t == 2.0
    (violation,) = metrics.violations()
    assert (violation.robot, violation.error, violation.value, violation.t) == (
        'robot2', 'separation', 1.3, 2.0)
    assert not metrics.within_tolerance
    table = metrics.table()
    assert 'robot2 separation error 1.300 m at t = 2.00 s' in table
    assert 'OUT OF TOLERANCE (0.5 m / 30°)' in table
    data = metrics.as_dict()
    assert data['held']['robot2']['in_slot_s'] == 1.0
    assert data['held']['robot2']['separation_m']['max'] == 1.3
    assert data['verdict']['violations'] == [{'robot': 'robot2', 'error': 'separation',
                                              'value': 1.3, 'unit': 'm', 't_s': 2.0}]


def test_a_follower_never_in_its_slot_is_judged_after_the_transient() -> None:
    # 0.9 m off at the start, approaching: never in the band before the transient, within the
    # tolerance after it
    metrics = FormationMetrics(2.0)
    for t, sep in ((0.0, 0.9), (1.0, 0.7), (2.0, 0.3), (3.0, 0.2)):
        metrics.add_follower('robot2', t, (sep, 0.0))
    assert metrics.within_tolerance and metrics.followers['robot2'].in_slot is None
    assert metrics.as_dict()['held']['robot2']['from_s'] == 2.0
    assert 'never' in metrics.table() and 'verdict: within tolerance' in metrics.table()
    # one that never settles and stays out after the transient fails
    metrics.add_follower('robot3', 0.0, (0.0, 40 * DEG))
    metrics.add_follower('robot3', 2.5, (0.0, 35 * DEG))
    (violation,) = metrics.violations()
    assert (violation.robot, violation.error, violation.t) == ('robot3', 'bearing', 2.5)
    assert violation.value == pytest.approx(35 * DEG)
    assert 'robot3 bearing error 35.00° at t = 2.50 s' in metrics.verdict()


def test_a_scenario_tolerance_changes_the_verdict_and_the_settle_band() -> None:
    metrics = FormationMetrics(5.0, tolerance=Tolerance(0.02, 10 * DEG))
    metrics.add_follower('robot2', 0.0, (0.03, 0.0))  # outside a band tightened to 0.02 m
    assert metrics.followers['robot2'].in_slot is None
    metrics.add_follower('robot2', 1.0, (0.01, 0.0))
    metrics.add_follower('robot2', 2.0, (0.03, 0.0))
    assert metrics.followers['robot2'].in_slot == 1.0
    assert [v.error for v in metrics.violations()] == ['separation']
    assert 'first t within 0.02 m / 2°' in metrics.table()


def test_bodies_that_touch_fail_the_verdict_naming_the_pair_and_time() -> None:
    body = RobotBody(0.45, 0.25)
    metrics = FormationMetrics(0.0, clearance=RobotClearance({'robot1': body, 'robot2': body}))
    metrics.add_follower('robot2', 0.0, (0.0, 0.0))
    metrics.clearance.add(0.0, {'robot1': RobotState(0, 0, 0), 'robot2': RobotState(0, 3, 0)})
    assert metrics.within_tolerance
    metrics.clearance.add(4.2, {'robot1': RobotState(0, 0, 0), 'robot2': RobotState(0.2, 0, 0)})
    assert not metrics.within_tolerance and metrics.violations() == []
    assert 'bodies of robot1 and robot2 touch at t = 4.20 s' in metrics.verdict()
    assert metrics.as_dict()['verdict']['contact'] is True


def test_the_approach_to_the_slot_is_not_judged_even_after_the_transient() -> None:
    # overshoots to 0.7 m after the transient while forming, then settles and holds
    metrics = FormationMetrics(0.5)
    for t, sep in ((0.0, 0.3), (0.8, 0.7), (1.3, 0.04), (2.0, 0.2)):
        metrics.add_follower('robot3', t, (sep, 0.0))
    assert metrics.followers['robot3'].in_slot == 1.3 and metrics.within_tolerance
    assert metrics.followers['robot3'].separation.peak == 0.7  # the transient's column shows it
    assert metrics.as_dict()['held']['robot3']['separation_m']['max'] == 0.2
