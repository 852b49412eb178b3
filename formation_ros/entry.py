"""The console scripts' first code: how a formation_ros process stops (SIGINT, SIGTERM, SIGHUP).

A console script runs one of the functions at the end of this module, which installs the stop
handlers before anything heavy is imported (rclpy, numpy: most of a node's start-up), then imports
and runs the program. From then on the first SIGINT or SIGTERM
- ends the process at once with the program's exit code for it (a node 0, `formation` 130) while
  the process holds nothing to release: during its imports;
- afterwards asks for a stop (see hold), which the program makes at its next check, releasing
  what it holds (a node: between two steps of its set-up, or two callbacks);
and a second one ends the process at once, releasing nothing.

SIGHUP (PARENT_DIED) is what the orchestrator's processes get when it dies (processes.
start_child), and what a terminal's hang-up sends: it asks for a stop as the first SIGINT or
SIGTERM does, but never ends a stop under way; a process started ignoring it (nohup) goes on
ignoring it. The kernel sends a process's parent-death signal each time the process passes from
a dying thread of its parent to another one: a multi-threaded orchestrator killed at once sends
it up to once per thread (measured: 1-3 times), and taken as a second signal it ended a robot
host before it closed its part of the bag.

Only the interpreter's own start-up (~60 ms before the first line here) keeps the default
dispositions (SIGINT: KeyboardInterrupt; SIGTERM, SIGHUP: killed). The orchestrator starts its
processes with the three signals blocked (processes.start_child), which install() unblocks: a
signal sent to them that early waits for these handlers. This module imports only the standard
library.
"""

import gc
from importlib import import_module
import os
import signal
import sys
import threading
from typing import Callable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
PARENT_DIED = signal.SIGHUP  # the orchestrator's death (processes.start_child): maybe repeated
NODE_EXIT_CODE = 0  # a node that stops on a signal has done what it was asked
INTERRUPTED_EXIT_CODE = 130  # `formation` (SPEC): interrupted
_asked: list[int] = []  # the signals received, once a stop can be asked for
_state = {'holding': False, 'exit_code': NODE_EXIT_CODE}


def _exit_now() -> None:
    """End the process at once (what is printed so far is flushed)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a stream the signal caught mid-write refuses a reentrant flush
            pass
    os._exit(_state['exit_code'])


def _handle(signum: int, _frame: object) -> None:
    if not _state['holding'] or (_asked and signum != PARENT_DIED):
        _exit_now()
    _asked.append(signum)


def taken_signals() -> tuple[int, ...]:
    """The signals that stop this process: SIGINT, SIGTERM, and SIGHUP unless it ignores it."""
    if signal.getsignal(PARENT_DIED) is signal.SIG_IGN:  # started under nohup
        return STOP_SIGNALS
    return (*STOP_SIGNALS, PARENT_DIED)


def install(exit_code: int = NODE_EXIT_CODE) -> None:
    """Handle SIGINT, SIGTERM and SIGHUP (taken_signals) as described above, then unblock them.

    `exit_code` is the code of a process ended at once. Python handles signals in the main thread
    only: elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    _state['exit_code'] = exit_code
    for signum in taken_signals():
        signal.signal(signum, _handle)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, (*STOP_SIGNALS, PARENT_DIED))


def hold() -> Callable[[], bool]:
    """From now on the process holds what it must release: a first signal asks for a stop.

    Returns whether a stop was asked for (installs the handlers if no console script did).
    """
    if signal.getsignal(signal.SIGINT) is not _handle:
        install()
    _state['holding'] = True
    return stop_asked


def stop_asked() -> bool:
    """Whether a SIGINT, SIGTERM or SIGHUP (PARENT_DIED) asked this process to stop."""
    return bool(_asked)


def asked_signal() -> int | None:
    """The first signal that asked this process to stop, None when none did."""
    return _asked[0] if _asked else None


def ask_stop(signum: int) -> None:
    """Note a stop signal another handler took (results.StopFlag), as if it came here."""
    _asked.append(signum)


def skip_collection_at_exit() -> None:
    """Leave every object out of the cyclic collections the interpreter runs as it exits.

    Those collections walk the objects of rclpy, numpy and the message modules: measured, half
    of a node's 0.25 s from its stop to its exit, and with a process per node on 2 cores they
    made the stop of a whole graph take ~2 s (docs/benchmarks.md). Called once the nodes are
    destroyed and the context shut down; the memory goes back to the system with the process.
    """
    gc.freeze()


def _run(module: str, function: str = 'main', exit_code: int = NODE_EXIT_CODE) -> None:
    install(exit_code)
    getattr(import_module(module), function)()


def plant() -> None:
    _run('formation_ros.nodes.plant')


def leader() -> None:
    _run('formation_ros.nodes.leader')


def follower() -> None:
    _run('formation_ros.nodes.follower')


def recorder() -> None:
    _run('formation_ros.nodes.recorder')


def obstacle_sensor() -> None:
    _run('formation_ros.nodes.obstacle_sensor')


def obstacles() -> None:
    _run('formation_ros.nodes.obstacles')


def formation() -> None:
    _run('formation_ros.orchestrator.cli', 'console_main', INTERRUPTED_EXIT_CODE)


def host() -> None:
    """`python -m formation_ros.entry HOST.json`: the nodes of a host file (orchestrator.host)."""
    _run('formation_ros.orchestrator.host')


if __name__ == '__main__':
    host()
