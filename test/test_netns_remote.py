"""`formation run --layout robot --hosts-elsewhere`: the base station alone, hosts elsewhere.

The robots' hosts are started elsewhere with the commands the base station prints.
With --netns the test is each robot's computer: it starts the robot's printed command in the
robot's namespace (root; skipped otherwise). A host never started is checked on loopback.
"""

from contextlib import contextmanager
import json
from pathlib import Path
import shlex
import signal
import subprocess
from typing import Iterator

import pytest
import yaml

from formation_ros.orchestrator.cli import main
from run_support import BIN, CONFIG, finish, Isolated, isolated_environment, stop, summary
from run_support import wait_for

pytestmark = pytest.mark.ros
ROBOTS = [robot['name']
          for robot in yaml.safe_load((CONFIG / 'column.yaml').read_text())['robots']]


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def printed_commands(output: Path) -> dict[str, list[str]]:
    """The host command printed for each robot (all of them, else {})."""
    lines = output.read_text().splitlines() if output.exists() else []
    commands = {line.split(': ', 1)[0]: shlex.split(line.split(': ', 1)[1])
                for line in lines if line.split(': ', 1)[0] in ROBOTS}
    return commands if len(commands) == len(ROBOTS) else {}


def base_station(iso: Isolated, scenario: Path, run_dir: Path,
                 *args: str) -> tuple[subprocess.Popen, Path]:
    """`formation run SCENARIO --layout robot --hosts-elsewhere ARGS`, its output in a file."""
    output = run_dir.with_suffix('.out')
    return iso.start_logged([str(BIN / 'formation'), 'run', str(scenario), '--layout', 'robot',
                             '--hosts-elsewhere', '--quiet', '--no-record', '--run-dir',
                             str(run_dir), *args], output), output


def start_hosts(iso: Isolated, output: Path, robots: list[str],
                prefix: dict[str, list[str]]) -> list[subprocess.Popen]:
    """Start the printed host command of each of `robots`, after its prefix."""
    commands = wait_for(lambda: printed_commands(output), 60.0, 'the host commands')
    return [iso.start_logged([*prefix.get(robot, []), *commands[robot]],
                             output.with_name(f'{robot}.host.log')) for robot in robots]


@contextmanager
def remote_run(iso: Isolated, scenario: Path, robots: list[str], *args: str,
               prefix: dict[str, list[str]] | None = None
               ) -> Iterator[tuple[subprocess.Popen, Path, list[subprocess.Popen]]]:
    """(base station, its output, hosts): a run with the hosts of `robots` started, then stopped.

    `base_station` in iso.tmp/remote, then the printed host command of each of `robots`; all of
    them are stopped after, whatever happened.
    """
    base, output = base_station(iso, scenario, iso.tmp / 'remote', *args)
    hosts: list[subprocess.Popen] = []
    try:
        hosts.extend(start_hosts(iso, output, robots, prefix or {}))
        yield base, output, hosts
    finally:
        stop(base)
        for host in hosts:
            stop(host)


def test_netns_hosts_elsewhere_is_refused_for_other_layouts(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code = main(['run', str(CONFIG / 'column.yaml'), '--composed', '--hosts-elsewhere',
                 '--run-dir', str(tmp_path / 'run')])
    assert code == 2
    assert '--hosts-elsewhere' in capsys.readouterr().err
    assert not (tmp_path / 'run').exists()


def test_netns_hosts_started_in_their_namespaces_end_bit_identical_to_composed(
        netns_iso: Isolated) -> None:
    scenario = netns_iso.scenario('column.yaml', duration=2.0)
    composed_dir = netns_iso.tmp / 'composed'
    composed = netns_iso.start([str(BIN / 'formation'), 'run', str(scenario), '--composed',
                                '--quiet', '--no-record', '--run-dir', str(composed_dir)])
    run_dir = netns_iso.tmp / 'remote'
    base, output = base_station(netns_iso, scenario, run_dir, '--netns')
    hosts: list[subprocess.Popen] = []
    try:
        wait_for(lambda: printed_commands(output), 60.0, 'the host commands')
        links = json.loads((run_dir / 'netns.json').read_text())['links']
        hosts = start_hosts(netns_iso, output, ROBOTS, {
            link['robot']: ['ip', 'netns', 'exec', link['namespace']] for link in links})
        assert finish(base, 120.0).returncode == 0, output.read_text()[-2000:]
    finally:
        stop(base)
        for host in hosts:
            stop(host)
    assert finish(composed, 120.0).returncode == 0
    assert summary(run_dir)['final_states'] == summary(composed_dir)['final_states']
    commands = printed_commands(output)
    for robot, link in summary(run_dir)['links'].items():  # over its link, with its profile
        assert link['sent_bytes_per_s'] > 1000, (robot, link)
        assert f'FASTRTPS_DEFAULT_PROFILES_FILE={(run_dir / "netns" / f"{robot}.xml").resolve()}' \
            in commands[robot], commands[robot]


def test_netns_hosts_elsewhere_in_realtime_forms_and_each_host_stops_on_ctrl_c(
        iso: Isolated) -> None:
    scenario = iso.scenario('column.yaml', duration=3.0, clock='realtime')
    run_dir = iso.tmp / 'remote'
    with remote_run(iso, scenario, ROBOTS) as (base, output, hosts):
        assert finish(base, 90.0).returncode == 0, output.read_text()[-2000:]
        for host in hosts:  # not the base station's processes: each stopped as a user would
            host.send_signal(signal.SIGINT)
        codes = [finish(host, 30.0).returncode for host in hosts]
    assert codes == [0] * len(ROBOTS), [path.read_text()[-1500:]
                                        for path in sorted(iso.tmp.glob('*.host.log'))]
    result = summary(run_dir)
    assert result['clock'] == 'realtime'
    assert result['metrics']['verdict']['within_tolerance'], result['metrics']
    followers = result['metrics']['followers']
    assert sorted(followers) == ROBOTS[1:]
    assert all(follower['separation_m']['samples'] > 100 for follower in followers.values())


def test_netns_hosts_elsewhere_a_host_never_started_fails_the_run_naming_it(
        iso: Isolated) -> None:
    scenario = iso.scenario('column.yaml', duration=2.0)
    with remote_run(iso, scenario, ['robot1', 'robot3'], '--startup-timeout', '3') as (
            base, output, _):
        assert finish(base, 60.0).returncode == 1, output.read_text()[-2000:]
    said = output.read_text()
    failure = said.split('start-up: ')[1].splitlines()[0]  # the nodes not ready, named
    assert '/robot2/follower' in failure and '/robot2/plant' in failure, said[-2000:]
    assert 'not ready after 3 s' in failure


def test_netns_hosts_elsewhere_a_host_started_twice_fails_the_run_naming_its_nodes(
        iso: Isolated) -> None:
    scenario = iso.scenario('column.yaml', duration=2.0)
    with remote_run(iso, scenario, [*ROBOTS, 'robot2'], '--startup-timeout', '60') as (
            base, output, _):
        assert finish(base, 90.0).returncode == 1, output.read_text()[-2000:]
    said = output.read_text()
    assert 'formation: run failed: ' in said, said[-2000:]
    failure = said.split('formation: run failed: ')[1].splitlines()[0]
    # robot2's nodes, as the graph has discovered them twice so far (its plant, its follower)
    assert failure.startswith('/robot2/') and ' run twice ' in failure, said[-2000:]
    assert 'robot1' not in failure and 'robot3' not in failure, failure


def test_netns_hosts_elsewhere_a_host_lost_mid_run_in_realtime_fails_naming_its_robot(
        iso: Isolated) -> None:
    scenario = iso.scenario('column.yaml', duration=2.5, clock='realtime')
    with remote_run(iso, scenario, ROBOTS) as (base, output, hosts):
        robot3_log = output.with_name('robot3.host.log')
        wait_for(lambda: 'the run has started' in robot3_log.read_text(), 60.0, 'the start')
        hosts[2].kill()  # robot3's computer gone: not a process of the run, nobody sees it exit
        assert finish(base, 60.0).returncode == 1, output.read_text()[-2000:]
    said = output.read_text()
    assert 'realtime: no formation/state at the end of the run from robot3 for ' in said, said
