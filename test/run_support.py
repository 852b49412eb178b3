"""Support for tests that start ROS: isolated domains, processes, in-process graphs.

Every test that starts ROS entities holds a lease on its own ROS_DOMAIN_ID (one of DOMAINS,
reserved by a lock file) and uses localhost-only discovery. A process is started in its own
session and stopped as a group: SIGINT, then SIGTERM, then SIGKILL, each after a grace without an
exit, always reaped; what outlives it is killed and reported. An in-process graph is one fresh
rclpy Context with a SingleThreadedExecutor, always spun with a timeout. Conditions are polled
until a deadline (`wait_for`, `RosGraph.spin_until`), never slept on.
"""

from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
import fcntl
import itertools
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Callable, IO, Iterable, Iterator, Sequence, TypeVar

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

from formation_ros.nodes.qos import STATE_QOS
from formation_ros.orchestrator.faults import node_process
from formation_ros.orchestrator.faults import run_processes as processes_in_domain

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'
BIN = Path(sys.executable).parent
# Inside 1..232 and away from the other users of this machine's domains: `formation run` derives
# 1..100 from its pid, 93..99 are taken by hand, and checkouts older than this module lease
# 101..149 for in-process graphs and take 141..149 without a lease (test_report).
DOMAINS = tuple(range(150, 230))
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
STOP_GRACE = 5.0  # [s] for a process group to end after each of STOP_SIGNALS
SPIN_STEP = 0.05  # [s] timeout of one spin_once
POLL_PERIOD = 0.05  # [s] between two looks at the outside world (processes, files)
# Variables that would widen or redirect discovery: an isolated run has none of them.
NOT_ISOLATED = ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS')
_LOCK_DIR = Path(tempfile.gettempdir()) / 'formation_ros_test_domains'
_LEASES = itertools.count()
T = TypeVar('T')


# --- waiting ------------------------------------------------------------------------------------
def poll(predicate: Callable[[], T], timeout: float, what: str,
         step: Callable[[float], object]) -> T:
    """predicate()'s first true value, step(seconds left) between two calls; fails at the deadline.

    The one polling loop: `wait_for` sleeps between the calls, `RosGraph.spin_until` spins.
    """
    deadline = time.monotonic() + timeout
    while not (value := predicate()):
        left = deadline - time.monotonic()
        if left <= 0.0:
            raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
        step(left)
    return value


def wait_for(predicate: Callable[[], T], timeout: float, what: str,
             period: float = POLL_PERIOD) -> T:
    """Check a condition about the outside world (processes, files) until a deadline."""
    return poll(predicate, timeout, what, lambda left: time.sleep(min(period, left)))


# --- domains ------------------------------------------------------------------------------------
class DomainLease:
    """A ROS_DOMAIN_ID held for one test (or one module's fixture); a context manager too.

    Derived from the pid and a per-process counter, then the next one whose lock file no other
    live process holds (flock, released on exit too). The lock keeps concurrent test sessions on
    this machine (another checkout running the same tests) out of each other's domains.
    """

    def __init__(self, domains: Sequence[int] = DOMAINS) -> None:
        _LOCK_DIR.mkdir(mode=0o777, exist_ok=True)
        start = os.getpid() * 37 + next(_LEASES)
        for offset in range(len(domains)):
            domain = domains[(start + offset) % len(domains)]
            fd = os.open(_LOCK_DIR / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            self.domain_id, self._fd = domain, fd
            return
        raise AssertionError(f'every ROS domain in {domains[0]}..{domains[-1]} is in use')

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> 'DomainLease':
        return self

    def __exit__(self, *exception: object) -> None:
        self.release()


def isolation(domain: int) -> dict[str, str]:
    """The variables that put a ROS process in its own localhost-only domain."""
    return {'ROS_DOMAIN_ID': str(domain), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'RCUTILS_COLORIZED_OUTPUT': '0', 'PYTHONUNBUFFERED': '1'}


def ros_environment(domain: int) -> dict[str, str]:
    """os.environ for a process in an isolated, localhost-only domain."""
    env = {name: value for name, value in os.environ.items() if name not in NOT_ISOLATED}
    env.update(isolation(domain))
    return env


def kill_domain(domain: int) -> list[int]:
    """SIGKILL every process left in the domain; returns their PIDs."""
    left = processes_in_domain(domain)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return left


# --- processes ----------------------------------------------------------------------------------
def start_process(command: Sequence[str], env: dict[str, str], cwd: Path | str | None,
                  output: int | IO = subprocess.PIPE,
                  errors: int | IO = subprocess.PIPE) -> subprocess.Popen:
    """A process in its own session (so it leads its own group), text output, no stdin."""
    return subprocess.Popen(list(command), env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                            stdout=output, stderr=errors, start_new_session=True, text=True)


def signal_group(pgid: int, signum: int) -> bool:
    """Send signum to a process group; False when the group is gone (0: only look)."""
    try:
        os.killpg(pgid, signum)
    except ProcessLookupError:
        return False
    return True


def group_alive(pgid: int) -> bool:
    """True while any process of the group exists (an unreaped leader included)."""
    return signal_group(pgid, 0)


def end_group(process: subprocess.Popen, reap: Callable[[float], T],
              grace: float = STOP_GRACE) -> T | None:
    """Stop a process that leads its group; what reap(timeout) gave (None: it gave nothing).

    Each of STOP_SIGNALS goes to the group until reap (which waits for and reaps the leader)
    returns within `grace`. The members still alive `grace` after the leader are SIGKILLed,
    and the test fails naming them.
    """
    result = None
    for signum in STOP_SIGNALS:
        if process.poll() is None or group_alive(process.pid):  # else its id may be reused
            signal_group(process.pid, signum)
        try:
            result = reap(grace)
            break
        except subprocess.TimeoutExpired:
            continue
    process.wait()  # dead by SIGKILL at the latest; reap() may still be reading its pipes
    try:
        wait_for(lambda: not group_alive(process.pid), grace, 'the rest of its group')
    except AssertionError:
        signal_group(process.pid, signal.SIGKILL)
        raise AssertionError(f'{process.args}: processes of its group outlived it (killed)')
    return result


def stop(process: subprocess.Popen, grace: float = STOP_GRACE) -> tuple[str, str]:
    """end_group with its output read meanwhile; returns that output ('' when not piped)."""
    output = end_group(process, lambda timeout: process.communicate(timeout=timeout), grace)
    return tuple(text or '' for text in output or ('', ''))


def finish(process: subprocess.Popen, timeout: float) -> subprocess.CompletedProcess:
    """Wait for a process; on timeout stop its group and fail with what it printed."""
    try:
        out, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        out, err = stop(process)
        raise AssertionError(f'{process.args} did not finish in {timeout} s:\n{out}\n{err}')
    return subprocess.CompletedProcess(process.args, process.returncode, out, err)


class NodeProcess:
    """A node executable in its own session; its stdout and stderr are collected by threads."""

    def __init__(self, argv: list[str], domain_id: int, cwd: str | None = None) -> None:
        self.argv = argv
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._changed = threading.Condition()
        self.process = start_process(argv, ros_environment(domain_id), cwd)
        self.pgid = self.process.pid  # start_new_session: the child leads its own group
        self._readers = [threading.Thread(target=self._read, args=(stream, lines), daemon=True)
                         for stream, lines in ((self.process.stdout, self.stdout),
                                               (self.process.stderr, self.stderr))]
        for reader in self._readers:
            reader.start()

    def _read(self, stream, lines: list[str]) -> None:
        for line in stream:
            with self._changed:
                lines.append(line)
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    @property
    def output(self) -> str:
        with self._changed:
            return ''.join(self.stdout) + ''.join(self.stderr)

    def wait_for_output(self, text: str, timeout: float) -> None:
        """Block (on the reader threads, not polling) until `text` appears in the output."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while text not in ''.join(self.stdout) + ''.join(self.stderr):
                left = deadline - time.monotonic()
                if left <= 0.0 or (self.process.poll() is not None
                                   and not any(r.is_alive() for r in self._readers)):
                    pytest.fail(f'{self.argv[0]}: no {text!r} within {timeout:g} s '
                                f'(exit code {self.process.poll()}); output:\n{self.output}')
                self._changed.wait(min(left, 0.5))

    def wait(self, timeout: float) -> int:
        """The exit code; fails the test when the process is still running after `timeout`."""
        try:
            code = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f'{self.argv[0]} still running after {timeout:g} s; output:\n'
                        f'{self.output}')
        for reader in self._readers:
            reader.join(timeout=5.0)
        return code

    def interrupt(self) -> None:
        """SIGINT to the process group (what Ctrl-C does)."""
        signal_group(self.pgid, signal.SIGINT)

    def group_alive(self) -> bool:
        """True while any process of the child's group exists (zombies included)."""
        return group_alive(self.pgid)

    def stop(self) -> None:
        """Teardown: end_group (fails when anything of the group outlived the node)."""
        try:
            end_group(self.process, self.process.wait)
        finally:
            for reader in self._readers:
                reader.join(timeout=5.0)
            for stream in (self.process.stdout, self.process.stderr):
                stream.close()


# --- process tests: an isolated environment and `formation` -------------------------------------
def shm_segments() -> set[str]:
    """Fast DDS shared-memory files in /dev/shm."""
    return {p.name for p in Path('/dev/shm').glob('*fastrtps*')}


def shared_memory_in_use(pids: Sequence[int] | None = None) -> set[str]:
    """Names of the /dev/shm files that these processes (default every live one) map or hold."""
    if pids is None:
        pids = [int(entry.name) for entry in Path('/proc').iterdir() if entry.name.isdigit()]
    used = set()
    for pid in pids:
        try:
            maps = Path(f'/proc/{pid}/maps').read_text().splitlines()
            fds = list(Path(f'/proc/{pid}/fd').iterdir())
        except OSError:
            continue
        used.update(line.split()[-1] for line in maps if '/dev/shm/' in line)
        for fd in fds:
            try:
                used.add(os.readlink(fd))
            except OSError:  # closed meanwhile
                continue
        used = {name for name in used if name.startswith('/dev/shm/')}
    return {name.removeprefix('/dev/shm/') for name in used}


def segment_files(name: str) -> set[str]:
    """The files of the Fast DDS segment that a file belongs to: it, its _el lock, its mutex."""
    base = name.removeprefix('sem.').removesuffix('_mutex').removesuffix('_el')
    return {base, f'{base}_el', f'sem.{base}_mutex'}


def shm_leftovers(files: set[str]) -> set[str]:
    """Those of `files` still in /dev/shm whose segment no live process uses.

    A segment another run uses stays (the port segments fastrtps_port70xx are shared by runs).
    """
    in_use = shared_memory_in_use()
    return {name for name in files
            if (Path('/dev/shm') / name).exists() and not segment_files(name) & in_use}


@dataclass
class Isolated:
    """An isolated ROS environment for one test."""

    domain: int
    env: dict[str, str]
    tmp: Path

    def start(self, command: Sequence[str]) -> subprocess.Popen:
        """Start a process in its own session with captured text output."""
        return start_process(command, self.env, self.tmp)

    def start_logged(self, command: Sequence[str], log: Path) -> subprocess.Popen:
        """Start a process in its own session with its output going to a file."""
        with open(log, 'wb') as output:
            return start_process(command, self.env, self.tmp, output, subprocess.STDOUT)

    def formation(self, *args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
        """Run `formation ARGS` to its end (its group stopped by `stop` on timeout)."""
        return self.formation_while(lambda: None, *args, timeout=timeout)[0]

    def formation_while(self, compute: Callable[[], T], *args: str,
                        timeout: float = 300.0) -> tuple[subprocess.CompletedProcess, T]:
        """Run `formation ARGS` to its end and meanwhile compute() here; both results.

        For a reference stepped by the pure core: a composed run keeps one of the 2 cores busy,
        and the core's steps take the other instead of adding their time to the test's.
        """
        process = self.start([str(BIN / 'formation'), *args])
        try:
            value = compute()
        except BaseException:
            stop(process)
            raise
        return finish(process, timeout), value

    def node_pid(self, namespace: str, executable: str) -> int | None:
        """The PID of a node process of this domain, found by its command line."""
        return node_process(self.domain, f'{namespace}/{executable}')

    def scenario(self, name: str, **changes: object) -> Path:
        """A copy of config/NAME with top-level keys changed, written under tmp."""
        data = yaml.safe_load((CONFIG / name).read_text())
        data.update(changes)
        path = self.tmp / f'{Path(name).stem}_{len(list(self.tmp.glob("*.yaml")))}.yaml'
        path.write_text(yaml.safe_dump(data))
        return path


def isolated_environment(tmp_path: Path) -> Iterator[Isolated]:
    """Fixture body: yield an Isolated; at teardown kill and report anything left running.

    Then the shared-memory files that appeared meanwhile and no live process uses are removed:
    those of the processes a test killed itself (a robot host started by hand, as on a robot's
    computer), which no run cleans up after.
    """
    before = shm_segments()
    with DomainLease() as lease:
        domain = lease.domain_id
        try:
            yield Isolated(domain, ros_environment(domain), tmp_path)
            left = kill_domain(domain)
            assert not left, f'processes left running in ROS domain {domain}: {left}'
        finally:
            kill_domain(domain)
            for name in shm_leftovers(shm_segments() - before):
                (Path('/dev/shm') / name).unlink(missing_ok=True)


def summary(run_dir: Path) -> dict:
    """The summary.json a run wrote."""
    return json.loads((run_dir / 'summary.json').read_text())


# --- in-process graphs --------------------------------------------------------------------------
def overrides(**values: object) -> list[Parameter]:
    """parameter_overrides from keyword arguments; '__' in a name stands for '.'."""
    return [Parameter(name.replace('__', '.'), value=value) for name, value in values.items()]


def all_finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(value) for value in values)


class RosGraph:
    """One isolated rclpy context: a SingleThreadedExecutor, a `tester` node, nodes under test."""

    def __init__(self, domain_id: int) -> None:
        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list[Node] = []
        self.tester = self.add(Node('tester', context=self.context))

    def add(self, node: Node) -> Node:
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def start(self, factory: Callable[..., Node], namespace: str = '/',
              **parameters: object) -> Node:
        """Construct a node under test in this context and add it to the executor."""
        return self.add(factory(context=self.context, namespace=namespace,
                                parameter_overrides=overrides(**parameters)))

    def close(self) -> None:
        try:
            for node in reversed(self.nodes):
                self.executor.remove_node(node)
                node.destroy_node()
            self.executor.shutdown(timeout_sec=1.0)
        finally:
            rclpy.try_shutdown(context=self.context)

    # --- test-side entities ---------------------------------------------------------------------
    def publisher(self, msg_type: type, topic: str):
        return self.tester.create_publisher(msg_type, topic, STATE_QOS)

    def recorder(self, msg_type: type, topic: str, node: Node | None = None) -> list:
        """Every message received on `topic` (by `node`, default the tester), in arrival order."""
        received: list = []
        (node or self.tester).create_subscription(msg_type, topic, received.append, STATE_QOS)
        return received

    def timed_recorder(self, msg_type: type, topic: str) -> list:
        """(monotonic arrival time, msg, source_timestamp [ns]) of each message on `topic`."""
        received: list = []

        def callback(msg, info) -> None:
            received.append((time.monotonic(), msg, info['source_timestamp']))
        self.tester.create_subscription(msg_type, topic, callback, STATE_QOS)
        return received

    def probe(self, node: Node, msg_type: type, topic: str) -> list:
        """A subscription added to a node under test after its own ones.

        The executor runs the ready subscriptions of one node in creation order, and a message
        published in this process is delivered to every local reader within publish(); so when
        the probe has seen a message, the node's own callback for it has run.
        """
        return self.recorder(msg_type, topic, node)

    # --- spinning -------------------------------------------------------------------------------
    def spin_until(self, predicate: Callable[[], T], timeout: float, what: str) -> T:
        """Spin until predicate() is true; fail the test naming `what` at the deadline."""
        return poll(predicate, timeout, what,
                    lambda left: self.executor.spin_once(timeout_sec=min(SPIN_STEP, left)))

    def spin_for(self, duration: float) -> None:
        """Spin (handle callbacks) for `duration` seconds: used to show that nothing happens."""
        deadline = time.monotonic() + duration
        while (left := deadline - time.monotonic()) > 0.0:
            self.executor.spin_once(timeout_sec=min(SPIN_STEP, left))

    def wait_matched(self, timeout: float = 15.0) -> None:
        """Spin until every publisher and subscription in the graph sees all its local peers."""
        def matched() -> bool:
            subs = [sub for node in self.nodes for sub in node.subscriptions]
            pubs = [pub for node in self.nodes for pub in node.publishers]
            for pub in pubs:
                peers = sum(sub.topic_name == pub.topic_name for sub in subs)
                if pub.get_subscription_count() < peers:
                    return False
            for sub in subs:
                peers = sum(pub.topic_name == sub.topic_name for pub in pubs)
                if sub.get_publisher_count() < peers:
                    return False
            return True
        self.spin_until(matched, timeout, 'publishers and subscriptions to match')

    def deliver(self, publisher, msg: object, probe: list, timeout: float = 5.0) -> None:
        """Publish msg and spin until the node under test has handled it (seen by its probe).

        The tester must be the only publisher on the topic (compared by count: NaN != NaN).
        """
        count = len(probe)
        publisher.publish(msg)
        self.spin_until(lambda: len(probe) > count, timeout,
                        f'{publisher.topic_name} to reach the node under test')


@contextmanager
def isolated_graph(monkeypatch: pytest.MonkeyPatch,
                   domain: int | None = None) -> Iterator[RosGraph]:
    """A RosGraph with this process' environment isolated, always shut down afterwards.

    In `domain` (one the caller holds, e.g. an Isolated's, to look at a run's graph), else in
    a domain leased for it.
    """
    with DomainLease() if domain is None else nullcontext() as lease:
        domain = domain if lease is None else lease.domain_id
        for name in NOT_ISOLATED:
            monkeypatch.delenv(name, raising=False)
        for name, value in isolation(domain).items():
            monkeypatch.setenv(name, value)
        graph = RosGraph(domain)
        try:
            yield graph
        finally:
            graph.close()
