"""Every example is a test: each shipped config runs through the node graph and keeps its promise.

A config states what it promises in one comment line (docs/running.md, "Scenarios"):

    # expect: in a 6 s run, from t = 2 s: every follower within 0.01 m and 0.2 deg of its slot
    # expect: in a 6 s run, from t = 2 s: a follower more than 0.3 m and 10 deg off its slot

The test runs `formation run CONFIG --duration 6` and holds that run's summary.json to it: the
metrics' transient must be the line's t, and the followers' maximum errors after it must keep
(or, for a controller shown failing, break) the bounds. The node graph must also end where the
pure core ends, bit for bit, and the core layout of a lockstep config record the graph's bag.
"""

from dataclasses import dataclass
from pathlib import Path
import re
import textwrap

import pytest
from rosbags.rosbag2 import Reader
import yaml

from core_support import assert_core_bag_is_the_graphs
from doc_blocks import block_after
from formation_ros.orchestrator.cli import main
from formation_ros.orchestrator.graph import graph_nodes
from formation_ros.scenario import model as scenario_format
from formation_ros.scenario.model import load_scenario
from run_support import CONFIG, Isolated, isolated_environment, REPO, summary

pytestmark = pytest.mark.ros

CONFIGS = sorted(CONFIG.glob('*.yaml'))
NODE_LAYOUT_CONFIG = 'column.yaml'  # also run with one process per node: the smallest team
EXPECT = re.compile(
    r'^# expect: in a (?P<duration>\d+(?:\.\d+)?) s run, from t = (?P<transient>\d+(?:\.\d+)?) '
    r's: (?:(?P<within>every follower within)|a follower more than) '
    r'(?P<separation>\d+(?:\.\d+)?) m and (?P<bearing>\d+(?:\.\d+)?) deg (?:of|off) its slot$',
    flags=re.M)


@dataclass(frozen=True)
class Promise:
    """A config's `# expect:` line."""

    duration: float  # [s] of the run
    transient: float  # [s] the errors count from here
    within: bool  # every follower within the bounds (else: some follower beyond both)
    separation: float  # [m]
    bearing: float  # [deg]


def promise(path: Path) -> Promise:
    """The one `# expect:` line of a scenario file."""
    text = path.read_text()
    found = list(EXPECT.finditer(text))
    assert len(found) == 1, f'{path.name}: needs exactly one line like {EXPECT.pattern!r}'
    match = found[0]
    return Promise(float(match['duration']), float(match['transient']),
                   match['within'] is not None, float(match['separation']),
                   float(match['bearing']))


def assert_kept(promised: Promise, metrics: dict) -> None:
    """The run's follower errors after the transient keep (or break, as promised) the bounds."""
    assert metrics['transient_s'] == pytest.approx(promised.transient), metrics['transient_s']
    worst = {name: (follower['separation_m']['max'], follower['bearing_deg']['max'])
             for name, follower in metrics['followers'].items()}
    assert worst and all(follower['separation_m']['samples'] > 0
                         for follower in metrics['followers'].values())
    if promised.within:
        for name, (separation, bearing) in worst.items():
            assert separation <= promised.separation and bearing <= promised.bearing, (
                name, worst)
    else:
        assert any(separation > promised.separation and bearing > promised.bearing
                   for separation, bearing in worst.values()), worst


def core_final_states(path: Path, duration: float) -> dict[str, list[float]]:
    """Final states of the scenario stepped by the pure core for `duration`."""
    scenario = load_scenario(path).with_overrides(duration=duration)
    last = scenario.simulation().run(scenario.steps)[-1]
    return {name: [s.x, s.y, s.yaw, s.v, s.w] for name, s in last.states.items()}


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def run_config(iso: Isolated, path: Path, layout: str) -> dict:
    """`formation run CONFIG --layout L --duration D` as a user types it; its summary.json."""
    promised = promise(path)
    run_dir = iso.tmp / 'run'
    result, core = iso.formation_while(
        lambda: core_final_states(path, promised.duration), 'run', str(path), '--layout', layout,
        '--duration', f'{promised.duration:g}', '--run-dir', str(run_dir), '--quiet')
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Traceback' not in result.stderr, result.stderr
    data = summary(run_dir)
    assert data['steps'] == round(promised.duration / load_scenario(path).dt)
    assert data['final_states'] == core, 'the node graph differs from the pure core'
    return data


def test_the_shipped_configs_are_all_here() -> None:
    assert {'column.yaml', 'wedge.yaml'} <= {path.name for path in CONFIGS}
    for path in CONFIGS:
        promise(path)


def test_the_documented_expect_lines_are_the_format_read_here() -> None:
    block = block_after(REPO / 'docs' / 'running.md', 'what it promises in one comment line')
    lines = block.text.splitlines()
    assert len(lines) == 2 and all(EXPECT.fullmatch(line) for line in lines), block.text


def test_a_waypoint_leader_gets_its_points_as_x_y_pairs(tmp_path: Path) -> None:
    path = CONFIG / 'column.yaml'
    [leader] = [node for node in graph_nodes(load_scenario(path), tmp_path)
                if node.executable == 'leader']
    points = yaml.safe_load(path.read_text())['robots'][0]['reference']['points']
    assert leader.parameters['reference.waypoints'] == [c for point in points for c in point]
    assert leader.parameters['reference.turn_rate'] == 0.5


@pytest.mark.parametrize('path', CONFIGS, ids=[path.stem for path in CONFIGS])
def test_every_config_runs_composed_and_keeps_its_promise(iso: Isolated, path: Path) -> None:
    data = run_config(iso, path, 'composed')
    assert_kept(promise(path), data['metrics'])
    with Reader(iso.tmp / 'run' / 'bag') as reader:
        counts = {connection.topic: connection.msgcount for connection in reader.connections}
    for robot in load_scenario(path).robots:  # the bag holds every sample of every robot
        assert counts[f'/{robot.name}/odom'] == data['steps'], robot.name
        if robot.mode == 'nn':
            assert counts[f'/{robot.name}/formation/nn_weights'] == data['steps'], robot.name
    if load_scenario(path).clock == 'lockstep':  # the core layout writes the same bag
        core = iso.tmp / 'core'
        assert main(['run', str(path), '--layout', 'core', '--duration',
                     f'{promise(path).duration:g}', '--run-dir', str(core), '--quiet']) == 0
        topics = assert_core_bag_is_the_graphs(iso.tmp / 'run' / 'bag', core / 'bag')
        scenario = load_scenario(path)
        lidars = [robot.name for robot in scenario.lidar_robots()] if scenario.obstacles else []
        assert {'/clock', '/tf', '/formation/scene', *(f'/{robot.name}/odom' for robot in
                scenario.robots), *(f'/{name}/scan' for name in lidars)} <= topics


def test_a_config_runs_with_one_process_per_node_and_keeps_its_promise(iso: Isolated) -> None:
    path = CONFIG / NODE_LAYOUT_CONFIG
    assert_kept(promise(path), run_config(iso, path, 'node')['metrics'])
    assert len(list((iso.tmp / 'run' / 'logs').glob('*.log'))) > 1


def test_the_scenario_formats_example_runs_composed(iso: Isolated) -> None:
    # the example at the top of scenario/model.py, where docs/running.md points
    example = textwrap.dedent(scenario_format.__doc__.split('\n\n')[1])
    assert example.startswith('name: wedge'), example
    path = iso.tmp / 'format_example.yaml'
    path.write_text(example)
    scenario = load_scenario(path)
    run_dir = iso.tmp / 'run'
    result, core = iso.formation_while(
        lambda: core_final_states(path, scenario.duration), 'run', str(path), '--composed',
        '--run-dir', str(run_dir), '--quiet')
    assert result.returncode == 0, result.stdout + result.stderr
    assert summary(run_dir)['final_states'] == core
