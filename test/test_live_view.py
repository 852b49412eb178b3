"""`formation run --foxglove`: a WebSocket client as the Foxglove app is, against a running graph.

The client speaks the Foxglove WebSocket protocol (foxglove.sdk.v1) with the `websockets`
package: it reads the server's advertisements, subscribes to channels of several types and
decodes each binary message data frame (opcode 1, subscription id, log time, CDR payload) with
rclpy, as the app decodes it with the advertised ros2msg schema.
"""

import json
import math
import os
from pathlib import Path
import re
import socket
import struct
import subprocess
import sys
import threading
import time

from nav_msgs.msg import Odometry
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from websockets.sync.client import connect

from doc_blocks import block_after
from formation_ros.bag.definitions import type_definition
from formation_ros.orchestrator.cli import main
from run_support import BIN, CONFIG, finish, Isolated, isolated_environment, REPO, stop

pytestmark = pytest.mark.ros
SUBPROTOCOL = 'foxglove.sdk.v1'  # the foxglove-sdk server's (the app offers it)
MESSAGE_DATA = 0x01  # opcode of a server's binary message data frame
FRAME = struct.Struct('<BIQ')  # opcode, subscription id, log time [ns]; then the payload
URL = re.compile(r'live view for Foxglove: (ws://\S+)')
WANTED = {'/robot1/odom': Odometry, '/robot2/wheel_torques': JointState,
          '/robot3/formation/state': Odometry, '/robot4/joint_states': JointState}
PER_TOPIC = 20  # messages decoded of each wanted topic


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


class Lines:
    """The stderr of a process, read by a thread, searchable while it runs."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self.thread = threading.Thread(target=self.read, args=(process.stderr,), daemon=True)
        self.thread.start()

    def read(self, stream) -> None:
        for line in stream:
            self.lines.append(line)

    def find(self, pattern: re.Pattern, timeout: float) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if match := pattern.search(line):
                    return match
            if not self.thread.is_alive():
                break
            time.sleep(0.05)
        raise AssertionError(f'no {pattern.pattern!r} in: {"".join(self.lines)[-3000:]}')


def advertised(socket, topics: set[str], timeout: float) -> dict[str, dict]:
    """The server's channels by topic, read until every one of `topics` was advertised."""
    channels: dict[str, dict] = {}
    deadline = time.monotonic() + timeout
    while not topics <= channels.keys():
        message = socket.recv(timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(message, str):
            data = json.loads(message)
            if data['op'] == 'advertise':
                channels.update({channel['topic']: channel for channel in data['channels']})
    return channels


def received(socket, subscriptions: dict[int, str], count: int,
             timeout: float) -> dict[str, list[tuple[int, bytes]]]:
    """(log time, payload) of `count` messages of every subscribed topic."""
    frames: dict[str, list] = {topic: [] for topic in subscriptions.values()}
    deadline = time.monotonic() + timeout
    while min(map(len, frames.values())) < count:
        message = socket.recv(timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(message, bytes) and message[0] == MESSAGE_DATA:
            _, subscription, log_time = FRAME.unpack_from(message)
            frames[subscriptions[subscription]].append((log_time, message[FRAME.size:]))
    return frames


def test_a_foxglove_client_subscribes_to_a_running_graph_and_decodes_its_channels(
        iso: Isolated) -> None:
    [command] = block_after(REPO / 'docs' / 'running.md', '## A live view in Foxglove').commands()
    process = subprocess.Popen(
        ['bash', '-c', f'{command} --duration 8 --run-dir {iso.tmp / "run"}'], cwd=REPO,
        env={**iso.env, 'PATH': f'{BIN}:{os.environ["PATH"]}'}, stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        url = Lines(process).find(URL, timeout=120.0).group(1)
        with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=30.0) as socket:
            assert socket.subprotocol == SUBPROTOCOL
            channels = advertised(socket, set(WANTED), timeout=60.0)
            for topic, msg_class in WANTED.items():
                type_name = f'{msg_class.__module__.split(".")[0]}/msg/{msg_class.__name__}'
                channel = channels[topic]
                assert (channel['encoding'], channel['schemaEncoding'], channel['schemaName'],
                        channel['schema']) == ('cdr', 'ros2msg', type_name,
                                               type_definition(type_name).msgdef), topic
            subscriptions = dict(enumerate(WANTED, start=1))
            socket.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                {'id': key, 'channelId': channels[topic]['id']}
                for key, topic in subscriptions.items()]}))
            frames = received(socket, subscriptions, PER_TOPIC, timeout=60.0)
        for topic, items in frames.items():
            messages = [deserialize_message(payload, WANTED[topic]) for _, payload in items]
            stamps = [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec for m in messages]
            assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), topic
            assert all(t > 0 for t, _ in items), topic
            if WANTED[topic] is Odometry:
                assert all(m.header.frame_id == 'world' for m in messages), topic
                assert all(math.isfinite(m.pose.pose.position.x) for m in messages), topic
            else:
                assert all(len(m.name) == 2 and all(map(math.isfinite, m.position or m.effort))
                           for m in messages), topic
        result = finish(process, timeout=180.0)
    finally:
        stop(process)
    assert result.returncode in (0, 3), result.stderr[-3000:]  # realtime on a loaded machine
    assert (iso.tmp / 'run' / 'bag' / 'metadata.yaml').is_file()


def test_foxglove_without_the_recorder_or_on_a_taken_port_exits_2(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(['run', str(CONFIG / 'wedge.yaml'), '--foxglove', '--no-record',
                 '--run-dir', str(tmp_path / 'a')]) == 2
    assert 'drop --no-record' in capsys.readouterr().err
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(['run', str(CONFIG / 'wedge.yaml'), '--foxglove', str(port),
                     '--run-dir', str(tmp_path / 'b')]) == 2
    assert (f'--foxglove: cannot serve on 127.0.0.1:{port}: Address already in use'
            in capsys.readouterr().err)
    with pytest.raises(SystemExit) as exited:
        main(['run', str(CONFIG / 'wedge.yaml'), '--foxglove', '70000'])
    assert exited.value.code == 2
    assert '--foxglove: must be in 0..65535, got 70000' in capsys.readouterr().err
    assert not (tmp_path / 'a').exists() and not (tmp_path / 'b').exists()


def test_foxglove_without_its_package_exits_2_naming_it(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, 'foxglove', None)  # as if foxglove-sdk were not installed
    assert main(['run', str(CONFIG / 'wedge.yaml'), '--foxglove',
                 '--run-dir', str(tmp_path / 'run')]) == 2
    assert '--foxglove: the live view needs the foxglove-sdk package' in capsys.readouterr().err
    assert not (tmp_path / 'run').exists()
