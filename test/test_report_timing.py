"""report.timing on a bag of known timing: jitter, latency, missed, late and skipped instants."""

from pathlib import Path

import pytest
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from formation_ros.conversions import command_message, Frames, odometry_message, WheelJoints
from formation_ros.core.geometry import RobotState
from formation_ros.core.model import RobotModel, TorqueCommand
from formation_ros.report.timing import realtime_timing

MS = 1_000_000  # [ns]
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
START = 1_700_000_000_000 * MS


def efforts(stamp: int) -> TorqueCommand:
    """A distinct command per instant (45 N m, above the 30 N m limit, at START + 40 ms)."""
    step = (stamp - START) // (10 * MS)
    return TorqueCommand(45.0 if step == 4 else 1.0 + step, -1.0 - step)


def write_bag(path: Path, odom: list[int], commands: dict[int, int],
              applied: dict[int, TorqueCommand]) -> Path:
    """One robot's odom, wheel_torques and joint_states.

    odom at the given stamps, wheel_torques(stamp) received at commands[stamp], joint_states(stamp)
    reporting the efforts applied[stamp] (zero where not given).
    """
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        odom_topic = writer.add_connection('/robot1/odom', 'nav_msgs/msg/Odometry',
                                           typestore=TYPESTORE)
        torque_topic = writer.add_connection('/robot1/wheel_torques', 'sensor_msgs/msg/JointState',
                                             typestore=TYPESTORE)
        joints_topic = writer.add_connection('/robot1/joint_states', 'sensor_msgs/msg/JointState',
                                             typestore=TYPESTORE)
        events = [(stamp, odom_topic, serialize_message(odometry_message(
            RobotState(0, 0, 0), stamp, Frames('world', 'robot1/base_link')))) for stamp in odom]
        events += [(stamp, joints_topic, serialize_message(command_message(
            applied.get(stamp, TorqueCommand(0.0, 0.0)), stamp, WheelJoints(), RobotModel())))
            for stamp in odom]
        events += [(receipt, torque_topic, serialize_message(command_message(
            efforts(stamp), stamp, WheelJoints(), RobotModel())))
            for stamp, receipt in commands.items()]
        for log_time, connection, data in sorted(events, key=lambda event: event[0]):
            writer.write(connection, log_time, data)
    return path


def test_timing_counts_jitter_latency_misses_and_skips(tmp_path: Path) -> None:
    # ticks every 10 ms with +0.5 ms jitter on tick 3 and tick 7 skipped (a 20 ms period)
    ticks = [START + k * 10 * MS + (MS // 2 if k == 3 else 0) for k in range(12) if k != 7]
    commands = {stamp: stamp + 2 * MS for stamp in ticks}
    applied = {after: efforts(stamp) for stamp, after in zip(ticks, ticks[1:])}
    applied[ticks[4 + 1]] = TorqueCommand(30.0, -5.0)  # 45 N m saturated: applied as commanded
    commands[ticks[5]] = ticks[6] + MS  # the recorder got it after the next instant: late only
    applied[ticks[2 + 1]] = efforts(ticks[1])  # the plant held the older command: missed only
    del commands[ticks[8]]  # never answered: the plant held the older command, missed and late
    applied[ticks[8 + 1]] = efforts(ticks[7])
    before = START - 10 * MS  # odometry before the controller's first command is not counted
    timing = realtime_timing(write_bag(tmp_path / 'bag', [before] + ticks, commands, applied),
                             0.01, {'robot1': 30.0})
    assert timing.robots == 1
    assert timing.instants == len(ticks) - 1
    assert (timing.missed, timing.late, timing.skipped) == (2, 2, 1)
    assert timing.jitter_ms_max == pytest.approx(10.0)  # the skipped tick
    assert timing.jitter_ms_p50 == pytest.approx(0.0)
    assert timing.latency_ms_p50 == pytest.approx(2.0)
    assert timing.latency_ms_max == pytest.approx(11.0)
