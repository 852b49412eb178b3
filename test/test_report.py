"""`formation report`: metrics and figures from a recorded lockstep wedge, and its errors.

Also a recorded run with obstacles (wedge_obstacles.yaml, composed): the body clearance the report
computes from /formation/obstacles and odom equals what the pure core records for the scenario.
"""

from collections import Counter
import contextlib
import dataclasses
import html
import io
import json
import math
import os
from pathlib import Path
import shutil
import subprocess
import sys
from typing import Callable

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from core_support import core_records
from formation_ros.conversions import (fill_obstacles, Frames, odometry_message, target_message,
                                       time_from_ns)
from formation_ros.core.geometry import RobotState, yaw_from_quaternion
from formation_ros.core.obstacles import Circle, Segment
from formation_ros.orchestrator.cli import main
from formation_ros.report.analysis import analyse, team_of
from formation_ros.report.bag import read_bag
from formation_ros.report.cli import write_report
from formation_ros.report.figures import trajectory_figure
from formation_ros.report.page import page_html
from formation_ros.scenario.model import load_scenario
from page_support import (cells_equal_metrics, loaded, looks_like, Page, png_size, probe,
                          read_page, region, screenshot)
from run_support import CONFIG, Isolated, isolated_environment

pytestmark = pytest.mark.ros

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
ROBOTS = ('robot1', 'robot2', 'robot3', 'robot4', 'robot5')
WEDGE_LEADERS = ('robot2=robot1', 'robot3=robot2', 'robot4=robot1', 'robot5=robot4')
PER_STEP = ('odom', 'wheel_torques', 'formation/state')  # exactly one per robot per step
FIGURES = ('trajectories.png', 'separation_errors.png', 'bearing_errors.png',
           'desired_robot3.png')  # robot3 = F2, the first follower of a follower
TOLERANCE = 1e-9
isolated = contextlib.contextmanager(isolated_environment)  # for module-scoped fixtures


class Recorded:
    """Lockstep runs recorded once for the module: the wedge (--report), its kinematic twin.

    The wedge composed, its twin by the core layout: the graph's layouts record the same bag
    (test_recorder); this module reads bags.
    """

    def __init__(self, iso: Isolated) -> None:
        self.iso = iso
        self.wedge = iso.tmp / 'wedge'
        self.kinematic = iso.tmp / 'kinematic'
        self.wedge_run = iso.formation('run', str(CONFIG / 'wedge.yaml'), '--duration', '4',
                                       '--composed', '--run-dir', str(self.wedge), '--quiet',
                                       '--report', timeout=120.0)
        self.kinematic_run = iso.formation('run', str(CONFIG / 'wedge_kinematic.yaml'),
                                           '--duration', '2', '--layout', 'core',
                                           '--run-dir', str(self.kinematic), '--quiet',
                                           timeout=120.0)
        for run in (self.wedge_run, self.kinematic_run):
            assert run.returncode == 0, run.stderr

    def summary(self, run_dir: Path | None = None) -> dict:
        return json.loads(((run_dir or self.wedge) / 'summary.json').read_text())


@pytest.fixture(scope='module')
def recorded(tmp_path_factory: pytest.TempPathFactory):
    with isolated(tmp_path_factory.mktemp('runs')) as iso:
        yield Recorded(iso)


def report(*args: str) -> tuple[int, str, str]:
    """`formation report ARGS` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(['report', *args])
    return code, out.getvalue(), err.getvalue()


def assert_same_metrics(ours: dict, theirs: dict) -> None:
    """The same robots, statistics within TOLERANCE and the same sample counts."""
    assert ours['transient_s'] == theirs['transient_s']
    for kind in ('followers', 'leaders'):
        assert theirs[kind] and list(ours[kind]) == list(theirs[kind]), kind
        for name, quantities in theirs[kind].items():
            assert list(ours[kind][name]) == list(quantities), name
            for quantity, stats in quantities.items():
                mine = ours[kind][name][quantity]
                assert mine['samples'] == stats['samples'] > 0, (name, quantity)
                for key in ('final', 'rms', 'max'):
                    assert mine[key] == pytest.approx(stats[key], rel=0.0, abs=TOLERANCE), (
                        name, quantity, key)


def test_run_report_metrics_equal_the_orchestrators_table(recorded: Recorded) -> None:
    out = recorded.wedge / 'report'
    assert f'report: {out}' in recorded.wedge_run.stdout
    metrics = json.loads((out / 'metrics.json').read_text())
    assert_same_metrics(metrics, recorded.summary()['metrics'])
    assert list(metrics['followers']) == list(ROBOTS[1:])
    assert list(metrics['leaders']) == ['robot1']
    assert set(metrics['settle_s']) == set(ROBOTS[1:])
    assert all(0.0 <= t < 2.0 for t in metrics['settle_s'].values()), metrics['settle_s']
    assert metrics['scan_clearance'] is None  # no scans in this scenario
    assert metrics['body_clearance'] is None  # nor obstacles
    assert metrics['setpoint_off_slot_s'] == {name: [] for name in ROBOTS[1:]}
    assert metrics['bag']['scenario'] == 'wedge' and metrics['compare'] == []


def test_report_gives_the_orchestrators_clearance_verdict_and_held_errors(
        recorded: Recorded) -> None:
    ours = json.loads((recorded.wedge / 'report' / 'metrics.json').read_text())
    theirs = recorded.summary()['metrics']
    assert ours['robot_clearance'] == theirs['robot_clearance']  # lockstep: the same instants
    assert ours['robot_clearance']['min_m'] > 1.0 and not ours['robot_clearance']['contact']
    assert ours['verdict'] == theirs['verdict'] == {'within_tolerance': True, 'contact': False,
                                                    'violations': []}
    for name in ROBOTS[1:]:
        mine, other = ours['held'][name], theirs['held'][name]
        assert mine['in_slot_s'] == pytest.approx(other['in_slot_s'], abs=1e-9), name
        assert mine['separation_m']['max'] == pytest.approx(other['separation_m']['max'],
                                                            abs=TOLERANCE), name
    code, stdout, stderr = report(str(recorded.wedge / 'bag'), '--out',
                                  str(recorded.wedge / 'report_again'))
    assert code == 0, stderr
    assert 'robot-robot clearance (body capsules): min ' in stdout and 'CONTACT' not in stdout


def test_report_flags_robots_whose_bodies_touch_from_their_odometry(tmp_path: Path) -> None:
    # robot2 samples 5 ms after robot1 (as realtime plants do) and drives into it from behind:
    # at 30 ms its base_link is 0.9 m behind robot1's, 0.45 m behind the front point -> gap -0.05
    frames = {name: Frames('world', f'{name}/base_link') for name in ('robot1', 'robot2')}
    messages = []
    for k in range(4):
        stamp = k * 10_000_000
        messages.append(('/robot1/odom', odometry_message(RobotState(0.0, 0.0, 0.0), stamp,
                                                          frames['robot1'])))
        messages.append(('/robot2/odom', odometry_message(
            RobotState(-1.2 + 0.1 * k, 0.0, 0.0), stamp + 5_000_000, frames['robot2'])))
    bag = write_bag(tmp_path / 'bag', messages)
    code, stdout, stderr = report(str(bag))
    assert code == 0, stderr
    clearance = json.loads((tmp_path / 'report' / 'metrics.json').read_text())['robot_clearance']
    assert clearance['pair'] == ['robot1', 'robot2'] and clearance['contact']
    assert clearance['min_m'] == pytest.approx(-0.05)
    assert clearance['first_contact']['t_s'] == pytest.approx(0.035)  # robot2's last sample
    assert clearance['instants'] == 7  # every stamp after both robots have odometry
    assert 'CONTACT (first: robot1-robot2 at t = 0.04 s)' in stdout


def decode_with_rosbags(bag: Path) -> dict[str, list]:
    """Map topic -> messages, strictly deserialised with the Jazzy typestore."""
    messages: dict[str, list] = {}
    with Reader(bag) as reader:
        for connection, _, raw in reader.messages():
            messages.setdefault(connection.topic, []).append(
                TYPESTORE.deserialize_cdr(raw, connection.msgtype))
    return messages


def decode_with_mcap(bag: Path) -> dict[str, list]:
    """Map topic -> messages, decoded through the schemas embedded in the MCAP file."""
    messages: dict[str, list] = {}
    with open(bag / 'bag.mcap', 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            messages.setdefault(channel.topic, []).append(decoded)
    return messages


def pose(msg: object) -> tuple[float, ...]:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return (p.x, p.y, p.z, q.x, q.y, q.z, q.w, msg.twist.twist.linear.x, msg.twist.twist.angular.z)


def test_both_readers_decode_every_message_with_exact_counts(recorded: Recorded) -> None:
    bag = recorded.wedge / 'bag'
    steps = recorded.summary()['steps']
    by_rosbags, by_mcap = decode_with_rosbags(bag), decode_with_mcap(bag)
    counts = Counter({topic: len(messages) for topic, messages in by_rosbags.items()})
    assert counts == Counter({topic: len(messages) for topic, messages in by_mcap.items()})
    with Reader(bag) as reader:
        assert sum(counts.values()) == reader.message_count
    for robot in ROBOTS:
        for topic in PER_STEP:
            assert counts[f'/{robot}/{topic}'] == steps, (robot, topic)
        ours, theirs = by_rosbags[f'/{robot}/odom'], by_mcap[f'/{robot}/odom']
        assert [pose(msg) for msg in ours] == [pose(msg) for msg in theirs], robot
        x, y, yaw, v, w = recorded.summary()['final_states'][robot]
        last = pose(ours[-1])
        assert (last[0], last[1], last[7], last[8]) == (x, y, v, w), robot
        assert yaw_from_quaternion(*last[3:7]) == pytest.approx(yaw, abs=1e-12), robot
    assert counts['/clock'] == steps


def test_figures_are_written_with_fixed_names(recorded: Recorded) -> None:
    out = recorded.wedge / 'report'
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(b'\x89PNG') and len(data) > 20_000, name
    assert sorted(p.name for p in out.iterdir()) == sorted([*FIGURES, 'metrics.json',
                                                            'index.html'])


def test_the_page_shows_the_table_every_figure_the_scenario_and_the_summary(
        recorded: Recorded) -> None:
    out = recorded.wedge / 'report'
    page = read_page(out / 'index.html')
    metrics = json.loads((out / 'metrics.json').read_text())
    assert [image['src'] for image in page.images] == list(FIGURES)
    for image, caption in zip(page.images, page.texts['figcaption'], strict=True):
        assert (out / image['src']).is_file() and image['alt'], image
        assert f'({image["src"]})' in caption and image['alt'] in caption, caption
    assert page.tags['figure'] == len(FIGURES)
    keys = cells_equal_metrics(page, metrics)
    for name in ROBOTS[1:]:
        for quantity in ('separation_m', 'bearing_deg'):
            for stat in ('final', 'rms', 'max'):
                assert ['followers', name, quantity, stat] in keys, (name, quantity, stat)
        assert ['settle_s', name] in keys and ['peak_wheel_torque_nm', name] in keys
    assert all(['leaders', 'robot1', 'tracking_m', stat] in keys
               for stat in ('final', 'rms', 'max'))
    held = [name for name in ROBOTS[1:] if ['held', name, 'separation_m', 'max'] in keys]
    assert held == list(ROBOTS[1:]) and ['held', 'robot2', 'in_slot_s'] in keys
    assert ['robot_clearance', 'min_m'] in keys and ['robot_clearance', 'instants'] in keys
    assert 'Verdict: within tolerance (0.5 m / 30°), no contact between robots' in page.texts['p']
    assert page.texts['pre'] == [(recorded.wedge / 'bag' / 'scenario.yaml').read_text()]
    summary = recorded.summary()
    shown = dict(zip(page.texts['td'], page.texts['td'][1:]))  # a cell -> the next one
    assert shown['steps'] == str(summary['steps']) and shown['clock'] == 'lockstep'
    assert shown['wall_time_s'] == repr(summary['wall_time_s'])
    assert page.texts['h1'] == ['Formation report: wedge']
    assert page.tags['script'] == 0  # and nothing from the network:
    assert all('/' not in url and ':' not in url for url in page.urls), page.urls


def test_the_report_summarises_the_diagnostics_with_the_warnings(recorded: Recorded) -> None:
    """The wedge's F2 (robot3) starts off its slot at its torque limit: WARN, then OK."""
    out = recorded.wedge / 'report'
    metrics = json.loads((out / 'metrics.json').read_text())
    found = metrics['diagnostics']
    expected = {f'{name}/{kind}' for name in ROBOTS for kind in ('plant', 'follower')
                if kind == 'plant' or name != 'robot1'} | {'robot1/leader', 'formation/recorder'}
    assert set(found) == expected
    assert all(summary['reports'] == 3 for summary in found.values())  # t = 1, 2, 3 s of 4
    warned = found['robot3/follower']
    assert (warned['worst'], warned['worst_from_s'], warned['hardware_id']) == (
        'WARN', 1.0, 'robot3')
    assert 1.0 <= warned['worst_s'] < 3.0
    assert warned['messages'] and all(message.endswith('of the instants at the limit')
                                      for message in warned['messages'])
    assert found['robot1/leader']['worst'] == 'OK' and found['robot1/leader']['messages'] == []
    bag = read_bag(recorded.wedge / 'bag')
    printed = analyse(bag, team_of(bag)).table()  # what `formation report` prints
    (line,) = [line for line in printed.splitlines() if line.strip().startswith('robot3/follower')]
    assert f'WARN   {warned["worst_s"]:g} s from t = 1.00 s: {warned["messages"][0]}' in line
    page = read_page(out / 'index.html')
    shown = dict(zip(page.texts['td'], page.texts['td'][1:]))  # a cell -> the next one
    assert shown['robot3/follower'] == 'WARN' and shown['robot1/leader'] == 'OK'
    assert ['diagnostics', 'robot3/follower', 'worst_s'] in cells_equal_metrics(page, metrics)


def test_comparison_overlays_a_kinematic_run(recorded: Recorded) -> None:
    out = recorded.kinematic / 'comparison'
    code, stdout, stderr = report(str(recorded.wedge / 'bag'), '--compare',
                                  str(recorded.kinematic / 'bag'), '--out', str(out))
    assert code == 0, stderr
    assert 'wedge_kinematic' in stdout and stdout.count('after the transient') == 2
    for name in ('comparison_trajectories.png', 'comparison_separation_errors.png', *FIGURES):
        assert (out / name).stat().st_size > 20_000, name
    metrics = json.loads((out / 'metrics.json').read_text())
    compared = metrics['compare']
    assert [entry['bag']['scenario'] for entry in compared] == ['wedge_kinematic']
    assert_same_metrics(compared[0], recorded.summary(recorded.kinematic)['metrics'])
    page = read_page(out / 'index.html')
    assert [image['src'] for image in page.images] == [
        *FIGURES, 'comparison_trajectories.png', 'comparison_separation_errors.png']
    keys = cells_equal_metrics(page, metrics)
    assert ['compare', 0, 'followers', 'robot5', 'separation_m', 'rms'] in keys
    assert len(page.texts['pre']) == 2  # both scenarios
    assert sum(text == 'steps' for text in page.texts['td']) == 2  # both summaries


def test_the_page_escapes_what_it_shows(recorded: Recorded, tmp_path: Path) -> None:
    hostile = '<script>alert("x")<\\script> & <b onclick="y">'  # a name has no '/'
    run = tmp_path / 'run'
    shutil.copytree(recorded.wedge / 'bag', run / 'bag')
    scenario = run / 'bag' / 'scenario.yaml'
    scenario.write_text(scenario.read_text().replace('name: wedge', f"name: '{hostile}'", 1))
    summary = recorded.summary()
    (run / 'summary.json').write_text(json.dumps({**summary, 'scenario': hostile}))
    code, _, stderr = report(str(run / 'bag'))
    assert code == 0, stderr
    text = (run / 'report' / 'index.html').read_text()
    page = read_page(run / 'report' / 'index.html')
    assert page.tags['script'] == page.tags['b'] - len(FIGURES) == 0  # (a <b> per caption)
    assert '<script>' not in text and '&lt;script&gt;' in text
    assert page.texts['h1'] == [f'Formation report: {hostile}']
    assert page.texts['title'] == [f'Formation report: {hostile}']
    assert page.texts['pre'] == [scenario.read_text()]
    assert hostile in page.texts['td'] and str(summary['steps']) in page.texts['td']
    # A summary.json of another scenario beside the bag is not this run's: not shown.
    (run / 'summary.json').write_text(json.dumps(summary))
    code, _, stderr = report(str(run / 'bag'), '--out', str(run / 'other'))
    assert code == 0, stderr
    page = read_page(run / 'other' / 'index.html')
    assert 'steps' not in page.texts['td']
    assert "of scenario 'wedge', not this bag's" in html.unescape(
        (run / 'other' / 'index.html').read_text())


def test_the_page_names_each_violation_and_a_contact(recorded: Recorded) -> None:
    metrics = json.loads((recorded.wedge / 'report' / 'metrics.json').read_text())
    metrics['verdict'] = {'within_tolerance': False, 'contact': True, 'violations': [
        {'robot': 'robot3', 'error': 'bearing', 'value': 41.5, 'unit': 'deg', 't_s': 1.25}]}
    metrics['robot_clearance']['first_contact'] = {'t_s': 0.5, 'pair': ['robot2', 'robot3'],
                                                   'gap_m': -0.01}
    page = Page(page_html(metrics, ()))
    keys = cells_equal_metrics(page, metrics)
    assert ['verdict', 'violations', 0, 'value'] in keys, keys
    assert 'Verdict: out of tolerance (0.5 m / 30°), robots touched' in page.texts['p']
    assert ['robot3', 'bearing'] == page.texts['td'][page.texts['td'].index('robot3'):][:2]
    assert 'robot2 – robot3 at 0.50 s' in page.texts['td']


def test_chromium_renders_the_page_with_every_figure(recorded: Recorded, tmp_path: Path) -> None:
    """Debian's chromium, headless, loads every figure and shows it where the page puts it.

    Each image loads at the size of its PNG, and on the screenshot its box holds the figure (its
    mean colour and contrast); a missing figure is seen as one.
    """
    out = tmp_path / 'report'
    shutil.copytree(recorded.wedge / 'report', out)
    dom = probe(out / 'index.html', tmp_path / 'profile')
    assert loaded(dom) == {name: png_size(out / name)[0] for name in FIGURES}
    shot = screenshot(out / 'index.html', tmp_path / 'profile', int(dom.body['data-height']),
                      tmp_path / 'screenshot.png')
    for image in dom.images:
        assert looks_like(region(shot, image['data-box']), out / image['src']), image
    (out / FIGURES[-1]).unlink()  # the check sees a figure that is not there
    assert loaded(probe(out / 'index.html', tmp_path / 'profile'))[FIGURES[-1]] == 0


def without_scenario(recorded: Recorded, tmp_path: Path) -> Path:
    bag = tmp_path / 'bag'
    shutil.copytree(recorded.wedge / 'bag', bag)
    (bag / 'scenario.yaml').unlink()
    return bag


def test_bag_without_scenario_takes_the_team_from_the_options(recorded: Recorded,
                                                              tmp_path: Path) -> None:
    bag = without_scenario(recorded, tmp_path)
    theirs = recorded.summary()['metrics']
    leaders = [arg for pair in WEDGE_LEADERS for arg in ('--leader', pair)]
    code, stdout, stderr = report(str(bag), *leaders, '--transient', repr(theirs['transient_s']))
    assert code == 0, stderr
    assert f'report: {tmp_path / "report"}' in stdout
    assert_same_metrics(json.loads((tmp_path / 'report' / 'metrics.json').read_text()), theirs)


def type_name(msg_class: type) -> str:
    """'nav_msgs/msg/Odometry' for nav_msgs.msg.Odometry."""
    return f'{msg_class.__module__.split(".")[0]}/msg/{msg_class.__name__}'


def write_bag(path: Path, messages: list[tuple[str, object]]) -> Path:
    """A bag of (topic, rclpy message) pairs, one instant of 10 ms each."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        for index, (topic, msg) in enumerate(messages):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, type_name(type(msg)),
                                                           typestore=TYPESTORE)
            writer.write(connections[topic], index * 10_000_000, serialize_message(msg))
    return path


CLEARANCE_CASES = {  # scans (range_min 0.1 m, range_max 20 m) -> nearest return, t, stdout
    'valid returns only': (([math.inf, 3.0, 0.05, 1.25], [2.0, math.nan, 30.0]), 1.25, 0.0,
                           '1.250 m (/ at t = 0.00 s; 2 scans)'),
    '-inf is too close': (([5.0], [-math.inf, 4.0]), pytest.approx(0.1), 0.01,
                          '0.100 m (/ at t = 0.01 s; 2 scans)'),
    'no return': (([math.inf], [math.nan, 25.0]), None, 0.0, 'no return in any of 2 scans'),
}


def test_a_bag_of_one_instant_gets_its_report(tmp_path: Path) -> None:
    # its snapshot period was 0 ns: range() of step 0, a traceback
    bag = write_bag(tmp_path / 'bag', [('/odom', odometry_message(
        RobotState(0.0, 0.0, 0.0), 0, Frames('world', 'base_link')))])
    code, stdout, stderr = report(str(bag))
    assert code == 0, stderr
    assert (tmp_path / 'report' / 'trajectories.png').is_file()


def test_a_non_finite_odometry_sample_exits_2_naming_the_topic_and_its_time(
        tmp_path: Path) -> None:
    # the NaN sample made the sep rms nan, its max skipped it, and the verdict "within tolerance"
    frames = Frames('world', 'base_link')
    bag = write_bag(tmp_path / 'bag', [('/odom', odometry_message(
        RobotState(math.nan if k == 2 else 0.01 * k, 0.0, 0.0), k * 10_000_000, frames))
        for k in range(4)])
    code, stdout, stderr = report(str(bag))
    assert code == 2 and not (tmp_path / 'report').exists(), stderr
    assert '/odom: the message of t = 0.02 s holds a non-finite value (nan, 0.0, 0.0)' in stderr


def test_followers_in_nested_namespaces_get_their_figures(tmp_path: Path) -> None:
    # desired_team/b.png: the report failed, "cannot write the report: No such file or directory"
    messages = []
    for k in range(5):
        stamp = k * 10_000_000
        for name, x in (('team/a', 0.01 * k), ('team/b', 0.01 * k - 2.45)):
            messages.append((f'/{name}/odom', odometry_message(
                RobotState(x, 0.0, 0.0), stamp, Frames('world', f'{name}/base_link'))))
        messages.append(('/team/b/formation/target', target_message(
            (0.01 * k - 2.45, 0.0, 0.0), stamp, 'world')))
    bag = write_bag(tmp_path / 'bag', messages)
    code, stdout, stderr = report(str(bag), '--leader', 'team/b=team/a')
    assert code == 0, stderr
    assert (tmp_path / 'report' / 'desired_team_b.png').is_file()
    assert 'desired_team_b.png' in (tmp_path / 'report' / 'index.html').read_text()


# The `formation` console script, which writes the names of the modules it imported at its exit.
FORMATION_LISTING_MODULES = (
    'import atexit, pathlib, sys\n'
    'listing = pathlib.Path(sys.argv.pop(1))\n'
    'atexit.register(lambda: listing.write_text("\\n".join(sys.modules)))\n'
    'from formation_ros.entry import formation\n'
    'formation()\n')


def test_formation_report_imports_no_rclpy_and_no_node_module(tmp_path: Path) -> None:
    frames = Frames('world', 'base_link')
    bag = write_bag(tmp_path / 'bag', [('/odom', odometry_message(
        RobotState(0.01 * k, 0.0, 0.0), k * 10_000_000, frames)) for k in range(3)])
    listing = tmp_path / 'modules.txt'
    run = subprocess.run([sys.executable, '-c', FORMATION_LISTING_MODULES, str(listing),
                          'report', str(bag)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert f'report: {tmp_path / "report"}' in run.stdout
    imported = set(listing.read_text().split())
    assert {'formation_ros.report.bag', 'formation_ros.report.figures'} <= imported
    assert not {name for name in imported if name.split('.')[0] == 'rclpy'}
    assert not {name for name in imported if name.startswith('formation_ros.nodes')}
    graph_modules = {f'formation_ros.orchestrator.{name}'
                     for name in ('run', 'graph', 'driver', 'bench', 'host', 'netns', 'core_run')}
    assert 'formation_ros.orchestrator.cli' in imported and not graph_modules & imported


@pytest.mark.parametrize('case', CLEARANCE_CASES)
def test_clearance_is_the_nearest_scan_return_of_a_root_namespace_robot(
        tmp_path: Path, case: str) -> None:
    scans, nearest, t, line = CLEARANCE_CASES[case]
    frames = Frames('world', 'base_link')
    messages = []
    for index, ranges in enumerate(scans):
        stamp = index * 10_000_000
        messages.append(('/odom', odometry_message(RobotState(index * 0.01, 0.0, 0.0, 1.0),
                                                   stamp, frames)))
        msg = LaserScan(ranges=ranges, range_min=0.1, range_max=20.0)
        msg.header.stamp = time_from_ns(stamp)
        messages.append(('/scan', msg))
    code, stdout, stderr = report(str(write_bag(tmp_path / 'bag', messages)))
    assert code == 0, stderr
    metrics = json.loads((tmp_path / 'report' / 'metrics.json').read_text())
    clearance = metrics['scan_clearance']
    assert clearance.pop('meaning').startswith('nearest valid lidar return')
    assert clearance == {'min_m': nearest, 'robot': '/', 't_s': t, 'scans': 2}
    assert f'scan clearance (nearest lidar return, from the front point): {line}' in stdout
    assert metrics['body_clearance'] is None  # a lidar but no /formation/obstacles
    assert 'body clearance (gap between robot body and obstacles): no /formation/obstacles' in (
        stdout)


def _truncated(recorded: Recorded, tmp_path: Path) -> list[str]:
    bag = tmp_path / 'bag'
    shutil.copytree(recorded.wedge / 'bag', bag)
    mcap = bag / 'bag.mcap'
    os.truncate(mcap, mcap.stat().st_size // 2)
    return [str(bag)]


def _unrelated(recorded: Recorded, tmp_path: Path) -> list[str]:
    return [str(write_bag(tmp_path / 'bag', [('/chatter', String(data='hello'))]))]


def _no_metadata(recorded: Recorded, tmp_path: Path) -> list[str]:
    bag = tmp_path / 'bag'
    bag.mkdir()
    shutil.copy(recorded.wedge / 'bag' / 'bag.mcap', bag)
    return [str(bag)]


def _out_not_empty(recorded: Recorded, tmp_path: Path) -> list[str]:
    (tmp_path / 'out').mkdir()
    (tmp_path / 'out' / 'notes.txt').write_text('mine')
    return [str(recorded.wedge / 'bag'), '--out', str(tmp_path / 'out')]


def _leader_missing(recorded: Recorded, tmp_path: Path) -> list[str]:
    leaders = [arg for pair in WEDGE_LEADERS[:3] for arg in ('--leader', pair)]  # not robot5
    return [str(without_scenario(recorded, tmp_path)), *leaders]


def _bad_obstacles(recorded: Recorded, tmp_path: Path) -> list[str]:
    frames = Frames('world', 'base_link')
    obstacles = fill_obstacles(MarkerArray(), [Circle((2.0, 0.0), 0.5)], 10_000_000, 'world')
    obstacles.markers[0].ns = 'cube'
    return [str(write_bag(tmp_path / 'bag', [
        ('/odom', odometry_message(RobotState(0.0, 0.0, 0.0), 0, frames)),
        ('/formation/obstacles', obstacles)]))]


ERROR_CASES: dict[str, tuple[Callable[[Recorded, Path], list[str]], tuple[str, ...]]] = {
    'missing bag directory': (lambda r, tmp: [str(tmp / 'nothing')],
                              ('nothing', 'no such bag directory')),
    'no metadata.yaml': (_no_metadata, ('no metadata.yaml', 'not a rosbag2 bag',
                                        'formation bag recover')),
    'truncated mcap': (_truncated, ('cannot read the bag', 'truncated or corrupt')),
    'no needed topics': (_unrelated, ('no robot odometry', '/<robot>/odom', '/chatter')),
    'output not empty': (_out_not_empty, ('out: exists and is not empty',)),
    'no scenario, no --leader': (lambda r, tmp: [str(without_scenario(r, tmp))],
                                 ('robot2', 'robot5', 'no known leader', '--leader')),
    'no scenario, a leader missing': (_leader_missing,
                                      ('robot5: formation/target', '--leader robot5=LEADER')),
    'unknown follower': (lambda r, tmp: [str(r.wedge / 'bag'), '--out', str(tmp / 'o'),
                                         '--follower', 'robot9'],
                         ('--follower robot9', 'followers: robot2, robot3, robot4, robot5')),
    '--leader with a scenario': (lambda r, tmp: [str(r.wedge / 'bag'), '--out', str(tmp / 'o'),
                                                 '--leader', 'robot2=robot1'],
                                 ('--leader', 'only for a bag without scenario.yaml')),
    '--body-radius with a scenario': (lambda r, tmp: [str(r.wedge / 'bag'), '--out',
                                                      str(tmp / 'o'), '--body-radius', '0.3'],
                                      ('--body-radius', 'only for a bag without scenario.yaml')),
    'not obstacles on /formation/obstacles': (_bad_obstacles, (
        '/formation/obstacles: the message of t = 0.01 s is not a list of obstacles',
        "unknown obstacle kind 'cube'")),
}


@pytest.mark.parametrize('case', ERROR_CASES)
def test_errors_exit_2_with_a_message_naming_the_problem(recorded: Recorded, tmp_path: Path,
                                                         case: str) -> None:
    build, expected = ERROR_CASES[case]
    code, stdout, stderr = report(*build(recorded, tmp_path))
    assert code == 2, (stdout, stderr)
    assert stderr.startswith('formation report: ') and 'Traceback' not in stderr, stderr
    for fragment in expected:
        assert fragment in stderr, (fragment, stderr)
    assert not (tmp_path / 'report').exists() and not (tmp_path / 'o').exists()


def test_a_truncated_bag_fails_cleanly_as_a_process(recorded: Recorded, tmp_path: Path) -> None:
    result = recorded.iso.formation('report', *_truncated(recorded, tmp_path), timeout=60.0)
    assert result.returncode == 2
    assert result.stderr.startswith('formation report: ') and 'Traceback' not in result.stderr


def test_run_refuses_report_without_a_bag(capsys: pytest.CaptureFixture) -> None:
    assert main(['run', str(CONFIG / 'wedge.yaml'), '--no-record', '--report']) == 2
    assert '--report needs the bag' in capsys.readouterr().err


# ---- obstacles: body clearance, obstacle drawing and the avoidance bends

class ObstacleRun:
    """wedge_obstacles.yaml recorded once for the module (by the core layout), and its report.

    The core layout's bag is the graph's but /diagnostics (test_core_run), which no test reads.
    """

    def __init__(self, iso: Isolated) -> None:
        self.iso = iso
        self.run_dir = iso.tmp / 'obstacles'
        self.bag = self.run_dir / 'bag'
        self.out = self.run_dir / 'report'
        scenario = load_scenario(CONFIG / 'wedge_obstacles.yaml')
        run, self.records = iso.formation_while(
            lambda: core_records(CONFIG / 'wedge_obstacles.yaml'), 'run',
            str(CONFIG / 'wedge_obstacles.yaml'), '--layout', 'core', '--quiet', '--run-dir',
            str(self.run_dir), timeout=150.0)  # the core's records of the run, meanwhile
        assert run.returncode == 0, run.stderr
        self.steps = json.loads((self.run_dir / 'summary.json').read_text())['steps']
        assert self.steps == scenario.steps
        assert load_scenario(self.bag / 'scenario.yaml').data == scenario.data
        (self.analysis,) = write_report([self.bag], self.out)  # (--report: the wedge's run)
        self.metrics = json.loads((self.out / 'metrics.json').read_text())


@pytest.fixture(scope='module')
def obstacle_run(tmp_path_factory: pytest.TempPathFactory):
    with isolated(tmp_path_factory.mktemp('obstacles')) as iso:
        yield ObstacleRun(iso)


def test_body_clearance_of_every_robot_is_positive_and_the_pure_cores(
        obstacle_run: ObstacleRun) -> None:
    body = obstacle_run.metrics['body_clearance']
    assert body['body_radius_m'] == 0.25 and 'gap between robot body' in body['meaning']
    assert list(body['robots']) == list(ROBOTS)
    for name, found in body['robots'].items():
        core = [record.clearances[name] for record in obstacle_run.records]
        assert found['min_m'] > 0.0, name  # no contact
        assert found['min_m'] == pytest.approx(min(core), rel=0.0, abs=1e-12), name
        assert found['t_s'] == pytest.approx(core.index(min(core)) * 0.01, abs=1e-9), name
        assert found['instants'] == obstacle_run.steps, name
        assert f'{found["min_m"]:.3f} m at t = {found["t_s"]:.2f} s' in (
            obstacle_run.analysis.table())
    assert body['robots']['robot1']['min_m'] > 1.0  # nothing in the leader's path
    scan = obstacle_run.metrics['scan_clearance']
    assert scan['scans'] == len(ROBOTS) * obstacle_run.steps and 0.0 < scan['min_m'] < 4.0


def test_followers_bend_off_their_slots_and_return(obstacle_run: ObstacleRun) -> None:
    bends = obstacle_run.metrics['setpoint_off_slot_s']
    end = obstacle_run.metrics['bag']['duration_s']
    for name in ROBOTS[1:]:  # every follower meets an obstacle on the north leg ...
        assert bends[name], name
        for start, stop in bends[name]:
            assert 15.0 < start < stop < end - 1.0, (name, bends[name])  # ... and is back


def test_figures_show_the_obstacles(obstacle_run: ObstacleRun, tmp_path: Path) -> None:
    for name in FIGURES:
        data = (obstacle_run.out / name).read_bytes()
        assert data.startswith(b'\x89PNG') and len(data) > 20_000, name
    analysis = obstacle_run.analysis
    bag = analysis.bag
    assert len(bag.obstacles.stamps) == obstacle_run.steps
    assert bag.obstacles.shapes[0][2] == Segment((4.62, 14.0), (5.32, 14.4))
    bare = dataclasses.replace(analysis, bag=dataclasses.replace(bag, obstacles=None))
    drawn = trajectory_figure([analysis], tmp_path / 'with.png').read_bytes()
    assert drawn == (obstacle_run.out / 'trajectories.png').read_bytes()
    assert drawn != trajectory_figure([bare], tmp_path / 'without.png').read_bytes()


def without_obstacles(bag: Path, path: Path) -> Path:
    """A copy of the bag (and its scenario.yaml) without /formation/obstacles."""
    with Reader(bag) as reader, Writer(path, version=9,
                                       storage_plugin=StoragePlugin.MCAP) as writer:
        kept = [c for c in reader.connections if c.topic != '/formation/obstacles']
        copies = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=TYPESTORE)
                  for c in kept}
        for connection, stamp, raw in reader.messages(connections=kept):
            writer.write(copies[connection.id], stamp, raw)
    shutil.copy(bag / 'scenario.yaml', path)
    return path


def test_a_bag_without_obstacles_reports_no_body_clearance(obstacle_run: ObstacleRun,
                                                           tmp_path: Path) -> None:
    bag = without_obstacles(obstacle_run.bag, tmp_path / 'bag')
    code, stdout, stderr = report(str(bag))
    assert code == 0, stderr
    metrics = json.loads((tmp_path / 'report' / 'metrics.json').read_text())
    assert metrics['body_clearance'] is None
    assert metrics['scan_clearance'] == obstacle_run.metrics['scan_clearance']
    assert metrics['setpoint_off_slot_s'] == obstacle_run.metrics['setpoint_off_slot_s']
    assert 'no /formation/obstacles in the bag' in stdout
    trajectories = (tmp_path / 'report' / 'trajectories.png').read_bytes()
    assert trajectories != (obstacle_run.out / 'trajectories.png').read_bytes()


def test_body_clearance_pairs_each_pose_with_the_obstacles_of_its_instant(tmp_path: Path) -> None:
    """A robot in the root namespace, a circle moving towards it then away; no scenario."""
    frames = Frames('world', 'base_link')
    centres = (3.0, 2.0, 2.5)  # the circle's x at the three instants (radius 0.5)
    messages = []
    for index, centre in enumerate(centres):
        stamp = index * 10_000_000
        messages.append(('/odom', odometry_message(RobotState(index * 0.01, 0.0, 0.0, 1.0),
                                                   stamp, frames)))
        messages.append(('/formation/obstacles', fill_obstacles(
            MarkerArray(), [Circle((centre, 0.0), 0.5)], stamp, 'world')))
    bag = write_bag(tmp_path / 'bag', messages)
    code, stdout, stderr = report(str(bag), '--body-radius', '0.1')
    assert code == 0, stderr
    body = json.loads((tmp_path / 'report' / 'metrics.json').read_text())['body_clearance']
    gap = 2.0 - (0.01 + 0.45) - 0.5 - 0.1  # instant 1: front point 0.46 m, circle edge 1.5 m
    assert body['body_radius_m'] == 0.1
    assert body['robots'] == {'/': {'min_m': pytest.approx(gap, abs=1e-12), 't_s': 0.01,
                                    'instants': 3}}
    assert f'  {"/":<12}{gap:.3f} m at t = 0.01 s' in stdout
    assert (tmp_path / 'report' / 'trajectories.png').stat().st_size > 20_000  # moving: drawn


@pytest.mark.parametrize('content, message', [
    (b'\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR',
     'scenario.yaml: a binary file (NUL byte at offset 8), not a YAML text'),
    ('name: caf\xe9\n'.encode('latin-1'),
     'scenario.yaml: not UTF-8 text (byte 0xe9 at offset 9), so not a YAML scenario'),
    (b'dt: 0.01\ndt: 0.02\n', 'scenario.yaml: line 2: dt: key given twice (first on line 1)'),
    (b'dt: 0.01\nduration: 1.0\nrobots: []\n',
     'scenario.yaml: robots: must list at least one robot'),
], ids=['binary', 'not UTF-8', 'a key twice', 'invalid'])
def test_a_bag_whose_scenario_is_unreadable_exits_2_naming_it(tmp_path: Path, content: bytes,
                                                              message: str) -> None:
    bag = write_bag(tmp_path / 'bag', [
        ('/odom', odometry_message(RobotState(0.0, 0.0, 0.0), 0, Frames('world', 'base_link')))])
    (bag / 'scenario.yaml').write_bytes(content)
    code, stdout, stderr = report(str(bag))
    assert code == 2, (stdout, stderr)
    assert stderr == f'formation report: {bag}/{message}\n'
    assert not (tmp_path / 'report').exists()
