"""The fault table: what a run does when a process is stopped or killed at each phase.

`python -m formation_ros.orchestrator.faults [--out FILE] [--only NAME ...]` runs the wedge once
per fault, as a user would (`formation run` in its own process group and ROS domain), injects
the fault (a signal to the orchestrator or to one node process, at start-up or mid-run), and
measures what followed: the run's exit code and first line of complaint, the time from the fault
to the orchestrator's exit and to the last process of the run gone, what the bag kept (read back
with rosbags, after `formation bag recover` when it needs it), and anything left behind
(processes, Fast DDS shared-memory files). It prints the table as Markdown, and writes it to
FILE with --out (docs/faults.md is made this way).
"""

import argparse
from dataclasses import dataclass
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Callable, Sequence, TypeVar

import yaml

from formation_ros.orchestrator.processes import unused_segment_files
from formation_ros.resources import config_file

_BIN = Path(sys.executable).parent
_POLL = 0.02  # [s] between looks at the run's processes and files
_EXIT_TIMEOUT = 60.0  # [s] the longest a run may take to end after its fault
_RUNNING_BAG_BYTES = 200_000  # a run counts as under way once its bag holds this much
# [s] simulated: long enough that a lockstep fault lands mid-run; a realtime run goes to its end
_DURATIONS = {'lockstep': 120.0, 'realtime': 8.0}
F = TypeVar('F')  # a fault of either table
R = TypeVar('R')  # its outcome


@dataclass(frozen=True)
class Fault:
    """One fault: which signal goes to which process, when."""

    name: str
    target: str  # 'orchestrator', or a node process: '<namespace>/<executable>'
    signum: signal.Signals
    phase: str  # 'start-up' (`delay` s after the launch) or 'running' (the bag is filling)
    delay: float = 0.0  # [s]
    layout: str = 'node'
    clock: str = 'lockstep'
    resume_after: float | None = None  # [s] SIGSTOP only: SIGCONT after this
    again_after: float | None = None  # [s] the same signal once more after this


FAULTS = (
    Fault('Ctrl-C while the processes start', 'orchestrator', signal.SIGINT, 'start-up', 0.5),
    Fault('Ctrl-C during the barrier', 'orchestrator', signal.SIGINT, 'start-up', 3.0),
    Fault('Ctrl-C mid-run', 'orchestrator', signal.SIGINT, 'running'),
    Fault('Ctrl-C twice mid-run', 'orchestrator', signal.SIGINT, 'running', again_after=0.05),
    Fault('SIGTERM mid-run', 'orchestrator', signal.SIGTERM, 'running'),
    Fault('SIGTERM mid-run, composed', 'orchestrator', signal.SIGTERM, 'running',
          layout='composed'),
    Fault('orchestrator SIGKILLed mid-run', 'orchestrator', signal.SIGKILL, 'running'),
    Fault('recorder SIGKILLed mid-run', '/formation/recorder', signal.SIGKILL, 'running'),
    Fault('plant SIGKILLed mid-run', '/robot2/plant', signal.SIGKILL, 'running'),
    Fault('follower SIGKILLed mid-run', '/robot3/follower', signal.SIGKILL, 'running'),
    Fault('robot host SIGKILLed mid-run', '/robot4/host', signal.SIGKILL, 'running',
          layout='robot'),
    Fault('follower stopped (SIGSTOP) mid-run', '/robot3/follower', signal.SIGSTOP, 'running'),
    Fault('follower stopped 1 s, realtime', '/robot3/follower', signal.SIGSTOP, 'running',
          clock='realtime', resume_after=1.0),
)


@dataclass
class Outcome:
    """What a run did after its fault."""

    fault: Fault
    exit_code: int | None
    said: str  # the first line of complaint on stderr
    to_exit: float  # [s] from the fault to the orchestrator's exit
    to_all_gone: float  # [s] from the fault to the last process of the run gone
    data: str  # what the bag kept
    left: str  # processes or files left behind

    def row(self) -> str:
        code = ('none (still running)' if self.exit_code is None else
                f'killed by {signal.Signals(-self.exit_code).name}' if self.exit_code < 0
                else str(self.exit_code))
        return (f'| {self.fault.name} | {self.fault.layout}, {self.fault.clock} | {self.said} | '
                f'{code} | {self.to_exit:.2f} | {self.to_all_gone:.2f} | {self.data} | '
                f'{self.left} |')


def run_processes(domain: int) -> list[int]:
    """Return the live processes (not zombies) whose environment has ROS_DOMAIN_ID=domain."""
    marker = f'ROS_DOMAIN_ID={domain}'.encode()
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if marker in (entry / 'environ').read_bytes().split(b'\0') and (
                    entry / 'stat').read_text().rsplit(') ', 1)[1][:1] != 'Z':
                found.append(int(entry.name))
        except (OSError, IndexError):
            continue
    return found


def node_process(domain: int, target: str) -> int | None:
    """The PID of the run's process for '<namespace>/<executable>' ('host': a robot's host)."""
    namespace, executable = target.rsplit('/', 1)
    for pid in run_processes(domain):
        try:
            args = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        host = namespace.strip('/') if executable == 'host' else (  # or a node and its part
            f'{namespace.strip("/")}_{executable}')                 # recorder (--record-at)
        if any(arg.endswith(f'{host}.json'.encode()) for arg in args):
            return pid
        if executable != 'host' and f'__ns:={namespace}'.encode() in args and any(
                arg.endswith(executable.encode()) for arg in args):
            return pid
    return None


def wait_until(condition: Callable[[], object], timeout: float) -> object:
    """condition()'s first true value before the deadline, else None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(_POLL)
    return None


def shm_files() -> set[str]:
    return {path.name for path in Path('/dev/shm').glob('*fastrtps*')}


def bag_contents(bag: Path) -> str:
    """What a bag holds: its messages, read with rosbags; recovered first when it must be."""
    from rosbags.rosbag2 import Reader
    if not bag.is_dir():
        return 'no bag'
    kept = 'scenario.yaml kept' if (bag / 'scenario.yaml').is_file() else 'no scenario.yaml'
    recovered = ''
    if not (bag / 'metadata.yaml').is_file():
        done = subprocess.run([str(_BIN / 'formation'), 'bag', 'recover', str(bag)],
                              capture_output=True, text=True, timeout=120)
        recovered = 'recovered, ' if done.returncode == 0 else 'not recoverable, '
    try:
        with Reader(bag) as reader:
            count = reader.message_count
            seconds = reader.duration / 1e9
    except Exception as error:  # any failure to read is the finding
        return f'{recovered}unreadable ({type(error).__name__}); {kept}'
    return f'{recovered}{count} messages, {seconds:.1f} s; {kept}'


def inject(fault: Fault, domain: int, run: subprocess.Popen, bag: Path) -> float | None:
    """Wait for the fault's phase, send its signal(s); the monotonic time of the fault."""
    if fault.phase == 'start-up':
        time.sleep(fault.delay)  # the fault is injected at a chosen moment, not awaited
    elif not wait_until(lambda: (bag / 'bag.mcap').is_file()
                        and (bag / 'bag.mcap').stat().st_size > _RUNNING_BAG_BYTES, 120.0):
        return None
    pid = run.pid if fault.target == 'orchestrator' else node_process(domain, fault.target)
    if pid is None:
        return None
    sent = time.monotonic()
    os.kill(pid, fault.signum)
    if fault.again_after is not None:
        time.sleep(fault.again_after)
        os.kill(pid, fault.signum)
    if fault.resume_after is not None:
        time.sleep(fault.resume_after)
        os.kill(pid, signal.SIGCONT)
    return sent


def run_with_fault(fault: Fault, domain: int, scratch: Path) -> Outcome:
    """One run of the wedge with `fault`, measured."""
    run_dir = scratch / fault.name.replace(' ', '_').replace(',', '')
    scenario = scratch / f'wedge_{fault.clock}.yaml'
    if not scenario.exists():
        data = yaml.safe_load(config_file('wedge.yaml').read_text())
        scenario.write_text(yaml.safe_dump({**data, 'duration': _DURATIONS[fault.clock]}))
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain), 'PYTHONUNBUFFERED': '1'}
    shm_before = shm_files()
    with open(scratch / 'stderr.txt', 'w+') as errors:
        run = subprocess.Popen([str(_BIN / 'formation'), 'run', str(scenario), '--layout',
                                fault.layout, '--clock', fault.clock, '--run-dir',
                                str(run_dir), '--quiet'], env=env, stdin=subprocess.DEVNULL,
                               stdout=subprocess.DEVNULL, stderr=errors,
                               start_new_session=True)
        try:
            sent = inject(fault, domain, run, run_dir / 'bag')
            if sent is None:
                run.send_signal(signal.SIGKILL)
                return Outcome(fault, None, 'the fault could not be injected', 0.0, 0.0, '-', '-')
            code = wait_until(lambda: run.poll() is not None, _EXIT_TIMEOUT)
            exited = time.monotonic()
            gone = wait_until(lambda: not run_processes(domain), 20.0)
            all_gone = time.monotonic()
        finally:
            left = run_processes(domain)
            for pid in left:
                os.kill(pid, signal.SIGKILL)
            run.wait()
        errors.seek(0)
        said = next((line.strip() for line in errors if line.startswith('formation')), '')
    said = (said + _dropped(run_dir / 'summary.json')).strip()
    leaked = unused_segment_files(shm_files() - shm_before)  # another run's are in use
    left_behind = ', '.join(filter(None, [f'{len(left)} processes' if left else '',
                                          f'{len(leaked)} shm files' if leaked else '']))
    return Outcome(fault, run.returncode if code else None,
                   said.replace('|', '/')[:160] or '-', exited - sent,
                   all_gone - sent if gone else float('nan'), bag_contents(run_dir / 'bag'),
                   left_behind or 'nothing')


def _dropped(summary: Path) -> str:
    """What a completed realtime run's summary says of the stale samples its robots dropped."""
    try:
        dropped = json.loads(summary.read_text()).get('stale_samples_dropped') or {}
    except (OSError, ValueError):
        return ''
    counts = ', '.join(f'{robot} {count}' for robot, count in dropped.items() if count)
    return f' completed; stale samples dropped: {counts or "none"}' if dropped else ''


def table(outcomes: Sequence[Outcome]) -> str:
    lines = ['| fault | layout, clock | what the run said | exit | to exit s | all gone s '
             '| data kept | left behind |', '|---|---|---|---|---|---|---|---|']
    return '\n'.join(lines + [outcome.row() for outcome in outcomes])


def fault_parser(module: str, doc: str) -> argparse.ArgumentParser:
    """The options both fault tables take: where to write the table, the ROS domain."""
    parser = argparse.ArgumentParser(prog=f'python -m {module}', description=doc.splitlines()[0])
    parser.add_argument('--out', type=Path, help='also write the table to this file')
    parser.add_argument('--domain-id', type=int, default=os.getpid() % 100 + 1)
    return parser


def tabulate(faults: Sequence[F], run: Callable[[F, int, Path], R], domain_id: int,
             label: Callable[[F], str]) -> list[R]:
    """Each fault's outcome, one run after another in a scratch directory removed after."""
    with tempfile.TemporaryDirectory(prefix='formation-faults-') as scratch:
        outcomes = []
        for fault in faults:
            outcomes.append(run(fault, domain_id, Path(scratch)))
            print(f'{label(fault)}: done', file=sys.stderr, flush=True)
    return outcomes


def publish(text: str, out: Path | None, document: Callable[[str], str]) -> int:
    """Print the table, and write its page to `out` when given."""
    print(text)
    if out:
        out.write_text(document(text))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = fault_parser('formation_ros.orchestrator.faults', __doc__)
    parser.add_argument('--only', nargs='+', metavar='NAME', choices=[f.name for f in FAULTS],
                        help='only these faults (by name)')
    args = parser.parse_args(argv)
    faults = [fault for fault in FAULTS if not args.only or fault.name in args.only]
    outcomes = tabulate(faults, run_with_fault, args.domain_id, lambda fault: fault.name)
    return publish(table(outcomes), args.out, document)


def document(table_text: str) -> str:
    """docs/faults.md: what the table is, how it was made, the table."""
    return (f'# Faults: what a run does when a process is stopped or killed\n\n'
            f'Made by `python -m formation_ros.orchestrator.faults --out docs/faults.md` '
            f'(rerun it to refresh the figures). {_DOC_INTRO}\n\n{table_text}\n')


_DOC_INTRO = (
    'Each row is one run of config/wedge.yaml (lockstep for 120 s, so every fault lands mid-run; '
    'realtime for 8 s) '
    'with `formation run`, as a user starts it, in its own process group and ROS domain. '
    '"to exit" is the time from the fault to the exit of `formation run`, "all gone" to the '
    'last process of the run gone; "data kept" is the bag read back with rosbags (after '
    '`formation bag recover` when it had no metadata.yaml); "left behind" counts the processes '
    'still alive 20 s after the exit (then killed) and the Fast DDS shared-memory files the run '
    'added to /dev/shm that no live process uses (those of other runs, in use, do not count). '
    'Exit codes: 0 completed within tolerance, 1 failed, 2 bad input, 3 out of '
    'tolerance, 130 interrupted.')


if __name__ == '__main__':
    raise SystemExit(main())
