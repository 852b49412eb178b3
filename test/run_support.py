"""Helpers for tests that start the orchestrator or node executables as processes.

Each test gets its own ROS_DOMAIN_ID and localhost-only discovery; whatever it started is stopped
and checked for at teardown, even when the test fails.
"""

from dataclasses import dataclass
import fcntl
import itertools
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Callable, Iterator, Sequence, TypeVar

import yaml

from formation_ros.orchestrator.faults import node_process
from formation_ros.orchestrator.faults import run_processes as processes_in_domain

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'
BIN = Path(sys.executable).parent
_DOMAINS = itertools.count()
_LOCK_DIR = Path(tempfile.gettempdir()) / 'formation_ros_test_domains'
# Inside 1..232 and away from the other users of this machine's domains: `formation run` derives
# 1..100 from its pid, and 93..99 are taken by hand.
PROCESS_DOMAINS = tuple(range(150, 230))  # tests that start `formation` or node executables
T = TypeVar('T')


class DomainLease:
    """A ROS_DOMAIN_ID held for one test.

    Derived from the pid and a per-process counter, then the next one whose lock file no other
    live process holds (flock, released on exit too). The lock keeps concurrent test sessions on
    this machine (another checkout running the same tests) out of each other's domains.
    """

    def __init__(self, domains: tuple[int, ...] = PROCESS_DOMAINS) -> None:
        _LOCK_DIR.mkdir(mode=0o777, exist_ok=True)
        start = os.getpid() * 37 + next(_DOMAINS)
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


def ros_environment(domain: int) -> dict[str, str]:
    """The environment of an isolated test run."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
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
        return subprocess.Popen(list(command), env=self.env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True, cwd=self.tmp)

    def start_logged(self, command: Sequence[str], log: Path) -> subprocess.Popen:
        """Start a process in its own session with its output going to a file."""
        with open(log, 'wb') as output:
            return subprocess.Popen(list(command), env=self.env, stdin=subprocess.DEVNULL,
                                    stdout=output, stderr=subprocess.STDOUT,
                                    start_new_session=True, cwd=self.tmp)

    def formation(self, *args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
        """Run `formation ARGS` to its end (stopped with SIGINT, then SIGKILL, on timeout)."""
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


def finish(process: subprocess.Popen, timeout: float) -> subprocess.CompletedProcess:
    """Wait for a process; on timeout stop its group and fail with what it printed."""
    try:
        out, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        out, err = stop(process)
        raise AssertionError(f'{process.args} did not finish in {timeout} s:\n{out}\n{err}')
    return subprocess.CompletedProcess(process.args, process.returncode, out, err)


def stop(process: subprocess.Popen, grace: float = 5.0) -> tuple[str, str]:
    """SIGINT the process group, then SIGKILL after `grace` seconds; returns its output."""
    for signum, wait in ((signal.SIGINT, grace), (signal.SIGKILL, grace)):
        try:
            os.killpg(process.pid, signum)
        except ProcessLookupError:
            pass
        try:
            return process.communicate(timeout=wait)
        except subprocess.TimeoutExpired:
            continue
    return ('', '')


def isolated_environment(tmp_path: Path) -> Iterator[Isolated]:
    """Fixture body: yield an Isolated; at teardown kill and report anything left running."""
    lease = DomainLease()
    domain = lease.domain_id
    try:
        yield Isolated(domain, ros_environment(domain), tmp_path)
        left = kill_domain(domain)
        assert not left, f'processes left running in ROS domain {domain}: {left}'
    finally:
        kill_domain(domain)
        lease.release()


def summary(run_dir: Path) -> dict:
    """The summary.json a run wrote."""
    return json.loads((run_dir / 'summary.json').read_text())


def wait_for(predicate, timeout: float, what: str, period: float = 0.05):
    """Check a condition about the outside world (processes, files) until a deadline."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f'timed out after {timeout} s waiting for {what}')
