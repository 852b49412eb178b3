"""In-process delivery: messages between nodes of one process skip DDS.

rclcpp has intra-process communication for composed nodes; rclpy has none, and a DDS delivery
between two nodes of one process costs ~10 µs of CPU (publish, take, executor dispatch) against
~1 µs for a Python call. When a process hosts several nodes (the composed and robot layouts,
`python -m formation_ros.orchestrator.host`), their hot topics go through an `IntraProcess`:

- every publisher still publishes on DDS whenever a DDS subscription is matched, so other
  processes (Foxglove, `ros2 topic echo`, a recorder elsewhere) see every message as before;
- a subscription to a topic that a node of the same process publishes takes the bytes from this
  process's queue instead of a DDS subscription (the same CDR bytes, deserialised for a typed
  callback); a topic published elsewhere gets one DDS subscription per process, whatever the
  number of its nodes that subscribe to it (with the same message type and QoS), and each DDS
  message taken is handed to every one of them.

Which is which is decided by `connect()` once every node of the process exists, before spinning.
Messages are delivered in publication order by `spin_once`, between executor callbacks, never
inside a publish. Local delivery keeps every message (no queue depth to overflow).

A publisher may hand its local subscribers the object it made the message from with the bytes
(`publish(data, local=...)`): a subscription made with a `local_callback` gets that object instead
of the bytes (e.g. the simulated lidar's core Scan, which the follower would decode from them);
over DDS it gets the bytes. Work that waits for the end of a batch of deliveries (the lidars of a
process cast as one, nodes.lidars) runs in the process's `after_batch` callbacks: after
`deliver_pending` has delivered something and after each turn of the executor.
"""

from collections import deque
from dataclasses import dataclass
import time
from typing import Callable
from weakref import WeakKeyDictionary

from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription

EXECUTOR_POLL = 0.01  # [s] longest the executor waits for its turn while local messages flow
_PROCESSES: 'WeakKeyDictionary[Context, IntraProcess]' = WeakKeyDictionary()


@dataclass(frozen=True)
class _Subscription:
    node: Node
    msg_class: type
    topic: str  # fully qualified, remapped
    callback: Callable[[object], None]
    qos: QoSProfile
    raw: bool
    local_callback: Callable[[object], None] | None = None  # takes a local publisher's object

    def deliver(self, data: bytes, local: object = None) -> None:
        if local is not None and self.local_callback is not None:
            self.local_callback(local)
        else:
            self.callback(data if self.raw else deserialize_message(data, self.msg_class))


class _SharedSubscription:
    """The one DDS subscription of a process to a topic published elsewhere, for its nodes."""

    def __init__(self, first: _Subscription) -> None:
        self.msg_class, self.qos = first.msg_class, first.qos
        self.subscriptions = [first]
        self.dds = first.node.create_subscription(first.msg_class, first.topic, self.deliver,
                                                  first.qos, raw=True)

    def serves(self, subscription: _Subscription) -> bool:
        """Whether `subscription` can share it: same message type and QoS."""
        return subscription.msg_class is self.msg_class and subscription.qos == self.qos

    def deliver(self, data: bytes) -> None:
        for subscription in self.subscriptions:
            subscription.deliver(data)


class IntraProcess:
    """The local topics of one rclpy context and their queue of undelivered messages."""

    def __init__(self) -> None:
        self.publishers: dict[str, type] = {}  # topic -> message type of its local publishers
        self.local: dict[str, list[_Subscription]] = {}
        self.remote: dict[str, list[_SharedSubscription]] = {}  # topics published elsewhere
        self.pending: list[_Subscription] = []
        self.connected = False
        self.queue: deque[tuple[list[_Subscription], bytes, object]] = deque()
        self.polled = 0.0  # monotonic time of the executor's last turn
        self.after_batch: list[Callable[[], None]] = []  # run once a batch is delivered

    def add_publisher(self, topic: str, msg_class: type) -> None:
        known = self.publishers.setdefault(topic, msg_class)
        if known is not msg_class:
            raise ValueError(f'{topic}: published here as both {known.__name__} and '
                             f'{msg_class.__name__}')

    def add_subscription(self, subscription: _Subscription) -> None:
        if self.connected:
            self._connect(subscription)
        else:
            self.pending.append(subscription)

    def connect(self) -> None:
        """Route each subscription made so far: local if this process publishes its topic."""
        self.connected = True
        for subscription in self.pending:
            self._connect(subscription)
        self.pending = []

    def _connect(self, subscription: _Subscription) -> None:
        published = self.publishers.get(subscription.topic)
        if published is None:
            shared = self.remote.setdefault(subscription.topic, [])
            serving = next((dds for dds in shared if dds.serves(subscription)), None)
            if serving is None:
                shared.append(_SharedSubscription(subscription))
            else:
                serving.subscriptions.append(subscription)
            return
        if published is not subscription.msg_class:
            raise ValueError(f'{subscription.topic}: {subscription.node.get_name()} subscribes '
                             f'with {subscription.msg_class.__name__}, published as '
                             f'{published.__name__}')
        self.local.setdefault(subscription.topic, []).append(subscription)

    def dds_subscriptions(self, node: Node) -> list[Subscription]:
        """The DDS subscriptions that deliver to the node: its own and those it shares."""
        shared = [dds.dds for subscriptions in self.remote.values() for dds in subscriptions
                  if any(sub.node is node for sub in dds.subscriptions)]
        return list(node.subscriptions) + [sub for sub in shared if sub not in node.subscriptions]

    def topics_of(self, node: Node) -> list[str]:
        """The topics the node subscribes to here, not connected yet or delivered locally."""
        routed = [sub for subs in self.local.values() for sub in subs]
        return [sub.topic for sub in self.pending + routed if sub.node is node]

    def deliver_pending(self) -> bool:
        """Deliver the messages queued so far, not those their callbacks publish.

        Then, if there were any, the `after_batch` callbacks run. Returns whether there were any.
        """
        count = len(self.queue)
        for _ in range(count):
            subscriptions, data, local = self.queue.popleft()
            for subscription in subscriptions:
                subscription.deliver(data, local)
        if count:
            self.batch_done()
        return count > 0

    def batch_done(self) -> None:
        """Run the `after_batch` callbacks (what they publish is delivered by the next turn)."""
        for callback in self.after_batch:
            callback()

    def spin_once(self, executor: Executor, timeout_sec: float) -> None:
        """Deliver what is queued, else wait up to timeout_sec for the executor's next event.

        While local messages keep coming, the executor is still given a turn every
        EXECUTOR_POLL seconds: a spin_once that finds nothing to do costs ~40 µs of CPU. Each
        turn of the executor is a batch of its own: the `after_batch` callbacks run after it.
        """
        if self.deliver_pending():
            now = time.monotonic()
            if now - self.polled < EXECUTOR_POLL:
                return
            timeout_sec = 0.0
        executor.spin_once(timeout_sec=timeout_sec)
        self.batch_done()
        self.polled = time.monotonic()


class IntraPublisher:
    """A DDS publisher that also queues each message for this process's local subscribers.

    Like rclcpp's intra-process publisher, it writes to DDS only while a DDS subscription is
    matched: a volatile writer's sample reaches no reader that matches later, and an unread
    write costs ~10 µs of CPU.
    """

    def __init__(self, process: IntraProcess, publisher: Publisher) -> None:
        self.process = process
        self.publisher = publisher
        self.topic_name = publisher.topic_name
        # A transient-local writer keeps its samples for readers that match later.
        self.keeps_history = (publisher.qos_profile.durability
                              == DurabilityPolicy.TRANSIENT_LOCAL)

    def publish(self, msg: object, local: object = None) -> None:
        """Publish `msg` (bytes or a message); `local`: the object for local_callbacks."""
        subscriptions = self.process.local.get(self.topic_name)
        if subscriptions:
            data = msg if isinstance(msg, bytes) else serialize_message(msg)
            self.process.queue.append((subscriptions, data, local))
            msg = data
        if self.keeps_history or self.publisher.get_subscription_count():
            self.publisher.publish(msg)

    def get_subscription_count(self) -> int:
        """DDS subscriptions matched plus the local ones."""
        return (self.publisher.get_subscription_count()
                + len(self.process.local.get(self.topic_name, ())))


AnyPublisher = Publisher | IntraPublisher


def publish(publisher: AnyPublisher, msg: object, local: object = None) -> None:
    """Publish `msg`, handing `local` to the local callbacks that take it (an IntraPublisher)."""
    if isinstance(publisher, IntraPublisher):
        publisher.publish(msg, local)
    else:
        publisher.publish(msg)


def enable(context: Context) -> IntraProcess:
    """Deliver locally between the nodes made from now on in `context`; connect() after."""
    return _PROCESSES.setdefault(context, IntraProcess())


def of(node: Node) -> IntraProcess | None:
    return _PROCESSES.get(node.context)


def create_publisher(node: Node, msg_class: type, topic: str,
                     qos: QoSProfile) -> Publisher | IntraPublisher:
    """A publisher, also delivering locally when the node's context does."""
    publisher = node.create_publisher(msg_class, topic, qos)
    process = of(node)
    if process is None:
        return publisher
    process.add_publisher(publisher.topic_name, msg_class)
    return IntraPublisher(process, publisher)


def dds_subscriptions(node: Node) -> list[Subscription]:
    """The DDS subscriptions that deliver to `node` (those it shares with nodes of its process)."""
    process = of(node)
    return process.dds_subscriptions(node) if process else list(node.subscriptions)


def create_subscription(node: Node, msg_class: type, topic: str,
                        callback: Callable[[object], None], qos: QoSProfile,
                        raw: bool = True,
                        local_callback: Callable[[object], None] | None = None) -> None:
    """A subscription (raw by default), local when this process publishes the topic.

    local_callback: takes instead the object a local publisher hands with the message, if any.
    """
    process = of(node)
    if process is None:
        node.create_subscription(msg_class, topic, callback, qos, raw=raw)
        return
    process.add_subscription(_Subscription(node, msg_class, node.resolve_topic_name(topic),
                                           callback, qos, raw, local_callback))
