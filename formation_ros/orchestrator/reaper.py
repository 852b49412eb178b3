"""What a killed `formation run` leaves, cleaned up: its processes' shared memory and its bag.

`formation run` starts this first (`python -m formation_ros.orchestrator.reaper`), in a session
of its own, with the read ends of two pipes (processes.Reaper): the write end of the first only
the orchestrator holds; that of the second, every process of the run. While the orchestrator
lives, the reaper notes each second the Fast DDS segments it and its children own
(processes.SharedMemoryLedger). At a normal end the orchestrator cleans up itself and then
writes one byte. When the first pipe closes with nothing in it, the orchestrator was killed: the
reaper waits for the end of file of the second, i.e. for every process of the run to end (they
are stopped with their parent; one started a moment before the kill too, which no note has
seen), removes the segments they left, recovers the bag when its recorder did not close it or
merges the parts of a bag recorded at the hosts (orchestrator/parts), and deletes the run's
network namespaces (`--netns`).
"""

import os
from pathlib import Path
import select
import sys
from typing import Sequence

from formation_ros.orchestrator.netns import delete as delete_namespaces
from formation_ros.orchestrator.processes import (remove_stale_shared_memory,
                                                  SharedMemoryLedger)

NOTE_PERIOD = 1.0  # [s] between two notes of the run's segments
GONE_TIMEOUT = 30.0  # [s] the longest the reaper waits for the run's processes to end
CLEANED = b'.'  # what the orchestrator writes once it has cleaned up itself


def children_of(parent: int) -> list[int]:
    """The PIDs of the live processes whose parent is `parent`."""
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / 'stat').read_text().rsplit(') ', 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == parent and fields[0] != 'Z':
            found.append(int(entry.name))
    return found


def watch(pipe: int, orchestrator: int) -> tuple[bool, SharedMemoryLedger]:
    """Note the run's segments until the pipe closes: (cleaned up, the ledger)."""
    ledger = SharedMemoryLedger()
    while True:
        readable, _, _ = select.select([pipe], [], [], NOTE_PERIOD)
        if readable:
            return os.read(pipe, 1) == CLEANED, ledger
        ledger.note([orchestrator] + [pid for pid in children_of(orchestrator)
                                      if pid != os.getpid()])


def wait_until_gone(liveness: int, timeout: float) -> bool:
    """Block until every holder of the pipe's write end has exited, or the timeout; True if so."""
    readable, _, _ = select.select([liveness], [], [], timeout)
    return bool(readable) and not os.read(liveness, 1)  # nothing is ever written: end of file


def recover(bag: Path) -> None:
    """Rebuild the bag if its recorder did not close it (see bag.recovery)."""
    from formation_ros.bag.recovery import needs_recovery, recover_bag, RecoveryError
    if not needs_recovery(bag):
        return
    try:
        recovery = recover_bag(bag)
    except (RecoveryError, OSError) as error:
        print(f'formation reaper: {bag}: cannot be recovered: {error}', file=sys.stderr)
        return
    if recovery is not None:
        print(f'formation reaper: formation run was killed; {recovery.describe()}',
              file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """PIPE_FD LIVENESS_FD ORCHESTRATOR_PID DOMAIN_ID SINCE BAG|'' [NETNS ...]: clean up a kill."""
    args = sys.argv[1:] if argv is None else list(argv)
    pipe, liveness, orchestrator = int(args[0]), int(args[1]), int(args[2])
    domain, since, bag = int(args[3]), float(args[4]), args[5]
    cleaned, ledger = watch(pipe, orchestrator)
    if cleaned:
        return 0
    if not wait_until_gone(liveness, GONE_TIMEOUT):
        print(f'formation reaper: processes of the killed run still ran after {GONE_TIMEOUT:g} '
              's; cleaning up what they left so far', file=sys.stderr)
    try:
        ledger.note_touched_since(since)
        remove_stale_shared_memory(domain, since, ledger)
        if bag and Path(bag).is_dir():
            recover(Path(bag))
        elif bag:
            from formation_ros.orchestrator.parts import merge_left_parts  # imports rclpy
            merge_left_parts(Path(bag))
    finally:  # the namespaces are the machine's: gone even when the bag could not be saved
        delete_namespaces(args[6:])
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
