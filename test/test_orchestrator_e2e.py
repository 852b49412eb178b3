"""End to end: `formation run` starts real nodes that talk over real topics."""

import math
import os
from pathlib import Path
import re
import signal
from typing import Callable

import pytest
import yaml

from formation_ros.core.team import TeamSimulation
from formation_ros.orchestrator import cli, commands
from formation_ros.orchestrator.graph import (graph_nodes, node_arguments, plant_node,
                                              write_params_file)
from formation_ros.scenario.model import load_scenario
from run_support import (BIN, CONFIG, finish, Isolated, isolated_environment,
                         processes_in_domain, shm_leftovers, shm_segments, stop, summary,
                         wait_for)

pytestmark = pytest.mark.ros

REALTIME_SEPARATION_BOUND = 0.1  # [m] realtime: one period of latency and scheduling jitter
REALTIME_BEARING_BOUND = 5.0  # [deg]


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def core_final_states(scenario_path: Path) -> dict[str, list[float]]:
    """Final states of the same scenario stepped by the pure core (the reference)."""
    scenario = load_scenario(scenario_path)
    simulation = TeamSimulation(scenario.team_members(), scenario.dt_ns)
    last = simulation.run(scenario.steps)[-1]
    return {name: [s.x, s.y, s.yaw, s.v, s.w] for name, s in last.states.items()}


def assert_formed(metrics: dict, separation_bound: float, bearing_bound: float) -> None:
    assert metrics['followers'], metrics
    for name, follower in metrics['followers'].items():
        assert follower['separation_m']['samples'] > 0, name
        assert follower['separation_m']['max'] < separation_bound, (name, follower)
        assert follower['bearing_deg']['max'] < bearing_bound, (name, follower)


def test_lockstep_is_bit_identical_across_layouts_and_the_core(iso: Isolated) -> None:
    # composed against the core: every shipped config in test_examples.py
    scenario = iso.scenario('wedge.yaml', duration=1.5)
    core = core_final_states(scenario)
    for layout in ('node', 'robot'):
        run_dir = iso.tmp / layout
        result = iso.formation('run', str(scenario), '--run-dir', str(run_dir), '--quiet',
                               '--layout', layout)
        assert result.returncode == 0, result.stderr
        assert summary(run_dir)['final_states'] == core, f'the {layout} layout is not the core'
    assert sorted(path.name for path in (iso.tmp / 'robot' / 'logs').iterdir()) == [
        f'robot{k}.log' for k in range(1, 6)]  # one process per robot, the recorder in the run's


def test_realtime_run_converges_to_a_looser_bound(iso: Isolated) -> None:
    # composed: the layout that keeps up in realtime on 2 cores of any speed seen here. One
    # process per node needs 1.7-1.9 cores on a slow day, then misses commands by the hundred
    # and a chained follower drifts (docs/benchmarks.md, Real time): a machine limit the
    # benchmark measures, not a behaviour to assert
    scenario = iso.scenario('wedge.yaml', duration=5.0, transient=3.0, clock='realtime')
    run_dir = iso.tmp / 'run'
    result = iso.formation('run', str(scenario), '--run-dir', str(run_dir), '--quiet',
                           '--composed')
    assert result.returncode == 0, result.stderr
    assert_formed(summary(run_dir)['metrics'], REALTIME_SEPARATION_BOUND, REALTIME_BEARING_BOUND)


def test_a_realtime_velocity_wedge_forms(iso: Isolated) -> None:
    """Velocity actuation in realtime: cmd_vel to velocity bases, formation/accel to followers."""
    scenario = iso.scenario('wedge_velocity.yaml', duration=5.0, transient=3.0,
                            clock='realtime')
    run_dir = iso.tmp / 'run'
    result = iso.formation('run', str(scenario), '--run-dir', str(run_dir), '--quiet',
                           '--composed', '--no-record')
    assert result.returncode == 0, result.stderr
    assert_formed(summary(run_dir)['metrics'], REALTIME_SEPARATION_BOUND, REALTIME_BEARING_BOUND)


def test_the_plants_of_a_team_sample_spread_over_the_period(tmp_path: Path) -> None:
    nodes = graph_nodes(load_scenario(CONFIG / 'wedge.yaml'), tmp_path)
    phases = [node.parameters['sampling_phase'] for node in nodes if node.executable == 'plant']
    assert phases == [0.0, 0.2, 0.4, 0.6, 0.8]


def external_plant(scenario_path: Path, robot: str, iso: Isolated) -> list[str]:
    """The command of a plant started by hand, as another simulator or a driver would be."""
    scenario = load_scenario(scenario_path)
    node = plant_node(scenario, scenario.robot(robot))
    params = write_params_file(node, iso.tmp)
    return [str(BIN / 'plant'), *node_arguments(node, params)]


def with_external_plant(iso: Isolated, source: Path, robot: str, **changes: object) -> Path:
    data = yaml.safe_load(source.read_text())
    data.update(changes)
    for entry in data['robots']:
        if entry['name'] == robot:
            entry['plant'] = 'external'
    path = iso.tmp / f'external_{robot}.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_an_external_plant_joins_the_lockstep_run(iso: Isolated) -> None:
    reference = iso.scenario('wedge.yaml', duration=2.0)
    scenario = with_external_plant(iso, reference, 'robot5')
    plant = iso.start(external_plant(reference, 'robot5', iso))
    try:
        run_dir = iso.tmp / 'run'  # composed: the external plant is the one other process
        result = iso.formation('run', str(scenario), '--run-dir', str(run_dir), '--quiet',
                               '--composed', '--no-record')
        assert result.returncode == 0, result.stderr
    finally:
        stop(plant)
    assert summary(run_dir)['final_states'] == core_final_states(reference)


def test_a_missing_input_fails_the_start_up_naming_the_node(iso: Isolated) -> None:
    scenario = with_external_plant(iso, iso.scenario('wedge.yaml', duration=2.0), 'robot3')
    # composed: its nodes are ready in a second or two; the 2 s reminder comes before the timeout
    result = iso.formation('run', str(scenario), '--run-dir', str(iso.tmp / 'run'), '--quiet',
                           '--composed', '--no-record', '--startup-timeout', '6')
    assert result.returncode == 1
    # the first thing the orchestrator says (composed, the nodes' log lines come before it)
    said = next(line for line in result.stderr.splitlines() if line.startswith('formation'))
    assert said.startswith('formation: run failed: start-up: /robot3/follower not ready after'
                           ' 6 s'), result.stderr
    assert 'still no publisher on /robot3/odom after' in result.stderr


def test_a_node_that_dies_fails_the_run_naming_it(iso: Isolated) -> None:
    before = shm_segments()
    scenario = iso.scenario('wedge.yaml', duration=120.0)
    process = iso.start([str(BIN / 'formation'), 'run', str(scenario), '--run-dir',
                         str(iso.tmp / 'run'), '--quiet'])
    try:
        pid = wait_for(lambda: iso.node_pid('/robot3', 'follower'), 30.0, 'the follower')
        os.kill(pid, signal.SIGKILL)
        result = finish(process, 30.0)
    finally:
        stop(process)
    assert result.returncode == 1
    assert '/robot3/follower exited' in result.stderr
    left = shm_leftovers(shm_segments() - before)
    assert left == set(), f"the killed node's shared memory was left: {sorted(left)}"


def test_sigint_stops_every_child_and_leaves_no_shared_memory(iso: Isolated) -> None:
    before = shm_segments()
    scenario = iso.scenario('wedge.yaml', duration=120.0)
    process = iso.start([str(BIN / 'formation'), 'run', str(scenario), '--run-dir',
                         str(iso.tmp / 'run')])
    try:
        wait_for(lambda: len(processes_in_domain(iso.domain)) >= 11, 30.0, 'every node process')
        last_log = iso.tmp / 'run' / 'logs' / 'robot5_follower.log'
        wait_for(lambda: last_log.exists() and last_log.stat().st_size > 0,
                 30.0, 'the last node to start')
        process.send_signal(signal.SIGINT)
        result = finish(process, 8.0)
    finally:
        stop(process)
    assert result.returncode == 130, result.stderr
    assert 'every node was stopped' in result.stderr
    assert processes_in_domain(iso.domain) == []
    assert shm_leftovers(shm_segments() - before) == set()


def refusal(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture, scenario: Path,
            run_dir: Path) -> str:
    """The stderr of `formation run SCENARIO` run in this process: exit 2 before anything starts.

    The console script's exit code is main()'s (a process exits 2 in the tests below).
    """
    def never(*args: object) -> None:
        raise AssertionError('the run started')
    monkeypatch.setattr(commands, 'run_layout', never)
    code = cli.main(['run', str(scenario), '--run-dir', str(run_dir), '--quiet'])
    stderr = capsys.readouterr().err
    assert code == 2, stderr
    assert not run_dir.exists()  # nothing was started, not even the run directory
    return stderr


@pytest.mark.parametrize('value', ['233', '-1', 'abc', '1e3'])
def test_a_ros_domain_id_that_is_not_one_exits_2_naming_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture,
        value: str) -> None:
    monkeypatch.setenv('ROS_DOMAIN_ID', value)
    run_dir = tmp_path / 'run'
    assert cli.main(['run', str(CONFIG / 'column.yaml'), '--run-dir', str(run_dir)]) == 2
    assert f'ROS_DOMAIN_ID={value!r} (from the environment): must be an integer in 0..232' in (
        capsys.readouterr().err)
    assert not run_dir.exists()


@pytest.mark.parametrize('content, field', [
    ('dt: 0.01\nduration: 1.0\nrobots: []\n', 'robots'),
    ('dt: -1\nduration: 1.0\nrobots: [{name: a, role: leader, reference: {type: line, '
     'speed: 1.0}}]\n', 'dt'),
    ('dt: 0.01\nduration: 1.0\nrobots: [{name: a, role: leader, reference: {type: line, '
     'speed: 1.0}}]\nevents: [{t: 0.5, robot: b, separation: 3.0}]\n', 'events[0].robot'),
])
def test_a_bad_scenario_exits_2_naming_the_field(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture,
        content: str, field: str) -> None:
    path = tmp_path / 'bad.yaml'
    path.write_text(content)
    assert f'scenario error: {field}:' in refusal(monkeypatch, capsys, path, tmp_path / 'run')


def test_a_missing_scenario_file_exits_2(iso: Isolated) -> None:
    result = iso.formation('run', str(iso.tmp / 'nowhere.yaml'), '--quiet')
    assert result.returncode == 2 and 'nowhere.yaml' in result.stderr


def test_bad_command_line_values_are_refused(iso: Isolated) -> None:
    result = iso.formation('run', str(CONFIG / 'wedge.yaml'), '--duration', 'nan')
    assert result.returncode == 2 and '--duration' in result.stderr


def test_a_stop_and_go_run_rests_through_the_graph_as_in_the_core(iso: Isolated) -> None:
    scenario = iso.scenario('stop_and_go.yaml', duration=10.0)  # the cart rests from 8 s on
    run_dir = iso.tmp / 'run'
    result = iso.formation('run', str(scenario), '--run-dir', str(run_dir), '--quiet',
                           '--composed')
    assert result.returncode == 0, result.stderr
    finals = summary(run_dir)['final_states']
    assert finals == core_final_states(scenario), 'the node graph differs from the pure core'
    for name, (_, _, _, v, w) in finals.items():
        assert abs(v) < 1e-9 and abs(w) < 1e-9, name  # every robot holds still


def test_a_follower_out_of_its_tolerance_exits_3_naming_it_and_when(iso: Isolated) -> None:
    # the wedge at 2 m/s with a sharp turn from 0.5 s: F4 (robot5), at 30 N·m, is lost in it
    data = yaml.safe_load((CONFIG / 'wedge.yaml').read_text())
    data['duration'] = 9.0
    data['robots'][0]['reference'].update(speed=2.0, turn_start=0.5, angular_acceleration=2.0,
                                          max_yaw_rate=1.0)
    scenario = iso.tmp / 'sharp_turn.yaml'
    scenario.write_text(yaml.safe_dump(data))
    run_dir = iso.tmp / 'run'
    result = iso.formation('run', str(scenario), '--run-dir', str(run_dir), '--quiet',
                           '--composed', '--no-record')
    assert result.returncode == 3, result.stderr
    assert ('OUT OF TOLERANCE (0.5 m / 30°): robot5 separation error 5.936 m at t = 8.59 s; '
            'robot5 bearing error 100.47° at t = 3.08 s') in result.stderr
    assert 'in slot' in result.stdout and 'robot-robot clearance' in result.stdout
    data = summary(run_dir)['metrics']
    assert data['tolerance'] == {'separation_m': 0.5, 'bearing_deg': pytest.approx(30.0)}
    assert data['verdict']['within_tolerance'] is False and not data['verdict']['contact']
    assert [(v['robot'], v['error']) for v in data['verdict']['violations']] == [
        ('robot5', 'separation'), ('robot5', 'bearing')]
    assert data['held']['robot5']['in_slot_s'] is None  # never in its slot: after the transient
    assert data['held']['robot3']['in_slot_s'] == pytest.approx(2.10)
    assert data['robot_clearance']['min_m'] > 0.5
    default = iso.scenario('wedge.yaml', duration=3.0)  # the same run under the defaults
    result = iso.formation('run', str(default), '--run-dir', str(iso.tmp / 'ok'), '--quiet',
                           '--layout', 'core', '--no-record')  # the same verdict, of the core
    assert result.returncode == 0, result.stderr
    assert 'verdict: within tolerance (0.5 m / 30°), no robots touched' in result.stdout


def test_robots_whose_bodies_touch_exit_3_naming_the_pair(iso: Isolated) -> None:
    # robot2 starts apart, but its front point's slot is 0.3 m behind robot1's rear axle: once
    # there, the 0.25 m capsules overlap by 0.2 m (bodies touching at t = 0 are refused, exit 2)
    scenario = iso.tmp / 'touching.yaml'
    scenario.write_text(yaml.safe_dump({'dt': 0.01, 'duration': 4.0, 'robots': [
        {'name': 'robot1', 'role': 'leader', 'reference': {'type': 'line', 'speed': 0.5}},
        {'name': 'robot2', 'role': 'follower', 'leader': 'robot1', 'separation': 0.3,
         'bearing_deg': 180.0, 'pose': {'x': -1.5, 'y': 0.0}}]}))
    run_dir = iso.tmp / 'run'
    result = iso.formation('run', str(scenario), '--run-dir', str(run_dir), '--quiet',
                           '--composed', '--no-record')
    assert result.returncode == 3, result.stderr
    touch = re.search(r'bodies of robot1 and robot2 touch at t = ([\d.]+) s', result.stderr)
    assert touch and float(touch[1]) > 0.0, result.stderr
    assert 'CONTACT' in result.stdout
    clearance = summary(run_dir)['metrics']['robot_clearance']
    assert clearance['contact'] and clearance['pair'] == ['robot1', 'robot2']
    assert clearance['min_m'] == pytest.approx(-0.2, abs=0.05)


# ---- the scenario validator and the nodes agree; bad input exits 2 before anything starts

def wedge_with(change: Callable[[dict], None]) -> str:
    data = yaml.safe_load((CONFIG / 'wedge.yaml').read_text())
    change(data)
    return yaml.safe_dump(data)


def _set(path: str, value: object) -> Callable[[dict], None]:
    """A change of the wedge: the value at a key path like robots.2.separation."""
    def change(data: dict) -> None:
        keys = [int(key) if key.isdigit() else key for key in path.split('.')]
        parent = data
        for key in keys[:-1]:
            parent = parent[key] if isinstance(parent, list) else parent.setdefault(key, {})
        parent[keys[-1]] = value
    return change


# issue 16.7: each was accepted, then a node refused its parameter at start-up (exit 1, late)
NODE_RANGE_CASES = {
    'separation 1e6': ('robots.2.separation', 1e6, 'robots[2].separation'),
    'wheel radius 1e9': ('defaults.model.wheel_radius', 1e9, 'defaults.model.wheel_radius'),
    '1e5 substeps': ('physics_substeps', 100000, 'physics_substeps'),
    'speed 1e7': ('robots.0.reference.speed', 1e7, 'robots[0].reference.speed'),
    'k1 1e7': ('defaults.leader_gains.k1', 1e7, 'defaults.leader_gains.k1'),
    'sign_band 5': ('defaults.model.sign_band', 5.0, 'defaults.model.sign_band'),
    'disturbance frequency 1e6': ('defaults.disturbance.frequency', 1e6,
                                  'defaults.disturbance.frequency'),
}


@pytest.mark.parametrize('case', NODE_RANGE_CASES)
def test_a_value_a_node_would_refuse_exits_2_before_anything_starts(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture,
        case: str) -> None:
    path, value, field = NODE_RANGE_CASES[case]
    scenario = tmp_path / 'bad.yaml'
    scenario.write_text(wedge_with(_set(path, value)))
    stderr = refusal(monkeypatch, capsys, scenario, tmp_path / 'run')
    assert stderr.startswith(f'formation: scenario error: {field}: must be in '), stderr


def _fifo(path: Path) -> None:
    os.mkfifo(path)


def _huge_team(path: Path) -> None:
    path.write_text(wedge_with(_set('robots', [
        {'name': f'robot{k}', 'role': 'leader', 'reference': {'type': 'line', 'speed': 1.0}}
        for k in range(1, 301)])))


HOSTILE = {  # name: (file content or a function writing the file, fragments of the message)
    'empty file': ('', ('bad.yaml: must be a mapping, got null',)),
    'a list at top level': ('- 1\n- 2\n', ('bad.yaml: must be a mapping, got list',)),
    'dt 1e308': (wedge_with(_set('dt', 1e308)), ('dt: must be in [0.0001, 0.1], got 1e+308',)),
    'dt .nan': ('dt: .nan\nduration: 1.0\nrobots: []\n', ('dt: must be finite, got nan',)),
    'duration .inf': (wedge_with(_set('duration', math.inf)), ('duration: must be finite',)),
    'duration 1e308': (wedge_with(_set('duration', 1e308)), ('duration: must be in (0, 1e+06]',)),
    'pose 1e308': (wedge_with(_set('robots.1.pose.x', 1e308)), ('robots[1].pose.x: must be in',)),
    'yaw 1e308': (wedge_with(_set('robots.1.pose.yaw_deg', 1e308)),
                  ('robots[1].pose.yaw_deg: must be in [-360, 360]',)),
    'friction 1e308': (wedge_with(_set('defaults.model.friction', [1e308, 0.0, 0.0, 0.0])),
                       ('defaults.model.friction[0]: must be in',)),
    'negative substeps': (wedge_with(_set('physics_substeps', -5)),
                          ('physics_substeps: must be in [1, 10000], got -5',)),
    'negative seed': (wedge_with(_set('friction_seed', -1)), ('friction_seed: must be >= 0',)),
    'negative beams': (wedge_with(_set('sensor', {'beams': -1})), ('sensor.beams: must be in',)),
    'a million neurons': (wedge_with(_set('defaults.nn.hidden', 10 ** 6)),
                          ('defaults.nn.hidden: must be in [1, 10000]',)),
    'huge team at one pose': (_huge_team, ('robots[1].pose: robot2 starts touching robot1',)),
    'unknown key': (wedge_with(_set('colour', 'red')), ('colour: unknown key',)),
    'wrong type': (wedge_with(_set('dt', 'fast')), ("dt: must be a number, got str 'fast'",)),
    'nested wrong type': (wedge_with(_set('defaults.model', [1, 2])),
                          ('defaults.model: must be a mapping, got list',)),
    'nested wrong type in a robot': (wedge_with(_set('robots.1.pose.x', [0.0])),
                                     ('robots[1].pose.x: must be a number, got list',)),
    'robots a mapping': (wedge_with(_set('robots', {'robot1': {}})),
                         ('robots: must be a list, got dict',)),
    '300-character robot name': (wedge_with(_set('robots.0.name', 'r' * 300)),
                                 ('robots[0].name: must be at most 64 characters, got 300',)),
    'non-ASCII robot name': (wedge_with(_set('robots.0.name', 'röbot')),
                             ('robots[0].name: must be a name',)),
    'scenario name with a slash': (wedge_with(_set('name', '../../etc')),
                                   ('name: must be at most 64 printable characters but /',)),
    'dt twice': ('dt: 0.01\nduration: 1.0\ndt: 0.02\nrobots: []\n',
                 ('bad.yaml: line 3: dt: key given twice (first on line 1)',)),
    'a robot key twice': ('dt: 0.01\nduration: 1.0\nrobots:\n  - name: a\n    role: leader\n'
                          '    name: b\n',
                          ('bad.yaml: line 6: name: key given twice (first on line 4)',)),
    'two robots at one pose': (wedge_with(_set('robots.1.pose', {'x': 0.0, 'y': 0.0})), (
        'robots[1].pose: robot2 starts touching robot1 (robots[0]): body gap -0.500 m',)),
    'binary file': (b'\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR',
                    ('bad.yaml: a binary file (NUL byte at offset 8)',)),
    'Latin-1 text': ('name: caf\xe9\n'.encode('latin-1'),
                     ('bad.yaml: not UTF-8 text (byte 0xe9 at offset 9)',)),
    'nested too deeply': ('dt: ' + '[' * 1000 + ']' * 1000 + '\n',
                          ('bad.yaml: not a scenario: nested too deeply',)),
    'not YAML': ('dt: [1, 2\n', ('bad.yaml: not valid YAML',)),
    'a directory': (Path.mkdir, ('bad.yaml: not a regular file',)),
    'a FIFO': (_fifo, ('bad.yaml: not a regular file',)),
    'a missing file': (lambda path: None, ('bad.yaml: cannot read the scenario: No such file',)),
    # integers no float holds: an OverflowError traceback (exit 1), or 2.14748e+09 shown as out
    'dt 10**400': (wedge_with(_set('dt', 10 ** 400)),
                   ('dt: must be finite, got 10000', '0000 (beyond every float)')),
    'mass -10**400': (wedge_with(_set('defaults.model.mass', -10 ** 400)),
                      ('defaults.model.mass: must be finite, got -1000',)),
    'substeps 10**400': (wedge_with(_set('physics_substeps', 10 ** 400)),
                         ('physics_substeps: must be in [1, 10000], got 10000',)),
    'friction seed -10**400': (wedge_with(_set('friction_seed', -10 ** 400)),
                               ('friction_seed: must be >= 0, got -1000',)),
    'odom_origin 10**400': (wedge_with(_set('robots.1.odom_origin', {'x': 10 ** 400})),
                            ('robots[1].odom_origin.x: must be a finite number, got 1000',)),
    'an integer of 5000 digits': ('dt: ' + '1' * 5000 + '\n', (
        'bad.yaml: not valid YAML: line 1, column 5: an integer of 5000 characters',)),
    'nn seed 2**31': (wedge_with(_set('defaults.nn.seed', 2 ** 31)),
                      ('defaults.nn.seed: must be in [0, 2147483647], got 2147483648',)),
    # 'must be in (0, 180], got 180'; a traceback (exit 1) where the radians underflow to 0
    'tolerance 180.0000001 deg': (
        wedge_with(_set('tolerance', {'bearing_deg': 180.0000001})),
        ('tolerance.bearing_deg: must be in (0, 180], got 180.0000001',)),
    'tolerance 5e-324 deg': (wedge_with(_set('tolerance', {'bearing_deg': 5e-324})),
                             ('tolerance.bearing_deg: must be in (0, 180], got 5e-324: 0 in',)),
    '1.0e308, a string in YAML 1.1': ('dt: 1.0e308\nduration: 1.0\nrobots: []\n', (
        "dt: must be a number, got str '1.0e308' (YAML 1.1 reads an exponent without a dot or "
        'a sign as a string: write 1.0e+308)',)),
}


@pytest.mark.parametrize('case', HOSTILE)
def test_hostile_scenario_files_exit_2_naming_the_file_or_field(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture,
        case: str) -> None:
    content, fragments = HOSTILE[case]
    path = tmp_path / 'bad.yaml'
    if callable(content):
        content(path)
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    stderr = refusal(monkeypatch, capsys, path, tmp_path / 'run')
    assert stderr.startswith('formation: scenario error: ') and stderr.count('\n') == 1, stderr
    for fragment in fragments:
        assert fragment in stderr, (fragment, stderr)


def test_a_run_directory_is_new_or_empty_and_never_reused(iso: Isolated) -> None:
    scenario = str(CONFIG / 'wedge.yaml')
    run_dir = iso.tmp / 'run'
    run_dir.mkdir()  # an empty directory is used
    result = iso.formation('run', scenario, '--duration', '2', '--layout', 'core', '--quiet',
                           '--run-dir', str(run_dir))
    assert result.returncode == 0, result.stderr
    earlier = {path: path.read_bytes() for path in run_dir.rglob('*') if path.is_file()}
    assert run_dir / 'summary.json' in earlier
    file = iso.tmp / 'notes.txt'
    file.write_text('mine')
    (iso.tmp / 'params_only' / 'params').mkdir(parents=True)
    for given, message in (
            (run_dir, f'{run_dir}: not empty (bag, '),
            (iso.tmp / 'params_only', 'params_only: not empty (params); a run directory is '
                                      'never reused: give a new or empty --run-dir'),
            (file, f'{file}: exists and is not a directory (--run-dir)'),
            (file / 'run', f'{file / "run"}: cannot create the run directory: Not a directory')):
        result = iso.formation('run', scenario, '--duration', '0.1', '--composed', '--quiet',
                               '--run-dir', str(given))
        assert result.returncode == 2, result.stderr
        assert result.stderr.startswith('formation: ') and message in result.stderr, (
            result.stderr)
        assert result.stderr.count('\n') == 1 and 'Traceback' not in result.stderr
    assert {path: path.read_bytes() for path in run_dir.rglob('*') if path.is_file()} == earlier
    assert file.read_text() == 'mine'
