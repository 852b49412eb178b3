"""Child processes of a run: isolated environment, logs, a shutdown that leaves nothing behind."""

import ctypes
from dataclasses import dataclass
from functools import partial
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time
from typing import Callable, IO, Iterable, Iterator, Sequence

_PR_SET_PDEATHSIG = 1  # prctl option (linux/prctl.h)


@dataclass(frozen=True)
class Grace:
    """How long a shutdown waits after SIGINT, then after SIGTERM, before SIGKILL [s].

    Each wait grows with the processes stopping at once: they share the cores to tear down
    (~0.1 s of CPU each, measured; a bag's summary more: docs/benchmarks.md).
    """

    interrupt: float = 3.0
    terminate: float = 1.5
    per_process: float = 0.2  # added for every process stopping beyond the first

    def waits(self, processes: int) -> tuple[tuple[signal.Signals, float], ...]:
        """(signal, wait) of each step of the escalation for that many processes."""
        extra = self.per_process * max(0, processes - 1)
        return ((signal.SIGINT, self.interrupt + extra), (signal.SIGTERM, self.terminate + extra))


# LOCALHOST discovery makes Fast DDS probe 127.0.0.1 on the ports of participant ids below
# maxInitialPeersRange (default 4): with more processes than that, some pairs never meet. This
# default profile raises the range; SHM stays the transport between processes of one machine.
# A graph's processes start over several seconds on 2 cores, after the first ones' initial
# announcements (5 in 0.5 s, then one every 3 s): announcing every second, the node layout's
# start-up took 7.0-7.6 s instead of 8.4-8.9 (docs/benchmarks.md).
# Localhost only (the default, LOCALHOST_ONLY below): UDP sends and listens on 127.0.0.1 alone
# (interfaceWhiteList), and discovery goes to 127.0.0.1's participant ports (initial peers), never
# to a multicast group.
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>formation_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>formation_udp</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>{peers_range}</maxInitialPeersRange>{udp}
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="formation_ros" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>{discovery}
        </builtin>
        <userTransports>{shm}
          <transport_id>formation_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>{writer}
  </profiles>
</dds>
"""
_SHM = """
          <transport_id>formation_shm</transport_id>"""
PEERS_RANGE = 120  # participants probed per address: a process per node of a large team
LOCALHOST_ONLY = {'udp': """
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>""",
                  'discovery': """
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>""", 'shm': _SHM, 'peers_range': PEERS_RANGE, 'writer': ''}
NETWORK = {'udp': '', 'discovery': '', 'shm': _SHM, 'peers_range': PEERS_RANGE, 'writer': ''}
# Reliable writers announce what they sent every 0.25 s (Fast DDS: 3 s), so that a reader that
# lost datagrams (a link down, a send dropped) asks for them again within that.
_QUICK_REPAIR = """
    <data_writer profile_name="formation_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>250000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>"""


def _locator(address: str) -> str:
    return f"""
            <locator><udpv4><address>{address}</address></udpv4></locator>"""


def peers_profile(own: str, peers: Sequence[str], peers_range: int) -> str:
    """A Fast DDS profile of UDP on the address `own` alone, discovery by unicast to `peers`.

    No shared memory: the hosts of a team on separate network stacks (network namespaces share
    /dev/shm, separate computers do not) talk UDP only, as over a real link. `peers_range`:
    the participants probed per peer address (those of its processes). Sends never block: on
    a link that is down, a peer's datagrams wait for its address to resolve (ARP, up to ~3 s)
    and fill the socket's buffer, and a blocking send then stalls the publishing node (its
    whole host: measured, 2 s of a 1 s cut); a datagram that does not fit is dropped instead,
    and reliable topics resend it.
    """
    return FASTDDS_PROFILE.format(
        udp=f"""
        <non_blocking_send>true</non_blocking_send>
        <interfaceWhiteList><address>{own}</address></interfaceWhiteList>""",
        discovery=f"""
          <metatrafficUnicastLocatorList>{_locator(own)}
          </metatrafficUnicastLocatorList>
          <initialPeersList>{''.join(_locator(peer) for peer in peers)}
          </initialPeersList>""", shm='', peers_range=peers_range, writer=_QUICK_REPAIR)


def profile_environment(env: dict[str, str], profile: Path, text: str) -> dict[str, str]:
    """`env` with the Fast DDS profile `text`, written to `profile`, in force alone."""
    profile.write_text(text)
    env = {**env, 'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile.resolve()),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT'}
    env.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)
    return env


def isolated_environment(domain_id: int | None, network: bool,
                         run_dir: Path) -> dict[str, str]:
    """The environment of a run's processes.

    Its own ROS_DOMAIN_ID (the caller's, else one derived from this process id), and discovery
    and traffic limited to this machine unless `network` is set: default discovery multicasts on
    the LAN, where real robots may listen. With the run's profile, loopback and shared memory
    only, and ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so that the profile rules: with
    LOCALHOST, rmw_fastrtps 8.4 adds a UDP transport of its own beside the profile's, which
    bound 0.0.0.0 and the network interfaces' addresses. A user's own Fast DDS profile file is
    kept, with LOCALHOST discovery then.
    """
    env = dict(os.environ)
    own_profile = not (env.get('FASTDDS_DEFAULT_PROFILES_FILE')
                       or env.get('FASTRTPS_DEFAULT_PROFILES_FILE'))
    if own_profile:
        profile = run_dir / 'fastdds_profile.xml'
        profile.write_text(FASTDDS_PROFILE.format(**(NETWORK if network else LOCALHOST_ONLY)))
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile.resolve())  # Fast DDS 2.x name
    if domain_id is None:
        domain_id = int(env['ROS_DOMAIN_ID']) if env.get('ROS_DOMAIN_ID') else (
            os.getpid() % 100 + 1)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    # Publish from the calling thread rather than through Fast DDS' asynchronous writer thread:
    # measured here, ~35 % less CPU per message between processes (see docs/benchmarks.md).
    env.setdefault('RMW_FASTRTPS_PUBLICATION_MODE', 'SYNCHRONOUS')
    # One BLAS thread per process: a node's matrices are small, and OpenBLAS' pool of a thread
    # per core spins while numpy is imported, ~0.1 s of CPU in every process of the run.
    env.setdefault('OPENBLAS_NUM_THREADS', '1')
    if not network:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT' if own_profile else 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    # a crash (SIGSEGV, SIGABRT, ...) leaves the Python traceback of every thread in its log
    env.setdefault('PYTHONFAULTHANDLER', '1')
    return env


def executable_command(executable: str, module: str) -> list[str]:
    """How to start a node: its console script beside this interpreter, else `python -m`."""
    script = Path(sys.executable).parent / executable
    if script.exists():
        return [str(script)]
    found = shutil.which(executable)
    return [found] if found else [sys.executable, '-m', module]


@dataclass
class Child:
    """A started node process and its log."""

    name: str
    process: subprocess.Popen
    log_path: Path
    log: IO[bytes]

    def exit_code(self) -> int | None:
        return self.process.poll()

    def log_tail(self, lines: int = 15) -> str:
        """The last lines the process printed."""
        self.log.flush()
        text = self.log_path.read_text(errors='replace').splitlines()
        return '\n'.join(text[-lines:])


def _prepare_child(parent: int) -> None:
    """In the child before exec: block SIGINT, SIGTERM and SIGHUP; get SIGHUP when we die (Linux).

    The blocked signals wait for the node's own handlers, which unblock them (formation_ros.entry):
    a stop sent during the interpreter's start-up is neither lost nor a traceback. The parent's
    death comes as entry.PARENT_DIED, which may come more than once. A `parent` that died
    between the fork and the prctl sends none: the child then sends it to itself. An
    orchestrator started under nohup ignores SIGHUP, which its children would inherit and never
    get: not ignored here.
    """
    signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGINT, signal.SIGTERM, signal.SIGHUP))
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    if sys.platform == 'linux':
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGHUP)
        if os.getppid() != parent:  # adopted already: no death of a parent is left to signal
            os.kill(os.getpid(), signal.SIGHUP)  # blocked: pending through exec until handled


def start_child(name: str, command: Sequence[str], env: dict[str, str], log_dir: Path,
                keep: Sequence[int] = ()) -> Child:
    """Start a node process.

    It gets its own session, so that a terminal's Ctrl-C reaches only the orchestrator, which
    then stops it in order; on Linux it is also sent SIGHUP if the orchestrator itself dies. It
    starts with SIGINT, SIGTERM and SIGHUP blocked, for formation_ros' handlers to unblock (see
    _prepare_child): a `command` must be one of its programs. It inherits the file descriptors
    `keep` (the reaper's liveness pipe: Reaper.liveness), and no other.
    """
    log_path = log_dir / f'{name.strip("/").replace("/", "_")}.log'
    log = open(log_path, 'wb')
    try:
        process = subprocess.Popen(
            list(command), env=env, stdin=subprocess.DEVNULL, stdout=log,
            stderr=subprocess.STDOUT, start_new_session=True,
            preexec_fn=partial(_prepare_child, os.getpid()), pass_fds=tuple(keep))
    except BaseException:  # not started: nothing will write to it
        log.close()
        raise
    return Child(name, process, log_path, log)


def stop_children(children: Sequence[Child], grace: Grace = Grace(),
                  before_kill: Callable[[list[Child]], None] | None = None) -> list[str]:
    """Stop every child by PID with escalating signals; returns the names that needed SIGKILL.

    before_kill(children) is called with those about to be sent SIGKILL.
    """
    for signum, wait in grace.waits(sum(child.exit_code() is None for child in children)):
        alive = [child for child in children if child.exit_code() is None]
        if not alive:
            break
        for child in alive:
            _signal_group(child, signum)
        deadline = time.monotonic() + wait
        for child in alive:
            try:
                child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    alive = [child for child in children if child.exit_code() is None]
    if alive and before_kill is not None:
        before_kill(alive)
    killed = [child.name for child in alive]
    for child in children:
        if child.exit_code() is None:
            _signal_group(child, signal.SIGKILL)
        child.process.wait()
        child.log.close()
    return killed


# What a machine can start at once: the most processes measured to start on 2 cores is 51 (a
# 50-robot team with a process per robot, in 161-190 s; docs/benchmarks.md), and each takes
# ~100 MB of memory.
PROCESSES_PER_CORE = 32
PROCESS_MEMORY = 100 * 2 ** 20  # [bytes] resident memory of a Python process with rclpy


def _available_memory() -> int | None:
    """The available memory (MemAvailable, /proc/meminfo) [bytes]; None where unknown."""
    try:
        lines = Path('/proc/meminfo').read_text().splitlines()
    except OSError:
        return None
    return next((int(line.split()[1]) * 1024 for line in lines
                 if line.startswith('MemAvailable:')), None)


def process_limit() -> tuple[int, str]:
    """How many node processes this machine can start for a run, and what sets that limit."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else os.cpu_count()
    limit = PROCESSES_PER_CORE * (cores or 1)
    reason = f'{cores} cores start at most {limit} ({PROCESSES_PER_CORE} per core)'
    memory = _available_memory()
    if memory is not None and memory // PROCESS_MEMORY < limit:
        limit = memory // PROCESS_MEMORY
        reason = (f'{memory / 2 ** 30:.1f} GiB of available memory hold at most {limit} '
                  f'(~{PROCESS_MEMORY // 2 ** 20} MB each)')
    return limit, reason


def _proc_files(pids: Sequence[int], name: str) -> Iterator[str]:
    """/proc/<pid>/<name> of each process of `pids` still alive."""
    for pid in pids:
        try:
            yield Path(f'/proc/{pid}/{name}').read_text()
        except OSError:
            continue


def resident_bytes(pids: Sequence[int]) -> int:
    """Total resident memory (VmRSS) of live processes [bytes]."""
    return sum(int(line.split()[1]) * 1024 for status in _proc_files(pids, 'status')
               for line in status.splitlines() if line.startswith('VmRSS:'))


def cpu_seconds(pids: Sequence[int]) -> float:
    """CPU time (user + system, every thread) of live processes so far [s], from /proc."""
    ticks = 0
    for stat in _proc_files(pids, 'stat'):
        fields = stat[stat.rindex(')') + 2:].split()
        ticks += int(fields[11]) + int(fields[12])  # utime, stime: fields 14 and 15 of stat
    return ticks / os.sysconf('SC_CLK_TCK')


SHM_DIR = Path('/dev/shm')
_PORTS_PER_DOMAIN = 250  # RTPS port formula: 7400 + 250 * domain + offset
_PORT_BASE = 7400


def _held_shared_memory(pid: int) -> set[str]:
    """The /dev/shm files that a process holds open (its file descriptors)."""
    prefix = f'{SHM_DIR}/'
    held = set()
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        try:
            link = os.readlink(fd)
        except OSError:  # closed meanwhile (this listing's own descriptor, in this process)
            continue
        if link.startswith(prefix):
            held.add(link.removeprefix(prefix))
    return held


def _used_shared_memory(pid: int) -> set[str]:
    """The /dev/shm files that a process maps or holds open (OSError once it is gone)."""
    prefix = f'{SHM_DIR}/'
    maps = Path(f'/proc/{pid}/maps').read_text()
    return _held_shared_memory(pid) | {
        line.split(None, 5)[5].removeprefix(prefix) for line in maps.splitlines()
        if prefix in line and len(line.split(None, 5)) == 6}


def _segments_in_use() -> set[str]:
    """The Fast DDS segments that some live process uses.

    This process's own mappings of other participants' data segments do not count: Fast DDS
    keeps them after its context is shut down, until the process exits.
    """
    used: set[str | None] = set()
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            names = _used_shared_memory(int(entry.name))
        except OSError:  # gone, or not ours to read
            continue
        segments = {_segment(name) for name in names}
        if int(entry.name) == os.getpid():
            segments = {segment for segment in segments
                        if segment is not None and segment.startswith('fastrtps_port')}
        used |= segments
    return {segment for segment in used if segment is not None}


def unused_segment_files(names: Iterable[str]) -> set[str]:
    """Those of the /dev/shm file names whose Fast DDS segment no live process uses."""
    in_use = _segments_in_use()
    return {name for name in names if _segment(name) not in in_use}


def _in_domain(name: str, domain_id: int) -> bool:
    """True for a Fast DDS port segment of this domain, or a participant data segment."""
    if not name.startswith('fastrtps_port'):
        return True
    digits = name.removeprefix('fastrtps_port').split('_')[0]
    low = _PORT_BASE + _PORTS_PER_DOMAIN * domain_id
    return digits.isdigit() and low <= int(digits) < low + _PORTS_PER_DOMAIN


def _segment(name: str) -> str | None:
    """The Fast DDS segment a /dev/shm file belongs to (itself, its _el lock, its sem mutex)."""
    base = name.removeprefix('sem.').removesuffix('_mutex').removesuffix('_el')
    return base if base.startswith('fastrtps_') else None


class SharedMemoryLedger:
    """The Fast DDS shared-memory segments of a run's processes, noted while they live.

    A process stopped by SIGKILL cannot unlink its segments, and the port segments of the
    shared-memory transport (fastrtps_port7000, 7001, ...) follow no domain. Fast DDS holds the
    _el lock file of each segment a process owns (its participant's, its listening ports') open:
    the run notes those, to remove at its end the ones that no live process uses any more.
    """

    def __init__(self) -> None:
        self.segments: set[str] = set()

    def note(self, pids: Sequence[int]) -> None:
        """Note the segments that these processes own now."""
        for pid in pids:
            try:
                held = _held_shared_memory(pid)
            except OSError:  # gone
                continue
            self.segments.update(segment for name in held if name.endswith('_el')
                                 and (segment := _segment(name)) is not None)

    def note_touched_since(self, since: float) -> None:
        """Note every segment written since `since` (epoch seconds).

        Once a killed run's processes are all gone, whatever of those no live process uses is
        theirs.
        """
        for path in SHM_DIR.glob('*fastrtps_*'):
            try:
                touched = path.stat().st_mtime >= since
            except OSError:
                continue
            if touched and (segment := _segment(path.name)) is not None:
                self.segments.add(segment)


def remove_stale_shared_memory(domain_id: int, since: float,
                               ledger: SharedMemoryLedger | None = None) -> list[str]:
    """Remove the Fast DDS shared-memory files a run's killed processes left behind.

    A segment is a fastrtps_* file with its _el lock and sem.*_mutex companions; one is removed
    when no live process uses any of its files (see _segments_in_use), and the run's `ledger`
    noted it, or it was modified since `since` (epoch seconds) and, for a port segment, its port
    belongs to `domain_id` (7400 + 250 domain + offset).
    """
    if not SHM_DIR.is_dir():
        return []
    in_use = _segments_in_use()
    noted = ledger.segments if ledger is not None else set()
    removed = []
    for path in SHM_DIR.glob('*fastrtps_*'):
        segment = _segment(path.name)
        try:
            stale = segment is not None and segment not in in_use and (
                segment in noted
                or (path.stat().st_mtime >= since and _in_domain(segment, domain_id)))
        except OSError:
            continue
        if stale:
            path.unlink(missing_ok=True)
            removed.append(path.name)
    return removed


def _signal_group(child: Child, signum: int) -> None:
    try:
        os.killpg(child.process.pid, signum)
    except ProcessLookupError:
        pass


class Reaper:
    """The run's reaper process (orchestrator.reaper): it cleans up if this process is killed.

    Two pipes lead to it. The write end of the first only this process holds: its closing with
    nothing written says this process was killed. The write end of the second, `liveness`, every
    process of the run holds (start_child's `keep`): its end of file says they have all exited,
    however recently started.
    """

    def __init__(self, domain_id: int, since: float, bag: Path | None,
                 namespaces: Sequence[str] = ()) -> None:
        read, self._write = os.pipe()
        alive, self.liveness = os.pipe()
        command = [sys.executable, '-m', 'formation_ros.orchestrator.reaper', str(read),
                   str(alive), str(os.getpid()), str(domain_id), repr(since), str(bag or ''),
                   *namespaces]
        try:
            self.process = subprocess.Popen(command, stdin=subprocess.DEVNULL,
                                            pass_fds=(read, alive), start_new_session=True)
        except BaseException:
            os.close(self._write)
            os.close(self.liveness)
            raise
        finally:
            os.close(read)
            os.close(alive)

    def done(self, timeout: float = 5.0) -> None:
        """This process has cleaned up: the reaper ends without doing anything.

        A reaper that is gone already (killed: a signal to its process group) is not told.
        """
        if self._write is None:
            return
        try:
            os.write(self._write, b'.')
        except BrokenPipeError:
            pass
        finally:
            os.close(self._write)
            os.close(self.liveness)
            self._write = None
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
