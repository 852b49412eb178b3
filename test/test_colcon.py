"""The colcon install path: what `ros2 run formation_ros follower` starts on a Jazzy machine."""

from pathlib import Path
import shutil
import subprocess

import pytest

from run_support import BIN, Isolated, isolated_environment, REPO, stop, wait_for

pytestmark = pytest.mark.ros
EXECUTABLES = ('plant', 'leader', 'follower', 'formation')


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`colcon build` of a copy of the package; returns the install base."""
    work = tmp_path_factory.mktemp('colcon')
    source = work / 'src' / 'formation_ros'
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', 'runs', '__pycache__', '*.egg-info'))
    result = subprocess.run(
        [str(BIN / 'colcon'), 'build', '--base-paths', 'src', '--build-base', 'build',
         '--install-base', 'install'], cwd=work, capture_output=True, text=True, timeout=300,
        env={'PATH': f'{BIN}:/usr/bin:/bin', 'HOME': str(work)})
    assert result.returncode == 0, result.stdout + result.stderr
    return work / 'install'


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def in_workspace(install: Path, command: str) -> list[str]:
    """A shell command run after sourcing the workspace, as a ROS user's terminal would."""
    return ['sh', '-c', f'. "{install}/setup.sh" && {command}']


def test_colcon_is_an_ament_python_build(colcon_install: Path) -> None:
    share = colcon_install / 'formation_ros' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'formation_ros').exists()
    assert (share / 'formation_ros' / 'package.xml').exists()
    assert (share / 'formation_ros' / 'config' / 'wedge.yaml').exists()
    for name in EXECUTABLES:
        assert (colcon_install / 'formation_ros' / 'lib' / 'formation_ros' / name).exists(), name


def test_the_workspace_python_is_the_colcon_install(colcon_install: Path, iso: Isolated) -> None:
    script = 'import formation_ros; print(formation_ros.__file__)'
    process = iso.start(in_workspace(colcon_install, f'"{BIN}/python" -c "{script}"'))
    out, err = process.communicate(timeout=60)
    assert out.strip().startswith(str(colcon_install)), out + err


def test_installed_follower_starts_with_defaults_and_waits(
        colcon_install: Path, iso: Isolated) -> None:
    follower = colcon_install / 'formation_ros' / 'lib' / 'formation_ros' / 'follower'
    log = iso.tmp / 'follower.log'
    process = iso.start_logged(in_workspace(
        colcon_install, f'exec "{follower}" --ros-args -p leader:=robot1 -r __ns:=/robot2'), log)
    try:
        wait_for(lambda: process.poll() is not None or 'waiting for' in log.read_text(), 30.0,
                 'the follower to start')
        assert process.poll() is None, log.read_text()
    finally:
        stop(process)
    output = log.read_text()
    assert process.returncode == 0, output
    assert 'waiting for /robot2/odom, /robot1/formation/state, /robot1/wheel_torques' in output
    assert 'ERROR' not in output and 'Traceback' not in output
