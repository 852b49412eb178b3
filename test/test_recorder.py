"""The recorder: every sample of a lockstep run lands in the bag exactly once, with its values."""

from collections import Counter
import os
from pathlib import Path
import re
import signal
import subprocess

from mcap.records import Channel, Message
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores

from formation_ros.bag import definitions
from formation_ros.bag.recovery import complete_records
from formation_ros.core.model import TorqueCommand
from formation_ros.core.team import TeamSimulation
from formation_ros.nodes.diagnostics import at_limit, DIAGNOSTICS_TOPIC
from formation_ros.nodes.recorder import recorded_topics, RecorderNode
from formation_ros.orchestrator import graph
from formation_ros.params import ParameterError
from formation_ros.report.analysis import analyse, team_of
from formation_ros.report.bag import read_bag as read_for_report
from formation_ros.scenario.model import load_scenario
from formation_ros.topics import OBSTACLES
from run_support import (BIN, CONFIG, finish, Isolated, isolated_environment, isolated_graph,
                         processes_in_domain, shm_leftovers, shm_segments, stop, summary,
                         wait_for)

pytestmark = pytest.mark.ros
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
PER_STEP = ('odom', 'joint_states', 'wheel_torques', 'formation/state', 'formation/target')


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def read_bag(bag: Path) -> dict[str, list]:
    """Every message of a bag, deserialised strictly, by topic: (log time, message)."""
    messages: dict[str, list] = {}
    with Reader(bag) as reader:
        for connection, timestamp, data in reader.messages():
            msg = TYPESTORE.deserialize_cdr(data, connection.msgtype)
            messages.setdefault(connection.topic, []).append((timestamp, msg))
    return messages


@pytest.mark.parametrize('layout', [[], ['--layout', 'robot'], ['--composed']],
                         ids=['node', 'robot', 'composed'])
def test_a_lockstep_bag_holds_every_sample_once_with_the_published_values(
        iso: Isolated, layout: list[str]) -> None:
    scenario_path = iso.scenario('wedge.yaml', duration=2.0)
    result = iso.formation('run', str(scenario_path), '--run-dir', str(iso.tmp / 'run'),
                           '--quiet', *layout)
    assert result.returncode == 0, result.stderr
    messages = read_bag(iso.tmp / 'run' / 'bag')
    scenario = load_scenario(scenario_path)
    steps = scenario.steps
    expected = {f'/{robot.name}/{topic}': steps for robot in scenario.robots for topic in PER_STEP}
    expected['/clock'] = steps
    drawn = drawn_topics(scenario)
    # one report a second (at t = 1 s of these 2) of each plant, controller and the recorder
    expected[DIAGNOSTICS_TOPIC] = 2 * len(scenario.robots) + 1
    assert {topic: len(items) for topic, items in messages.items()} == {**expected, **drawn}
    for topic in expected:
        if topic == DIAGNOSTICS_TOPIC:
            continue
        stamps = [timestamp for timestamp, _ in messages[topic]]
        assert stamps == [k * scenario.dt_ns for k in range(steps)], topic
    assert_tf_is_the_odometry(messages, scenario)

    records = TeamSimulation(scenario.team_members(), scenario.dt_ns).run(steps)
    assert steps > 0 and scenario.robots
    for robot in scenario.robots:
        odom = messages[f'/{robot.name}/odom']
        torques = messages[f'/{robot.name}/wheel_torques']
        for record, (_, pose), (_, command) in zip(records, odom, torques):
            state = record.states[robot.name]
            position = pose.pose.pose.position
            assert (position.x, position.y, pose.twist.twist.linear.x) == (
                state.x, state.y, state.v)
            core = record.outputs[robot.name].command
            assert isinstance(core, TorqueCommand)
            assert list(command.effort) == [core.left, core.right]
            assert list(command.name) == ['left_wheel_joint', 'right_wheel_joint']
    assert_diagnostics_are_the_cores(messages[DIAGNOSTICS_TOPIC], scenario, records)
    assert (iso.tmp / 'run' / 'bag' / 'scenario.yaml').exists()
    assert summary(iso.tmp / 'run')['steps'] == steps


def drawn_topics(scenario) -> dict[str, int]:
    """Topic -> count of what the recorder draws in a lockstep run (nodes/scene)."""
    scenes = -(-scenario.steps // 10)  # at 10 Hz of stamp time: t = 0, 0.1, ... s
    return {'/tf_static': 1, '/tf': scenario.steps * len(scenario.robots),
            '/formation/scene': scenes, **{f'/{robot.name}/path': scenes
                                           for robot in scenario.robots}}


def assert_tf_is_the_odometry(messages: dict[str, list], scenario) -> None:
    """/tf holds each odometry sample's pose as <robot>/odom -> <robot>/base_link, at its time."""
    odometry = {(timestamp, msg.child_frame_id): msg.pose.pose
                for robot in scenario.robots
                for timestamp, msg in messages[f'/{robot.name}/odom']}
    for timestamp, msg in messages['/tf']:
        (transform,) = msg.transforms
        pose = odometry.pop((timestamp, transform.child_frame_id))
        assert transform.header.frame_id == transform.child_frame_id.replace('base_link', 'odom')
        assert (transform.transform.translation.x, transform.transform.translation.y) == (
            pose.position.x, pose.position.y)
        assert transform.transform.rotation.z == pytest.approx(pose.orientation.z, abs=1e-12)
    assert not odometry
    ((timestamp, static),) = messages['/tf_static']
    assert timestamp == 0
    assert {(t.header.frame_id, t.child_frame_id) for t in static.transforms} == {
        pair for robot in scenario.robots for pair in (
            ('world', f'{robot.name}/odom'), (f'{robot.name}/base_link',
                                              f'{robot.name}/front_point'),
            (f'{robot.name}/base_link', f'{robot.name}/laser'))}


def assert_diagnostics_are_the_cores(items: list, scenario, records: list) -> None:
    """/diagnostics at t = 1 s of sim time, what the pure core's run gives, whatever the layout.

    A controller's report covers the instants 0 ... 1 s, a plant's the commands it applied over
    them (those of 0 ... 0.99 s); `at limit` is their share at max_wheel_torque.
    """
    second = 1_000_000_000
    statuses = {}
    for timestamp, msg in items:
        assert timestamp == second and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 0)
        (status,) = msg.status
        statuses[status.name] = {pair.key: pair.value for pair in status.values}
    steps = second // scenario.dt_ns
    for robot in scenario.robots:
        def share(instants: range, model) -> str:
            limited = [at_limit(records[k].outputs[robot.name].command, model) for k in instants]
            return f'{sum(limited) / len(limited):.6g}'
        controller = statuses[f'{robot.name}/{robot.role}']
        plant = statuses[f'{robot.name}/plant']
        assert (controller['at limit [share]'], controller['instants']) == (
            share(range(steps + 1), robot.model), str(steps + 1)), robot.name
        assert (plant['at limit [share]'], plant['instants']) == (
            share(range(steps), robot.plant_model), str(steps)), robot.name
        assert controller[f'age /{robot.name}/odom [s]'] == '0'
        assert plant[f'age /{robot.name}/wheel_torques [s]'] == f'{scenario.dt_ns * 1e-9:.6g}'
        assert controller['braking'] == plant['braking'] == 'false'
    assert {'formation/recorder'} == statuses.keys() - {
        f'{robot.name}/{kind}' for robot in scenario.robots for kind in (robot.role, 'plant')}


def test_an_existing_bag_is_never_overwritten(iso: Isolated) -> None:
    bag = iso.tmp / 'bag'
    bag.mkdir()
    (bag / 'keep.txt').write_text('mine')
    result = iso.formation('run', str(iso.scenario('wedge.yaml', duration=1.0)), '--record',
                           str(bag), '--run-dir', str(iso.tmp / 'run'), '--quiet')
    assert result.returncode == 2
    assert 'exists already' in result.stderr and str(bag) in result.stderr
    assert (bag / 'keep.txt').read_text() == 'mine'
    assert not (iso.tmp / 'run').exists()


def test_no_record_writes_no_bag(iso: Isolated) -> None:
    # 2 s: the wedge is in its slots by 1.3 s; a shorter run ends out of tolerance (exit 3)
    # composed: graph_nodes leaves the recorder out of every layout alike
    result = iso.formation('run', str(iso.scenario('wedge.yaml', duration=2.0)), '--no-record',
                           '--composed', '--run-dir', str(iso.tmp / 'run'), '--quiet')
    assert result.returncode == 0, result.stderr
    assert not (iso.tmp / 'run' / 'bag').exists()
    assert 'bag:' not in result.stdout


def recorded_counts(bag: Path) -> Counter:
    with Reader(bag) as reader:
        return Counter(connection.topic for connection, _, _ in reader.messages())


def start_long_run(iso: Isolated, run_dir: Path, *options: str) -> subprocess.Popen:
    """A long lockstep run, returned once its bag (or its parts: --record-at hosts) fills."""
    process = iso.start([str(BIN / 'formation'), 'run',
                         str(iso.scenario('wedge.yaml', duration=300.0)), '--run-dir',
                         str(run_dir), '--quiet', *options])

    def recorded() -> int:
        return sum(mcap.stat().st_size for pattern in ('bag/*.mcap', 'bag.parts/*/*.mcap')
                   for mcap in run_dir.glob(pattern))
    try:
        wait_for(lambda: recorded() > 200_000, 60.0, 'the bag to fill')
    except AssertionError:
        stop(process)
        raise
    return process


def test_ctrl_c_leaves_a_readable_bag(iso: Isolated) -> None:
    run_dir = iso.tmp / 'run'
    process = start_long_run(iso, run_dir, '--layout', 'robot')  # recorded at the hosts
    try:
        process.send_signal(signal.SIGINT)
        result = finish(process, 10.0)
    finally:
        stop(process)
    assert result.returncode == 130
    counts = recorded_counts(run_dir / 'bag')
    assert counts['/clock'] > 10
    for robot in range(1, 6):  # the parts merged, complete up to the last instant
        for topic in PER_STEP:
            assert counts[f'/robot{robot}/{topic}'] >= counts['/clock'] - 1, (robot, topic)


def test_a_killed_robot_host_leaves_its_part_of_the_bag_recovered_and_merged(
        iso: Isolated) -> None:
    run_dir = iso.tmp / 'run'
    process = start_long_run(iso, run_dir, '--layout', 'robot')  # records at the hosts
    try:
        # the parts fill the bag's 200 kB together; robot2's own may not hold a chunk yet
        part = run_dir / 'bag.parts' / 'robot2_recorder'
        wait_for(lambda: len(chunked_topics(part)) == 5, 60.0, "robot2's part to hold a chunk")
        os.kill(iso.node_pid('/robot2', 'host'), signal.SIGKILL)
        result = finish(process, 30.0)
    finally:
        stop(process)
    assert result.returncode == 1 and '/robot2 exited' in result.stderr
    counts = recorded_counts(run_dir / 'bag')
    assert counts['/robot1/odom'] > 10
    # the host's part, left unclosed, was recovered and merged, up to its last complete chunk
    assert re.search(r'a recorder did not close its part of the bag; \S*robot2_recorder: '
                     r'recovered \d+ messages on 5 topics', result.stderr), result.stderr
    assert 10 < counts['/robot2/odom'] <= counts['/robot1/odom']
    assert counts['/robot2/formation/state'] > 10 and counts['/tf'] > 5 * 10
    assert not (run_dir / 'bag.parts').exists()


def chunked_topics(part: Path) -> set[str]:
    """The topics of the messages a part's MCAP file holds in complete chunks so far."""
    channels, found = {}, set()
    for mcap in part.glob('*.mcap'):
        for record in complete_records(mcap):
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                found.add(channels[record.channel_id])
    return found


def assert_reported(iso: Isolated, bag: Path) -> None:
    """`formation report` and rosbags' reader read the bag."""
    assert_analysed(bag)
    report = iso.formation('report', str(bag), '--out', str(iso.tmp / 'report'), timeout=120.0)
    assert report.returncode == 0, report.stderr


def assert_analysed(bag: Path) -> None:
    """The bag is read by rosbags' reader and the report's, and the report analyses every robot.

    What `formation report` adds, its figures and page, it draws from that analysis.
    """
    assert recorded_counts(bag)['/robot1/odom'] > 10
    data = read_for_report(bag)
    table = analyse(data, team_of(data)).table()
    assert all(f'robot{k}' in table for k in range(1, 6)), table


def test_a_killed_recorder_fails_the_run_and_the_run_recovers_its_bag(iso: Isolated) -> None:
    run_dir, before = iso.tmp / 'run', shm_segments()
    process = start_long_run(iso, run_dir, '--record-at', 'base')
    try:
        os.kill(iso.node_pid('/formation', 'recorder'), signal.SIGKILL)
        result = finish(process, 60.0)
    finally:
        stop(process)
    assert not shm_leftovers(shm_segments() - before)  # the run removed what the recorder left
    assert result.returncode == 1, result.stderr
    assert '/formation/recorder exited with code -9' in result.stderr
    recovered = re.search(r'the recorder did not close its bag; .* recovered \d+ messages on \d+ '
                          r'topics, ([\d.]+) s of log time; .* \(the run had reached t = ([\d.]+)'
                          r' s\)', result.stderr)
    assert recovered, result.stderr
    span, reached = float(recovered[1]), float(recovered[2])
    assert reached - 1.5 <= span <= reached  # the open chunk, under a second, is lost
    assert (run_dir / 'bag' / 'bag.mcap.unfinished').is_file()
    assert_reported(iso, run_dir / 'bag')


@pytest.mark.parametrize('layout', [['--layout', 'robot'], ['--composed']],
                         ids=['robot-hosts', 'composed'])
def test_a_killed_orchestrator_leaves_a_readable_bag_with_its_scenario_and_no_shared_memory(
        iso: Isolated, layout: list[str]) -> None:
    run_dir, before = iso.tmp / 'run', shm_segments()
    process = start_long_run(iso, run_dir, *layout)
    try:
        process.kill()
        _, printed = process.communicate(timeout=30.0)  # the reaper's too: it holds the pipes
        # its nodes stop with it; its reaper then cleans up after them all, and ends too
        wait_for(lambda: not processes_in_domain(iso.domain), 60.0,
                 'the nodes and the reaper to end')
    finally:
        stop(process)
    assert not shm_leftovers(shm_segments() - before)
    bag = run_dir / 'bag'
    assert (bag / 'scenario.yaml').is_file(), printed
    # The robot layout's hosts close their parts when their parent dies, and the reaper merges
    # them, the team's (which died with the orchestrator) recovered first; composed, the
    # recorder died with the orchestrator and the reaper recovered its bag. (`formation report`
    # itself reads a recovered bag in test_a_killed_recorder_fails_the_run_and_the_run_...)
    try:
        assert_analysed(bag)
    except Exception as error:  # what the reaper and the hosts said, to tell why
        logs = '\n'.join(f'{log.name}: {log.read_text(errors="replace")[-2000:]}'
                         for log in sorted((run_dir / 'logs').glob('*.log')))
        raise AssertionError(f'{error}\nformation run and its reaper printed:\n{printed}\n'
                             f'{logs}') from None
    result = iso.formation('bag', 'recover', str(bag), timeout=60.0)
    assert result.returncode == 0 and 'nothing to recover' in result.stdout, result.stdout
    if '--composed' not in layout:  # the parts, the team's recovered, merged and deleted
        assert 'parts were merged into' in printed and 'kept as' not in printed, printed
        assert not (run_dir / 'bag.parts').exists()


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_signal_during_the_bags_close_waits_for_the_close(monkeypatch, tmp_path: Path,
                                                            signum: int) -> None:
    # a second Ctrl-C while the summary is written: the bag is closed first, then it interrupts
    def interrupt(received: int, frame: object) -> None:
        raise KeyboardInterrupt
    previous = {each: signal.signal(each, interrupt) for each in (signal.SIGINT, signal.SIGTERM)}
    try:
        with isolated_graph(monkeypatch) as graph:
            recorder = graph.start(RecorderNode, bag=str(tmp_path / 'bag'), robots=['robot1'])
            close = recorder.writer.close

            def close_while_signalled() -> None:
                os.kill(os.getpid(), signum)
                close()
            monkeypatch.setattr(recorder.writer, 'close', close_while_signalled)
            with pytest.raises(KeyboardInterrupt):
                recorder.close()
            assert recorder.writer is None
    finally:
        for each, handler in previous.items():
            signal.signal(each, handler)
    with Reader(tmp_path / 'bag') as reader:
        assert reader.message_count == 0


def test_a_type_without_an_installed_definition_is_refused_before_the_bag_exists(
        monkeypatch, tmp_path: Path) -> None:
    # a bag must describe its topics: without visualization_msgs' .msg files it cannot
    share = definitions.package_share
    monkeypatch.setattr(definitions, 'package_share', lambda package: (
        None if package == 'visualization_msgs' else share(package)))
    definitions.type_definition.cache_clear()
    try:
        with isolated_graph(monkeypatch) as graph:
            with pytest.raises(ParameterError, match='bag: cannot describe MarkerArray in it: '
                               'visualization_msgs/msg/MarkerArray: the interface package '
                               'visualization_msgs is not installed'):
                graph.start(RecorderNode, bag=str(tmp_path / 'bag'), robots=['robot1'])
    finally:
        definitions.type_definition.cache_clear()
    assert not (tmp_path / 'bag').exists()


@pytest.mark.parametrize('config, extras', [
    ('wedge.yaml', set()),
    ('wedge_nn.yaml', {'formation/nn_weights'}),
    ('wedge_obstacles.yaml', {'scan'}),
    ('wedge_nn_obstacles.yaml', {'scan', 'formation/nn_weights'})])
def test_the_recorder_takes_only_the_topics_the_scenario_publishes(config: str,
                                                                   extras: set[str]) -> None:
    scenario = load_scenario(CONFIG / config)
    topics = graph.recorder_node(scenario, Path('bag')).parameters['topics']
    robots = [robot.name for robot in scenario.robots]
    assert robots
    per_robot = {topic.split('/', 2)[2] for topic in topics if topic.count('/') >= 2
                 and topic.split('/')[1] in robots}
    assert per_robot == set(PER_STEP) | extras
    assert (OBSTACLES.name in topics) == bool(scenario.obstacles)
    assert set(topics) <= recorded_topics(robots).keys()


def test_the_recorder_takes_cmd_vel_and_accel_of_velocity_robots_not_their_torques() -> None:
    scenario = load_scenario(CONFIG / 'wedge_velocity.yaml')
    topics = set(graph.recorder_node(scenario, Path('bag')).parameters['topics'])
    assert scenario.robots
    for robot in scenario.robots:
        assert {f'/{robot.name}/cmd_vel', f'/{robot.name}/formation/accel'} <= topics
        assert f'/{robot.name}/wheel_torques' not in topics
    assert topics <= recorded_topics([robot.name for robot in scenario.robots]).keys()


def test_the_recorder_waits_for_and_subscribes_to_only_its_topics(monkeypatch,
                                                                  tmp_path: Path) -> None:
    with isolated_graph(monkeypatch) as ros:
        recorder = ros.start(RecorderNode, bag=str(tmp_path / 'bag'), robots=['robot1'],
                             topics=['/robot1/odom', '/robot1/wheel_torques'])
        assert [channel.topic for channel in recorder.channels] == ['/robot1/odom',
                                                                    '/robot1/wheel_torques']
        with pytest.raises(ParameterError, match=r"topics: \['/robot9/odom'\] are not topics "
                           r"of the robots \['robot1'\]"):
            ros.start(RecorderNode, bag=str(tmp_path / 'other'), robots=['robot1'],
                      topics=['/robot1/odom', '/robot9/odom'])
