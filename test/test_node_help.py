"""`--help` on every node executable: what the node does, its topics, every parameter; exit 0."""

from pathlib import Path
import subprocess
import sys

import pytest
from test_docs import documented

from formation_ros.nodes.usage import help_requested
from run_support import DomainLease, ros_environment

BIN = Path(sys.executable).parent
EXECUTABLES = ('plant', 'leader', 'follower', 'obstacle_sensor', 'obstacles', 'recorder')


@pytest.fixture
def environment():
    lease = DomainLease()
    try:
        yield ros_environment(lease.domain_id)
    finally:
        lease.release()


@pytest.mark.ros
@pytest.mark.parametrize('executable', EXECUTABLES)
@pytest.mark.parametrize('flag', ['--help', '-h'])
def test_help_describes_the_node_and_every_parameter(executable: str, flag: str, environment,
                                                     tmp_path: Path) -> None:
    # follower without `leader`, obstacles without a file, recorder without a bag: still help
    done = subprocess.run([str(BIN / executable), flag], env=environment, cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert out.startswith(f'usage: {executable} ')
    assert f'{executable}:' in out  # the module docstring says what the node does
    assert 'Topics' in out and 'Parameters' in out
    for name in documented(executable):
        assert f'\n  {name} (' in out, f'{name} missing from {executable} --help'
    assert 'waiting for' not in done.stdout + done.stderr  # no node was started
    assert list(tmp_path.iterdir()) == []  # nothing written where it ran


@pytest.mark.ros
def test_help_gives_type_default_range_and_description(environment, tmp_path: Path) -> None:
    done = subprocess.run([str(BIN / 'follower'), '--help'], env=environment, cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    lines = done.stdout.splitlines()
    head = next(line for line in lines if line.startswith('  separation ('))
    assert head == '  separation (double, default 2, range [0.001, 10000])'
    assert 'Desired separation' in lines[lines.index(head) + 1]
    assert '  leader (string, required)' in lines
    assert any(line.split()[:2] == ['subscribes', 'odom'] for line in lines)


def test_help_after_ros_args_is_not_ours() -> None:
    # inside --ros-args, --help belongs to rcl's argument parser, not to the node's help
    assert help_requested(['--help'])
    assert help_requested(['-h', '--ros-args', '-p', 'x:=1'])
    assert not help_requested(['--ros-args', '-p', 'leader:=robot1', '--help'])
    assert not help_requested(['--ros-args', '-p', 'leader:=robot1'])
