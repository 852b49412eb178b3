"""What every formation_ros node shares at run time: its parameters, its clock, the main() shape.

The common parameters, the clock in lockstep, the executor and the signals; the start-up barrier
is nodes/barrier, the QoS profiles nodes/qos.
"""

from contextlib import contextmanager
import os
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Callable, Iterator, Sequence

import rclpy
from rclpy.clock import ClockType
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time

from formation_ros import entry
from formation_ros.conversions import Frames, WheelJoints
from formation_ros.nodes import intra, links
from formation_ros.nodes.usage import help_requested, print_help
from formation_ros.params import declare_bool, declare_string, ParameterError

_SPIN_TIMEOUT = 0.1  # [s]
_CODE_GENERATOR = 'rosidl_generator_py.generate_py_impl'  # what that package imports if it can
EXECUTOR_ENV = 'FORMATION_EXECUTOR'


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
    A first SIGINT or SIGTERM, or the orchestrator's death (SIGHUP; see formation_ros.entry),
    stops the set-up after its current step, or the spin between two callbacks, then the nodes
    are destroyed: exit code 0. rclpy's own
    handlers (not installed) would shut the context down inside the handler, i.e. in the middle
    of whatever callback runs, whose next publish then fails ('publisher's context is invalid'),
    which EventsExecutor reports as a FATAL exception.
    """
    stop = entry.hold()
    links.wait_for_links(stop, ', '.join(name for name, _ in factories))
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
        entry.skip_collection_at_exit()
    return 0
