"""Every code block of README.md and docs/*.md runs in the suite as the docs show it.

Each block is named here by the line it follows and run by a test (its commands verbatim; a
`formation run` gets at most a `--run-dir` or `--duration` added), or listed with the reason it
cannot run here. A block that is neither fails test_every_doc_block_is_run_or_listed.
"""

import json
from pathlib import Path
import re
import shutil
import subprocess

import pytest

from doc_blocks import all_blocks, Block, block_after
from formation_ros.orchestrator.cli import build_parser
from formation_ros.scenario.model import load_scenario
from run_support import (BIN, Isolated, isolated_environment, REPO, start_process, stop, summary,
                         wait_for)

pytestmark = pytest.mark.ros

README = REPO / 'README.md'
RUNNING = REPO / 'docs' / 'running.md'
THEORY = REPO / 'docs' / 'theory.md'
ARCHITECTURE = REPO / 'docs' / 'architecture.md'

TWO_COMMANDS = block_after(README, '## The two commands')
VENV_BY_HAND = block_after(RUNNING, '**pip only, no ROS install.**')
VENV_FOLLOWER = block_after(RUNNING, 'The console scripts `plant`')
COLCON = block_after(RUNNING, '**colcon, on a ROS 2 Jazzy machine**')
RUN_USAGE = block_after(RUNNING, '## Scenarios and `formation run`')
EXPECT_LINES = block_after(RUNNING, 'states what it promises in one comment line')
CONFIG_RUN = block_after(RUNNING, '`test/test_examples.py` runs every file')
REPORT_USAGE = block_after(RUNNING, 'does so. For any bag:')
RECORD_AT = block_after(RUNNING, '**Where it is recorded**')
MIXED_TEAM = block_after(RUNNING, '## Mixed teams')
MIXED_DRIVERS = block_after(RUNNING, "This package's `plant` stands in for both drivers")
BENCH_USAGE = block_after(RUNNING, '## Benchmark')
BAG_RECOVER = block_after(RUNNING, '**A recorder that was killed.**')
FRAME_KEYS = block_after(RUNNING, '## Real robots: frames')
LIVE_VIEW = block_after(RUNNING, '## A live view in Foxglove')
LAYOUT = block_after(RUNNING, '**The layout.**')
NETNS = block_after(RUNNING, '## Across network namespaces and computers')
ELSEWHERE_HOSTS = block_after(RUNNING, '**On separate computers.**')
SWEEP_USAGE = block_after(RUNNING, '## Sweeps')
SWEEPS = REPO / 'docs' / 'sweeps.md'
SWEEP_SYNOPSIS = block_after(SWEEPS, '# Sweeps')
SWEEP_EXAMPLE = block_after(SWEEPS, 'A short grid of the wedge that the test suite runs')
SWEEP_WEDGE = block_after(SWEEPS, 'period dt, 3 seeds, 10 s each')
BENCHMARKS = REPO / 'docs' / 'benchmarks.md'
WIRE = block_after(BENCHMARKS, '## On the wire: each robot')
LOOPBACK_COLUMN = block_after(BENCHMARKS, 'layout ran the 3 s lockstep column')
RECORD_AT_BENCH = block_after(BENCHMARKS, 'two rounds (base first, then hosts first), the plain')
BEFORE_AFTER_BENCH = block_after(BENCHMARKS, 'round 2), one run per row, each bench in its own')
WINDOW_BENCH = block_after(BENCHMARKS, '## The lockstep window')
CORE_RATIO = block_after(BENCHMARKS, "## The obstacle wedge's core step")
CORE_RATIO_BENCH = block_after(BENCHMARKS, "`formation bench`'s own rows of the same two")
LIDARS_CPU = block_after(BENCHMARKS, 'In a process of several nodes the lidars cast as one team')
WORLD_ODOMETRY_BENCH = block_after(BENCHMARKS, 'of each version:')
EQUATION = block_after(THEORY, '## The model (eq 6 → eq 10)')
LAYERS_COMMAND = block_after(ARCHITECTURE, 'Regenerate the page')
LAYERS_DRAWING = block_after(ARCHITECTURE, '## The layers, top to bottom')
LAYERS_MERMAID = block_after(ARCHITECTURE, 'The same arrows between layers')

RUN_HERE = {  # block -> the test of this file that runs it
    TWO_COMMANDS: 'test_make_demo_runs_the_wedge_and_writes_its_report (make demo)',
    VENV_BY_HAND: 'test_the_install_by_hand_gives_the_console_scripts',
    VENV_FOLLOWER: 'test_the_install_by_hand_gives_the_console_scripts',
    RUN_USAGE: 'test_every_option_of_a_usage_block_is_accepted',
    CONFIG_RUN: 'test_the_documented_config_run_completes',
    RECORD_AT: 'test_a_record_at_that_cannot_be_exits_2_before_anything_starts',
    REPORT_USAGE: 'test_every_option_of_a_usage_block_is_accepted',
    MIXED_TEAM: 'test_the_mixed_team_scenario_runs_with_its_external_plant_started_by_hand',
    MIXED_DRIVERS: 'test_the_mixed_team_scenario_runs_with_its_external_plant_started_by_hand',
    BENCH_USAGE: 'test_every_option_of_a_usage_block_is_accepted',
    LAYOUT: 'test_the_documented_layout_command_writes_a_layout_of_the_column',
    SWEEP_USAGE: 'test_every_option_of_a_usage_block_is_accepted',
    SWEEP_SYNOPSIS: 'test_every_option_of_a_usage_block_is_accepted',
    SWEEP_EXAMPLE: 'test_the_sweep_example_writes_its_table_and_heatmap',
}
ELSEWHERE = {
    BAG_RECOVER: 'test_recorder.py runs `formation bag recover BAG_DIR` on the bag of a killed '
                 'formation run (test_a_killed_orchestrator_leaves_a_bag_with_its_scenario_...)',
    COLCON: 'test_colcon.py runs the colcon recipe line by line',
    SWEEP_WEDGE: 'the measurement of docs/sweeps.md: 36 runs of 10 s of the wedge, a minute '
                 'or more here; SWEEP_EXAMPLE runs the same command shorter, test_sweep.py '
                 'the rest (same CSV for 1 and 2 jobs, seeds, keys)',
    LIVE_VIEW: 'test_live_view.py runs it and connects to it as a Foxglove client',
    NETNS: 'root only: test_netns_team.py runs `formation run --layout robot --netns` and takes '
           "a robot's link down and up with NetnsTeam.set_link, which this command calls",
    ELSEWHERE_HOSTS: 'it waits for hosts on other computers: test_netns_remote.py runs it with '
                     '--netns and starts each printed host command in its robot namespace',
    WIRE: 'root only: test_netns_team.py runs the column across namespaces (lockstep and '
          'realtime, robot layout) and checks the link figures of its summary',
    LOOPBACK_COLUMN: 'test_examples.py runs config/column.yaml (composed); the robot layout runs '
                     'in test_orchestrator_e2e.py',
    RECORD_AT_BENCH: 'minutes of benchmark: test_bench.py runs formation bench, and '
                     'test_record_at.py runs --layout robot --record-at hosts',
    BEFORE_AFTER_BENCH: 'minutes of benchmark, with each version (V, of round R) in its own '
                        'checkout: test_bench.py runs formation bench on the wedge and with '
                        '--json',
    CORE_RATIO: 'a minute of CPU timing per version, each from its own checkout: '
                'test_core_ratio.py runs scripts/core_ratio.py on 5 steps',
    CORE_RATIO_BENCH: 'minutes of benchmark, each version from its own checkout: test_bench.py '
                      'runs formation bench on the wedge, with --layouts and --duration',
    LIDARS_CPU: 'minutes of CPU timing, each version from its own checkout: test_examples.py '
                'runs both configs composed, test_lidars.py the team cast against each alone',
    WORLD_ODOMETRY_BENCH: 'minutes of benchmark, each version from its own checkout: '
                          'test_bench.py runs formation bench with --layouts and --duration',
    WINDOW_BENCH: 'minutes of benchmark: test_bench.py runs formation bench with '
                  '--lockstep-window 2, and test_record_at.py compares the bag of a robot layout '
                  "run with 3 instants in flight with the composed run's",
    EXPECT_LINES: 'test_examples.py: the `# expect:` lines a config carries (no command)',
    FRAME_KEYS: 'test_core_sensing.py loads them as the defaults of config/wedge.yaml',
    LAYERS_COMMAND: 'test_layers.py runs it with --check and compares the page with its output',
}
NOT_RUN = {  # command -> why the suite does not run it
    'make test': 'the whole suite, which this test is part of',
}
NOT_COMMANDS = {
    EQUATION: 'an equation of docs/theory.md',
    LAYERS_DRAWING: 'the import drawing that scripts/import_layers.py writes',
    LAYERS_MERMAID: 'the same drawing as a Mermaid flowchart',
}


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def test_every_doc_block_is_run_or_listed() -> None:
    known = {**RUN_HERE, **ELSEWHERE, **NOT_COMMANDS}
    for block in all_blocks():
        assert block in known, f'{block.where}: a block that no test runs:\n{block.text}'
    assert len(set(known)) == len(known) == len(all_blocks())


def shell(command: str, cwd: Path, env: dict[str, str], timeout: float
          ) -> subprocess.CompletedProcess:
    """A command as a user's terminal runs it."""
    return subprocess.run(['bash', '-c', command], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def with_bin(env: dict[str, str]) -> dict[str, str]:
    """The environment with the venv's console scripts on the PATH, as after activating it."""
    return {**env, 'PATH': f'{BIN}:{env.get("PATH", "/usr/bin:/bin")}'}


def test_make_demo_runs_the_wedge_and_writes_its_report(iso: Isolated) -> None:
    assert TWO_COMMANDS.commands() == ['make demo', *NOT_RUN]
    runs = REPO / 'runs'
    before = set(runs.iterdir()) if runs.exists() else None
    try:
        result = shell('make demo', REPO, iso.env, timeout=900)
        assert result.returncode == 0, result.stdout + result.stderr
        run_dir = REPO / re.search(r'^run directory: (.+)$', result.stdout, re.M)[1]
        data = summary(run_dir)
        assert data['steps'] == 3000 and data['startup_s'] > 0 and data['shutdown_s'] > 0
        assert data['metrics']['followers'] and all(  # formed from t = 10 s to the end
            follower['separation_m']['max'] < 0.05 and follower['bearing_deg']['max'] < 2.0
            for follower in data['metrics']['followers'].values()), data['metrics']
        assert 'robot5' in result.stdout and 'leader tracking error' in result.stdout
        assert (run_dir / 'report' / 'metrics.json').exists()
        assert (run_dir / 'report' / 'trajectories.png').exists()
        assert (run_dir / 'report' / 'index.html').exists()  # as the README says
    finally:
        if before is None:
            shutil.rmtree(runs, ignore_errors=True)
        else:
            for made in set(runs.iterdir()) - before:
                shutil.rmtree(made, ignore_errors=True)


def checkout_copy(target: Path) -> Path:
    """The checkout as a fresh clone has it (no venv, no build output)."""
    shutil.copytree(REPO, target, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', 'runs', '__pycache__', '*.egg-info',
        '.pytest_cache'))
    return target


def test_the_install_by_hand_gives_the_console_scripts(iso: Isolated) -> None:
    checkout = checkout_copy(iso.tmp / 'checkout')
    env = {**iso.env, 'PIP_COMPILE': '0'}  # no .pyc ahead of time: a third of pip's CPU here
    for command in VENV_BY_HAND.commands():
        result = shell(command, checkout, env, timeout=900)
        assert result.returncode == 0, f'{command}:\n{result.stdout}\n{result.stderr}'
    for name in ('plant', 'leader', 'follower', 'formation'):
        assert (checkout / '.venv' / 'bin' / name).exists(), name
    [command] = VENV_FOLLOWER.commands()
    log = iso.tmp / 'follower.log'
    with open(log, 'wb') as output:
        process = subprocess.Popen(['bash', '-c', f'exec {command}'], cwd=checkout, env=iso.env,
                                   stdin=subprocess.DEVNULL, stdout=output,
                                   stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_for(lambda: process.poll() is not None or 'waiting for' in log.read_text(), 60.0,
                 'the follower to start')
        assert process.poll() is None, log.read_text()
    finally:
        stop(process)
    assert process.returncode == 0, log.read_text()
    assert 'waiting for /robot2/odom, /robot1/formation/state' in log.read_text()


def options(block: Block) -> tuple[str, set[str]]:
    """The verb of a usage block and the options it shows."""
    [usage] = block.commands()
    verb = usage.split()[1]
    return verb, set(re.findall(r'(?<![\w-])--[a-z][a-z-]*', usage))


@pytest.mark.parametrize('block', [RUN_USAGE, REPORT_USAGE, BENCH_USAGE, SWEEP_USAGE,
                                   SWEEP_SYNOPSIS],
                         ids=lambda block: block.commands()[0].split()[1])
def test_every_option_of_a_usage_block_is_accepted(block: Block) -> None:
    verb, shown = options(block)
    [verbs] = build_parser()._subparsers._group_actions  # `formation VERB --help`'s text
    accepted = set(re.findall(r'(?<![\w-])--[a-z][a-z-]*', verbs.choices[verb].format_help()))
    assert shown and shown <= accepted, shown - accepted


def run_documented(block: Block, iso: Isolated,
                   timeout: float) -> tuple[subprocess.CompletedProcess, Path]:
    """A block's one command, run from the checkout into a run directory of the test's."""
    [command] = block.commands()
    run_dir = iso.tmp / 'run'
    return shell(f'{command} --run-dir {run_dir}', REPO, with_bin(iso.env), timeout), run_dir


def test_the_documented_config_run_completes(iso: Isolated) -> None:
    result, run_dir = run_documented(CONFIG_RUN, iso, 300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'after the transient (t >= 2 s):' in result.stdout
    assert summary(run_dir)['steps'] == 600


def test_a_record_at_that_cannot_be_exits_2_before_anything_starts(iso: Isolated) -> None:
    result, run_dir = run_documented(RECORD_AT, iso, 60)
    assert result.returncode == 2, result.stdout + result.stderr
    assert '--record-at hosts: the composed layout has one process' in result.stderr
    assert not run_dir.exists()


def test_the_mixed_team_scenario_runs_with_its_external_plant_started_by_hand(
        iso: Isolated) -> None:
    assert MIXED_TEAM.language == 'yaml'
    path = iso.tmp / 'mixed_team.yaml'
    path.write_text(MIXED_TEAM.text + '\n')
    scenario = load_scenario(path)
    assert [(robot.plant, robot.actuation) for robot in scenario.robots] == [
        ('sim', 'torque'), ('external', 'torque'), ('external', 'velocity')]
    assert scenario.clock == 'realtime'
    # the robots' drivers: the package's plant (torque, velocity base) as the docs start them
    drivers = [start_process(['bash', '-c', f'exec {command}'], with_bin(iso.env), iso.tmp)
               for command in MIXED_DRIVERS.commands()]
    try:
        run_dir = iso.tmp / 'run'
        result = iso.formation('run', str(path), '--duration', '3', '--run-dir', str(run_dir),
                               '--quiet')
        assert result.returncode == 0, result.stdout + result.stderr
    finally:
        for driver in drivers:
            stop(driver)
    metrics = summary(run_dir)['metrics']
    assert [name for name, held in metrics['held'].items() if held['in_slot_s'] is not None] == [
        'robot2', 'robot3']
    assert metrics['verdict']['within_tolerance'] and not metrics['verdict']['contact']


def test_the_documented_layout_command_writes_a_layout_of_the_column(iso: Isolated) -> None:
    [command] = LAYOUT.commands()
    (iso.tmp / 'config').symlink_to(REPO / 'config')  # run verbatim, writing into iso.tmp
    result = shell(command, iso.tmp, with_bin(iso.env), timeout=120)
    assert result.returncode == 0, result.stderr
    written = json.loads((iso.tmp / 'column_layout.json').read_text())
    assert 'robot2_separation_error_m' in written['userScripts']['formation_errors']['sourceCode']


def test_the_sweep_example_writes_its_table_and_heatmap(iso: Isolated) -> None:
    [command] = SWEEP_EXAMPLE.commands()
    (iso.tmp / 'config').symlink_to(REPO / 'config')
    result = shell(command, iso.tmp, with_bin(iso.env), timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    out = iso.tmp / 'runs' / 'sweep_example'
    assert len((out / 'sweep.csv').read_text().splitlines()) == 1 + 4
    assert (out / 'sweep.png').stat().st_size > 0
