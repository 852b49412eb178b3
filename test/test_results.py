"""orchestrator.results without ROS: the lockstep clearances measured in batches."""

import math
import random

from formation_ros.core.contact import RobotClearance
from formation_ros.core.geometry import RobotState
from formation_ros.core.obstacles import RobotBody
from formation_ros.orchestrator.results import ClearanceBatch

BODIES = {'robot1': RobotBody(0.45, 0.25), 'robot2': RobotBody(0.3, 0.2),
          'robot3': RobotBody(0.45, 0.25), 'robot4': RobotBody(0.0, 0.3)}


def team_states(rng: random.Random, k: int) -> dict[str, RobotState]:
    """Robots in a 3 m square (touching at times); one of them lost or non-finite at times."""
    states = {name: RobotState(rng.uniform(0, 3), rng.uniform(0, 3), rng.uniform(-4, 4))
              for name in BODIES}
    if k % 7 == 3:
        states['robot2'] = RobotState(math.nan, 1.0, 0.0)
    if k % 11 == 5:
        del states['robot3']
    if k % 13 == 0:
        states = {'robot4': states['robot4']}  # nothing to measure
    return states


def test_a_batch_keeps_the_figures_of_every_instant_measured_alone() -> None:
    rng = random.Random(7)
    alone, batch = RobotClearance(dict(BODIES)), RobotClearance(dict(BODIES))
    batches = ClearanceBatch(batch)
    for k in range(2 * ClearanceBatch.BATCH + 37):
        t, states = 0.01 * k, team_states(rng, k)
        alone.add(t, states)
        batches.add(t, states)
        states.clear()  # a caller's dict, used again
    batches.flush()
    assert alone.first_contact is not None and alone.minimum.distance < 0.0
    assert (batch.minimum, batch.first_contact, batch.instants) == (
        alone.minimum, alone.first_contact, alone.instants)


def test_the_first_contact_and_the_first_of_equal_gaps_are_kept() -> None:
    apart = {'robot1': RobotState(0.0, 0.0, 0.0), 'robot3': RobotState(5.0, 0.0, 0.0)}
    touching = {'robot1': RobotState(0.0, 0.0, 0.0), 'robot3': RobotState(0.0, 0.5, 0.0)}
    bodies = {name: BODIES[name] for name in ('robot1', 'robot3')}
    alone, batch = RobotClearance(dict(bodies)), RobotClearance(dict(bodies))
    batches = ClearanceBatch(batch)
    for t, states in [(0.0, apart), (0.1, touching), (0.2, apart), (0.3, touching)]:
        alone.add(t, states)
        batches.add(t, states)
    batches.flush()
    assert batch.first_contact.t == 0.1 and batch.minimum.t == 0.1
    assert (batch.minimum, batch.first_contact, batch.instants) == (
        alone.minimum, alone.first_contact, alone.instants)
