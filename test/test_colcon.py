"""The colcon install path: docs/running.md's recipe, run line by line as it stands there.

The lines before `ros2 run` run in one bash from the checkout's root, with a temporary home; the
`ros2 run` line then runs in the environment they left (the sourced workspace). ros2cli is not
on PyPI: without a `ros2` on the PATH the test runs what `ros2 run` would, the executable
`lib/<package>/<name>` under the package's prefix in the ament index.
"""

from dataclasses import dataclass
from pathlib import Path
import shlex
import shutil
import subprocess

import pytest

from doc_blocks import block_after
from run_support import BIN, Isolated, isolated_environment, REPO, stop, wait_for

pytestmark = pytest.mark.ros
EXECUTABLES = ('plant', 'leader', 'follower', 'formation')
RECIPE = block_after(REPO / 'docs' / 'running.md', '**colcon, on a ROS 2 Jazzy machine**')


@dataclass(frozen=True)
class Workspace:
    """Where the recipe left its terminal: the environment after sourcing the workspace."""

    env: dict[str, str]
    build_output: str

    @property
    def root(self) -> Path:
        return Path(self.env['PWD'])

    @property
    def install(self) -> Path:
        return self.root / 'install'


def recipe() -> tuple[list[str], str]:
    """The recipe's lines up to the sourcing of the workspace, and its `ros2 run` line."""
    commands = RECIPE.commands()
    assert commands[-1].startswith('ros2 run formation_ros '), RECIPE.text
    return commands[:-1], commands[-1]


@pytest.fixture(scope='module')
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    """The recipe's lines before `ros2 run`, as a user types them from the checkout's root."""
    home = tmp_path_factory.mktemp('home')
    environment = home / 'environment'
    lines, _ = recipe()
    script = '\n'.join(['set -e', *lines, f'env -0 > {shlex.quote(str(environment))}'])
    result = subprocess.run(['bash', '-c', script], cwd=REPO, capture_output=True, text=True,
                            timeout=600, env={'PATH': f'{BIN}:/usr/bin:/bin', 'HOME': str(home)})
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    variables = (item.split('=', 1) for item in environment.read_text().split('\0') if item)
    return Workspace(dict(variables), output)


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def in_workspace(workspace: Workspace, iso: Isolated) -> Isolated:
    """The test's isolated ROS environment on top of the sourced workspace's."""
    ros = {key: iso.env[key] for key in
           ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'PYTHONUNBUFFERED')}
    return Isolated(iso.domain, {**workspace.env, **ros}, iso.tmp)


def package_prefix(workspace: Workspace, package: str) -> Path:
    """The prefix the ament index of the sourced workspace gives the package (as ros2 run asks)."""
    script = ('from ament_index_python.packages import get_package_prefix; '
              f'print(get_package_prefix({package!r}))')
    result = subprocess.run([str(BIN / 'python'), '-c', script], env=workspace.env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    return Path(result.stdout.strip())


def ros2_run(workspace: Workspace, line: str) -> list[str]:
    """The recipe's `ros2 run` line: itself with ros2cli installed, else what it executes."""
    if shutil.which('ros2', path=workspace.env['PATH']):
        return ['bash', '-c', f'exec {line}']
    package, executable, *arguments = shlex.split(line)[2:]
    return [str(package_prefix(workspace, package) / 'lib' / package / executable), *arguments]


def test_colcon_builds_the_package(workspace: Workspace) -> None:
    assert 'Finished <<< formation_ros' in workspace.build_output, workspace.build_output
    assert workspace.root == Path(workspace.env['HOME']) / 'ws'


def test_colcon_is_an_ament_python_build(workspace: Workspace) -> None:
    share = workspace.install / 'formation_ros' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'formation_ros').exists()
    assert (share / 'formation_ros' / 'package.xml').exists()
    assert (share / 'formation_ros' / 'config' / 'wedge.yaml').exists()
    for name in EXECUTABLES:
        assert (workspace.install / 'formation_ros' / 'lib' / 'formation_ros' / name).exists()


def test_the_sourced_workspace_is_where_ros2_run_looks(workspace: Workspace) -> None:
    prefixes = workspace.env['AMENT_PREFIX_PATH'].split(':')
    assert str(workspace.install / 'formation_ros') in prefixes
    assert package_prefix(workspace, 'formation_ros') == workspace.install / 'formation_ros'


def test_the_workspace_python_is_the_colcon_install(workspace: Workspace, iso: Isolated) -> None:
    script = 'import formation_ros; print(formation_ros.__file__)'
    process = in_workspace(workspace, iso).start([str(BIN / 'python'), '-c', script])
    out, err = process.communicate(timeout=60)
    assert out.strip().startswith(str(workspace.install)), out + err


def test_the_documented_ros2_run_starts_the_follower_with_defaults_and_waits(
        workspace: Workspace, iso: Isolated) -> None:
    _, line = recipe()
    log = iso.tmp / 'follower.log'
    process = in_workspace(workspace, iso).start_logged(ros2_run(workspace, line), log)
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
