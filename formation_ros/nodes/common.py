"""What every formation_ros node shares: QoS, the start-up barrier and the main() shape."""

from contextlib import contextmanager
import gc
import os
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Callable, Iterator, Sequence

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from std_msgs.msg import String

from formation_ros import entry
from formation_ros.conversions import Frames, WheelJoints
from formation_ros.nodes import intra
from formation_ros.nodes.usage import help_requested, print_help
from formation_ros.params import (declare_bool, declare_string, ParameterError,
                                  reject_unknown_overrides)

# SPEC QoS: reliable, keep-last; deep enough that lockstep and the recorder never drop a sample.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
# The start-up barrier: each node announces its name once its inputs are matched.
READY_TOPIC = '/formation/ready'
READY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Whoever listens to the barrier must keep every node's announcement, even when they come at once.
READY_LISTENER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
# realtime: the orchestrator publishes here the time it released the barrier (rosgraph_msgs/Clock).
START_TOPIC = '/formation/start'
# The obstacles node publishes the obstacles here (visualization_msgs/MarkerArray).
OBSTACLES_TOPIC = '/formation/obstacles'
# The recorder reports here the stamp up to which it has written every topic.
PROGRESS_TOPIC = '/formation/recorded'
_READY_POLL = 0.02  # [s] steady time between checks of the subscriptions' matches
_SPIN_TIMEOUT = 0.1  # [s]
_FIRST_REMINDER = 2.0  # [s] after the 'waiting for' line; each reminder doubles the wait ...
_LONGEST_REMINDER = 60.0  # [s] ... up to this
_CODE_GENERATOR = 'rosidl_generator_py.generate_py_impl'  # what that package imports if it can
EXECUTOR_ENV = 'FORMATION_EXECUTOR'


def scan_qos(lockstep: bool) -> QoSProfile:
    """The QoS of `scan` subscriptions: reliable in lockstep, sensor-data in realtime.

    Lockstep may lose no scan; realtime takes sensor-data (best effort, which also matches a
    reliable publisher), as real lidars publish.
    """
    return STATE_QOS if lockstep else qos_profile_sensor_data


def robot_name(node: Node) -> str:
    """The robot a node belongs to: its namespace without slashes ('' in the root namespace)."""
    return node.get_namespace().strip('/').replace('/', '_')


def declare_common(node: Node) -> tuple[bool, Frames, WheelJoints]:
    """Parameters every node has: lockstep, frames and wheel joint names."""
    lockstep = declare_bool(node, 'lockstep', False,
                            'Lockstep simulation: join inputs by stamp, step on /clock '
                            '(requires use_sim_time).')
    if lockstep and not node.get_parameter('use_sim_time').value:
        raise ParameterError('lockstep: requires use_sim_time:=true')
    if lockstep:
        follow_lockstep_instants(node)
    robot = robot_name(node)
    world = declare_string(node, 'world_frame', 'world', 'Frame of poses (odom header).')
    base = declare_string(node, 'base_frame', f'{robot}/base_link' if robot else 'base_link',
                          'Child frame of odometry: the rear-axle midpoint.')
    joints = WheelJoints(
        declare_string(node, 'left_joint', 'left_wheel_joint', 'Left wheel joint name.'),
        declare_string(node, 'right_joint', 'right_wheel_joint', 'Right wheel joint name.'))
    return lockstep, Frames(world, base), joints


def follow_lockstep_instants(node: Node) -> None:
    """lockstep: the node's sim-time clock follows the instants it handles (see set_sim_time).

    rclpy gives each node with use_sim_time a /clock subscription of its own, only to set its
    clock. In lockstep every node learns each instant anyway (a plant from /clock, a controller
    or sensor from its odometry, which carries the instant), so it sets its clock there and that
    subscription goes: one /clock delivery less per node and step, each across a process
    boundary with one process per node.
    """
    node._time_source.detach_node()  # rclpy offers no public accessor of a node's time source


def set_sim_time(node: Node, stamp_ns: int) -> None:
    """lockstep: the node's clock reads the instant stamp_ns from now on."""
    node.get_clock().set_ros_time_override(Time(nanoseconds=stamp_ns,
                                                clock_type=ClockType.ROS_TIME))


def now_ns(node: Node) -> int:
    """The node's clock [ns]: its ROS time, read without building a Time where it can be.

    Without an active sim time a ROS-time clock reads the system clock, as time.time_ns() does
    (CLOCK_REALTIME); 2.5 µs against 13 µs for Clock.now() here, which the realtime hot paths
    call a few dozen times per sampling instant.
    """
    clock = node.get_clock()
    return clock.now().nanoseconds if clock.ros_time_is_active else time.time_ns()


def finish_setup(node: Node, optional: Sequence[str] = (),
                 awaiting: Callable[[], list[str]] | None = None) -> None:
    """End of a node's constructor: refuse unknown parameters, then join the start-up barrier.

    `optional` topics may have no publisher (the barrier does not wait for them); `awaiting`
    returns the topics whose first message the node still waits for (the barrier waits for them).
    """
    reject_unknown_overrides(node)
    ReadyAnnouncer(node, optional, awaiting)
    process = intra.of(node)
    topics = [sub.topic_name for sub in node.subscriptions]
    topics = ', '.join(topic for topic in topics + (process.topics_of(node) if process else [])
                       if topic != '/clock')
    node.get_logger().info(f'waiting for {topics}')


class Reminder:
    """When to remind that a node still waits: after 2, 4, 8, ... s, then every 60 s."""

    def __init__(self) -> None:
        self.next = _FIRST_REMINDER  # [s] of waiting

    def due(self, waited: float) -> bool:
        """Whether a reminder is due after `waited` seconds; if so, the next one is scheduled."""
        if waited < self.next:
            return False
        self.next += min(self.next, _LONGEST_REMINDER)
        return True


class ReadyAnnouncer:
    """Publishes the node's name on /formation/ready once every subscription has a publisher.

    And, with `awaiting`, once that returns no topic (e.g. a realtime controller's first
    odometry). The orchestrator starts the run only when every node it started has announced.
    """

    def __init__(self, node: Node, optional: Sequence[str] = (),
                 awaiting: Callable[[], list[str]] | None = None) -> None:
        self._node = node
        self._optional = set(optional)
        self._awaiting = awaiting or list
        self._since = time.monotonic()
        self._reminder = Reminder()
        self._publisher = node.create_publisher(String, READY_TOPIC, READY_QOS)
        self._timer = node.create_timer(_READY_POLL, self._check,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _check(self) -> None:
        lockstep = self._node.get_parameter('lockstep').value
        subscriptions = [sub for sub in intra.dds_subscriptions(self._node)
                         if sub.topic_name not in self._optional
                         and (sub.topic_name != '/clock' or lockstep)]
        unmatched = sorted({sub.topic_name for sub in subscriptions
                            if sub.get_publisher_count() == 0})
        silent = [] if unmatched else self._awaiting()
        if unmatched or silent:
            waited = time.monotonic() - self._since
            if self._reminder.due(waited):
                what = (f'still no publisher on {", ".join(unmatched)}' if unmatched
                        else f'still no message on {", ".join(silent)}')
                self._node.get_logger().info(f'{what} after {waited:.0f} s')
        else:
            self._publisher.publish(String(data=self._node.get_fully_qualified_name()))
            self._timer.cancel()
            self._node.destroy_timer(self._timer)


def make_executor(context: Context | None = None) -> Executor:
    """The executor named by $FORMATION_EXECUTOR: 'events' (default) or 'single'.

    rclpy's EventsExecutor costs several times less CPU per message; in this rclpy build it must
    be spun with a timeout (spin_forever below), and SingleThreadedExecutor remains the fallback.
    """
    choice = os.environ.get(EXECUTOR_ENV, 'events')
    if choice == 'events':
        return EventsExecutor(context=context)
    if choice == 'single':
        return SingleThreadedExecutor(context=context)
    raise ParameterError(f"{EXECUTOR_ENV}: unknown executor '{choice}'; expected events or "
                         'single')


def spin_forever(executor: Executor, process: intra.IntraProcess,
                 stop: Callable[[], bool]) -> None:
    """Spin until stop() or the context shuts down (with a timeout: see make_executor)."""
    while rclpy.ok() and not stop():
        process.spin_once(executor, _SPIN_TIMEOUT)


@contextmanager
def signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block ends, then act on the first one that came.

    For work that a signal must not cut short, such as the writing of a bag's summary. Python
    handles signals in the main thread only, and cannot put back a handler that it did not
    install: in those cases the block runs unguarded.
    """
    previous = {signum: signal.getsignal(signum) for signum in entry.STOP_SIGNALS}
    if threading.current_thread() is not threading.main_thread() or None in previous.values():
        yield
        return
    held: list[int] = []
    for signum in entry.STOP_SIGNALS:
        signal.signal(signum, lambda received, _frame: held.append(received))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if held:
            signal.raise_signal(held[0])


def import_type_support_without_generator() -> None:
    """Import rosidl_generator_py, through which messages load their C type support, alone.

    Importing that package also imports the Python code generator (rosidl_parser, lark, empy)
    when it can: 65-140 ms of CPU in every process, for code that runs only when a package is
    built (docs/benchmarks.md). Called before a process makes its first node, this makes that
    one import fail, which the package expects; the generator stays importable afterwards.
    """
    if 'rosidl_generator_py' in sys.modules:
        return
    sys.modules[_CODE_GENERATOR] = None  # an import of a module set to None fails
    try:
        import rosidl_generator_py  # noqa: F401
    finally:
        del sys.modules[_CODE_GENERATOR]


def skip_collection_at_exit() -> None:
    """Leave every object out of the cyclic collections the interpreter runs as it exits.

    Those collections walk the objects of rclpy, numpy and the message modules: measured, half
    of a node's 0.25 s from its stop to its exit, and with a process per node on 2 cores they
    made the stop of a whole graph take ~2 s (docs/benchmarks.md). Called once the nodes are
    destroyed and the context shut down; the memory goes back to the system with the process.
    """
    gc.freeze()


def run_node(factory: Callable[..., Node], args: Sequence[str] | None = None) -> int:
    """Initialise rclpy, spin one node, clean up; 2 when a parameter is refused.

    `--help` (before any --ros-args) prints what the node does, its topics and its parameters.
    """
    executable = Path(sys.argv[0]).name
    if help_requested(args):
        return print_help(executable, factory)
    return run_nodes([(executable, factory)], args)


def run_nodes(factories: Sequence[tuple[str, Callable[[], Node]]],
              args: Sequence[str] | None = None) -> int:
    """Initialise rclpy, spin the named nodes on one executor, clean up.

    Messages between the nodes are delivered in-process (see intra). Returns 2 when a node
    refuses a parameter (printed with its name); the nodes already made are destroyed then too.
    A first SIGINT or SIGTERM (see formation_ros.entry) stops the set-up after its current step,
    or the spin between two callbacks, then the nodes are destroyed: exit code 0. rclpy's own
    handlers (not installed) would shut the context down inside the handler, i.e. in the middle
    of whatever callback runs, whose next publish then fails ('publisher's context is invalid'),
    which EventsExecutor reports as a FATAL exception.
    """
    stop = entry.hold()
    import_type_support_without_generator()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    nodes: list[Node] = []
    executor = None
    try:
        process = intra.enable(rclpy.get_default_context())
        for name, factory in factories:
            if stop():
                return 0
            try:
                nodes.append(factory())
            except (ParameterError, ParameterException) as error:
                print(f'{name}: refused: {error}', file=sys.stderr)
                return 2
        process.connect()
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        spin_forever(executor, process, stop)
    except ExternalShutdownException:
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        skip_collection_at_exit()
    return 0
