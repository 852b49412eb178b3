"""Lockstep mode at the ROS level.

The test plays the orchestrator (publishes /clock) and the other robots, and checks that the
nodes join their inputs by stamp and compute exactly what the core computes on the same,
identically decoded inputs.
"""

import math

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
import pytest
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from formation_ros.conversions import (command_message, Frames, joint_state_message,
                                       ns_from_time, odometry_message, robot_state,
                                       target_message, time_from_ns, torque_from_message,
                                       WheelJoints)
from formation_ros.core.control import torque_law
from formation_ros.core.follower import FollowerController
from formation_ros.core.formation import FollowerGains, Slot
from formation_ros.core.geometry import RobotState
from formation_ros.core.model import Disturbance, Plant, PlantState, RobotModel, TorqueCommand
from formation_ros.core.timing import seconds
from formation_ros.nodes.common import now_ns, set_sim_time
from formation_ros.nodes.follower import FollowerNode
from formation_ros.nodes.plant import PlantNode

pytestmark = pytest.mark.ros

JOINTS = WheelJoints()
MODEL = RobotModel()
T0 = 5_000_000_000  # [ns]
DT = 10_000_000  # [ns] 0.01 s, the plant's dt below
QUIET_WINDOW = 0.15  # [s] spun after an input that must not produce output
TIMEOUT = 5.0  # [s]
LOCKSTEP = {'use_sim_time': True, 'lockstep': True}


def stamp(msg) -> int:
    return ns_from_time(msg.header.stamp)


def torque_message(left: float, right: float, stamp_ns: int) -> JointState:
    return command_message(TorqueCommand(left, right), stamp_ns, JOINTS, MODEL)


# --- plant ---------------------------------------------------------------------------------------
class PlantRig:
    FRAMES = Frames('world', 'robot1/base_link')
    DISTURBANCE = Disturbance((0.2, 0.05), 0.5)  # makes the integration depend on t too

    def __init__(self, graph) -> None:
        self.graph = graph
        self.node = graph.start(PlantNode, '/robot1', dt=seconds(DT),
                                initial_pose=[1.0, 2.0, 0.5], disturbance_amplitude=[0.2, 0.05],
                                disturbance_frequency=0.5, **LOCKSTEP)
        self.core = Plant(model=MODEL, substeps=10, disturbance=self.DISTURBANCE)
        self.state = PlantState(RobotState(1.0, 2.0, 0.5))
        self.clock = graph.publisher(Clock, '/clock')
        self.command = graph.publisher(JointState, '/robot1/wheel_torques')
        self.clock_probe = graph.probe(self.node, Clock, '/clock')
        self.command_probe = graph.probe(self.node, JointState, '/robot1/wheel_torques')
        self.odom = graph.recorder(Odometry, '/robot1/odom')
        self.joints = graph.recorder(JointState, '/robot1/joint_states')
        graph.wait_matched()

    def tick(self, stamp_ns: int) -> None:
        self.graph.deliver(self.clock, Clock(clock=time_from_ns(stamp_ns)), self.clock_probe)

    def send(self, left: float, right: float, stamp_ns: int) -> None:
        self.graph.deliver(self.command, torque_message(left, right, stamp_ns),
                           self.command_probe)

    def expect_nothing_new(self, count: int) -> None:
        self.graph.spin_for(QUIET_WINDOW)
        assert len(self.odom) == count, [stamp(msg) for msg in self.odom[count:]]
        assert len(self.joints) == count

    def expect(self, count: int, stamp_ns: int, applied: TorqueCommand) -> Odometry:
        """The count-th odom (and joint_states) is the core state at stamp_ns, exactly."""
        self.graph.spin_until(lambda: len(self.odom) >= count and len(self.joints) >= count,
                              TIMEOUT, f'odom and joint_states stamped {stamp_ns}')
        self.graph.spin_for(QUIET_WINDOW)
        assert len(self.odom) == count and len(self.joints) == count
        odom, joints = self.odom[-1], self.joints[-1]
        robot = self.state.robot
        assert odom == odometry_message(robot, stamp_ns, self.FRAMES)
        assert joints == joint_state_message(
            stamp_ns, JOINTS, (self.state.left_angle, self.state.right_angle),
            MODEL.wheel_rates(robot.v, robot.w), (applied.left, applied.right))
        return odom

    def core_step(self, command: TorqueCommand, stamp_ns: int) -> None:
        self.state = self.core.step(self.state, command, seconds(stamp_ns), seconds(DT))


def test_plant_steps_on_clock_and_command_of_the_instant(graph):
    rig = PlantRig(graph)
    zero = TorqueCommand(0.0, 0.0)
    rig.expect_nothing_new(0)  # nothing before the first /clock

    rig.tick(T0)  # the initial pose at the first instant
    first = rig.expect(1, T0, zero)
    assert robot_state(first).x == 1.0 and robot_state(first).y == 2.0
    rig.tick(T0)  # re-sent before any command: the identical initial state again
    assert rig.expect(2, T0, zero) == first

    # command first, then the clock
    rig.send(1.5, -0.5, T0)
    rig.expect_nothing_new(2)
    rig.tick(T0 + DT)
    rig.core_step(TorqueCommand(1.5, -0.5), T0)
    rig.expect(3, T0 + DT, TorqueCommand(1.5, -0.5))

    # clock first, then the command
    rig.tick(T0 + 2 * DT)
    rig.expect_nothing_new(3)
    rig.send(2.0, 1.0, T0 + DT)
    rig.core_step(TorqueCommand(2.0, 1.0), T0 + DT)
    before = rig.expect(4, T0 + 2 * DT, TorqueCommand(2.0, 1.0))

    # an idempotent re-send of /clock re-publishes the identical state
    rig.tick(T0 + 2 * DT)
    rig.graph.spin_until(lambda: len(rig.odom) >= 5 and len(rig.joints) >= 5, TIMEOUT,
                         'the re-published odom and joint_states')
    assert rig.odom[4] == before and rig.joints[4] == rig.joints[3]

    # commands for other instants (the past one, a future one) are ignored
    rig.send(9.0, 9.0, T0 + DT)
    rig.send(-9.0, 9.0, T0 + 5 * DT)
    rig.tick(T0 + 3 * DT)
    rig.expect_nothing_new(5)
    rig.send(-1.0, 0.25, T0 + 2 * DT)
    rig.core_step(TorqueCommand(-1.0, 0.25), T0 + 2 * DT)
    rig.expect(6, T0 + 3 * DT, TorqueCommand(-1.0, 0.25))

    # a second command for an instant already integrated is ignored (zero-order hold of the first)
    rig.send(0.5, 0.5, T0 + 3 * DT)
    rig.send(7.0, -7.0, T0 + 3 * DT)
    rig.tick(T0 + 4 * DT)
    rig.core_step(TorqueCommand(0.5, 0.5), T0 + 3 * DT)
    rig.expect(7, T0 + 4 * DT, TorqueCommand(0.5, 0.5))

    # a torque beyond max_wheel_torque is integrated and reported saturated, as the core does
    rig.send(45.0, -3.0, T0 + 4 * DT)
    rig.tick(T0 + 5 * DT)
    rig.core_step(TorqueCommand(45.0, -3.0), T0 + 4 * DT)
    rig.expect(8, T0 + 5 * DT, TorqueCommand(MODEL.max_wheel_torque, -3.0))


def test_a_plant_missing_its_command_asks_for_it_again_when_the_instant_is_re_sent(graph):
    rig = PlantRig(graph)
    zero = TorqueCommand(0.0, 0.0)
    rig.tick(T0)
    first = rig.expect(1, T0, zero)
    rig.tick(T0 + DT)  # the command of T0 was lost: nothing to integrate
    rig.expect_nothing_new(1)
    rig.tick(T0 + DT)  # the orchestrator re-sends the instant
    rig.graph.spin_until(lambda: len(rig.odom) >= 2, TIMEOUT, 'the state of T0 once more')
    assert rig.odom[1] == first  # its controller answers that with the command of T0 again
    rig.send(1.5, -0.5, T0)
    rig.core_step(TorqueCommand(1.5, -0.5), T0)
    rig.expect(3, T0 + DT, TorqueCommand(1.5, -0.5))


def test_a_plant_keeps_the_instants_published_ahead_and_steps_through_them_in_order(graph):
    """A window of instants in flight: /clock runs up to three instants ahead of the command."""
    rig = PlantRig(graph)
    rig.tick(T0)
    rig.expect(1, T0, TorqueCommand(0.0, 0.0))
    for k in (1, 2, 3):
        rig.tick(T0 + k * DT)
    rig.tick(T0)  # instants re-sent by the orchestrator: the current one re-publishes, ...
    rig.graph.spin_until(lambda: len(rig.odom) >= 2, TIMEOUT, 'the state of T0 once more')
    rig.tick(T0 + 2 * DT)  # ... one waiting for its turn changes nothing
    rig.expect_nothing_new(2)
    for k, (left, right) in enumerate([(1.5, -0.5), (2.0, 1.0), (-1.0, 0.25)]):
        rig.send(left, right, T0 + k * DT)
        rig.core_step(TorqueCommand(left, right), T0 + k * DT)
        rig.expect(3 + k, T0 + (k + 1) * DT, TorqueCommand(left, right))
    rig.tick(T0 + DT)  # an instant passed: ignored
    rig.expect_nothing_new(5)
    rig.send(0.5, 0.5, T0 + 3 * DT)  # the command of T0 + 3 dt waits for its instant
    rig.expect_nothing_new(5)
    rig.tick(T0 + 4 * DT)
    rig.core_step(TorqueCommand(0.5, 0.5), T0 + 3 * DT)
    rig.expect(6, T0 + 4 * DT, TorqueCommand(0.5, 0.5))


# --- follower ------------------------------------------------------------------------------------
class FollowerRig:
    FRAMES = Frames('world', 'robot2/base_link')
    LEADER_FRAMES = Frames('world', 'robot1/base_link')
    SLOT = Slot(1.5, 2.094)
    OUTPUTS = ('wheel_torques', 'formation/state', 'formation/target')

    def __init__(self, graph) -> None:
        self.graph = graph
        self.node = graph.start(FollowerNode, '/robot2', leader='robot1',
                                separation=self.SLOT.separation, bearing=self.SLOT.bearing,
                                **LOCKSTEP)
        self.core = FollowerController(MODEL, MODEL, FollowerGains(), self.SLOT,
                                       torque_law('computed_torque', MODEL, FollowerGains().k4))
        self.inputs = {
            'odom': (graph.publisher(Odometry, '/robot2/odom'),
                     graph.probe(self.node, Odometry, '/robot2/odom')),
            'state': (graph.publisher(Odometry, '/robot1/formation/state'),
                      graph.probe(self.node, Odometry, '/robot1/formation/state')),
            'torque': (graph.publisher(JointState, '/robot1/wheel_torques'),
                       graph.probe(self.node, JointState, '/robot1/wheel_torques')),
        }
        self.outputs = {
            name: graph.timed_recorder(msg_type, f'/robot2/{name}')
            for name, msg_type in zip(self.OUTPUTS, (JointState, Odometry, PoseStamped))}
        graph.wait_matched()

    def messages(self, k: int) -> dict[str, object]:
        """The inputs of instant k: both robots moving, the follower off its slot."""
        t = T0 + k * DT
        s = 0.1 * k
        leader = RobotState(1.0 + s, 0.5 + 0.2 * s, 0.3 + 0.05 * s, 1.0 + 0.1 * s, 0.2 - 0.03 * k)
        own = RobotState(0.2 + 0.9 * s, 1.9 - 0.1 * s, 0.1 * k, 0.8, -0.1 + 0.05 * k)
        return {'odom': odometry_message(own, t, self.FRAMES),
                'state': odometry_message(leader, t, self.LEADER_FRAMES),
                'torque': torque_message(0.4 - 0.1 * k, 0.3 + 0.2 * k, t)}

    def deliver(self, name: str, msg: object) -> None:
        publisher, probe = self.inputs[name]
        self.graph.deliver(publisher, msg, probe)

    def output_stamps(self) -> list[set[int]]:
        return [{stamp(msg) for _, msg, _ in self.outputs[name]} for name in self.OUTPUTS]

    def sets_for(self, stamp_ns: int) -> list[list[tuple]]:
        """Per output topic, every (arrival, msg, source_timestamp) stamped stamp_ns."""
        return [[item for item in self.outputs[name] if stamp(item[1]) == stamp_ns]
                for name in self.OUTPUTS]

    def expected(self, inputs: dict[str, object], stamp_ns: int) -> list[object]:
        """What the node must publish: the core on the inputs decoded as the node decodes them."""
        output = self.core.update(robot_state(inputs['odom']), robot_state(inputs['state']),
                                  torque_from_message(inputs['torque'], JOINTS, MODEL))
        assert all(map(math.isfinite, (output.command.left, output.command.right)))
        return [command_message(output.command, stamp_ns, JOINTS, MODEL), inputs['odom'],
                target_message(output.target, stamp_ns, 'world')]


def test_follower_joins_inputs_by_stamp_and_matches_the_core(graph):
    rig = FollowerRig(graph)
    inputs = {k: rig.messages(k) for k in range(1, 5)}
    # (instant, input) in delivery order; None: the instant completed by the previous delivery
    plan = [(1, 'odom'), (1, 'state'), (1, 'torque'), None,
            (2, 'torque'), (2, 'odom'), (3, 'state'), (3, 'torque'), (2, 'state'), None,
            (3, 'odom'), None,
            (4, 'state'), (4, 'odom'), (4, 'torque'), None]
    done: set[int] = set()
    for index, step in enumerate(plan):
        if step is None:
            continue
        k, name = step
        rig.deliver(name, inputs[k][name])
        completes = index + 1 < len(plan) and plan[index + 1] is None
        if completes:
            done.add(k)
            t = T0 + k * DT
            rig.graph.spin_until(lambda: all(rig.sets_for(t)), TIMEOUT, f'outputs of instant {k}')
        rig.graph.spin_for(QUIET_WINDOW if not completes else 0.05)
        expected_stamps = {T0 + j * DT for j in done}
        assert rig.output_stamps() == [expected_stamps] * 3, f'after delivering {step}'

    for k in range(1, 5):
        t = T0 + k * DT
        sets = rig.sets_for(t)
        assert [len(items) for items in sets] == [1, 1, 1], k
        got = [items[0][1] for items in sets]
        assert got == rig.expected(inputs[k], t), k  # bit-identical floats
        # published in the order wheel_torques, formation/state, formation/target
        sources = [items[0][2] for items in sets]
        assert sources[0] < sources[1] < sources[2], (k, sources)


def test_follower_resends_cached_outputs_for_a_duplicate_odometry(graph):
    rig = FollowerRig(graph)
    inputs = rig.messages(1)
    for name in ('odom', 'state', 'torque'):
        rig.deliver(name, inputs[name])
    t = T0 + DT
    rig.graph.spin_until(lambda: all(rig.sets_for(t)), TIMEOUT, 'outputs of instant 1')
    first = [items[0][1] for items in rig.sets_for(t)]
    assert first == rig.expected(inputs, t)

    rig.deliver('odom', inputs['odom'])  # the orchestrator's idempotent re-send
    rig.graph.spin_until(lambda: all(len(items) == 2 for items in rig.sets_for(t)), TIMEOUT,
                         'the re-sent outputs of instant 1')
    rig.graph.spin_for(QUIET_WINDOW)
    sets = rig.sets_for(t)
    assert [len(items) for items in sets] == [2, 2, 2]
    assert [items[1][1] for items in sets] == first
    sources = [items[1][2] for items in sets]
    assert sources[0] < sources[1] < sources[2]

    # late leader data of that instant changes nothing
    rig.deliver('state', odometry_message(RobotState(9.0, 9.0, 1.0), t, rig.LEADER_FRAMES))
    rig.deliver('torque', torque_message(5.0, 5.0, t))
    rig.graph.spin_for(QUIET_WINDOW)
    assert [len(items) for items in rig.sets_for(t)] == [2, 2, 2]
    assert rig.output_stamps() == [{t}] * 3


def test_lockstep_clocks_follow_the_instants_without_a_clock_subscription_each(graph) -> None:
    plants = [graph.start(PlantNode, f'/robot{k}', **LOCKSTEP) for k in (1, 2)]
    follower = graph.start(FollowerNode, '/robot2', leader='robot1', **LOCKSTEP)
    clock = graph.publisher(Clock, '/clock')
    graph.wait_matched()
    # only the plants' own /clock subscriptions: no node has a time-source one of its own
    assert plants[0].count_subscribers('/clock') == len(plants)
    stamp = 7 * DT
    clock.publish(Clock(clock=time_from_ns(stamp)))
    graph.spin_until(lambda: all(plant.get_clock().now().nanoseconds == stamp
                                 for plant in plants), TIMEOUT, 'the plant clocks at 70 ms')
    graph.spin_until(lambda: follower.get_clock().now().nanoseconds == stamp, TIMEOUT,
                     "the follower's clock at the stamp of its odometry, 70 ms")


def test_now_ns_reads_the_sim_time_in_lockstep_and_the_system_clock_otherwise(graph) -> None:
    plant = graph.start(PlantNode, '/robot1', **LOCKSTEP)
    set_sim_time(plant, 7 * DT)
    assert now_ns(plant) == 7 * DT == plant.get_clock().now().nanoseconds
    before = graph.tester.get_clock().now().nanoseconds  # no sim time: the system clock
    reading = now_ns(graph.tester)
    assert before <= reading <= graph.tester.get_clock().now().nanoseconds
