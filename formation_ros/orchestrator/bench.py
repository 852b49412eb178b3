"""`formation bench`: lockstep speed of a team per layout, against the pure-core floor.

Layouts: `core` (the scenario stepped by core.team in one loop, no middleware: the floor), and the
run layouts `composed` (every node in one process and executor), `robot` (one process per robot)
and `node` (one process per node), recording on. Teams: the scenario given (default the installed
config/wedge.yaml), or with `--robots N ...` teams of N robots generated from it: its leader and
reference, a wedge of followers at its first follower's slot, further followers in columns behind
the wedge's robots (generated_team), each starting in its slot. Figures are medians over the
repeats: real-time factor, CPU per step (every process of the run, from the clock's start), wall
time per step (median, and p50 / p99 of the single instants), resident memory of all the run's
processes at its end; start-up is excluded throughout. `x core` is a graph run's wall time per step
over the core's, timed just before that run: the middleware's cost, which the machine's speed of
the hour moves less than the RTF. The core row has no percentiles, RSS or `x core`. Every row also
has the share of the machine's CPU time the hypervisor stole during its runs (start-up included;
/proc/stat), the first thing to look at when figures differ between two days on the same machine.

`--realtime` runs the team in realtime instead and reports, per layout, the timing of the
sampling instants read back from the bag (report.timing): period jitter, command latency, missed
(at the plant), late (at the recorder) and skipped instants; and, as the machine's speed at the
time, the core step of the same team timed just before the run (`core ms`: a realtime run's CPU
share and timing scale with it).
"""

import argparse
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
import json
import math
from pathlib import Path
import signal
import statistics
import sys
import tempfile
import time
from typing import Callable, Iterable, Iterator, TypeVar

import numpy as np
from rosbags.rosbag2 import Reader

from formation_ros import entry
from formation_ros.bag.definitions import type_definition
from formation_ros.bag.writer import BagWriter
from formation_ros.core.formation import Slot, target_point
from formation_ros.core.geometry import RobotState
from formation_ros.core.team import TeamSimulation
from formation_ros.drawing import Drawing, drawn_topics, RobotView, SceneParams, TfDeriver
from formation_ros.orchestrator import layouts
from formation_ros.orchestrator.graph import check_process_limit
from formation_ros.orchestrator.options import BENCH_LAYOUTS, Timeouts
from formation_ros.orchestrator.results import (RunFailure, RunInterrupted, RunOptions, RunResult,
                                                RunSetupError)
from formation_ros.report.timing import realtime_timing
from formation_ros.resources import config_file
from formation_ros.scenario.model import load_scenario, parse_scenario, Scenario
from formation_ros.topics import OBSTACLES, TF

# The benchmark times steady stepping: start-up may take long (40+ processes on 2 cores).
TIMEOUTS = Timeouts(startup=300.0)
REFERENCE_DURATION = 5.0  # [s] simulated by the core before each graph run, as a yardstick
CHECK_STEPS = 100  # core instants between two looks for a stop (check_stop)
T = TypeVar('T')


@dataclass(frozen=True)
class Sample:
    """One timed run."""

    wall: float  # [s] from the first instant to the last
    cpu: float  # [s] of every process involved, stepping only (start-up excluded)
    steps: int
    step_walls: tuple[float, ...] = ()  # [s] per instant (graph layouts)
    rss_bytes: int = 0
    steal_percent: float = math.nan  # of the machine's CPU time, during the run
    core_step: float = math.nan  # [s] the core's wall time per step, timed just before
    startup: float = math.nan  # [s] until the start-up barrier completed (graph layouts)
    shutdown: float = math.nan  # [s] from the last instant to every process stopped


@dataclass(frozen=True)
class Figures:
    """Medians of one layout and team size."""

    layout: str
    robots: int
    steps: int
    real_time_factor: float
    wall_ms_per_step: float
    cpu_ms_per_step: float
    wall_ms_p50: float
    wall_ms_p99: float
    rss_mb: float
    messages: int = 0  # published per step
    failure: str = ''  # why the runs failed (then the figures are NaN)
    steal_percent: float = math.nan  # median over the runs
    core_ratio: float = math.nan  # median of each run's wall per step / its core_step
    startup_s: float = math.nan  # median, graph layouts: what each run costs on top of its steps
    shutdown_s: float = math.nan


WEDGE_SIZE = 5  # robots of a generated team's wedge: the leader and two chains of two


def generated_team(base: Scenario, robots: int) -> Scenario:
    """`robots` robots: base's leader and wedge, then columns behind the wedge's robots.

    The first WEDGE_SIZE robots are the wedge of config/wedge.yaml: followers alternating left
    and right in two chains of two at base's first follower's separation and ±bearing. Each
    further robot follows the last robot of a column, in turn behind each wedge robot, directly
    behind it (bearing 180°) at that separation. Short chains keep every body clear of the
    others through the leader's turn: longer chains amplify the errors down the chain until the
    tails drive through each other (two chains of 10 at 120° did in the wedge's turn).
    """
    if robots < 1:
        raise ValueError(f'--robots: needs at least 1 robot, got {robots}')
    data = dict(base.data)
    leader = next(item for item in data['robots'] if item['role'] == 'leader')
    sample = next(robot for robot in base.robots if robot.role == 'follower')
    d = sample.model.front_offset
    poses = {'robot1': RobotState(0.0, 0.0, 0.0)}
    team = [dict(leader, name='robot1', pose={'x': 0.0, 'y': 0.0, 'yaw_deg': 0.0})]
    columns = [['robot1']]  # a column per wedge robot, from its head
    for k in range(2, robots + 1):
        name = f'robot{k}'
        if k <= WEDGE_SIZE:
            ahead = 'robot1' if k <= 3 else f'robot{k - 2}'
            side = 1.0 if k % 2 == 0 else -1.0
            slot = Slot(sample.slot.separation, side * abs(sample.slot.bearing))
            columns.append([name])
        else:
            column = columns[(k - WEDGE_SIZE - 1) % len(columns)]
            ahead = column[-1]
            slot = Slot(sample.slot.separation, math.pi)
            column.append(name)
        front = target_point(poses[ahead], slot)
        poses[name] = RobotState(front[0] - d, front[1], 0.0)
        team.append({'name': name, 'role': 'follower', 'leader': ahead,
                     'separation': slot.separation, 'bearing_deg': math.degrees(slot.bearing),
                     'pose': {'x': front[0] - d, 'y': front[1], 'yaw_deg': 0.0}})
    data['robots'] = team
    data['name'] = f'{base.name}_{robots}'
    return parse_scenario(data, f'{base.source} ({robots} robots)')


def machine_cpu_ticks() -> tuple[int, int]:
    """The machine's CPU time so far: stolen by the hypervisor, and in all [clock ticks]."""
    try:
        with open('/proc/stat') as stat:
            fields = [int(value) for value in stat.readline().split()[1:9]]
    except (OSError, ValueError):
        return 0, 0
    return fields[7], sum(fields)  # user nice system idle iowait irq softirq steal


def with_steal(run: Callable[[], T]) -> tuple[T, float]:
    """run()'s result and the share of the machine's CPU time stolen meanwhile [%].

    NaN when the run took less than one of /proc/stat's clock ticks: nothing was measured.
    """
    stolen, total = machine_cpu_ticks()
    result = run()
    stolen_after, total_after = machine_cpu_ticks()
    elapsed = total_after - total
    return result, 100 * (stolen_after - stolen) / elapsed if elapsed > 0 else math.nan


def check_stop() -> None:
    """Raise RunInterrupted once a signal asked the bench to stop (entry.hold)."""
    signum = entry.asked_signal()
    if signum is not None:
        raise RunInterrupted(f'stopped by {signal.Signals(signum).name}')


def step_core(simulation: TeamSimulation, steps: int) -> None:
    """Run `steps` instants of the pure core, looking for a stop every CHECK_STEPS."""
    for first in range(0, steps, CHECK_STEPS):
        check_stop()
        simulation.run(min(CHECK_STEPS, steps - first))


def time_core(scenario: Scenario) -> Sample:
    """The floor: the pure core steps the team (obstacles and lidars included) in one loop."""
    simulation = scenario.simulation()
    cpu, start = time.process_time(), time.perf_counter()
    _, steal = with_steal(lambda: step_core(simulation, scenario.steps))
    return Sample(time.perf_counter() - start, time.process_time() - cpu, scenario.steps,
                  steal_percent=steal)


def core_step(scenario: Scenario) -> float:
    """The core's wall time per step of the team [s], over its first REFERENCE_DURATION."""
    core = time_core(scenario.with_overrides(
        duration=min(scenario.duration, REFERENCE_DURATION)))
    return core.wall / core.steps


@dataclass(frozen=True)
class GraphChoices:
    """What `formation bench` was asked for its graph runs, beyond the layout."""

    record_at: str | None = None  # the robot and node layouts' (composed: the base always)
    window: int | None = None  # lockstep: instants in flight (default: the layout's)
    ignore_process_limit: bool = False  # start runs with more processes than process_limit()


def run_logged(scenario: Scenario, layout: str, run_dir: Path,
               choices: GraphChoices = GraphChoices()) -> RunResult:
    """A bench run of the graph, its log lines in <run_dir>/logs/orchestrator.log."""
    return layouts.run_logged(scenario, RunOptions(
        layout=layout, run_dir=run_dir, progress=False, timeouts=TIMEOUTS,
        record_at=None if layout == 'composed' else choices.record_at, window=choices.window,
        ignore_process_limit=choices.ignore_process_limit))


def time_graph(scenario: Scenario, layout: str, run_dir: Path,
               choices: GraphChoices = GraphChoices()) -> Sample:
    """One lockstep run of the node graph (start-up excluded from the wall time)."""
    reference = core_step(scenario)
    result, steal = with_steal(lambda: run_logged(scenario, layout, run_dir, choices))
    return Sample(result.wall_time, result.cpu_time, result.steps, result.step_walls,
                  result.rss_bytes, steal, reference, result.startup_time, result.shutdown_time)


def messages_per_step(scenario: Scenario) -> int:
    """Messages published each instant: every robot's SPEC topics, /clock, recorder progress."""
    per_robot = 5 * len(scenario.robots)  # odom, joint_states, wheel_torques, formation/*
    extras = len(scenario.lidar_robots()) + (1 if scenario.obstacles else 0)  # scan, markers
    extras += sum(robot.mode == 'nn' for robot in scenario.robots)  # formation/nn_weights
    return per_robot + extras + 2


def figures(layout: str, scenario: Scenario, samples: list[Sample]) -> Figures:
    wall = statistics.median(s.wall / s.steps for s in samples)
    cpu = statistics.median(s.cpu / s.steps for s in samples)
    walls = np.concatenate([s.step_walls for s in samples if s.step_walls] or [[math.nan]])
    return Figures(layout, len(scenario.robots), samples[0].steps, scenario.dt / wall,
                   1e3 * wall, 1e3 * cpu, 1e3 * float(np.percentile(walls, 50)),
                   1e3 * float(np.percentile(walls, 99)),
                   statistics.median(s.rss_bytes for s in samples) / 2 ** 20,
                   messages_per_step(scenario),
                   steal_percent=median_measured(s.steal_percent for s in samples),
                   core_ratio=statistics.median(s.wall / s.steps / s.core_step for s in samples),
                   startup_s=statistics.median(s.startup for s in samples),
                   shutdown_s=statistics.median(s.shutdown for s in samples))


DRAWING_REPEATS = 3  # replays of a bag through the drawing (the fastest counts)


def drawing_costs(scenario: Scenario, bag: Path, scratch: Path) -> tuple[float, float]:
    """CPU time per step [s] of the recorder's drawing of a lockstep bag: TF, and the scene.

    Replays the messages the recorder took, in their order, through drawing.Drawing and
    writes what it draws to a scratch bag, as the recorder does (the scene's live publish, at
    10 Hz, left out); TF is timed alone by a replay of the odometry only, the scene (its paths
    included) is the rest. The fastest of DRAWING_REPEATS replays each.
    """
    views = [RobotView(robot.name, robot.model.front_offset, robot.leader or '')
             for robot in scenario.robots]
    drawn = drawn_topics(views)
    with Reader(bag) as reader:
        messages = [(connection.topic, stamp, bytes(data))
                    for connection, stamp, data in reader.messages()
                    if connection.topic not in drawn]
    odometry = [message for message in messages if message[0].endswith('/odom')]
    scratch.mkdir(parents=True)
    replays = iter(range(2 * DRAWING_REPEATS))

    def drawing() -> Callable[[str, int, bytes], list]:
        whole = Drawing(views, 'world', SceneParams(body_radius=scenario.body_radius), True,
                        OBSTACLES.name)
        whole.expect(sorted({topic for topic, _, _ in messages}))
        return whole.take

    def tf_only() -> Callable[[str, int, bytes], list]:
        deriver = TfDeriver(views, 'world')
        return lambda topic, _, data: [(TF.name, TF.msgtype, deriver.transform(
            topic.split('/')[1], data), None)]

    def fastest(draw: Callable[[], Callable[[str, int, bytes], list]], taken: list) -> float:
        return min(replay_drawing(draw(), taken, scratch / str(next(replays)))
                   for _ in range(DRAWING_REPEATS)) / scenario.steps
    everything, tf = fastest(drawing, messages), fastest(tf_only, odometry)
    return tf, everything - tf


def replay_drawing(draw: Callable[[str, int, bytes], list], messages: list,
                   bag: Path) -> float:
    """CPU time [s] of drawing `messages` (topic, stamp, data) and writing it all to `bag`."""
    writer = BagWriter(bag)
    writer.open()
    connections: dict = {}
    cpu = time.process_time()
    for topic, stamp, data in messages:
        for drawn, msgtype, message, _ in draw(topic, stamp, data):
            if drawn not in connections:
                definition = type_definition(msgtype)
                connections[drawn] = writer.add_connection(
                    drawn, msgtype, msgdef=definition.msgdef, rihs01=definition.rihs01)
            writer.write(connections[drawn], stamp, message)
    cpu = time.process_time() - cpu
    writer.close()
    return cpu


def drawing_lines(teams: list[Scenario], rows: list[dict], runs: Path) -> Iterator[str]:
    """Per team, the drawing's CPU per step against the composed layout's (bags in `runs`)."""
    for scenario in teams:
        check_stop()
        composed = [row for row in rows if row['layout'] == 'composed'
                    and row['robots'] == len(scenario.robots) and not row['failure']]
        bag = runs / f'{scenario.name}_composed0' / 'bag'
        if not composed or not bag.is_dir():
            continue
        step = 1e-3 * composed[0]['cpu_ms_per_step']
        with tempfile.TemporaryDirectory(prefix='formation-drawing-') as scratch:
            tf, scene = drawing_costs(scenario, bag, Path(scratch) / 'bags')
        yield (f'{len(scenario.robots)} robots, what the recorder draws per step: TF '
               f'{1e6 * tf:.1f} us of CPU ({100 * tf / step:.1f} % of a composed step), '
               f'the scene and paths {1e6 * scene:.1f} us ({100 * scene / step:.1f} %)')


def median_measured(values: Iterable[float]) -> float:
    """The median of the values that are not NaN; NaN if none is."""
    measured = [value for value in values if not math.isnan(value)]
    return statistics.median(measured) if measured else math.nan


def table(rows: list[Figures]) -> str:
    """The lockstep figures; per robot and per published message from CPU per step."""
    lines = [f'{"layout":<10}{"robots":>7}{"steps":>7}{"RTF":>9}{"wall ms/step":>14}'
             f'{"CPU ms/step":>13}{"p50 ms":>9}{"p99 ms":>9}{"RSS MB":>9}'
             f'{"CPU ms/robot":>14}{"CPU us/msg":>12}{"steal %":>9}{"x core":>8}'
             f'{"start s":>9}{"stop s":>8}']
    lines += [f'{r.layout:<10}{r.robots:>7}  failed: {r.failure}' if r.failure
              else f'{r.layout:<10}{r.robots:>7}{r.steps:>7}{r.real_time_factor:>8.2f}x'
              f'{r.wall_ms_per_step:>14.3f}{r.cpu_ms_per_step:>13.3f}{r.wall_ms_p50:>9.3f}'
              f'{r.wall_ms_p99:>9.3f}{r.rss_mb:>9.1f}{r.cpu_ms_per_step / r.robots:>14.3f}'
              f'{1e3 * r.cpu_ms_per_step / r.messages if r.messages else math.nan:>12.1f}'
              f'{r.steal_percent:>9.1f}{r.core_ratio:>8.2f}{r.startup_s:>9.2f}'
              f'{r.shutdown_s:>8.2f}' for r in rows]
    return '\n'.join(lines)


def realtime_rows(scenario: Scenario, layouts: list[str], scratch: Path,
                  choices: GraphChoices = GraphChoices()) -> Iterator[dict]:
    """One realtime run per layout, one by one: its timing figures, CPU share and RSS."""
    for layout in layouts:
        run_dir = scratch / f'{scenario.name}_{layout}_realtime'
        reference = core_step(scenario)
        try:
            result, steal = with_steal(lambda: run_logged(
                scenario.with_overrides(clock='realtime'), layout, run_dir,
                replace(choices, record_at=choices.record_at or 'base')))
        except RunFailure as error:
            yield {'layout': layout, 'robots': len(scenario.robots),
                   'failure': first_line(error)}
            continue
        timing = realtime_timing(result.bag, scenario.dt, {
            robot.name: robot.plant_model.max_wheel_torque for robot in scenario.robots})
        show_progress(f'{scenario.name} {layout} realtime: done')
        yield {'layout': layout, **asdict(timing),
               'cpu_percent': 100 * result.cpu_time / result.wall_time,
               'rss_mb': result.rss_bytes / 2 ** 20, 'steal_percent': steal,
               'core_ms_per_step': 1e3 * reference, 'failure': ''}


def realtime_table(rows: list[dict]) -> str:
    lines = [f'{"layout":<10}{"robots":>7}{"instants":>9}{"jitter p50/p99/max ms":>23}'
             f'{"latency p50/p99/max ms":>24}{"missed":>7}{"late":>6}{"skipped":>8}{"CPU %":>7}'
             f'{"RSS MB":>8}{"steal %":>9}{"core ms":>9}']
    lines += [f'{r["layout"]:<10}{r["robots"]:>7}  failed: {r["failure"]}' if r['failure']
              else f'{r["layout"]:<10}{r["robots"]:>7}{r["instants"]:>9}'
              f'{r["jitter_ms_p50"]:>9.3f}/{r["jitter_ms_p99"]:.3f}/{r["jitter_ms_max"]:.2f}'
              f'{r["latency_ms_p50"]:>10.3f}/{r["latency_ms_p99"]:.3f}/{r["latency_ms_max"]:.2f}'
              f'{r["missed"]:>7}{r["late"]:>6}{r["skipped"]:>8}{r["cpu_percent"]:>7.0f}'
              f'{r["rss_mb"]:>8.1f}{r["steal_percent"]:>9.1f}{r["core_ms_per_step"]:>9.3f}'
              for r in rows]
    return '\n'.join(lines)


def lockstep_rows(teams: list[Scenario], layouts: list[str], repeats: int,
                  scratch: Path, choices: GraphChoices = GraphChoices()) -> Iterator[Figures]:
    """The figures of every team and layout (medians over the repeats), one by one."""
    for scenario in teams:
        for layout in layouts:
            try:
                samples = [time_core(scenario) if layout == 'core' else time_graph(
                    scenario, layout, scratch / f'{scenario.name}_{layout}{repeat}', choices)
                    for repeat in range(repeats)]
            except RunFailure as error:
                yield Figures(layout, len(scenario.robots), scenario.steps, *(math.nan,) * 6,
                              messages_per_step(scenario), first_line(error))
                continue
            show_progress(f'{scenario.name} {layout}: done')
            yield figures(layout, scenario, samples)


def show_progress(text: str) -> None:
    """One progress line on stderr, rewritten in place on a terminal."""
    end = '\r' if sys.stderr.isatty() else '\n'
    print(f'\x1b[2K{text}' if end == '\r' else text, end=end, file=sys.stderr, flush=True)


def first_line(error: Exception) -> str:
    return str(error).splitlines()[0][:200]


def without_nan(row: dict) -> dict:
    """A JSON-ready row: NaN as null."""
    return {key: None if isinstance(value, float) and math.isnan(value) else value
            for key, value in row.items()}


@contextmanager
def run_directories(out: Path | None) -> Iterator[str]:
    """Where the runs' directories go: `out` (kept), else a temporary directory."""
    if out is None:
        with tempfile.TemporaryDirectory(prefix='formation-bench-') as scratch:
            yield scratch
        return
    out.mkdir(parents=True, exist_ok=True)
    yield str(out)


def bench_command(args: argparse.Namespace) -> int:
    """Run the benchmark and print (and optionally save) its table."""
    if args.realtime and args.lockstep_window is not None:
        raise RunSetupError('--lockstep-window: how far the lockstep clock may lead; --realtime '
                            'runs have no such clock')
    path = args.scenario or config_file('wedge.yaml')
    base = load_scenario(path).with_overrides(duration=args.duration, clock='lockstep')
    teams = [generated_team(base, n) for n in args.robots] if args.robots else [base]
    layouts = [layout for layout in BENCH_LAYOUTS if layout in args.layouts]
    if not args.ignore_process_limit:  # before any run, not after the first layouts'
        for scenario in teams:
            for layout in layouts:
                if layout != 'core':
                    check_process_limit(scenario, layout)
    choices = GraphChoices(args.record_at, args.lockstep_window, args.ignore_process_limit)
    entry.hold()  # a first signal stops the bench at its next look, the rows so far printed
    rows: list[dict] = []
    with run_directories(args.out) as scratch:
        try:
            if args.realtime:
                graph = [layout for layout in layouts if layout != 'core']
                for scenario in teams:
                    rows.extend(realtime_rows(scenario, graph, Path(scratch), choices))
            else:
                rows.extend(asdict(row) for row in lockstep_rows(
                    teams, layouts, args.repeats, Path(scratch), choices))
        finally:
            print_rows(base, args, rows)
        if not args.realtime:
            for line in drawing_lines(teams, rows, Path(scratch)):
                print(line)
    check_stop()  # one that came while the last figures were made
    return 0


def print_rows(base: Scenario, args: argparse.Namespace, rows: list[dict]) -> None:
    """The bench's table of `rows` (all of them, or those done when it was stopped), its JSON."""
    if rows and args.realtime:
        print(f'{base.name}, realtime, dt = {base.dt:g} s, {args.duration:g} s per run, '
              'recording on')
        print(realtime_table(rows))
    elif rows:
        print(f'{base.name}, lockstep, dt = {base.dt:g} s, {args.duration:g} s simulated, '
              f'recording on, median of {args.repeats}')
        print(table([Figures(**row) for row in rows]))
    if args.json:
        args.json.write_text(json.dumps([without_nan(row) for row in rows], indent=2))
    return 0
