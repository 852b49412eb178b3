"""Stopping a run's processes: the escalation, waits that grow with their number, kills named."""

from functools import partial
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

from formation_ros.nodes.barrier import Reminder
from formation_ros.orchestrator import parts, reaper
from formation_ros.orchestrator.processes import (_prepare_child, Child, Grace,
                                                  isolated_environment, Reaper,
                                                  start_child, stop_children,
                                                  unused_segment_files)
from run_support import DomainLease, wait_for

# A child that needs `delay` seconds to stop after SIGINT; `deaf` ignores SIGINT and SIGTERM.
# Like formation_ros' programs it unblocks both once its handlers are in place (start_child).
SLOW_TO_STOP = """
import signal, sys, time
def stop(signum, frame):
    time.sleep({delay})
    sys.exit(0)
signal.signal(signal.SIGINT, signal.SIG_IGN if {deaf} else stop)
if {deaf}:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))
print('ready', flush=True)
while True:
    time.sleep(1.0)
"""
START_TIMEOUT = 20.0  # [s]


def wait_for_output(child: Child, text: str) -> None:
    wait_for(lambda: text in child.log_tail() or child.exit_code() is not None, START_TIMEOUT,
             f'{text!r} from {child.name}', period=0.01)
    assert text in child.log_tail(), child.log_tail()


def start_ready(name: str, tmp_path: Path, delay: float = 0.0, deaf: bool = False) -> Child:
    """A child started and past the installation of its handlers."""
    code = SLOW_TO_STOP.format(delay=delay, deaf=deaf)
    child = start_child(name, [sys.executable, '-c', code], {}, tmp_path)
    wait_for_output(child, 'ready')
    return child


@pytest.fixture
def children(tmp_path: Path):
    """Start children; every one left is killed at teardown."""
    started: list[Child] = []

    def start(count: int, **kwargs: object) -> list[Child]:
        started.extend(start_ready(f'child{len(started)}', tmp_path, **kwargs)
                       for _ in range(count))
        return started[-count:]
    yield start
    stop_children(started, Grace(0.0, 0.0, 0.0))


@pytest.mark.parametrize('per_process, exit_code', [(0.6, 0), (0.0, -signal.SIGTERM)],
                         ids=['wait-grows', 'fixed-wait'])
def test_children_stopping_together_get_a_wait_that_grows_with_their_number(
        children, per_process: float, exit_code: int) -> None:
    # each needs 0.6 s to stop: three of them are given 0.2 + 2 x 0.6 = 1.4 s after SIGINT,
    # while a wait that does not grow sends SIGTERM after 0.2 s, which ends them mid-stop
    slow = children(3, delay=0.6)
    killed = stop_children(slow, Grace(interrupt=0.2, terminate=5.0, per_process=per_process))
    assert killed == []
    assert [child.exit_code() for child in slow] == [exit_code] * 3


def test_a_child_deaf_to_sigint_and_sigterm_is_killed_and_named(children) -> None:
    deaf, prompt = children(1, deaf=True) + children(1)
    assert stop_children([deaf, prompt], Grace(0.2, 0.2, 0.1)) == [deaf.name]
    assert deaf.exit_code() == -signal.SIGKILL
    assert prompt.exit_code() == 0


def test_the_waits_of_a_graph_grow_by_the_process() -> None:
    assert Grace().waits(1) == ((signal.SIGINT, 3.0), (signal.SIGTERM, 1.5))
    (_, interrupt), (_, terminate) = Grace().waits(16)
    assert (interrupt, terminate) == pytest.approx((6.0, 4.5))


@pytest.mark.ros
@pytest.mark.parametrize('network', [False, True], ids=['localhost-only', 'network-discovery'])
def test_the_runs_fast_dds_profile_is_accepted_as_written(monkeypatch, tmp_path: Path,
                                                          network: bool) -> None:
    # Fast DDS ignores a profile it cannot parse (a misspelt element included), saying so
    for name in ('FASTDDS_DEFAULT_PROFILES_FILE', 'FASTRTPS_DEFAULT_PROFILES_FILE'):
        monkeypatch.delenv(name, raising=False)
    lease = DomainLease()
    try:
        env = isolated_environment(lease.domain_id, network, tmp_path)
        assert Path(env['FASTRTPS_DEFAULT_PROFILES_FILE']).parent == tmp_path
        plant = start_child('plant', [str(Path(sys.executable).parent / 'plant')], env, tmp_path)
        try:
            wait_for_output(plant, 'waiting for /wheel_torques')
        finally:
            stop_children([plant])
    finally:
        lease.release()
    assert 'XMLPARSER' not in plant.log_path.read_text(), plant.log_tail()


def test_a_waiting_node_reminds_after_2_4_8_s_and_then_every_60_s() -> None:
    reminder = Reminder()
    due = [second for second in range(400) if reminder.due(float(second))]
    assert due == [2, 4, 8, 16, 32, 64, 124, 184, 244, 304, 364]


# A run's orchestrator: its reaper, then a child that needs 1 s to stop on its parent's death.
KILLED_AT_ONCE = """
import sys, time
from pathlib import Path
from formation_ros.orchestrator.processes import Reaper, start_child
reaper = Reaper({domain}, time.time(), None)
child = start_child('late', [sys.executable, '-c', {child!r}], {{}}, Path({folder!r}),
                    (reaper.liveness,))
print(reaper.process.pid, child.process.pid, flush=True)
time.sleep(60.0)
"""
STOPS_IN_1_S = """
import signal, sys, time
from pathlib import Path
def stop(signum, frame):
    time.sleep(1.0)
    Path({closed!r}).write_text('closed')
    sys.exit(0)
signal.signal(signal.SIGHUP, stop)  # its parent's death (processes.start_child)
signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGHUP,))
print('ready', flush=True)
while True:
    time.sleep(1.0)
"""


def running(pid: int) -> bool:
    """Whether the process runs (not a zombie that its new parent has yet to reap)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(') ', 1)[1][0] != 'Z'
    except OSError:
        return False


def test_the_reaper_of_a_killed_run_waits_for_a_process_started_just_before_the_kill(
        tmp_path: Path) -> None:
    # the reaper notes the run's processes once a second; one started since (and a merge of its
    # part of the bag) must still be waited for, or the reaper cleans up under it
    closed = tmp_path / 'closed'
    with DomainLease() as lease:
        code = KILLED_AT_ONCE.format(domain=lease.domain_id, folder=str(tmp_path),
                                     child=STOPS_IN_1_S.format(closed=str(closed)))
        orchestrator = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE,
                                        text=True)
        reaper, child = map(int, orchestrator.stdout.readline().split())
        try:
            wait_for(lambda: 'ready' in (tmp_path / 'late.log').read_text(), START_TIMEOUT,
                     'the child to start', period=0.01)
            orchestrator.kill()
            orchestrator.wait()
            wait_for(lambda: not running(reaper), 30.0, 'the reaper to end')
        finally:
            orchestrator.kill()
            orchestrator.communicate()
            for pid in (child, reaper):  # left by a failure
                if running(pid):
                    os.kill(pid, signal.SIGKILL)
        assert closed.is_file(), 'the reaper ended before the last process of the run'


def test_a_run_whose_reaper_was_killed_still_ends_cleanly() -> None:
    # e.g. by a signal to its process group: the run's end has nobody to tell, and no traceback
    before = set(os.listdir('/proc/self/fd'))
    with DomainLease() as lease:
        reaper = Reaper(lease.domain_id, time.time(), None)
        try:
            reaper.process.kill()
            reaper.process.wait()
            reaper.done()
        finally:
            reaper.process.kill()
            reaper.process.wait()
    assert set(os.listdir('/proc/self/fd')) == before  # both pipes' ends closed


def test_a_segment_file_another_process_holds_is_not_counted_as_left_behind() -> None:
    # what docs/faults.md counts as left in /dev/shm: not another run's, which are in use
    held, free = (Path('/dev/shm') / f'fastrtps_formation_test_{os.getpid()}_{name}'
                  for name in ('held', 'free'))
    for path in (held, free):
        path.write_bytes(b'')
    holder = subprocess.Popen([sys.executable, '-c', f'f = open({str(held)!r}); '
                               'print("ready", flush=True); import time; time.sleep(60)'],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == 'ready\n'
        assert unused_segment_files({held.name, free.name}) == {free.name}
    finally:
        holder.kill()
        holder.communicate()
        for path in (held, free):
            path.unlink()


# A formation_ros program that holds something until it is asked to stop (then what follows).
HOLDS_UNTIL_ASKED = """
import sys, time
from pathlib import Path
from formation_ros import entry
entry.install()
stop = entry.hold()
print('ready', flush=True)
while not stop():
    time.sleep(0.01)
"""
# One that takes 1 s to release what it holds.
RELEASES_IN_1_S = HOLDS_UNTIL_ASKED + """time.sleep(1.0)
Path({released!r}).write_text('released')
"""
# Its parent, with threads as the orchestrator has (rclpy's, Fast DDS'), killed at once;
# started under nohup (SIGHUP ignored) or not.
THREADED_PARENT = """
import signal, sys, threading, time
from pathlib import Path
from formation_ros.orchestrator.processes import start_child
if {nohup}:
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
for _ in range(16):
    threading.Thread(target=time.sleep, args=(60.0,), daemon=True).start()
child = start_child('child', [sys.executable, '-c', {child!r}], {{}}, Path({folder!r}))
print(child.process.pid, flush=True)
time.sleep(60.0)
"""


@pytest.mark.parametrize(('signums', 'releases'), [
    ([signal.SIGHUP] * 3, True), ([signal.SIGHUP, signal.SIGTERM], False)],
    ids=['parent-death-repeated', 'then-SIGTERM'])
def test_a_repeated_parent_death_signal_does_not_cut_a_stop_short(
        tmp_path: Path, signums: list[int], releases: bool) -> None:
    # the kernel sends it each time the child passes between dying threads of its parent;
    # a SIGINT or SIGTERM after it still ends the process at once, as a second signal does
    released = tmp_path / 'released'
    child = subprocess.Popen([sys.executable, '-c', RELEASES_IN_1_S.format(
        released=str(released))], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline() == 'ready\n'
        for signum in signums:  # while it releases what it holds (1 s)
            child.send_signal(signum)
            time.sleep(0.2)
        assert child.wait(timeout=START_TIMEOUT) == 0 and released.is_file() == releases
    finally:
        child.kill()
        child.communicate()


def test_a_child_whose_parent_died_before_it_asked_for_the_signal_still_stops(
        tmp_path: Path) -> None:
    # the orchestrator killed between the fork and the prctl: no parent-death signal would come,
    # the child would run on without a parent (0: the PID of no parent)
    child = subprocess.Popen([sys.executable, '-c', RELEASES_IN_1_S.format(
        released=str(tmp_path / 'released'))], stdout=subprocess.PIPE, text=True,
        preexec_fn=partial(_prepare_child, 0))
    try:
        assert child.wait(timeout=START_TIMEOUT) == 0  # at once: in install(), holding nothing
        assert child.stdout.read() == ''
    finally:
        child.kill()
        child.communicate()


# A program started under nohup, which stops on its first signal and says which it took.
SAYS_WHAT_STOPPED_IT = HOLDS_UNTIL_ASKED + """print(entry._asked, flush=True)
"""


def test_a_program_started_under_nohup_goes_on_through_a_hang_up() -> None:
    child = subprocess.Popen(
        [sys.executable, '-c', SAYS_WHAT_STOPPED_IT], stdout=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN))
    try:
        assert child.stdout.readline() == 'ready\n'
        child.send_signal(signal.SIGHUP)  # the terminal closed: ignored (discarded at once)
        child.send_signal(signal.SIGTERM)
        output, _ = child.communicate(timeout=START_TIMEOUT)
        assert (child.returncode, output) == (0, f'[{signal.SIGTERM.value}]\n')
    finally:
        child.kill()
        child.communicate()


@pytest.mark.parametrize('nohup', [False, False, True], ids=['1', '2', 'parent-under-nohup'])
def test_a_node_releases_what_it_holds_when_its_threaded_parent_is_killed(
        tmp_path: Path, nohup: bool) -> None:
    # an ignored SIGHUP would be inherited across exec: the parent's death would never come
    released = tmp_path / 'released'
    code = THREADED_PARENT.format(folder=str(tmp_path), nohup=nohup,
                                  child=RELEASES_IN_1_S.format(released=str(released)))
    parent = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    try:
        wait_for(lambda: 'ready' in (tmp_path / 'child.log').read_text(), START_TIMEOUT,
                 'the child to start', period=0.01)
        parent.kill()
        wait_for(released.is_file, START_TIMEOUT, 'the child to release what it holds')
    finally:
        parent.kill()
        parent.communicate()
        if running(child):
            os.kill(child, signal.SIGKILL)


def test_a_reaper_that_cannot_start_leaves_no_pipe_open(monkeypatch: pytest.MonkeyPatch) -> None:
    # a run whose reaper fails to start (the interpreter gone, no process left) must not keep
    # the write ends of its two pipes for the rest of a sweep's process
    def no_process(*_args: object, **_kwargs: object) -> None:
        raise OSError('no process')

    before = set(os.listdir('/proc/self/fd'))
    monkeypatch.setattr(subprocess, 'Popen', no_process)
    with pytest.raises(OSError, match='no process'):
        Reaper(0, time.time(), None)
    assert set(os.listdir('/proc/self/fd')) == before


def test_a_reaper_deletes_the_killed_runs_namespaces_even_when_its_bag_fails(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # a merge of the parts that raises (a part unreadable) must not leave the run's network
    # namespaces on the machine
    deleted: list[str] = []
    monkeypatch.setattr(reaper, 'delete_namespaces', deleted.extend)

    def unreadable(_bag: Path) -> None:
        raise OSError('a part is unreadable')
    monkeypatch.setattr(parts, 'merge_left_parts', unreadable)
    pipe, orchestrator_end = os.pipe()
    liveness, processes_end = os.pipe()
    for end in (orchestrator_end, processes_end):  # all gone: killed, nothing written
        os.close(end)
    try:
        with pytest.raises(OSError, match='unreadable'):  # nothing touched since: none removed
            reaper.main([str(pipe), str(liveness), str(os.getpid()), '0',
                         repr(time.time() + 3600.0), str(tmp_path / 'bag'), 'ns_a', 'ns_b'])
    finally:
        os.close(pipe)
        os.close(liveness)
    assert deleted == ['ns_a', 'ns_b']


def test_a_child_that_cannot_start_leaves_no_log_file_open(tmp_path: Path) -> None:
    before = set(os.listdir('/proc/self/fd'))
    with pytest.raises(OSError):
        start_child('/robot1/plant', [str(tmp_path / 'no-such-program')], {}, tmp_path)
    assert set(os.listdir('/proc/self/fd')) == before
