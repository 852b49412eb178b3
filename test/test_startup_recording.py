"""Lockstep start-up with a recorder: no first message lost unnoticed (in-process, deterministic).

A message sent before its publisher had matched the recorder is lost without trace (volatile
QoS). So the recorder's progress waits for every topic that has publishers, and the driver holds
the second instant until the recorder has all of the first, re-sending the first if it must.
"""

from pathlib import Path

from nav_msgs.msg import Odometry
import pytest
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from formation_ros.conversions import Frames, ns_from_time, odometry_message, time_from_ns
from formation_ros.core.geometry import RobotState
from formation_ros.nodes.qos import READY_QOS
from formation_ros.nodes.recorder import RecorderNode
from formation_ros.orchestrator.driver import Driver
from formation_ros.orchestrator.options import Timeouts
from formation_ros.topics import READY, RECORDED
from formation_ros.wire import OdometryEncoder

pytestmark = pytest.mark.ros
DT = 10_000_000  # [ns]
TIMEOUT = 5.0  # [s]
FRAMES = Frames('world', 'robot1/base_link')


class NoReports:
    def on_states(self, stamp, states, reported) -> None:
        pass

    def on_target(self, robot, stamp, target) -> None:
        pass


def state(stamp: int) -> Odometry:
    return odometry_message(RobotState(0.0, 0.0, 0.0), stamp, FRAMES)


def test_the_driver_re_sends_the_first_instant_until_the_recorder_has_it(graph) -> None:
    driver = graph.add(Driver([], ['robot1'], [], 0, DT, 5, True, NoReports(),
                              Timeouts(resend_after=0.3, step=5.0), recorder=True,
                              context=graph.context))
    states = graph.publisher(Odometry, '/robot1/formation/state')
    progress = graph.publisher(Clock, RECORDED.name)
    clocks = graph.recorder(Clock, '/clock')
    graph.tester.create_publisher(String, READY.name, READY_QOS)  # the barrier's topic
    graph.wait_matched()

    def instants() -> list[int]:
        driver.poll()
        return [ns_from_time(msg.clock) for msg in clocks]
    graph.spin_until(lambda: instants() == [0], TIMEOUT, 'the first instant')
    states.publish(state(0))  # every controller answered t0, the recorder has nothing yet
    graph.spin_until(lambda: instants() == [0, 0], TIMEOUT, 't0 re-sent, t1 held back')
    progress.publish(Clock(clock=time_from_ns(0)))  # now the recorder has all of t0
    graph.spin_until(lambda: instants() == [0, 0, DT], TIMEOUT, 't1 once t0 is recorded')


def test_recorder_progress_waits_for_every_topic_with_publishers(graph, tmp_path: Path) -> None:
    recorder = graph.start(RecorderNode, '/formation', bag=str(tmp_path / 'bag'),
                           robots=['robot1'], use_sim_time=True, lockstep=True)
    odom = graph.publisher(Odometry, '/robot1/odom')
    states = graph.publisher(Odometry, '/robot1/formation/state')
    clock = graph.publisher(Clock, '/clock')
    progress = graph.recorder(Clock, RECORDED.name)
    graph.wait_matched()
    for publisher in (odom, clock):  # formation/state of t0 was lost
        publisher.publish(state(0) if publisher is odom else Clock(clock=time_from_ns(0)))
    graph.spin_for(0.3)
    assert progress == []  # formation/state has a publisher but no t0 yet
    states.publish(state(0))
    graph.spin_until(lambda: [m.clock.nanosec for m in progress] == [0], TIMEOUT,
                     'progress through t0')
    recorder.close()


class Reported:
    def __init__(self) -> None:
        self.calls: list[tuple[int, set[str], list[str]]] = []

    def on_states(self, stamp, states, reported) -> None:
        self.calls.append((stamp, set(states), list(reported)))

    def on_target(self, robot, stamp, target) -> None:
        pass


def test_a_realtime_driver_pairs_only_states_of_about_one_instant(graph) -> None:
    # after a gap in what reached the base station, a robot's latest state may be 1.5 s older
    # than another's newest: paired, they made slot errors that were not there
    reports = Reported()
    driver = graph.add(Driver([], ['robot1', 'robot2'], [], 0, DT, 500, False, reports,
                              context=graph.context))
    driver.started = 0.0
    encoder = OdometryEncoder(FRAMES)
    for robot, stamp in (('robot1', 100 * DT), ('robot2', 100 * DT + DT // 2),
                         ('robot2', 250 * DT), ('robot1', 251 * DT)):
        driver.on_state(robot, encoder.encode(RobotState(0.0, 0.0, 0.0), stamp))
    assert reports.calls == [(100 * DT, {'robot1'}, ['robot1']),
                             (100 * DT + DT // 2, {'robot1', 'robot2'}, ['robot2']),
                             (250 * DT, {'robot2'}, ['robot2']),  # robot1's is of 1.5 s before
                             (251 * DT, {'robot1', 'robot2'}, ['robot1'])]
