"""`formation sweep`: grids, seeds, parallel runs, their table, figure and stop."""

import csv
import json
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys

import distributed
import pytest
import yaml

from formation_ros.orchestrator.bench import generated_team
from formation_ros.orchestrator.cli import main
from formation_ros.orchestrator.processes import process_limit
from formation_ros.orchestrator.sweep_grid import (lookup, parse_setting, random_keys, Setting,
                                                   SweepError, with_seed, with_value)
from formation_ros.scenario.model import load_scenario
from run_support import BIN, CONFIG, finish, wait_for

WEDGE = str(CONFIG / 'wedge.yaml')


def rows(out: Path) -> list[dict]:
    with open(out / 'sweep.csv', newline='') as file:
        return list(csv.DictReader(file))


def test_values_are_yaml_and_keys_dotted_paths() -> None:
    assert parse_setting('dt=0.01, 0.02') == Setting('dt', (0.01, 0.02))
    assert parse_setting('dt=1e-2,2E-2') == Setting('dt', (0.01, 0.02))  # YAML 1.1: strings
    assert parse_setting("robots.0.name='1e3'") == Setting('robots.0.name', ('1e3',))  # YAML's
    assert parse_setting('defaults.plant_model.friction=random,"[0.5, 0.2, 0.7, 0.3]"') == (
        Setting('defaults.plant_model.friction', ('random', [0.5, 0.2, 0.7, 0.3])))
    data = load_scenario(CONFIG / 'wedge.yaml').data
    changed = with_value(data, 'robots.2.separation', 2.5)
    assert lookup(changed, 'robots.2.separation') == 2.5
    assert lookup(data, 'robots.2.separation') == 2.0
    assert lookup(with_value(data, 'defaults.nn.seed', 3), 'defaults.nn.seed') == 3
    for key, message in (('robots.9.separation', 'index'), ('dt.x', 'dt is a value')):
        with pytest.raises(SweepError, match=message):
            with_value(data, key, 1)
    for text in ('dt', 'dt=', '=1,2'):
        with pytest.raises(SweepError, match='expected KEY=V1,V2'):
            parse_setting(text)
    with pytest.raises(SweepError, match='--set dt: 0.01 is given twice'):
        parse_setting('dt=0.01,0.02,0.010')


def test_seeds_add_to_every_seed_the_scenario_holds() -> None:
    assert random_keys(load_scenario(CONFIG / 'wedge.yaml').data) == []
    data = load_scenario(CONFIG / 'wedge_nn_obstacles.yaml').data
    assert random_keys(data) == ['friction_seed', 'defaults.nn.seed']
    seeded = with_seed(data, 2)
    assert lookup(seeded, 'friction_seed') == lookup(data, 'friction_seed') + 2
    assert lookup(seeded, 'defaults.nn.seed') == lookup(data, 'defaults.nn.seed', 0) + 2
    noisy = with_value(with_value(data, 'sensor.noise_std', 0.01), 'sensor.seed', 5)
    assert lookup(with_seed(noisy, 3), 'sensor.seed') == 8
    assert with_seed(data, 0) == data


@pytest.mark.parametrize('option, named', [
    ('defaults.follower_gains.k9=1,2', 'k9'),
    ('dt=0.01,0.5', 'dt'),
    ('robots.1.leader=robot1,robot7', 'robot7'),
    ('robots.12.separation=1', 'robots.12'),
])
def test_a_bad_key_or_value_exits_2_naming_it_before_any_run(
        tmp_path: Path, capsys: pytest.CaptureFixture, option: str, named: str) -> None:
    assert main(['sweep', WEDGE, '--set', option, '--out', str(tmp_path / 'out'),
                 '--quiet']) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


def closed_port() -> int:
    """A loopback port nothing listens on."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


@pytest.mark.parametrize('options, named', [
    (['--jobs', '1000000'], '--jobs: at most'),
    (['--seeds', '1000000000'], '--set, --seeds: 1000000000 runs; at most 10000'),
    (['--dask', f'tcp://127.0.0.1:{closed_port()}'], '--dask: no scheduler answers at'),
])
def test_a_sweep_it_cannot_run_exits_2_before_any_run(
        tmp_path: Path, capsys: pytest.CaptureFixture, options: list[str], named: str) -> None:
    assert main(['sweep', WEDGE, '--set', 'dt=0.01', *options, '--out', str(tmp_path / 'out'),
                 '--quiet']) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


def test_out_on_an_existing_file_exits_2_and_leaves_it(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture) -> None:
    file = tmp_path / 'notes.txt'  # was a NotADirectoryError traceback
    file.write_text('mine')
    assert main(['sweep', WEDGE, '--set', 'dt=0.01', '--out', str(file), '--quiet']) == 2
    assert f'{file}: exists and is not a directory' in capsys.readouterr().err
    assert file.read_text() == 'mine'


def test_a_value_of_more_digits_than_python_reads_is_named(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as stopped:  # argparse's usage error, exit 2
        main(['sweep', WEDGE, '--set', 'dt=' + '1' * 5000, '--out', str(tmp_path / 'out')])
    assert stopped.value.code == 2
    assert '--set dt: a value is not a number Python reads' in capsys.readouterr().err


def test_a_team_the_layout_cannot_start_is_refused_before_any_run(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    limit, _ = process_limit()
    team = generated_team(load_scenario(CONFIG / 'wedge.yaml'), limit + 1)
    scenario = tmp_path / 'team.yaml'
    scenario.write_text(yaml.safe_dump(team.data))
    assert main(['sweep', str(scenario), '--set', 'dt=0.01', '--layout', 'robot', '--out',
                 str(tmp_path / 'out'), '--quiet']) == 2
    said = capsys.readouterr().err
    assert f'{limit + 1} processes (--layout robot)' in said and 'a smaller team' in said
    assert '--ignore-process-limit' not in said  # not an option of the sweep
    assert not (tmp_path / 'out').exists()


def test_dask_without_its_package_exits_2_naming_it_before_any_run(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, 'distributed', None)  # as if it were not installed
    assert main(['sweep', WEDGE, '--set', 'dt=0.01', '--dask', f'tcp://127.0.0.1:{closed_port()}',
                 '--out', str(tmp_path / 'out'), '--quiet']) == 2
    assert '--dask: needs the Dask distributed package' in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


def test_lockstep_rows_are_the_same_for_one_and_two_jobs_and_on_dask(tmp_path: Path) -> None:
    # friction: random, so that the seeds differ
    common = [WEDGE, '--set', 'defaults.follower_gains.k4=20,40', '--set',
              'defaults.plant_model.friction=random', '--seeds', '2', '--duration', '0.1',
              '--quiet']
    assert main(['sweep', *common, '--jobs', '1', '--out', str(tmp_path / 'one')]) == 0
    assert main(['sweep', *common, '--jobs', '2', '--out', str(tmp_path / 'two')]) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  protocol='tcp', host='127.0.0.1',
                                  dashboard_address=None) as cluster:
        assert main(['sweep', *common, '--dask', cluster.scheduler_address, '--out',
                     str(tmp_path / 'dask')]) == 0
    one = (tmp_path / 'one' / 'sweep.csv').read_text()
    assert one == (tmp_path / 'two' / 'sweep.csv').read_text()
    assert one == (tmp_path / 'dask' / 'sweep.csv').read_text()
    table = rows(tmp_path / 'one')
    assert [(row['defaults.follower_gains.k4'], row['seed']) for row in table] == [
        ('20', '0'), ('20', '1'), ('40', '0'), ('40', '1')]
    assert all(row['status'] == 'ok' and row['success'] in ('True', 'False') for row in table)
    assert table[0]['sep_max_m'] != table[1]['sep_max_m'], 'the seeds ran the same friction'
    assert table[0]['sep_max_m'] != table[2]['sep_max_m'], 'k4 changed nothing'
    record = json.loads((tmp_path / 'one' / 'sweep.json').read_text())
    assert record['seed_keys'] == ['friction_seed'] and len(record['rows']) == 4
    assert (tmp_path / 'one' / 'sweep.png').stat().st_size > 0
    assert json.loads((tmp_path / 'one' / 'runs' / '0003' / 'summary.json').read_text())[
        'steps'] == 10


def _children(pid: int) -> set[int]:
    """The processes whose parent is `pid`."""
    found = set()
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.add(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def test_sigint_stops_the_sweep_its_workers_and_their_runs(tmp_path: Path) -> None:
    out = tmp_path / 'out'
    process = subprocess.Popen(
        [str(BIN / 'formation'), 'sweep', WEDGE, '--set', 'defaults.follower_gains.k4=20,30,40,50',
         '--jobs', '2', '--duration', '60', '--out', str(out)], stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        workers = wait_for(lambda: len(_children(process.pid)) >= 2 and _children(process.pid),
                           60, 'two sweep workers')
        wait_for(lambda: (out / 'runs' / '0001' / 'logs').is_dir(), 60, 'the second run')
        process.send_signal(signal.SIGINT)  # the sweep's process only, not its group
        result = finish(process, 60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert result.returncode == 130, result.stderr
    assert 'stopped by SIGINT' in result.stderr
    wait_for(lambda: not any(_alive(pid) for pid in workers), 10, 'the workers to exit')
    table = rows(out)
    assert {row['status'] for row in table} == {'interrupted'}, table


@pytest.mark.parametrize('layout', ['core', 'composed'])
def test_a_sigkilled_sweep_leaves_no_worker_and_no_run_running(tmp_path: Path,
                                                               layout: str) -> None:
    out = tmp_path / 'out'
    process = subprocess.Popen(
        [str(BIN / 'formation'), 'sweep', WEDGE, '--set', 'defaults.follower_gains.k4=20,30,40,50',
         '--jobs', '2', '--layout', layout, '--duration', '60', '--out', str(out)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)
    try:
        workers = wait_for(lambda: len(_children(process.pid)) >= 2 and _children(process.pid),
                           60, 'two sweep workers')
        wait_for(lambda: (out / 'runs' / '0001' / 'logs').is_dir(), 60, 'the second run')
        if layout == 'core':
            wait_for(lambda: (out / 'sweep.csv').is_file(), 60, 'the first rows')
        process.kill()
        process.wait(10)
        wait_for(lambda: not any(_alive(pid) for pid in workers), 30,
                 'the workers to stop their runs and exit')
        if layout == 'core':  # the rows written before the kill are whole
            done = rows(out)
            assert done and {row['status'] for row in done} == {'ok'}, done
            assert len(json.loads((out / 'sweep.json').read_text())['rows']) == len(done)
        wait_for(lambda: not _running_in(out), 30, "the runs' processes to exit")
    finally:
        try:
            os.killpg(process.pid, signal.SIGKILL)  # whatever is left of the group
        except ProcessLookupError:
            pass


def test_a_killed_worker_fails_the_runs_left_and_the_sweep_ends(tmp_path: Path) -> None:
    # the sweep hung for good: multiprocessing.Event.set() waited for the dead worker to wake
    out = tmp_path / 'out'
    process = subprocess.Popen(
        [str(BIN / 'formation'), 'sweep', WEDGE, '--set', 'defaults.follower_gains.k4=20,30,40,50',
         '--jobs', '2', '--duration', '60', '--out', str(out), '--quiet'],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        workers = wait_for(lambda: len(_children(process.pid)) >= 2 and _children(process.pid),
                           60, 'two sweep workers')
        wait_for(lambda: (out / 'runs' / '0001').is_dir(), 60, 'the second run')
        os.kill(min(workers), signal.SIGKILL)
        result = finish(process, 60)
        assert result.returncode == 1, result.stderr[-2000:]
        done = rows(out)
        assert [int(row['run']) for row in done] == [0, 1, 2, 3]
        failed = [row for row in done if row['status'] == 'failed']
        assert failed and {row['error'] for row in failed} == {
            'a worker process of the sweep died (killed?)'}, done
        wait_for(lambda: not any(_alive(pid) for pid in workers), 30, 'the workers to exit')
    finally:
        try:
            os.killpg(process.pid, signal.SIGKILL)  # whatever is left of the group
        except ProcessLookupError:
            pass


def _running_in(directory: Path) -> list[str]:
    """The command lines of the processes that name `directory`."""
    found = []
    for cmdline in Path('/proc').glob('[0-9]*/cmdline'):
        try:
            text = cmdline.read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if str(directory) in text:
            found.append(text)
    return found
