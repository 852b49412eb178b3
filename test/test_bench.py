"""`formation bench` keeps working: a tiny run of every layout (timings are not asserted)."""

import json
import math
from pathlib import Path
import re
import signal
import subprocess
import sys

import pytest

from formation_ros.core.contact import RobotClearance
from formation_ros.core.timing import seconds
from formation_ros.orchestrator import bench
from formation_ros.orchestrator.bench import generated_team, median_measured, with_steal
from formation_ros.orchestrator.cli import main
from formation_ros.orchestrator.options import BENCH_LAYOUTS
from formation_ros.orchestrator.processes import process_limit
from formation_ros.scenario.model import load_scenario, Scenario
from run_support import BIN, CONFIG, finish, Isolated, isolated_environment, stop, wait_for

pytestmark = pytest.mark.ros
TICKS_MS = 50  # a few of /proc/stat's 10 ms ticks, shared by the machine's CPUs


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def test_bench_prints_saves_and_keeps_every_layout_and_team_size(iso: Isolated) -> None:
    out, runs = iso.tmp / 'bench.json', iso.tmp / 'runs'
    result = iso.formation('bench', '--robots', '1', '3', '--repeats', '1', '--duration', '0.2',
                           '--lockstep-window', '2', '--json', str(out), '--out', str(runs))
    assert result.returncode == 0, result.stderr
    rows = json.loads(out.read_text())
    assert [(row['layout'], row['robots']) for row in rows] == [
        (layout, n) for n in (1, 3) for layout in BENCH_LAYOUTS]
    assert all(row['real_time_factor'] > 0 and row['steps'] == 20 for row in rows)
    for row in rows:  # the machine's, from /proc; a core run shorter than its tick has none
        if row['layout'] == 'core' and row['steal_percent'] is None:
            assert row['steps'] * row['wall_ms_per_step'] < TICKS_MS
        else:
            assert 0 <= row['steal_percent'] <= 100
    graph = [row for row in rows if row['layout'] != 'core']
    assert all(row['rss_mb'] > 0 and row['wall_ms_p99'] >= row['wall_ms_p50'] for row in graph)
    assert all(row['core_ratio'] > 0 for row in graph)  # against the core timed before each run
    assert all(row['startup_s'] > 0 and row['shutdown_s'] > 0 for row in graph)  # per-run cost
    core = [row for row in rows if row['layout'] == 'core']
    assert all(row['core_ratio'] is None and row['startup_s'] is None for row in core)
    assert all(heading in result.stdout for heading in ('RTF', 'p99 ms', 'steal %', 'x core',
                                                        'start s', 'stop s'))
    for robots in (1, 3):  # the recorder's drawing, timed over the composed run's bag
        assert re.search(rf'^{robots} robots, what the recorder draws per step: TF [0-9.]+ us '
                         r'of CPU \([0-9.]+ % of a composed step\), the scene and paths -?[0-9.]+'
                         r' us', result.stdout, flags=re.M), result.stdout
    assert_only_progress(result.stdout, result.stderr)
    assert_runs_kept(runs)


def assert_runs_kept(runs: Path) -> None:
    """--out keeps each graph run with its logs and summary (the core layout's run has none)."""
    kept = sorted(path.name for path in runs.iterdir())
    assert kept == sorted(f'wedge_{n}_{layout}0' for n in (1, 3)
                          for layout in BENCH_LAYOUTS if layout != 'core')
    composed = (runs / 'wedge_3_composed0' / 'logs' / 'orchestrator.log').read_text()
    assert '[robot1.plant]: waiting for /robot1/wheel_torques' in composed
    robot = runs / 'wedge_3_robot0' / 'logs'
    assert '[robot2.follower]: waiting for' in (robot / 'robot2.log').read_text()
    assert all((runs / run / 'summary.json').is_file() for run in kept)


def assert_only_progress(stdout: str, stderr: str) -> None:
    """The table on stdout, one progress line per row on stderr, and no node's log line."""
    for text in (stdout, stderr):
        assert '[INFO]' not in text and 'waiting for' not in text, text
    assert stderr.splitlines() and all(line.endswith(': done') for line in stderr.splitlines())


def test_bench_realtime_reports_the_timing_of_each_layout(iso: Isolated) -> None:
    out = iso.tmp / 'realtime.json'
    result = iso.formation('bench', '--realtime', '--robots', '2', '--duration', '1.5',
                           '--layouts', 'composed', 'robot', '--json', str(out))
    assert result.returncode == 0, result.stderr
    rows = json.loads(out.read_text())
    assert [(row['layout'], row['robots']) for row in rows] == [('composed', 2), ('robot', 2)]
    for row in rows:
        assert row['instants'] > 2 * 50  # two robots answered for at least 0.5 s at 100 Hz
        assert 0 <= row['jitter_ms_p50'] <= row['jitter_ms_p99'] <= row['jitter_ms_max']
        assert 0 < row['latency_ms_p50'] <= row['latency_ms_p99'] <= row['latency_ms_max']
        assert 0 <= row['steal_percent'] <= 100 and row['core_ms_per_step'] > 0
    assert 'jitter p50/p99/max ms' in result.stdout
    assert_only_progress(result.stdout, result.stderr)


def test_generated_teams_start_in_formation() -> None:
    base = load_scenario(CONFIG / 'wedge.yaml')
    team = generated_team(base, 7)
    assert [robot.leader for robot in team.robots] == [
        None, 'robot1', 'robot1', 'robot2', 'robot3', 'robot1', 'robot2']
    first = team.simulation().run(1)[0]
    for robot in team.followers():
        output = first.outputs[robot.name]
        assert abs(output.separation - robot.slot.separation) < 1e-9
    with pytest.raises(ValueError, match='--robots'):
        generated_team(base, 0)


@pytest.mark.parametrize('robots', [10, 20])
def test_generated_teams_keep_their_bodies_apart_through_the_turn(robots: int) -> None:
    # 14 s: past the wedge's 90° turn (2-12 s), where two chains of 10 at ±120° collided
    team = generated_team(load_scenario(CONFIG / 'wedge.yaml').with_overrides(duration=14.0),
                          robots)
    clearance = RobotClearance(team.bodies())
    for record in team.simulation().run(team.steps):
        clearance.add(seconds(record.stamp_ns), record.states)
    assert clearance.minimum.distance > 0.25, clearance.line()
    assert max(len(chain(team, robot.name)) for robot in team.robots) <= 6  # short chains


def chain(team: Scenario, name: str) -> list[str]:
    """The robots from `name` up to the formation leader."""
    names = [name]
    while team.robot(names[-1]).leader is not None:
        names.append(team.robot(names[-1]).leader)
    return names


def test_steal_is_unmeasured_when_no_clock_tick_passed(monkeypatch: pytest.MonkeyPatch) -> None:
    ticks = iter([(3, 1000), (3, 1000), (3, 1000), (5, 1100)])
    monkeypatch.setattr(bench, 'machine_cpu_ticks', lambda: next(ticks))
    assert math.isnan(with_steal(lambda: None)[1])
    assert with_steal(lambda: None)[1] == pytest.approx(2.0)
    assert median_measured([math.nan, 4.0, 1.0, math.nan]) == 2.5
    assert math.isnan(median_measured([math.nan]))


@pytest.mark.parametrize('options, named', [
    (['--repeats', '0'], '--repeats: must be >= 1, got 0'),
    (['--robots', '0'], '--robots: must be >= 1, got 0'),
    (['--duration', 'nan'], '--duration: must be a finite number > 0'),
    (['--layouts', 'core', 'fast'], "--layouts: invalid choice: 'fast'"),
])
def test_a_bench_it_cannot_run_exits_2_naming_the_option(
        capsys: pytest.CaptureFixture, options: list[str], named: str) -> None:
    with pytest.raises(SystemExit) as exited:
        main(['bench', *options])
    assert exited.value.code == 2 and named in capsys.readouterr().err


def test_a_team_the_robot_layout_cannot_start_is_refused_before_any_layout_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    limit, _ = process_limit()
    code = main(['bench', '--robots', '3', str(limit + 1), '--layouts', 'core', 'composed',
                 'robot', '--repeats', '1', '--duration', '0.05', '--out', str(tmp_path / 'out')])
    said = capsys.readouterr()
    assert code == 2
    assert f'{limit + 1} processes (--layout robot)' in said.err
    assert '--ignore-process-limit' in said.err
    assert said.out == '' and not (tmp_path / 'out').exists()  # not even the core ran


def test_a_bench_stopped_by_ctrl_c_prints_and_saves_the_rows_done_and_exits_130(
        iso: Isolated) -> None:
    out, log = iso.tmp / 'bench.json', iso.tmp / 'bench.log'
    process = iso.start_logged([str(BIN / 'formation'), 'bench', str(CONFIG / 'column.yaml'),
                                '--layouts', 'core', 'composed', 'robot', '--repeats', '1',
                                '--duration', '60', '--json', str(out)], log)
    try:  # the composed run has begun: its nodes log into its own run directory
        wait_for(lambda: 'column core: done' in log.read_text(), 60.0, 'the core row')
        process.send_signal(signal.SIGINT)
        code = finish(process, 60.0).returncode
    finally:
        stop(process)
    said = log.read_text()
    assert code == 130, said[-2000:]
    assert 'formation: stopped by SIGINT; every node was stopped' in said
    assert re.search(r'^core +3 +6000 ', said, flags=re.M) and '\ncomposed ' not in said, said
    assert [row['layout'] for row in json.loads(out.read_text())] == ['core']


# `formation bench ARGS` with Ctrl-C coming while it times the recorder's drawing (its last step).
INTERRUPTED_WHILE_IT_DRAWS = """
import os, signal, sys
from formation_ros import entry
entry.install(entry.INTERRUPTED_EXIT_CODE)
from formation_ros.orchestrator import bench, cli
drawing_costs = bench.drawing_costs
def interrupted(*args):
    os.kill(os.getpid(), signal.SIGINT)
    return drawing_costs(*args)
bench.drawing_costs = interrupted
sys.argv = ['formation', *sys.argv[1:]]
cli.console_main()
"""


def test_a_bench_stopped_while_it_draws_exits_130_with_its_table(iso: Isolated) -> None:
    result = subprocess.run(
        [sys.executable, '-c', INTERRUPTED_WHILE_IT_DRAWS, 'bench', str(CONFIG / 'column.yaml'),
         '--layouts', 'core', 'composed', '--repeats', '1', '--duration', '0.3'],
        env=iso.env, cwd=iso.tmp, capture_output=True, text=True, timeout=120)
    assert result.returncode == 130, result.stderr[-2000:]
    assert re.search(r'^composed +3 +30 ', result.stdout, flags=re.M), result.stdout
    assert 'formation: stopped by SIGINT' in result.stderr
