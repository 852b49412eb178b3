"""End to end, realtime: a stalled controller, a team that starts late, no /clock."""

import os
from pathlib import Path
import re
import signal
import time

from nav_msgs.msg import Odometry
import pytest
from rosbags.rosbag2 import Reader
import yaml

from formation_ros.core.geometry import RobotState
from formation_ros.orchestrator.graph import node_arguments, plant_node, write_params_file
from formation_ros.scenario.model import load_scenario
from formation_ros.wire import decode_odometry, stamp_ns
from run_support import (BIN, CONFIG, finish, Isolated, isolated_environment, isolated_graph,
                         RosGraph, stop, summary, wait_for)

pytestmark = pytest.mark.ros

STALL = 1.0  # [s] SIGSTOP to SIGCONT
OLD = 0.1  # [s] a command computed from odometry this much older than the resume is a replay
LATE = 2.0  # [s] from the team's controllers to the external plant
REALTIME_SEPARATION_BOUND = 0.1  # [m] as test_orchestrator_e2e's realtime run
REALTIME_BEARING_BOUND = 5.0  # [deg]


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def chain(iso: Isolated, **changes: object) -> Path:
    """The wedge's leader and its chain robot1 -> robot2 -> robot3, in realtime."""
    data = yaml.safe_load((CONFIG / 'wedge.yaml').read_text())
    data.update({'clock': 'realtime', 'robots': data['robots'][:3], **changes})
    path = iso.tmp / f'chain_{len(list(iso.tmp.glob("*.yaml")))}.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def received(bag: Path, topic: str) -> list[tuple[int, int]]:
    """(stamp, receipt by the recorder) [ns] of every message of a topic in a realtime bag."""
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [(stamp_ns(raw), log_time)
                for _, log_time, raw in reader.messages(connections=connections)]


def log_text(path: Path) -> str:
    return path.read_text(errors='replace') if path.is_file() else ''


def test_a_stalled_follower_acts_on_its_newest_odometry_only(iso: Isolated) -> None:
    # A follower stopped for a second leaves its slot, and so does robot3 behind it: what is
    # judged here is what it does once resumed, so the verdict's tolerance is wide.
    scenario = chain(iso, duration=7.0, tolerance={'separation': 2.0, 'bearing_deg': 90.0})
    run_dir = iso.tmp / 'run'
    log = run_dir / 'logs' / 'robot2_follower.log'
    process = iso.start([str(BIN / 'formation'), 'run', str(scenario), '--run-dir',
                         str(run_dir), '--quiet'])
    try:
        wait_for(lambda: 'the run has started' in log_text(log), 120.0, 'the run to start')
        pid = iso.node_pid('/robot2', 'follower')
        started = time.monotonic()
        wait_for(lambda: time.monotonic() - started > 2.0, 5.0, 'the follower to control')
        stopped = time.time_ns()
        os.kill(pid, signal.SIGSTOP)
        time.sleep(STALL)
        resumed = time.time_ns()
        os.kill(pid, signal.SIGCONT)
        result = finish(process, 120.0)
    finally:
        stop(process)
    assert result.returncode == 0, result.stderr
    commands = received(run_dir / 'bag', '/robot2/wheel_torques')
    after = [stamp for stamp, receipt in commands if receipt > resumed]
    replayed = [stamp for stamp in after if stamp < resumed - OLD * 1e9]
    print(f'{len(after)} commands after the resume, {len(replayed)} from old odometry')
    assert after, 'the follower published nothing after the resume'
    assert len(replayed) <= 10, f'{len(replayed)} commands from odometry older than {OLD} s'
    dropped = summary(run_dir)['stale_samples_dropped']
    assert set(dropped) == {'robot1', 'robot2', 'robot3'}
    # the backlog: robot2's odometry of the stall (about 100 samples, fewer when the plant's
    # own process lagged on a loaded machine), taken once resumed and dropped as stale
    backlog = [stamp for stamp, _ in received(run_dir / 'bag', '/robot2/odom')
               if stopped <= stamp <= resumed]
    assert len(backlog) >= 10 and dropped['robot2'] >= len(backlog) // 2, (len(backlog), dropped)
    # the node's own count at its exit, which may have dropped more since the run's summary
    final = re.search(r'(\d+) stale odometry samples dropped in all', log_text(log))
    assert final and 0 <= int(final[1]) - dropped['robot2'] <= 5, (final, dropped)
    assert f'stale odometry samples dropped: robot1 {dropped["robot1"]}, ' in result.stdout


def odometry(bag: Path, topic: str) -> list[tuple[int, RobotState]]:
    """(stamp, state) of every odometry message of a topic in a bag."""
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [decode_odometry(raw) for _, _, raw in reader.messages(connections=connections)]


def with_external_robot3(iso: Isolated, **changes: object) -> tuple[Path, list[str]]:
    """The chain with robot3's plant external, and the command of that plant."""
    reference = chain(iso, **changes)
    data = yaml.safe_load(reference.read_text())
    data['robots'][2]['plant'] = 'external'
    path = iso.tmp / 'external_robot3.yaml'
    path.write_text(yaml.safe_dump(data))
    scenario = load_scenario(reference)
    node = plant_node(scenario, scenario.robot('robot3'))
    return path, [str(BIN / 'plant'), *node_arguments(node, write_params_file(node, iso.tmp))]


@pytest.fixture
def graph(iso: Isolated, monkeypatch: pytest.MonkeyPatch):
    """A test node in the run's domain, to look at its graph."""
    with isolated_graph(monkeypatch, iso.domain) as graph:
        yield graph


def test_a_realtime_team_starts_only_once_its_late_external_plant_is_there(
        iso: Isolated, graph: RosGraph) -> None:
    # 5 s: the chain is in its slots by about 1.3 s (lockstep); errors count from 3 s
    scenario, plant_command = with_external_robot3(iso, duration=5.0, transient=3.0)
    run_dir = iso.tmp / 'run'
    process = iso.start([str(BIN / 'formation'), 'run', str(scenario), '--run-dir',
                         str(run_dir), '--quiet', '--composed', '--startup-timeout', '120'])
    plant = None
    try:
        wait_for(lambda: graph.tester.count_publishers('/robot1/formation/state'), 60.0,
                 "the team's controllers")
        appeared = time.monotonic()
        wait_for(lambda: time.monotonic() - appeared > LATE, LATE + 5.0, 'the plant to be late')
        plant_started = time.time_ns()
        plant = iso.start(plant_command)
        result = finish(process, 120.0)
    finally:
        stop(process)
        if plant is not None:
            stop(plant)
    assert result.returncode == 0, result.stderr
    bag = run_dir / 'bag'
    targets = received(bag, '/robot1/formation/target')
    assert targets and targets[0][0] > plant_started, 'the reference ran before robot3 was there'
    before = [state for stamp, state in odometry(bag, '/robot1/odom') if stamp < plant_started]
    assert before and all(abs(state.x) < 1e-3 for state in before), 'the leader drove alone'
    metrics = summary(run_dir)['metrics']
    assert metrics['leaders']['robot1']['tracking_m']['max'] < 0.5, metrics['leaders']
    assert metrics['followers'], metrics
    for name, follower in metrics['followers'].items():
        assert follower['separation_m']['samples'] > 0, name
        assert follower['separation_m']['max'] < REALTIME_SEPARATION_BOUND, (name, follower)
        assert follower['bearing_deg']['max'] < REALTIME_BEARING_BOUND, (name, follower)


def test_a_realtime_start_up_waits_for_external_odometry_until_its_timeout(
        iso: Isolated, graph: RosGraph) -> None:
    scenario, _ = with_external_robot3(iso, duration=5.0)
    graph.publisher(Odometry, '/robot3/odom')  # advertised, never published
    result = iso.formation('run', str(scenario), '--run-dir', str(iso.tmp / 'run'), '--quiet',
                           '--composed', '--no-record', '--startup-timeout', '6')
    assert result.returncode == 1, result.stderr
    failure = next(line for line in result.stderr.splitlines() if 'run failed' in line)
    assert '/robot3/follower not ready after 6 s' in failure, result.stderr
    assert 'still no message on /robot3/odom after' in result.stderr


@pytest.mark.parametrize('clock, publishers', [('realtime', 0), ('lockstep', 1)])
def test_clock_has_a_publisher_in_lockstep_only(iso: Isolated, graph: RosGraph, clock: str,
                                                publishers: int) -> None:
    scenario = chain(iso, duration=600.0, clock=clock)
    process = iso.start([str(BIN / 'formation'), 'run', str(scenario), '--run-dir',
                         str(iso.tmp / 'run'), '--quiet', '--composed', '--no-record'])
    try:
        # the orchestrator's node makes its publishers before the controllers make theirs
        wait_for(lambda: graph.tester.count_publishers('/robot1/formation/target'), 60.0,
                 "the run's nodes")
        if publishers:
            wait_for(lambda: graph.tester.count_publishers('/clock'), 30.0, '/clock')
        assert graph.tester.count_publishers('/clock') == publishers
    finally:
        stop(process)
