"""In-process delivery between the nodes of one process (formation_ros.nodes.intra).

Local subscribers get the published CDR bytes without DDS, in publication order and never
inside a publish; every message still goes out on DDS while another process subscribes (and
only then, as in rclcpp); a topic no node of the process publishes is one DDS subscription
per process, shared by its nodes; remapping is honoured.
"""

import time

from nav_msgs.msg import Odometry
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from formation_ros.conversions import Frames, odometry_message
from formation_ros.core.geometry import RobotState
from formation_ros.nodes import intra
from formation_ros.nodes.qos import READY_QOS, STATE_QOS
from formation_ros.wire import decode_odometry, OdometryEncoder

pytestmark = pytest.mark.ros
TIMEOUT = 10.0  # [s]
ENCODER = OdometryEncoder(Frames('world', 'robot1/base_link'))


@pytest.fixture
def other_process(graph):
    """A second rclpy context in the graph's domain: its own DDS participant, like a process."""
    context = Context()
    rclpy.init(context=context, domain_id=graph.domain_id)
    node = Node('observer', context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.remove_node(node)
    node.destroy_node()
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown(context=context)


def odometry(index: int) -> bytes:
    return ENCODER.encode(RobotState(0.1 * index, -0.2 * index, 0.01 * index, 1.0, 0.5),
                          index * 10_000_000)


def spin_until(graph, process: intra.IntraProcess, predicate, what: str, *others) -> None:
    """Spin the graph through `process` (and the other executors) until predicate() holds."""
    deadline = time.monotonic() + TIMEOUT
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f'timed out waiting for {what}')
        process.spin_once(graph.executor, 0.01)
        for executor in others:
            executor.spin_once(timeout_sec=0.01)


def test_local_subscribers_get_the_bytes_and_other_processes_still_see_every_message(
        graph, other_process) -> None:
    process = intra.enable(graph.context)
    talker = graph.add(Node('talker', context=graph.context))
    listener = graph.add(Node('listener', context=graph.context))
    raw, typed = [], []
    intra.create_subscription(listener, Odometry, '/robot1/odom', raw.append, STATE_QOS)
    intra.create_subscription(listener, Odometry, '/robot1/odom', typed.append, STATE_QOS,
                              raw=False)
    publisher = intra.create_publisher(talker, Odometry, '/robot1/odom', STATE_QOS)
    process.connect()
    observer, observer_executor = other_process
    seen = []
    observer.create_subscription(Odometry, '/robot1/odom', seen.append, STATE_QOS, raw=True)
    assert list(listener.subscriptions) == [], 'a local topic needs no DDS subscription'
    spin_until(graph, process, lambda: publisher.publisher.get_subscription_count() == 1,
               'the other process to match', observer_executor)
    assert publisher.get_subscription_count() == 3, 'local subscribers count as matched'

    sent = [odometry(index) for index in range(5)]
    for data in sent:
        publisher.publish(data)
    assert raw == [], 'nothing is delivered inside publish()'
    spin_until(graph, process, lambda: len(raw) == 5 and len(seen) == 5,
               'every message here and in the other process', observer_executor)
    assert raw == sent
    assert seen == sent
    assert typed == [deserialize_message(data, Odometry) for data in sent]
    assert decode_odometry(raw[3])[0] == 30_000_000


def count_dds_writes(monkeypatch, publisher: intra.IntraPublisher) -> list[bytes]:
    """The messages `publisher` writes to DDS from now on (still written)."""
    written = []
    write = publisher.publisher.publish

    def counted(msg: object) -> None:
        written.append(msg)
        write(msg)
    monkeypatch.setattr(publisher.publisher, 'publish', counted)
    return written


def test_dds_is_written_only_while_another_process_subscribes(
        graph, other_process, monkeypatch) -> None:
    process = intra.enable(graph.context)
    talker = graph.add(Node('talker', context=graph.context))
    received = []
    intra.create_subscription(talker, Odometry, '/robot1/odom', received.append, STATE_QOS)
    publisher = intra.create_publisher(talker, Odometry, '/robot1/odom', STATE_QOS)
    unheard = intra.create_publisher(talker, Odometry, '/robot1/unheard', STATE_QOS)
    process.connect()
    written, unheard_written = (count_dds_writes(monkeypatch, pub) for pub in (publisher, unheard))
    for index in range(3):
        publisher.publish(odometry(index))
        unheard.publish(odometry(index))
    spin_until(graph, process, lambda: len(received) == 3, 'the local messages')
    assert (written, unheard_written) == ([], []), 'no DDS reader, no DDS write'

    observer, observer_executor = other_process
    seen = []
    observer.create_subscription(Odometry, '/robot1/odom', seen.append, STATE_QOS, raw=True)
    spin_until(graph, process, lambda: publisher.publisher.get_subscription_count() == 1,
               'the other process to match', observer_executor)
    publisher.publish(odometry(3))
    spin_until(graph, process, lambda: seen, 'the message in the other process',
               observer_executor)
    assert written == seen == [odometry(3)]
    assert received == [odometry(index) for index in range(4)]


def test_a_transient_local_publisher_always_writes_for_readers_that_come_later(
        graph, monkeypatch) -> None:
    process = intra.enable(graph.context)
    node = graph.add(Node('announcer', context=graph.context))
    publisher = intra.create_publisher(node, Odometry, '/robot1/latched', READY_QOS)
    process.connect()
    written = count_dds_writes(monkeypatch, publisher)
    publisher.publish(odometry(1))
    assert written == [odometry(1)]


def test_a_topic_published_elsewhere_stays_a_dds_subscription(graph, other_process) -> None:
    process = intra.enable(graph.context)
    listener = graph.add(Node('listener', context=graph.context))
    received = []
    intra.create_subscription(listener, Odometry, '/robot2/odom', received.append, STATE_QOS,
                              raw=False)
    process.connect()
    assert [sub.topic_name for sub in listener.subscriptions] == ['/robot2/odom']
    observer, observer_executor = other_process
    publisher = observer.create_publisher(Odometry, '/robot2/odom', STATE_QOS)
    spin_until(graph, process, lambda: publisher.get_subscription_count() == 1,
               'the subscription to match', observer_executor)
    msg = odometry_message(RobotState(1.0, 2.0, 0.5, 0.3, 0.1), 7, Frames('world', 'b'))
    publisher.publish(msg)
    spin_until(graph, process, lambda: received, 'the message from the other process')
    assert received == [msg]


def test_nodes_of_a_process_share_one_dds_subscription_to_a_topic_published_elsewhere(
        graph, other_process) -> None:
    process = intra.enable(graph.context)
    recorder = graph.add(Node('recorder', context=graph.context))
    driver = graph.add(Node('driver', context=graph.context))
    raw, typed, deep = [], [], []
    intra.create_subscription(recorder, Odometry, '/robot2/formation/state', raw.append,
                              STATE_QOS)
    intra.create_subscription(driver, Odometry, '/robot2/formation/state', typed.append,
                              STATE_QOS, raw=False)
    other_qos = QoSProfile(depth=7)
    intra.create_subscription(driver, Odometry, '/robot2/formation/state', deep.append,
                              other_qos)
    process.connect()
    assert [sub.topic_name for sub in recorder.subscriptions] == ['/robot2/formation/state']
    assert [sub.qos_profile.depth for sub in driver.subscriptions] == [7], \
        'another QoS, another DDS subscription'
    shared = intra.dds_subscriptions(driver)
    assert [sub.qos_profile.depth for sub in shared] == [7, STATE_QOS.depth]
    observer, observer_executor = other_process
    publisher = observer.create_publisher(Odometry, '/robot2/formation/state', STATE_QOS)
    spin_until(graph, process, lambda: publisher.get_subscription_count() == 2,
               'both DDS subscriptions to match', observer_executor)
    sent = [odometry(index) for index in range(3)]
    for data in sent:
        publisher.publish(data)
    spin_until(graph, process, lambda: len(raw) == len(typed) == len(deep) == 3,
               'every message at every subscriber', observer_executor)
    assert raw == deep == sent
    assert typed == [deserialize_message(data, Odometry) for data in sent]


def test_a_callback_that_publishes_runs_its_subscribers_after_it_returns(graph) -> None:
    process = intra.enable(graph.context)
    node = graph.add(Node('relay', context=graph.context))
    events = []
    torques = intra.create_publisher(node, JointState, 'wheel_torques', STATE_QOS)

    def on_odom(data: bytes) -> None:
        events.append('odom begins')
        torques.publish(JointState(effort=[1.0, 2.0]))
        events.append('odom ends')
    intra.create_subscription(node, Odometry, 'odom', on_odom, STATE_QOS)
    intra.create_subscription(node, JointState, 'wheel_torques',
                              lambda msg: events.append(f'torques {list(msg.effort)}'),
                              STATE_QOS, raw=False)
    odom = intra.create_publisher(node, Odometry, 'odom', STATE_QOS)
    process.connect()
    odom.publish(odometry(1))
    spin_until(graph, process, lambda: len(events) == 3, 'the relayed message')
    assert events == ['odom begins', 'odom ends', 'torques [1.0, 2.0]']


def test_a_local_object_reaches_the_local_callbacks_and_the_bytes_everyone_else(
        graph, other_process) -> None:
    # what the lidars hand their followers (nodes.lidars.SensedScan), and what waits for the end
    # of a batch (their casts): after the local deliveries, and after each executor turn
    process = intra.enable(graph.context)
    node = graph.add(Node('sensor', context=graph.context))
    events: list[object] = []
    process.after_batch.append(lambda: events.append('batch done'))
    intra.create_subscription(node, Odometry, 'odom', events.append, STATE_QOS,
                              local_callback=lambda local: events.append(('local', local)))
    intra.create_subscription(node, Odometry, 'odom', events.append, STATE_QOS)  # bytes only
    intra.create_subscription(node, Odometry, '/robot2/odom', lambda _data: events.append('dds'),
                              STATE_QOS, local_callback=events.append)
    publisher = intra.create_publisher(node, Odometry, 'odom', STATE_QOS)
    process.connect()
    intra.publish(publisher, odometry(1), 'its object')
    publisher.publish(odometry(2))  # no object: the bytes for every callback
    assert process.deliver_pending() and not process.deliver_pending()
    assert events == [('local', 'its object'), odometry(1), odometry(2), odometry(2),
                      'batch done']
    observer, observer_executor = other_process
    remote = observer.create_publisher(Odometry, '/robot2/odom', STATE_QOS)
    spin_until(graph, process, lambda: remote.get_subscription_count() == 1,
               'the subscription to match', observer_executor)
    events.clear()
    remote.publish(odometry(3))
    spin_until(graph, process, lambda: 'dds' in events, 'the message from the other process')
    assert events[events.index('dds') + 1] == 'batch done'


def test_remapping_is_honoured(graph) -> None:
    process = intra.enable(graph.context)
    plant = graph.add(Node('plant', namespace='/robot9', context=graph.context))
    controller = graph.add(Node('controller', context=graph.context,
                                cli_args=['--ros-args', '-r', 'odom:=/robot9/odom']))
    received = []
    intra.create_subscription(controller, Odometry, 'odom', received.append, STATE_QOS)
    publisher = intra.create_publisher(plant, Odometry, 'odom', STATE_QOS)
    process.connect()
    assert process.topics_of(controller) == ['/robot9/odom']
    publisher.publish(odometry(2))
    spin_until(graph, process, lambda: received, 'the remapped topic')
    assert received == [odometry(2)]


def test_a_subscription_of_another_type_than_the_local_publisher_is_refused(graph) -> None:
    process = intra.enable(graph.context)
    node = graph.add(Node('mixed', context=graph.context))
    intra.create_publisher(node, Odometry, '/robot1/odom', STATE_QOS)
    intra.create_subscription(node, JointState, '/robot1/odom', print, STATE_QOS)
    with pytest.raises(ValueError, match='/robot1/odom.*JointState.*Odometry'):
        process.connect()


def test_without_intra_process_delivery_the_helpers_are_plain_rclpy(graph) -> None:
    node = graph.add(Node('plain', context=graph.context))
    publisher = intra.create_publisher(node, Odometry, 'odom', STATE_QOS)
    intra.create_subscription(node, Odometry, 'odom', print, STATE_QOS)
    assert isinstance(publisher, rclpy.publisher.Publisher)
    assert [sub.topic_name for sub in node.subscriptions] == ['/odom']
