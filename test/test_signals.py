"""A node stops on SIGINT or SIGTERM at any moment of its life: exit 0, no traceback, promptly.

And the orchestrator stops spawning at once, and refuses more processes than the machine can
start. The moments of a node: the interpreter's start-up (the orchestrator's processes start
with the signals blocked, see processes.start_child), the imports (the stop handlers are the
console script's first code), rclpy's initialisation, its construction, the barrier, the spin.
"""

import errno
import io
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
import yaml

from formation_ros.orchestrator.bench import generated_team
from formation_ros.orchestrator.failures import exit_code, Failure
from formation_ros.orchestrator.host import host_command, HostedNode, write_host_file
from formation_ros.orchestrator.processes import (Grace, process_limit,
                                                  remove_stale_shared_memory, SharedMemoryLedger,
                                                  start_child, stop_children)
from formation_ros.orchestrator.results import RunInterrupted
from formation_ros.scenario.model import load_scenario
from run_support import (CONFIG, DomainLease, finish, Isolated, isolated_environment,
                         NodeProcess, processes_in_domain, ros_environment, segment_files,
                         shared_memory_in_use, shm_leftovers, stop, summary, wait_for)

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent
FOLLOWER = [str(BIN / 'follower'), '--ros-args', '-p', 'leader:=robot1']
START_TIMEOUT = 20.0  # [s] generous: a loaded machine starts Python slowly
STOP_DEADLINE = 5.0  # [s] from the signal to the exit; the goal (docs/running.md) is 2 s
# [s] after the handlers are installed: the imports, rclpy.init, the node's construction
DELAYS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.5)
STOPS = {'SIGINT': signal.SIGINT, 'SIGTERM': signal.SIGTERM}


def handles(pid: int, signum: int) -> bool:
    """Whether the process has a handler of its own for signum (SigCgt in /proc/PID/status)."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    caught = next(line.split()[1] for line in status.splitlines() if line.startswith('SigCgt:'))
    return bool(int(caught, 16) >> (signum - 1) & 1)


@pytest.fixture
def domain():
    lease = DomainLease()
    yield lease.domain_id
    lease.release()


def stopped_within(process: NodeProcess, signums: list[int]) -> float:
    """Send the signals to the process' group; the time until it exited, checked to be clean."""
    for signum in signums:
        os.killpg(process.pgid, signum)
    sent = time.monotonic()
    code = process.wait(STOP_DEADLINE)
    elapsed = time.monotonic() - sent
    assert code == 0, process.output
    for bad in ('Traceback', 'KeyboardInterrupt', 'FATAL', 'context is invalid'):
        assert bad not in process.output, process.output
    return elapsed


@pytest.mark.parametrize('name', STOPS)
@pytest.mark.parametrize('delay', DELAYS)
def test_a_signal_during_the_start_up_stops_the_node_cleanly(domain, name: str, delay: float):
    process = NodeProcess(FOLLOWER, domain)
    try:
        # SIGTERM is caught once the console script's first line has run: the imports begin
        wait_for(lambda: handles(process.process.pid, signal.SIGTERM)
                 or process.process.poll() is not None, START_TIMEOUT, 'the stop handlers',
                 period=0.005)
        time.sleep(delay)  # a moment of the start-up, whichever phase it falls in
        elapsed = stopped_within(process, [STOPS[name]])
        if delay == 0.0:
            assert 'waiting for' not in process.output, 'the signal came after the imports'
        assert elapsed < STOP_DEADLINE
    finally:
        process.stop()


@pytest.mark.parametrize('signums', [[signal.SIGINT], [signal.SIGTERM],
                                     [signal.SIGINT, signal.SIGTERM]],
                         ids=['SIGINT', 'SIGTERM', 'SIGINT-then-SIGTERM'])
def test_a_signal_at_the_barrier_stops_the_node_cleanly(domain, signums: list[int]):
    # the follower waits for its leader's topics; a second signal ends it at once, leaving its
    # shared memory as a SIGKILL would: removed here as the orchestrator does
    process = NodeProcess(FOLLOWER, domain)
    ledger = SharedMemoryLedger()
    try:
        process.wait_for_output('waiting for', START_TIMEOUT)
        ledger.note([process.process.pid])
        assert stopped_within(process, signums) < STOP_DEADLINE
    finally:
        process.stop()
        remove_stale_shared_memory(domain, time.time(), ledger)


@pytest.mark.parametrize('host', [False, True], ids=['node', 'host'])
@pytest.mark.parametrize('name', STOPS)
def test_a_signal_before_the_interpreter_runs_waits_for_the_handlers(
        domain, tmp_path: Path, name: str, host: bool):
    # the orchestrator's processes start with the signals blocked: one sent before the Python
    # code runs is delivered once the handlers are in place, instead of killing the process
    if host:
        command = host_command(write_host_file(tmp_path / 'host.json', [
            HostedNode('/robot2/follower', 'follower',
                       ['--ros-args', '-r', '__ns:=/robot2', '-p', 'leader:=robot1'])]))
    else:
        command = FOLLOWER
    child = start_child('follower', command, ros_environment(domain), tmp_path)
    try:
        os.killpg(child.process.pid, STOPS[name])
        code = child.process.wait(START_TIMEOUT)
        assert code == 0, child.log_tail()
        assert 'Traceback' not in child.log_tail()
    finally:
        stop_children([child], Grace(0.0, 0.0, 0.0))


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def team_scenario(iso: Isolated, robots: int) -> Path:
    """The wedge's leader with `robots` - 1 followers (bench's generated team), as a file."""
    team = generated_team(load_scenario(CONFIG / 'wedge.yaml'), robots)
    path = iso.tmp / f'team_{robots}.yaml'
    path.write_text(yaml.safe_dump(dict(team.data, duration=60.0)))
    return path


def test_a_team_with_more_processes_than_the_machine_can_start_is_refused(iso: Isolated):
    limit, _ = process_limit()
    scenario = team_scenario(iso, limit)  # one process per node: 2 per robot, and the recorder
    run_dir = iso.tmp / 'run'
    result = iso.formation('run', str(scenario), '--run-dir', str(run_dir), timeout=60.0)
    assert result.returncode == 2, result.stderr
    assert f'{2 * limit + 1} processes (--layout node)' in result.stderr
    assert 'per core' in result.stderr or 'memory' in result.stderr
    assert '--ignore-process-limit' in result.stderr
    assert not run_dir.exists() and processes_in_domain(iso.domain) == []


def test_a_signal_while_the_processes_start_stops_the_spawning_at_once(iso: Isolated):
    robots = 20
    total = 2 * robots + 1
    scenario = team_scenario(iso, robots)
    logs = iso.tmp / 'run' / 'logs'
    process = iso.start([str(BIN / 'formation'), 'run', str(scenario), '--run-dir',
                         str(iso.tmp / 'run'), '--quiet'])
    try:
        wait_for(lambda: logs.is_dir() and any(logs.iterdir()), 60.0, 'the first node process',
                 period=0.005)
        process.send_signal(signal.SIGINT)
        sent = time.monotonic()
        result = finish(process, 60.0)
        elapsed = time.monotonic() - sent
    finally:
        stop(process)
    assert result.returncode == 130, result.stderr
    assert 'every node was stopped' in result.stderr
    assert 'needed SIGKILL' not in result.stderr
    started = len(list(logs.iterdir()))
    assert started < total / 2, f'{started} of {total} processes started after the signal'
    assert processes_in_domain(iso.domain) == []
    assert elapsed < 30.0


def long_wedge_run(iso: Isolated, *options: str) -> tuple[subprocess.Popen, Path]:
    """`formation run config/wedge.yaml --duration 100 OPTIONS` started; its output's file."""
    log = iso.tmp / 'formation.log'
    return iso.start_logged([str(BIN / 'formation'), 'run', str(CONFIG / 'wedge.yaml'),
                             '--duration', '100', *options, '--run-dir', str(iso.tmp / 'run')],
                            log), log


def test_a_hang_up_stops_a_run_as_sigterm_does(iso: Isolated):
    # the terminal of `formation run` closed: its nodes stopped in order, its recorder closed
    process, log = long_wedge_run(iso, '--composed')
    try:
        recorded = iso.tmp / 'run' / 'bag' / 'bag.mcap'
        wait_for(lambda: recorded.is_file() and recorded.stat().st_size > 65536, 120.0,
                 'the first chunk of the bag', period=0.01)
        process.send_signal(signal.SIGHUP)
        assert process.wait(60.0) == 130, log.read_text()
    finally:
        stop(process)
    output = log.read_text()
    assert 'formation: stopped by SIGHUP; every node was stopped' in output, output
    assert 'reaper' not in output
    bag = iso.tmp / 'run' / 'bag'
    assert (bag / 'metadata.yaml').is_file() and not list(bag.glob('*.unfinished'))
    assert processes_in_domain(iso.domain) == []


class HungUpTerminal(io.StringIO):
    """stderr once its terminal is gone: every write fails (EIO)."""

    def write(self, text: str) -> int:
        raise OSError(errno.EIO, os.strerror(errno.EIO))


def test_the_exit_code_of_a_run_stopped_by_a_hang_up_survives_its_terminal(monkeypatch):
    # the message has nowhere to go; the 130 of an interrupted run must not become a traceback
    def hung_up() -> int:
        raise RunInterrupted('stopped by SIGHUP')
    monkeypatch.setattr(sys, 'stderr', HungUpTerminal())
    assert exit_code(hung_up, [Failure(RunInterrupted, '{error}', 130)]) == 130


def inodes(names: set[str]) -> dict[str, int]:
    """The inode of each of these /dev/shm files that exists."""
    found = {}
    for name in names:
        try:
            found[name] = (Path('/dev/shm') / name).stat().st_ino
        except OSError:
            continue
    return found


# `formation run ARGS` whose bag takes 0.5 s to close, Ctrl-C coming meanwhile.
INTERRUPTED_WHILE_THE_BAG_CLOSES = """
import os, signal, sys, time
from formation_ros import entry
entry.install(entry.INTERRUPTED_EXIT_CODE)
from formation_ros.orchestrator import cli, run
close_bag = run._close_bag
def slowly(*args):
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.5)
    return close_bag(*args)
run._close_bag = slowly
sys.argv = ['formation', *sys.argv[1:]]
cli.console_main()
"""


def test_a_signal_while_the_run_closes_its_bag_lets_it_finish(iso: Isolated):
    # every instant was run: the bag is closed, the summary written, not left to the reaper
    run_dir = iso.tmp / 'run'
    result = subprocess.run(
        [sys.executable, '-c', INTERRUPTED_WHILE_THE_BAG_CLOSES, 'run',
         str(CONFIG / 'column.yaml'), '--composed', '--duration', '0.5', '--run-dir',
         str(run_dir), '--quiet'],
        env=iso.env, cwd=iso.tmp, capture_output=True, text=True, timeout=120)
    assert result.returncode == 3, result.stderr[-2000:]  # 0.5 s: short of the transient
    assert 'formation: run completed' in result.stderr and 'reaper' not in result.stderr
    assert summary(run_dir)['steps'] == 50


def test_a_run_removes_the_shared_memory_of_its_killed_processes(iso: Isolated):
    # robot3's processes are SIGKILLed: they cannot unlink their segments, among them port
    # segments (fastrtps_port70xx) that follow no domain
    process, log = long_wedge_run(iso, '--no-record')
    try:
        wait_for(lambda: 'running:' in log.read_text(), 120.0, 'every node ready')
        pids = processes_in_domain(iso.domain)
        used = inodes({file for name in shared_memory_in_use(pids + [process.pid])
                       for file in segment_files(name) if 'fastrtps_' in file})
        killed = [pid for pid in pids if iso.node_pid('/robot3', 'plant') == pid
                  or iso.node_pid('/robot3', 'follower') == pid]
        assert len(killed) == 2, killed
        for pid in killed:
            os.kill(pid, signal.SIGKILL)
        assert process.wait(60.0) == 1, log.read_text()
    finally:
        stop(process)
    assert processes_in_domain(iso.domain) == []
    # those other runs use stay: port segments are shared by domains, and a port number freed
    # during the run may be another run's file by now (another inode)
    left = {name for name in shm_leftovers(set(used)) if inodes({name}) == {name: used[name]}}
    assert not left, f'the run left {sorted(left)}'
    assert '/robot3/' in log.read_text()


@pytest.mark.parametrize('name', STOPS)
def test_a_signal_during_the_orchestrators_imports_exits_130_cleanly(iso: Isolated, name: str):
    process = iso.start([str(BIN / 'formation'), 'run', str(CONFIG / 'wedge.yaml'),
                         '--run-dir', str(iso.tmp / 'run')])
    try:
        wait_for(lambda: handles(process.pid, signal.SIGTERM) or process.poll() is not None,
                 START_TIMEOUT, 'the stop handlers', period=0.005)
        process.send_signal(STOPS[name])
        result = finish(process, STOP_DEADLINE)
    finally:
        stop(process)
    assert result.returncode == 130, result.stderr
    assert 'Traceback' not in result.stderr
    assert processes_in_domain(iso.domain) == []
