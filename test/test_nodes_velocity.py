"""Velocity actuation at the ROS level: the simulated velocity base, a controller's cmd_vel.

The base (plant with interface velocity, realtime) must keep every odometry sample within its
velocity and acceleration limits, report in its own odom frame, and stop once its command is
older than cmd_vel_timeout (by the command's stamp; a zero stamp or a plain Twist counts from its
receipt). A velocity-actuated controller stamps cmd_vel with its clock, with zero, or sends a
plain Twist. The node parameters' defaults are the core.build configurations' fields.
"""

from dataclasses import dataclass
import math
import time

from geometry_msgs.msg import AccelStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
import pytest

from formation_ros.conversions import Frames, ns_from_time, odometry_message, set_stamp
from formation_ros.core.build import FollowerConfig, LeaderConfig, PlantConfig
from formation_ros.core.formation import Slot
from formation_ros.core.geometry import RobotState
from formation_ros.nodes import follower as follower_module
from formation_ros.nodes.follower import FollowerNode
from formation_ros.nodes.leader import LeaderNode
from formation_ros.nodes.plant import PlantNode
from formation_ros.orchestrator.graph import controller_parameters, plant_parameters

pytestmark = pytest.mark.ros

REPLY_TIMEOUT = 10.0  # [s]
LIMITS = {'limits__max_speed': 0.5, 'limits__max_acceleration': 2.0,
          'limits__max_yaw_rate': 1.0, 'limits__max_yaw_acceleration': 4.0}


def twist(v: float, w: float, stamp_ns: int | None) -> Twist | TwistStamped:
    msg = Twist()
    msg.linear.x, msg.angular.z = v, w
    if stamp_ns is None:
        return msg
    stamped = TwistStamped(twist=msg)
    set_stamp(stamped.header, stamp_ns)
    return stamped


def base(graph, **parameters):
    """A realtime velocity base in /robot1 and a recorder of its odometry."""
    graph.start(PlantNode, '/robot1', interface='velocity', dt=0.01, time_constant=0.02,
                **parameters)
    odom = graph.recorder(Odometry, '/robot1/odom')
    return odom


def test_the_velocity_base_keeps_its_limits_reports_in_its_odom_frame_and_times_out(graph):
    timeout = 0.3
    odom = base(graph, cmd_vel_timeout=timeout, **LIMITS)
    command = graph.publisher(TwistStamped, '/robot1/cmd_vel')
    graph.wait_matched()
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:  # 4 m/s and 3 rad/s asked for, at 20 Hz
        last_sent = time.time_ns()
        command.publish(twist(4.0, 3.0, last_sent))
        graph.spin_for(0.05)
    graph.spin_until(lambda: odom and odom[-1].twist.twist.linear.x == 0.0, REPLY_TIMEOUT,
                     'the base to stop after cmd_vel_timeout')
    samples = [(ns_from_time(msg.header.stamp), msg.twist.twist.linear.x,
                msg.twist.twist.angular.z) for msg in odom]
    assert {msg.header.frame_id for msg in odom} == {'robot1/odom'}
    # one factor keeps the curvature: (4, 3) scaled into |ω| <= 1 gives (1.33, 1), then |v| <= 0.5
    assert max(abs(v) for _, v, _ in samples) <= 0.5 * (1 + 1e-9)
    assert max(abs(w) for _, _, w in samples) <= 1.0 * (1 + 1e-9)
    moving = [sample for sample in samples if sample[1] > 0.49]
    assert moving, 'the base never reached its speed limit'
    for (t0, v0, w0), (t1, v1, w1) in zip(samples, samples[1:]):
        dt = (t1 - t0) * 1e-9
        assert abs(v1 - v0) <= 2.0 * dt * (1 + 1e-6) + 1e-12
        assert abs(w1 - w0) <= 4.0 * dt * (1 + 1e-6) + 1e-12
    braking = next(t for t, v, _ in samples if t > moving[-1][0] and v < moving[-1][1])
    # not before the timeout from the last command sent (a 10 ms tick, and the clocks' reads)
    assert braking - last_sent >= timeout * 1e9 - 0.02e9


@pytest.mark.parametrize('stamped', [True, False], ids=['zero_stamp', 'plain_twist'])
def test_the_base_takes_a_zero_stamp_or_a_plain_twist_as_now(graph, stamped):
    odom = base(graph, cmd_vel_stamped=stamped, cmd_vel_timeout=60.0)
    command = graph.publisher(TwistStamped if stamped else Twist, '/robot1/cmd_vel')
    graph.wait_matched()
    command.publish(twist(0.2, 0.0, 0 if stamped else None))
    graph.spin_until(lambda: odom and odom[-1].twist.twist.linear.x > 0.19, REPLY_TIMEOUT,
                     'the base to follow the command')


def test_the_base_refuses_a_command_older_than_its_timeout(graph):
    odom = base(graph, cmd_vel_timeout=0.2)
    command = graph.publisher(TwistStamped, '/robot1/cmd_vel')
    graph.wait_matched()
    for _ in range(10):  # stamped 1 s ago: stale on arrival
        command.publish(twist(0.3, 0.0, time.time_ns() - 1_000_000_000))
        graph.spin_for(0.03)
    graph.spin_until(lambda: len(odom) >= 40, REPLY_TIMEOUT, '40 odometry samples')
    assert all(msg.twist.twist.linear.x == 0.0 for msg in odom)


@dataclass(frozen=True)
class Sent:
    """What a velocity-actuated leader published for one odometry sample."""

    cmd_vel: object
    accel: AccelStamped
    stamp_ns: int


def leader_output(graph, **parameters) -> Sent:
    graph.start(LeaderNode, '/robot1', actuation='velocity', **parameters)
    stamped = parameters.get('cmd_vel_stamped', True)
    commands = graph.recorder(TwistStamped if stamped else Twist, '/robot1/cmd_vel')
    accels = graph.recorder(AccelStamped, '/robot1/formation/accel')
    odom = graph.publisher(Odometry, '/robot1/odom')
    graph.wait_matched()
    stamp = time.time_ns()
    odom.publish(odometry_message(RobotState(0.0, 0.0, 0.0, 0.5, 0.0), stamp,
                                  Frames('world', 'robot1/base_link')))
    graph.spin_until(lambda: commands and accels, REPLY_TIMEOUT, 'cmd_vel and formation/accel')
    return Sent(commands[0], accels[0], stamp)


def test_a_velocity_leader_stamps_cmd_vel_with_its_clock_by_default(graph):
    before = time.time_ns()
    sent = leader_output(graph)
    stamp = ns_from_time(sent.cmd_vel.header.stamp)
    assert before <= stamp <= time.time_ns()  # the node clock when it computed the command
    assert ns_from_time(sent.accel.header.stamp) == sent.stamp_ns  # the sampling instant
    assert sent.cmd_vel.twist.linear.x > 0.5 and math.isfinite(sent.accel.accel.linear.x)


def test_a_velocity_leader_sends_a_zero_stamp_when_told(graph):
    sent = leader_output(graph, cmd_vel_stamp='zero')
    assert ns_from_time(sent.cmd_vel.header.stamp) == 0
    assert ns_from_time(sent.accel.header.stamp) == sent.stamp_ns


def test_a_velocity_leader_sends_a_plain_twist_when_told(graph):
    sent = leader_output(graph, cmd_vel_stamped=False)
    assert isinstance(sent.cmd_vel, Twist) and sent.cmd_vel.linear.x > 0.5


def node_values(node, names) -> dict:
    return {name: node.get_parameter(name).value for name in names}


def test_node_defaults_are_the_core_build_configurations(graph, monkeypatch):
    """One set of defaults: every node parameter a configuration sets defaults to its field."""
    leader_defaults = controller_parameters(LeaderConfig())
    follower_defaults = controller_parameters(FollowerConfig())
    plant_defaults = plant_parameters(PlantConfig())
    leader = graph.start(LeaderNode, '/robot1')
    follower = graph.start(FollowerNode, '/robot2', leader='robot1')
    plant = graph.start(PlantNode, '/robot3')
    assert node_values(leader, leader_defaults) == leader_defaults
    assert node_values(follower, follower_defaults) == follower_defaults
    assert node_values(plant, plant_defaults) == plant_defaults

    @dataclass(frozen=True)
    class Changed(FollowerConfig):
        slot: Slot = Slot(3.5, 2.0)

    monkeypatch.setattr(follower_module, 'FollowerConfig', Changed)
    changed = graph.start(FollowerNode, '/robot4', leader='robot1')
    assert node_values(changed, ('separation', 'bearing')) == {'separation': 3.5,
                                                               'bearing': 2.0}
    assert changed.controller.slot == Slot(3.5, 2.0)
