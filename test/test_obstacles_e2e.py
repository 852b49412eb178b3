"""End to end, through real nodes: the wedge among static and moving obstacles (Paper 1 §V-B).

The node graph (obstacles world, obstacle_sensor per robot, avoiding followers) must compute what
the pure core computes, bit for bit, through every obstacle: the paper's law among moving
obstacles, whose followers touch and exit 3, runs the whole graph here (test_examples holds every
shipped config's graph to the core for 6 s). The core's record of a run then gives the clearances
and errors at every instant: of that run, and of each shipped obstacle scene with its own law
(the NN controllers' included). test_core_avoidance covers the paper's law among static ones.
"""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from core_support import core_records
from formation_ros.core.metrics import slot_errors
from formation_ros.core.team import StepRecord
from formation_ros.scenario.model import load_scenario
from run_support import CONFIG, Isolated, isolated_environment, summary

pytestmark = pytest.mark.ros
RETURN_BOUND = (0.05, math.radians(2.0))  # [m, rad] within the slot after the last obstacle
BACK_BY = 25.5  # [s] every follower is back in its slot from here to the end (27 s)
MANEUVER_BOUND = {'bounded': (1.2, math.radians(25.0)),  # [m, rad] worst error while avoiding
                  'paper': (2.5, math.radians(120.0))}  # the paper's set point is unbounded


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def with_avoidance(iso: Isolated, config: str, law: str, s_d: float) -> Path:
    data = yaml.safe_load((CONFIG / config).read_text())
    data['defaults']['avoidance'] = {'law': law, 's_d': s_d}
    path = iso.tmp / f'{law}_{config}'
    path.write_text(yaml.safe_dump(data))
    return path


SHIPPED = ('wedge_obstacles.yaml', 'wedge_moving_obstacles.yaml', 'wedge_nn_obstacles.yaml',
           'wedge_nn_moving_obstacles.yaml')  # unknown dynamics (issue 5): the NN controllers
CASES = [(config, 'bounded', 1.5) for config in SHIPPED]  # each config's own law
CASES += [('wedge_moving_obstacles.yaml', 'paper', 2.0)]


def graph_agrees_with_the_core(iso: Isolated, path: Path) -> list[StepRecord]:
    """The core's record of the scenario, once the node graph's run has ended where it ends."""
    scenario = load_scenario(path)
    run_dir = iso.tmp / 'run'
    result, records = iso.formation_while(
        lambda: scenario.simulation().run(scenario.steps), 'run', str(path),
        '--composed', '--quiet', '--run-dir', str(run_dir), timeout=600)
    # the paper's unbounded set point drives F1 and F2 into each other (16.5-16.7 s)
    assert result.returncode == 3, result.stderr
    assert 'bodies of robot2 and robot3 touch at t = 16.' in result.stderr
    final = {name: [s.x, s.y, s.yaw, s.v, s.w] for name, s in records[-1].states.items()}
    assert summary(run_dir)['final_states'] == final, 'the node graph differs from the core'
    return records


@pytest.mark.parametrize('config, law, s_d', CASES)
def test_followers_avoid_every_obstacle_and_return_to_their_slots(
        iso: Isolated, config: str, law: str, s_d: float) -> None:
    if law == 'paper':
        scenario_path = with_avoidance(iso, config, law, s_d)
        records = graph_agrees_with_the_core(iso, scenario_path)
    else:
        scenario_path = CONFIG / config
        assert yaml.safe_load(scenario_path.read_text())['defaults']['avoidance'] == {
            'law': law, 's_d': s_d}
        records = core_records(scenario_path)
    scenario = load_scenario(scenario_path)
    assert scenario.followers()
    for robot in scenario.robots:
        assert min(r.clearances[robot.name] for r in records) > 0.0, robot.name
    for robot in scenario.followers():
        errors = np.abs([slot_errors(r.states[robot.leader], r.states[robot.name], robot.slot,
                                     robot.model.front_offset) for r in records])
        back = errors[round(BACK_BY / scenario.dt):]
        assert np.all(back < RETURN_BOUND), (robot.name, back.max(axis=0))
        maneuver = errors[round(scenario.transient / scenario.dt):].max(axis=0)  # start-up over
        assert np.all(maneuver < MANEUVER_BOUND[law]), (robot.name, maneuver)
    shifted = [r.outputs['robot2'].avoiding for r in records]
    assert any(shifted), 'F1 never bent its set point: the obstacles missed the formation'


def test_other_robots_are_obstacles_only_when_the_sensor_says_so(iso: Isolated) -> None:
    data = yaml.safe_load((CONFIG / 'wedge_obstacles.yaml').read_text())
    data.update(duration=2.0, sensor={**data['sensor'], 'see_robots': True})
    path = iso.tmp / 'see_robots.yaml'
    path.write_text(yaml.safe_dump(data))
    # composed: the layouts carry the same nodes (test_orchestrator_e2e holds them bit-identical)
    result = iso.formation('run', str(path), '--composed', '--no-record', '--quiet',
                           '--run-dir', str(iso.tmp / 'run'))
    assert result.returncode == 0, result.stderr
    scenario = load_scenario(path)
    records = scenario.simulation().run(scenario.steps)
    final = {name: [s.x, s.y, s.yaw, s.v, s.w] for name, s in records[-1].states.items()}
    assert summary(iso.tmp / 'run')['final_states'] == final
    assert records[0].outputs['robot2'].obstacle_range < 2.0  # F1 sees the leader
    blind = load_scenario(CONFIG / 'wedge_obstacles.yaml').simulation().run(1)
    assert blind[0].outputs['robot2'].obstacle_range == math.inf
