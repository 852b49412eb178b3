"""The orchestrator's own node: start-up barrier, the lockstep clock, and what the robots report.

lockstep (SPEC): /clock steps by dt; instant t_k+1 is published only once every controller's
formation/state of t_k is in (each controller publishes it after its wheel_torques). When nothing
answers for `resend_after` seconds the instant is re-sent (nodes re-publish what they cached);
after `step_timeout` the run fails naming the robots that did not answer. When a recorder runs,
the clock also waits while it lags more than RECORDER_WINDOW instants behind.
realtime: no clock (and no /clock publisher); when the barrier is complete the driver publishes
the wall-clock time on /formation/start, from which the controllers' reference time runs, and the
run lasts `duration` seconds of wall time. Each controller reports the stale odometry samples it
dropped on formation/dropped, and each gap in its inputs that it braked for on formation/stale.
"""

from collections import Counter
from functools import partial
import time
from typing import Protocol

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import TimeReference
from std_msgs.msg import String, UInt64

from formation_ros.conversions import ns_from_time
from formation_ros.core.geometry import RobotState
from formation_ros.nodes import intra
from formation_ros.nodes.qos import qos_of, READY_LISTENER_QOS
from formation_ros.orchestrator.options import Timeouts
from formation_ros.orchestrator.results import RunFailure
from formation_ros.topics import (CLOCK, DROPPED, FORMATION_STATE, FORMATION_TARGET, READY,
                                  RECORDED, STALE, START, STATE)
from formation_ros.wire import decode_clock, decode_odometry, decode_pose_stamped, encode_clock


# How many instants the recorder may lag behind the clock: half of what the topics' queues
# keep, so that lockstep never loses a sample.
RECORDER_WINDOW = STATE.depth // 2
# [s] between the driver's reads of the ROS graph for a node of the run that exists twice (a
# robot's host started twice by hand: it silently doubled every message of its topics)
TWINS_PERIOD = 1.0
# [s] realtime: a controller whose formation/state has not come for this long when the run ends
# fails it (its host, node or odometry stopped; with hosts elsewhere or an external plant the run
# has no process whose exit would say so)
SILENT_AT_END = 1.0
# realtime: states of two robots count as of one instant when their stamps are this many
# sampling periods apart at most (each robot's host samples on its own timer)
PAIRING_PERIODS = 1.5


class Reports(Protocol):
    """Where the driver sends what the robots report."""

    def on_states(self, stamp: int, states: dict[str, RobotState], reported: list[str]) -> None:
        """Every robot's latest state; `reported` are the robots that reported at `stamp`."""

    def on_target(self, robot: str, stamp: int, target: tuple[float, float, float]) -> None:
        """A leader's reference cart pose (its formation/target) at `stamp`."""


class Driver(Node):
    """Watches the barrier and the controllers' formation/state; drives /clock in lockstep."""

    def __init__(self, expected_nodes: list[str], controllers: list[str], leaders: list[str],
                 clock_readers: int, dt_ns: int, steps: int, lockstep: bool, reports: Reports,
                 timeouts: Timeouts = Timeouts(), recorder: bool = False, window: int = 1,
                 **node_options: object) -> None:
        super().__init__('orchestrator', namespace='/formation', **node_options)
        self.expected = set(expected_nodes)
        self.controllers = controllers
        self.clock_readers = clock_readers  # lockstep: /clock subscribers to wait for
        self.dt_ns = dt_ns
        self.steps = steps
        self.lockstep = lockstep
        self.reports = reports
        self.timeouts = timeouts
        self.ready: set[str] = set()
        self.created = time.monotonic()
        self.looked_for_twins = self.created  # when the graph was last read for nodes run twice
        self.started: float | None = None
        self.index = 0  # lockstep: the oldest instant not answered by every controller
        self.window = window  # lockstep: instants in flight at once (see advance)
        self.published = -1  # lockstep: the latest instant published on /clock
        self.answers: dict[int, dict[str, RobotState]] = {}  # instant -> robot -> its state
        self.answered_at: list[float] = []  # lockstep: monotonic time each instant completed
        self.latest: dict[str, tuple[int, RobotState]] = {}  # realtime: stamp and state
        self.heard: dict[str, float] = {}  # realtime: monotonic time of each one's latest state
        self.last_progress = time.monotonic()
        self.resent = False
        self.recorder = recorder
        self.recorded = -1  # stamp up to which the recorder has written every topic
        self.waiting_for_recorder = False
        self.dropped: dict[str, int] = {}  # realtime: stale odometry samples each dropped
        # realtime: per robot, each gap in its inputs (from, to [ns, wall clock], input)
        self.stale: dict[str, list[tuple[int, int, str]]] = {}
        self.start_ns = 0  # realtime: the wall-clock time of the start [ns]
        if lockstep:
            self.clock_pub = intra.create_publisher(self, Clock, CLOCK.name, qos_of(CLOCK))
        else:
            self.start_pub = self.create_publisher(Clock, START.name, qos_of(START))
            self.dropped = dict.fromkeys(controllers, 0)
            self.stale = {robot: [] for robot in controllers}
            for robot in controllers:
                self.create_subscription(UInt64, f'/{robot}/{DROPPED.name}',
                                         partial(self.on_dropped, robot), qos_of(DROPPED))
                self.create_subscription(TimeReference, f'/{robot}/{STALE.name}',
                                         partial(self.on_stale, robot), qos_of(STALE))
        if recorder:
            intra.create_subscription(self, Clock, RECORDED.name, self.on_recorded,
                                      qos_of(RECORDED))
        self.create_subscription(String, READY.name, self.on_ready, READY_LISTENER_QOS)
        for robot in controllers:
            intra.create_subscription(self, Odometry, f'/{robot}/{FORMATION_STATE.name}',
                                      partial(self.on_state, robot), qos_of(FORMATION_STATE))
        for robot in leaders:
            intra.create_subscription(self, PoseStamped, f'/{robot}/{FORMATION_TARGET.name}',
                                      partial(self.on_target, robot), qos_of(FORMATION_TARGET))

    @property
    def done(self) -> bool:
        if self.started is None:
            return False
        if self.lockstep:
            return self.index >= self.steps and (
                not self.recorder or self.recorded >= (self.steps - 1) * self.dt_ns)
        return time.monotonic() - self.started >= self.steps * self.dt_ns * 1e-9

    @property
    def sim_time(self) -> float:
        """Seconds of the run done so far (sim time in lockstep, wall time in realtime)."""
        if self.started is None:
            return 0.0
        if self.lockstep:
            return self.index * self.dt_ns * 1e-9
        return time.monotonic() - self.started

    def on_ready(self, msg: String) -> None:
        self.ready.add(msg.data)

    def on_state(self, robot: str, data: bytes) -> None:
        stamp, state = decode_odometry(data)
        if not self.lockstep:
            if self.started is not None:
                self.latest[robot] = (stamp, state)
                self.heard[robot] = time.monotonic()
                self.reports.on_states(stamp, self.states_near(stamp), [robot])
            return
        instant, offset = divmod(stamp, self.dt_ns)
        if self.started is None or offset or not self.index <= instant <= self.published:
            return
        self.answers.setdefault(instant, {})[robot] = state
        completed = []
        while len(self.answers.get(self.index, ())) == len(self.controllers):
            completed.append((self.index, self.answers.pop(self.index)))
            self.index += 1
            self.last_progress = time.monotonic()
            self.answered_at.append(self.last_progress)
            self.resent = False
        if completed:
            self.advance()  # first: the robots step on while the instants answered report
        for instant, answers in completed:
            self.reports.on_states(instant * self.dt_ns, answers, self.controllers)

    def advance(self) -> None:
        """Publish the next instants, unless the recorder is too far behind (then wait for it).

        Up to `window` instants are in flight: t_k+w is published once every controller has
        answered t_k (window 1: t_k+1 once all of t_k is in). The first instant is answered
        alone: a message sent before its publisher had matched a reader is lost, and only the
        oldest instant unanswered is re-sent (see poll); the recorder, too, must have every
        topic of the first instant before the second is published.
        """
        lag = max(self.index - RECORDER_WINDOW, 0)
        self.waiting_for_recorder = self.recorder and self.recorded < lag * self.dt_ns
        if self.waiting_for_recorder:
            return
        last = min(self.index + self.window - 1 if self.index else 0, self.steps - 1)
        while self.published < last:
            self.publish_clock(self.published + 1)

    def on_recorded(self, data: bytes) -> None:
        self.recorded = decode_clock(data)
        self.last_progress = time.monotonic()
        if self.waiting_for_recorder:
            self.advance()

    def on_dropped(self, robot: str, msg: UInt64) -> None:
        self.dropped[robot] = msg.data

    def on_stale(self, robot: str, msg: TimeReference) -> None:
        self.stale[robot].append((ns_from_time(msg.time_ref), ns_from_time(msg.header.stamp),
                                  msg.source))

    def stale_inputs(self) -> dict[str, list[tuple[float, float, str]]]:
        """realtime: per robot, its input gaps as (from, to [s since the start], input)."""
        return {robot: [((start - self.start_ns) * 1e-9, (end - self.start_ns) * 1e-9, what)
                        for start, end, what in gaps] for robot, gaps in self.stale.items()}

    def on_target(self, robot: str, data: bytes) -> None:
        if self.started is not None:
            self.reports.on_target(robot, *decode_pose_stamped(data))

    def publish_clock(self, index: int) -> None:
        """Publish instant `index`."""
        self.clock_pub.publish(encode_clock(index * self.dt_ns))
        self.published = max(self.published, index)

    def poll(self) -> None:
        """Start once the barrier is complete; enforce the timeouts. Raises RunFailure."""
        now = time.monotonic()
        if now - self.looked_for_twins >= TWINS_PERIOD:
            self.looked_for_twins = now
            if twice := self.nodes_run_twice():
                raise RunFailure(f'{", ".join(twice)} run twice (a robot host or node started '
                                 'twice?): their topics would carry both', tuple(twice))
        if self.started is None:
            if self.barrier_complete():
                self.started = now
                self.last_progress = now
                if self.lockstep:
                    self.publish_clock(0)
                else:
                    self.start_ns = time.time_ns()
                    self.start_pub.publish(encode_clock(self.start_ns))
            elif now - self.created > self.timeouts.startup:
                missing = tuple(sorted(self.expected - self.ready))
                raise RunFailure(f'start-up: {", ".join(missing) or self.clock_reach()} not '
                                 f'ready after {self.timeouts.startup:g} s (inputs unmatched)',
                                 missing)
            return
        if not self.lockstep:
            return
        waited = now - self.last_progress
        if waited > self.timeouts.step:
            if self.waiting_for_recorder or self.index >= self.steps:
                raise RunFailure(f'lockstep: the recorder wrote nothing after t = '
                                 f'{self.recorded * 1e-9:.3f} s for {self.timeouts.step:g} s')
            silent = [robot for robot in self.controllers
                      if robot not in self.answers.get(self.index, ())]
            raise RunFailure(f'lockstep: no formation/state from {", ".join(silent)} for '
                             f't = {self.sim_time:.3f} s within {self.timeouts.step:g} s')
        first_unrecorded = self.recorder and self.recorded < 0 < self.index
        if first_unrecorded and waited > self.timeouts.resend_after and not self.resent:
            self.resent = True
            self.get_logger().warning('the recorder lacks topics of the first instant after '
                                      f'{waited:.1f} s: re-sending it')
            self.publish_clock(0)
        if self.waiting_for_recorder or self.index >= self.steps:
            return
        if waited > self.timeouts.resend_after and not self.resent:
            self.resent = True
            self.get_logger().warning(f'instant {self.sim_time:.3f} s unanswered after '
                                      f'{waited:.1f} s: re-sending it')
            self.publish_clock(self.index)

    def states_near(self, stamp: int) -> dict[str, RobotState]:
        """realtime: the latest state of each robot stamped within PAIRING_PERIODS dt of `stamp`.

        A robot's latest state may be much older than another's newest: after a gap in what
        reached this node (its link down, a burst of repairs), paired with it, it made errors
        that were not there (0.5 m after a 1.5 s cut of the base station's link).
        """
        window = PAIRING_PERIODS * self.dt_ns
        return {robot: state for robot, (at, state) in self.latest.items()
                if abs(at - stamp) <= window}

    def check_heard_at_end(self) -> None:
        """realtime: raise RunFailure naming the controllers silent for SILENT_AT_END s."""
        if self.lockstep or self.started is None:
            return
        now = time.monotonic()
        silent = {robot: now - self.heard.get(robot, self.started) for robot in self.controllers
                  if now - self.heard.get(robot, self.started) > SILENT_AT_END}
        if silent:
            gaps = ', '.join(f'{robot} for {gap:.1f} s' for robot, gap in silent.items())
            raise RunFailure(f'realtime: no formation/state at the end of the run from {gaps} '
                             '(its host, controller or odometry stopped)',
                             tuple(f'/{robot}' for robot in silent))

    def nodes_run_twice(self) -> list[str]:
        """The run's nodes that the ROS graph holds more than once."""
        names = Counter(f'{namespace.rstrip("/")}/{name}'
                        for name, namespace in self.get_node_names_and_namespaces())
        return sorted(node for node in self.expected if names[node] > 1)

    def clock_reach(self) -> str:
        """lockstep: how many of the /clock subscribers the clock reaches."""
        return (f'the clock subscribers (/clock reaches {self.clock_pub.get_subscription_count()} '
                f'of {self.clock_readers}: every plant, external ones too, the recorder, the '
                'obstacles node)' if self.lockstep else "the orchestrator's subscriptions")

    def barrier_complete(self) -> bool:
        """Every node announced; lockstep: the clock reaches every plant, external ones too."""
        if not self.expected <= self.ready:
            return False
        subscribers_known = all(sub.get_publisher_count() > 0
                                for sub in intra.dds_subscriptions(self))
        return subscribers_known and (
            not self.lockstep or self.clock_pub.get_subscription_count() >= self.clock_readers)
