"""`formation run --layout core`: the graph's bag, metrics and exit codes without ROS."""

import json
from pathlib import Path
import subprocess
import sys

import pytest
import yaml

from core_support import assert_core_bag_is_the_graphs
from formation_ros.orchestrator.bench import generated_team
from formation_ros.orchestrator.cli import main
from formation_ros.orchestrator.core_run import run_core
from formation_ros.orchestrator.results import RunOptions
from formation_ros.scenario.model import load_scenario
from run_support import CONFIG, Isolated, isolated_environment, summary


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def pair(iso: Isolated, config: str, name: str, duration: float = 0.2) -> Path:
    """A leader and one follower of `config`, as a short scenario file."""
    team = generated_team(load_scenario(CONFIG / config), 2)
    path = iso.tmp / f'{name}.yaml'
    path.write_text(yaml.safe_dump({**team.data, 'duration': duration}))
    return path


def assert_same_bag(iso: Isolated, scenario: Path, name: str) -> set[str]:
    """A composed lockstep run and a core run of `scenario` record the same bag; its topics."""
    graph, core = iso.tmp / f'{name}_graph', iso.tmp / f'{name}_core'
    result = iso.formation('run', str(scenario), '--composed', '--run-dir', str(graph),
                           '--quiet')
    assert result.returncode == 0, result.stderr
    assert main(['run', str(scenario), '--layout', 'core', '--run-dir', str(core),
                 '--quiet']) == 0
    topics = assert_core_bag_is_the_graphs(graph / 'bag', core / 'bag')
    graph_summary, core_summary = summary(graph), summary(core)
    assert core_summary['metrics'] == graph_summary['metrics']
    assert core_summary['final_states'] == graph_summary['final_states']
    return topics


@pytest.mark.ros
def test_the_core_layout_of_robots_with_their_own_odom_frames_writes_the_graphs_bytes(
        iso: Isolated) -> None:
    # their controllers read the odometry through its frame, the follower its leader's
    # formation/state through one more quaternion: the core must not use the world state as is
    path = pair(iso, 'wedge.yaml', 'origins')
    data = yaml.safe_load(path.read_text())
    for robot, origin in zip(data['robots'], ({'x': 2.0, 'y': -1.0, 'yaw_deg': 90.0},
                                              {'x': -3.0, 'y': 0.5, 'yaw_deg': -30.0})):
        robot['odom_origin'] = origin
    path.write_text(yaml.safe_dump(data))
    assert '/robot2/formation/state' in assert_same_bag(iso, path, 'origins')


def test_the_core_layout_never_imports_rclpy(tmp_path: Path) -> None:
    code = (f'import sys\nfrom formation_ros.orchestrator.cli import main\n'
            f'code = main(["run", {str(CONFIG / "wedge_obstacles.yaml")!r}, "--layout", "core", '
            f'"--duration", "0.05", "--run-dir", {str(tmp_path / "run")!r}, "--quiet"])\n'
            f'print(code, "rclpy" in sys.modules)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.stdout.split()[-2:] == ['0', 'False'], result.stderr
    assert (tmp_path / 'run' / 'bag' / 'metadata.yaml').is_file()


def test_the_core_layout_exits_3_out_of_tolerance_and_2_on_what_needs_the_graph(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    strict = tmp_path / 'strict.yaml'
    strict.write_text((CONFIG / 'wedge.yaml').read_text()
                      + 'tolerance: {separation: 0.0001, bearing_deg: 0.01}\n')
    assert main(['run', str(strict), '--layout', 'core', '--duration', '0.5', '--no-record',
                 '--run-dir', str(tmp_path / 'strict'), '--quiet']) == 3
    assert 'OUT OF TOLERANCE' in capsys.readouterr().err
    assert main(['run', str(CONFIG / 'wedge.yaml'), '--layout', 'core', '--netns',
                 '--run-dir', str(tmp_path / 'netns'), '--quiet']) == 2
    assert '--netns: a property of the node graph' in capsys.readouterr().err
    external = tmp_path / 'external.yaml'
    external.write_text((CONFIG / 'wedge.yaml').read_text().replace(
        '  - name: robot2  # F1\n', '  - name: robot2  # F1\n    plant: external\n'))
    assert main(['run', str(external), '--layout', 'core', '--run-dir',
                 str(tmp_path / 'external'), '--quiet']) == 2
    assert 'robots[1].plant' in capsys.readouterr().err
    assert not (tmp_path / 'netns').exists() and not (tmp_path / 'external').exists()


def test_a_core_run_is_the_team_simulation_in_lockstep_and_keeps_its_scenario(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    scenario = load_scenario(CONFIG / 'wedge.yaml').with_overrides(duration=0.5)
    result = run_core(scenario.with_overrides(clock='realtime'),  # the core runs it in lockstep
                      RunOptions(layout='core', run_dir=tmp_path / 'run', progress=False))
    assert result.scenario.clock == 'lockstep'
    simulation = scenario.simulation()
    records = simulation.run(scenario.steps)
    assert result.steps == len(records) == 50
    assert result.final_states == records[-1].states
    assert load_scenario(result.bag / 'scenario.yaml').data == scenario.data
    written = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert written['metrics'] == json.loads(json.dumps(result.metrics.as_dict()))
    assert written['clock'] == 'lockstep' and written['layout'] == 'core'
    assert written['lockstep_window'] is None  # no clock to lead
    main(['run', str(CONFIG / 'wedge.yaml'), '--layout', 'core', '--clock', 'realtime',
          '--duration', '0.1', '--no-record', '--run-dir', str(tmp_path / 'rt'), '--quiet'])
    assert ', lockstep, the pure core, no ROS,' in capsys.readouterr().out
