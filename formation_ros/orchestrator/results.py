"""What every layout of a run shares, without ROS: its options, errors, directory and result.

The graph layouts (orchestrator.run) and the core layout (orchestrator.core_run) fill the same
RunResult from the same ScenarioMetrics, so that their tables, summary.json and exit codes agree.
"""

from dataclasses import dataclass, field
import datetime
import json
from pathlib import Path
import signal
import threading
from typing import Mapping

import yaml

from formation_ros import entry
from formation_ros.core.contact import RobotClearance
from formation_ros.core.geometry import RobotState
from formation_ros.core.metrics import (ErrorStats, FollowerMetrics, FormationMetrics,
                                        leader_tracking_error, slot_errors)
from formation_ros.core.timing import seconds
from formation_ros.orchestrator.options import LiveOptions, Timeouts
from formation_ros.scenario.model import Scenario, SCENARIO_FILE


class RunFailure(RuntimeError):
    """The run cannot go on; the message says which node or robot and why."""

    def __init__(self, message: str, nodes: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.nodes = nodes  # fully qualified names of the nodes at fault, when known


class RunInterrupted(RuntimeError):
    """Ctrl-C, SIGTERM or a hang-up (SIGHUP) ended the run early."""


class RunSetupError(ValueError):
    """The run cannot start as asked (nothing was started)."""


@dataclass(frozen=True)
class RunOptions:
    """How to run a scenario."""

    layout: str = 'node'  # one of LAYOUTS
    run_dir: Path | None = None  # default: runs/<timestamp>_<name>
    record: bool = True
    bag: Path | None = None  # default: <run_dir>/bag
    domain_id: int | None = None
    network_discovery: bool = False
    timeouts: Timeouts = Timeouts()
    progress: bool = True
    ignore_process_limit: bool = False  # start more processes than processes.process_limit()
    live: LiveOptions | None = None  # the recorder serves the run to the Foxglove app
    netns: bool = False  # each robot's processes in a network namespace of their own (root)
    hosts_elsewhere: bool = False  # robot layout: print the robots' host commands, start none
    record_at: str | None = None  # base | hosts (options.RECORD_AT); default: parts.record_at
    window: int | None = None  # lockstep: instants in flight; default: options.DEFAULT_WINDOW


class ClearanceBatch:
    """RobotClearance.add of instants at which every robot reported, measured BATCH at a time.

    RobotClearance.add_all measures every pair of a batch in one array pass (the figures of add,
    instant by instant); lockstep instants are measured so.
    """

    BATCH = 200  # instants

    def __init__(self, clearance: RobotClearance) -> None:
        self.clearance = clearance
        self.pending: list[tuple[float, Mapping[str, RobotState]]] = []

    def add(self, t: float, states: Mapping[str, RobotState]) -> None:
        self.pending.append((t, dict(states)))  # the caller may reuse its dict
        if len(self.pending) >= self.BATCH:
            self.flush()

    def flush(self) -> None:
        """Measure the instants added so far, in their order."""
        instants, self.pending = self.pending, []
        self.clearance.add_all(instants)


@dataclass
class ScenarioMetrics:
    """Feeds the end-of-run table from what the controllers report (driver.Reports)."""

    scenario: Scenario
    metrics: FormationMetrics = field(init=False)
    history: list[tuple[int, dict[str, RobotState]]] = field(default_factory=list)
    start_stamp: int | None = None

    def __post_init__(self) -> None:
        self.metrics = FormationMetrics(self.scenario.transient,
                                        tolerance=self.scenario.tolerance,
                                        clearance=RobotClearance(self.scenario.bodies()))
        for robot in self.scenario.robots:  # the table lists robots in scenario order
            if robot.role == 'leader':
                self.metrics.leaders[robot.name] = ErrorStats()
            else:
                self.metrics.followers[robot.name] = FollowerMetrics()
        self.pending: dict[tuple[str, int], list] = {}  # (leader, stamp) -> [state, cart]
        self.slots = self.scenario.planned_slots()  # where the controllers move their slots
        self.clearances = ClearanceBatch(self.metrics.clearance)

    def on_states(self, stamp: int, states: dict[str, RobotState], reported: list[str]) -> None:
        if self.start_stamp is None:
            self.start_stamp = stamp
        if self.scenario.clock == 'lockstep':
            self.history.append((stamp, dict(states)))
        if set(self.metrics.clearance.bodies) <= set(reported):
            self.clearances.add(self.time(stamp), states)  # (every pair is measured)
        else:
            self.clearances.flush()
            self.metrics.clearance.add(self.time(stamp), states, reported)
        for name in reported:
            robot = self.scenario.robot(name)
            if robot.role == 'leader':
                self.join_leader(name, stamp, 0, states[name])
            elif robot.leader in states:
                t = self.time(stamp)
                self.metrics.add_follower(name, t, slot_errors(
                    states[robot.leader], states[name], self.slots[name](t),
                    robot.model.front_offset))

    def finish(self) -> FormationMetrics:
        """The metrics of every instant reported so far (the last clearances measured)."""
        self.clearances.flush()
        return self.metrics

    def on_target(self, robot: str, stamp: int, target: tuple[float, float, float]) -> None:
        self.join_leader(robot, stamp, 1, target)

    def join_leader(self, name: str, stamp: int, index: int, item: object) -> None:
        """A leader's state and cart pose of one stamp, in either order, give its error."""
        entry = self.pending.setdefault((name, stamp), [None, None])
        entry[index] = item
        if entry[0] is None or entry[1] is None or self.start_stamp is None:
            return
        del self.pending[(name, stamp)]
        for key in [key for key in self.pending if key[0] == name and key[1] < stamp]:
            del self.pending[key]
        self.metrics.add_leader(name, self.time(stamp), leader_tracking_error(
            entry[1], entry[0], self.scenario.robot(name).model.front_offset))

    def time(self, stamp: int) -> float:
        """Seconds since the first instant of the run."""
        return seconds(stamp - self.start_stamp)


@dataclass
class RunResult:
    """What a completed run measured."""

    scenario: Scenario
    metrics: FormationMetrics
    history: list[tuple[int, dict[str, RobotState]]]
    final_states: dict[str, RobotState]
    steps: int
    wall_time: float  # [s] from the clock's start to the last instant
    run_dir: Path
    bag: Path | None
    step_walls: tuple[float, ...] = ()  # [s] lockstep: wall time of each instant after the first
    rss_bytes: int = 0  # resident memory of every process of the run, at its end
    cpu_time: float = 0.0  # [s] CPU of every process of the run from the clock's start
    startup_time: float = 0.0  # [s] from the call to the start-up barrier's completion
    shutdown_time: float = 0.0  # [s] from the last instant to every process stopped
    dropped: dict[str, int] = field(default_factory=dict)  # realtime: stale odometry samples
    # realtime: per robot, the gaps in its inputs it braked for: (from, to [s], input)
    stale: dict[str, list[tuple[float, float, str]]] = field(default_factory=dict)
    links: dict[str, dict[str, float]] = field(default_factory=dict)  # netns: each robot's link
    layout: str = ''  # options.RUN_LAYOUTS
    window: int | None = None  # lockstep graph runs: the instants in flight (--lockstep-window)

    @property
    def real_time_factor(self) -> float:
        return self.steps * self.scenario.dt / self.wall_time if self.wall_time > 0 else 0.0

    def summary(self) -> dict:
        """JSON-ready summary: final poses (exact floats), metrics, timing."""
        return {'scenario': self.scenario.name, 'clock': self.scenario.clock,
                'layout': self.layout, 'lockstep_window': self.window, 'steps': self.steps,
                'wall_time_s': self.wall_time,
                'real_time_factor': self.real_time_factor, 'startup_s': self.startup_time,
                'shutdown_s': self.shutdown_time, 'stale_samples_dropped': self.dropped,
                'stale_inputs': {robot: [list(gap) for gap in gaps]
                                 for robot, gaps in self.stale.items()},
                'links': self.links,
                'final_states': {name: [s.x, s.y, s.yaw, s.v, s.w]
                                 for name, s in self.final_states.items()},
                'metrics': self.metrics.as_dict()}


class StopFlag:
    """Turns SIGINT, SIGTERM and SIGHUP into a flag the run loop checks.

    SIGHUP is a terminal's hang-up; under nohup it stays ignored (entry.taken_signals).

    Off the main thread (a Dask worker's task) no handler can be installed: there the flag only
    comes from a signal the main thread's handler passes on (none by default).
    """

    def __init__(self) -> None:
        self.signum: int | None = entry.asked_signal()  # one asked before this run: it stops
        main = threading.current_thread() is threading.main_thread()
        self.previous = {sig: signal.signal(sig, self.handle)
                         for sig in entry.taken_signals()} if main else {}

    def handle(self, signum: int, _frame: object) -> None:
        self.signum = signum
        entry.ask_stop(signum)  # so that a program running runs one after another stops too

    def check(self) -> None:
        """Raise RunInterrupted once a signal came."""
        if self.signum is not None:
            raise RunInterrupted(f'stopped by {signal.Signals(self.signum).name}')

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def default_run_dir(scenario: Scenario) -> Path:
    """runs/<UTC timestamp>_<scenario name> under the working directory."""
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%S.%fZ')
    return Path('runs') / f'{stamp}_{scenario.name}'


def check_run_dir(run_dir: Path) -> None:
    """Refuse a run directory that is a file or not empty.

    A run directory is new or an empty directory: one holding anything (an earlier run's
    summary, params, logs or bag) is never reused.
    """
    if run_dir.exists() and not run_dir.is_dir():
        raise RunSetupError(f'{run_dir}: exists and is not a directory (--run-dir)')
    try:
        held = sorted(item.name for item in run_dir.iterdir()) if run_dir.is_dir() else []
    except OSError as error:
        raise RunSetupError(f'{run_dir}: cannot read the run directory: '
                            f'{error.strerror or error}') from None
    if held:
        raise RunSetupError(f'{run_dir}: not empty ({", ".join(held[:5])}'
                            f'{", ..." if len(held) > 5 else ""}); a run directory is never '
                            'reused: give a new or empty --run-dir')


def make_run_dir(run_dir: Path) -> None:
    """Create the run directory (unless it exists, empty) and its params/ and logs/."""
    try:
        (run_dir / 'params').mkdir(parents=True)
        (run_dir / 'logs').mkdir()
    except OSError as error:
        raise RunSetupError(f'{run_dir}: cannot create the run directory: '
                            f'{error.strerror or error}') from None


def keep_scenario(bag: Path | None, scenario: Scenario) -> None:
    """Write the scenario into the bag directory once the recorder has made it (once).

    Written at the start of the run, so that a bag whose orchestrator was killed holds it too.
    """
    if bag is not None and bag.is_dir() and not (bag / SCENARIO_FILE).exists():
        (bag / SCENARIO_FILE).write_text(yaml.safe_dump(scenario.data, sort_keys=False))


def write_summary(result: RunResult) -> None:
    """<run dir>/summary.json of a completed run."""
    (result.run_dir / 'summary.json').write_text(json.dumps(result.summary(), indent=2))


def progress_line(scenario: Scenario, state: str, t: float, rtf: float) -> str:
    """The progress line of a run at sim time t [s]."""
    return (f'[{scenario.name}] {state}: t = {t:7.2f} / {scenario.duration:.2f} s '
            f'({100 * t / scenario.duration:3.0f} %), RTF {rtf:5.2f}x')
