"""`--record-at hosts`: each process records its own nodes' topics, merged into the one bag."""

import json
from pathlib import Path

from mcap.records import Channel, Message
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from test_bag_recovery import closed_bag, messages, read, Recording, snapshot

from formation_ros.bag.merge import merge_parts, MergeError
from formation_ros.bag.recovery import complete_records
from formation_ros.orchestrator import cli
from formation_ros.orchestrator import run
from formation_ros.orchestrator.run import run_scenario, RunOptions, RunSetupError
from formation_ros.scenario.model import load_scenario
from run_support import CONFIG, Isolated, isolated_environment

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def canonical(bag: Path) -> tuple[dict, dict]:
    """(topic -> type, definition, offered QoS; topic -> sorted (log time, CDR bytes)).

    The CDR bytes are re-serialised from the message: rclpy's serializer leaves its alignment
    padding uninitialised (no two runs give the same padding) and DDS pads a payload to 4 bytes.
    Messages of one log time are sorted: a single recorder writes them as they arrive.
    """
    connections, by_topic = {}, {}
    with Reader(bag) as reader:
        for connection in reader.connections:
            connections[connection.topic] = (connection.msgtype, connection.msgdef,
                                             connection.ext.offered_qos_profiles)
        for connection, timestamp, data in reader.messages():
            message = TYPESTORE.deserialize_cdr(data, connection.msgtype)
            by_topic.setdefault(connection.topic, []).append(
                (timestamp, bytes(TYPESTORE.serialize_cdr(message, connection.msgtype))))
    return connections, {topic: sorted(items) for topic, items in by_topic.items()}


@pytest.mark.ros
def test_the_merged_bag_of_the_hosts_is_the_single_recorders(iso: Isolated) -> None:
    """Recorded at the hosts, 3 instants in flight at once: the composed run's bag."""
    scenario = iso.scenario('wedge_velocity.yaml', duration=0.5)
    bags = {}
    for name, layout in (('hosts', ['--layout', 'robot', '--record-at', 'hosts',
                                    '--lockstep-window', '3']),
                         ('single', ['--composed', '--lockstep-window', '1'])):
        run_dir = iso.tmp / name
        result = iso.formation('run', str(scenario), '--run-dir', str(run_dir), '--quiet',
                               *layout)
        assert result.returncode in (0, 3), result.stderr
        bags[name] = canonical(run_dir / 'bag')
    assert [json.loads((iso.tmp / name / 'summary.json').read_text())['lockstep_window']
            for name in bags] == [3, 1]
    assert sorted(path.name for path in (iso.tmp / 'hosts').iterdir()) == [
        'bag', 'fastdds_profile.xml', 'hosts', 'logs', 'params', 'summary.json']  # parts gone
    hosted = json.loads((iso.tmp / 'hosts' / 'hosts' / 'robot1.json').read_text())
    assert [node['name'] for node in hosted] == ['/robot1/plant', '/robot1/leader',
                                                 '/robot1/recorder']
    (connections, merged), (single_connections, single) = bags['hosts'], bags['single']
    assert connections == single_connections
    steps = load_scenario(scenario).steps
    assert len(merged['/robot1/cmd_vel']) == len(merged['/tf']) / 5 == steps
    assert {'/tf_static', '/formation/scene', '/robot5/path', '/clock'} < merged.keys()
    for topic in single:
        assert merged[topic] == single[topic], topic
    assert merged.keys() == single.keys()


def in_file_order(bag: Path) -> list[tuple[str, int, bytes]]:
    """(topic, log time, data) of every message, in the order of the bag's MCAP file."""
    topics, found = {}, []
    for record in complete_records(bag / f'{bag.name}.mcap'):
        if isinstance(record, Channel):
            topics[record.id] = record.topic
        elif isinstance(record, Message):
            found.append((topics[record.channel_id], record.log_time, record.data))
    return found


def test_the_parts_merge_in_log_time_order_with_what_is_derived(tmp_path: Path) -> None:
    batch = messages(1.5)
    odom = [item for item in batch if item[0] == '/robot1/odom']
    rest = [item for item in batch if item[0] != '/robot1/odom']
    parts = [closed_bag(tmp_path / 'parts' / 'a', rest),
             closed_bag(tmp_path / 'parts' / 'b', odom)]

    def derivation(topics: set[str]):
        assert topics == {'/robot1/odom', '/robot1/wheel_torques', '/robot2/odom'}
        return lambda topic, stamp, data: [('/robot1/copy', 'nav_msgs/msg/Odometry', data, [])
                                           ] if topic == '/robot1/odom' else []
    merged = merge_parts([*parts, tmp_path / 'parts' / 'absent'], tmp_path / 'bag', derivation)
    assert merged.counts['/robot1/copy'] == len(odom) and not merged.recovered
    expected = []  # by log time, part a before part b at one log time, each copy after its odom
    for _, _, item in sorted((item[1], index, item) for index, part in enumerate((rest, odom))
                             for item in part):
        expected += [item, ('/robot1/copy', *item[1:])] if item in odom else [item]
    assert in_file_order(tmp_path / 'bag') == expected
    assert sorted(read(tmp_path / 'bag')) == sorted(expected)  # and rosbags reads it
    assert not any(part.exists() for part in parts)


def test_a_bag_its_recorder_did_not_close_is_recovered_and_named(tmp_path: Path) -> None:
    # what fails a run whose recorder was killed during the shutdown, when nothing else did
    scenario = load_scenario(CONFIG / 'wedge.yaml')
    recording = Recording(tmp_path / 'live')
    for message in messages(1.5):
        recording.write(*message)
    killed = snapshot(recording.mcap, tmp_path / 'killed')
    recording.writer.close()
    closed = closed_bag(tmp_path / 'closed', messages(0.5))
    assert run._close_bag(scenario, [], killed, 1.5) == ['the recorder']
    assert read(killed) and (killed / 'scenario.yaml').is_file()
    assert run._close_bag(scenario, [], closed, 0.5) == []


def test_a_merge_that_fails_keeps_every_part(tmp_path: Path) -> None:
    good = closed_bag(tmp_path / 'parts' / 'a', messages(0.2))
    before = {path: path.read_bytes() for path in good.iterdir()}
    broken = tmp_path / 'parts' / 'b'
    broken.mkdir()
    (broken / 'b.mcap').write_bytes(b'not an MCAP file')
    with pytest.raises(MergeError, match='the parts are kept|cannot read the parts'):
        merge_parts([good, broken], tmp_path / 'bag')
    assert {path: path.read_bytes() for path in good.iterdir()} == before
    assert (broken / 'b.mcap').read_bytes() == b'not an MCAP file'
    assert not (tmp_path / 'bag').exists()


def test_where_a_run_records_is_refused_when_it_cannot_be(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exited:
        cli.main(['run', str(CONFIG / 'wedge.yaml'), '--record-at', 'robots',
                  '--run-dir', str(tmp_path / 'run')])
    assert exited.value.code == 2 and "--record-at: invalid choice: 'robots'" in (
        capsys.readouterr().err)
    for window in ('0', '9', 'two'):
        with pytest.raises(SystemExit) as exited:
            cli.main(['run', str(CONFIG / 'wedge.yaml'), '--lockstep-window', window,
                      '--run-dir', str(tmp_path / 'run')])
        assert exited.value.code == 2 and '--lockstep-window: ' in capsys.readouterr().err
    for options, named in ((['--clock', 'realtime'], 'the clock of this run is realtime'),
                           (['--layout', 'core'], 'the core layout runs no node'),
                           (['--composed', '--clock', 'realtime'], 'realtime')):
        assert cli.main(['run', str(CONFIG / 'wedge.yaml'), '--lockstep-window', '2', *options,
                         '--run-dir', str(tmp_path / 'run')]) == 2
        error = capsys.readouterr().err
        assert '--lockstep-window: ' in error and named in error, error
    assert cli.main(['bench', '--realtime', '--lockstep-window', '2']) == 2
    assert '--lockstep-window: ' in capsys.readouterr().err
    scenario = load_scenario(CONFIG / 'wedge.yaml')
    for options, reason in ((RunOptions(layout='composed'), 'the composed layout has one'),
                            (RunOptions(layout='robot', hosts_elsewhere=True), 'elsewhere')):
        with pytest.raises(RunSetupError, match=f'--record-at hosts: .*{reason}'):
            run_scenario(scenario, RunOptions(**{**options.__dict__, 'record_at': 'hosts',
                                                 'run_dir': tmp_path / 'run'}))
    assert not (tmp_path / 'run').exists()
