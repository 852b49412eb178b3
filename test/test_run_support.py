"""The test support itself: a process group is stopped step by step and reaped; domains leased."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap

import pytest

from run_support import (DomainLease, DOMAINS, group_alive, ros_environment, signal_group,
                         start_process, stop, wait_for)

GRACE = 0.3  # [s] between two stop signals here: the children below answer at once or never
# A child that says which signals it survives, then waits for them; one it does not survive kills
# it at once (SIGINT too: no KeyboardInterrupt, whose traceback and teardown take their time).
CHILD = textwrap.dedent("""
    import signal, subprocess, sys, time
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    for name in sys.argv[1].split(','):
        if name:
            signal.signal(getattr(signal, name), signal.SIG_IGN)
    if len(sys.argv) > 2:  # a member of the group that survives SIGINT and SIGTERM
        subprocess.Popen([sys.executable, '-c', sys.argv[2]])
    print('ready', flush=True)
    while True:
        time.sleep(1)
""")
SURVIVOR = ('import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); '
            'signal.signal(signal.SIGTERM, signal.SIG_IGN); print("member", flush=True); '
            'time.sleep(60)')


@pytest.fixture
def child(tmp_path: Path):
    """Start CHILD (ignoring some signals, with a surviving member); its group is killed after."""
    started = []

    def start(ignored: str, *member: str) -> subprocess.Popen:
        process = start_process([sys.executable, '-c', CHILD, ignored, *member],
                                dict(os.environ), tmp_path)
        started.append(process)
        said = {process.stdout.readline() for _ in range(1 + len(member))}
        assert said == {'ready\n', *(['member\n'] if member else [])}
        return process
    yield start
    for process in started:
        if process.poll() is None:  # not reaped: its group id is still its own
            signal_group(process.pid, signal.SIGKILL)
        process.communicate()


@pytest.mark.parametrize('ignored, signum', [
    ('', signal.SIGINT), ('SIGINT', signal.SIGTERM), ('SIGINT,SIGTERM', signal.SIGKILL)])
def test_stop_sends_sigint_then_sigterm_then_sigkill_and_reaps(child, ignored: str,
                                                               signum: int) -> None:
    process = child(ignored)
    stop(process, GRACE)
    assert process.returncode == -signum  # reaped, by the first signal it did not ignore
    assert not group_alive(process.pid)


def test_a_member_of_the_group_that_outlives_its_leader_is_killed_and_reported(child) -> None:
    process = child('', SURVIVOR)
    with pytest.raises(AssertionError, match='outlived it'):
        stop(process, GRACE)
    assert process.returncode == -signal.SIGINT
    wait_for(lambda: not group_alive(process.pid), 5.0, 'the killed member to be gone')


def test_leases_are_distinct_domains_until_released() -> None:
    with DomainLease() as first, DomainLease() as second:
        assert first.domain_id != second.domain_id
        assert {first.domain_id, second.domain_id} <= set(DOMAINS)
        taken = first.domain_id
    with DomainLease([taken]) as again:  # free again once released
        assert again.domain_id == taken
        with pytest.raises(AssertionError, match=f'every ROS domain in {taken}..{taken}'):
            DomainLease([taken])


def test_the_environment_of_a_test_process_is_isolated(monkeypatch) -> None:
    monkeypatch.setenv('ROS_LOCALHOST_ONLY', '1')
    monkeypatch.setenv('ROS_STATIC_PEERS', '192.168.0.2')
    env = ros_environment(123)
    assert env['ROS_DOMAIN_ID'] == '123' and env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_LOCALHOST_ONLY' not in env and 'ROS_STATIC_PEERS' not in env
    assert env['PATH'] == os.environ['PATH']
