"""`formation bench`: lockstep speed of a team per layout, against the pure-core floor.

Layouts: `core` (the scenario stepped by core.team in one loop, no middleware: the floor),
`composed` (every node in one process and executor) and `processes` (one process per node),
recording on. Teams: the scenario given (default the installed config/wedge.yaml), or with
`--robots N ...` teams of N robots generated from it: its leader and reference, followers in two
chains at its first follower's separation and ±bearing, each starting in its slot. Figures are
medians over the repeats: real-time factor, CPU per step (every process of the run, start-up
included), wall time per step (median, and p50 / p99 of the single instants; start-up excluded),
resident memory of all the run's processes at its end. The core row has no percentiles or RSS.
"""

import argparse
from dataclasses import asdict, dataclass
import json
import math
from pathlib import Path
import resource
import statistics
import tempfile
import time

import numpy as np

from formation_ros.core.follower import Slot, target_point
from formation_ros.core.geometry import RobotState
from formation_ros.core.team import TeamSimulation
from formation_ros.orchestrator.run import run_scenario, RunOptions
from formation_ros.orchestrator.scenario import load_scenario, parse_scenario, Scenario
from formation_ros.resources import config_file

LAYOUTS = ('core', 'composed', 'processes')


@dataclass(frozen=True)
class Sample:
    """One timed run."""

    wall: float  # [s] from the first instant to the last
    cpu: float  # [s] of every process involved
    steps: int
    step_walls: tuple[float, ...] = ()  # [s] per instant (graph layouts)
    rss_bytes: int = 0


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


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def generated_team(base: Scenario, robots: int) -> Scenario:
    """`robots` robots: base's leader, then followers alternating left/right in two chains."""
    if robots < 1:
        raise ValueError(f'--robots: needs at least 1 robot, got {robots}')
    data = dict(base.data)
    leader = next(item for item in data['robots'] if item['role'] == 'leader')
    sample = next(robot for robot in base.robots if robot.role == 'follower')
    d = sample.model.front_offset
    poses = {'robot1': RobotState(0.0, 0.0, 0.0)}
    team = [dict(leader, name='robot1', pose={'x': 0.0, 'y': 0.0, 'yaw_deg': 0.0})]
    for k in range(2, robots + 1):
        side = 1.0 if k % 2 == 0 else -1.0
        name, ahead = f'robot{k}', ('robot1' if k <= 3 else f'robot{k - 2}')
        slot = Slot(sample.slot.separation, side * abs(sample.slot.bearing))
        front = target_point(poses[ahead], slot)
        poses[name] = RobotState(front[0] - d, front[1], 0.0)
        team.append({'name': name, 'role': 'follower', 'leader': ahead,
                     'separation': slot.separation, 'bearing_deg': math.degrees(slot.bearing),
                     'pose': {'x': front[0] - d, 'y': front[1], 'yaw_deg': 0.0}})
    data['robots'] = team
    data['name'] = f'{base.name}_{robots}'
    return parse_scenario(data, f'{base.source} ({robots} robots)')


def time_core(scenario: Scenario) -> Sample:
    """The floor: the pure core steps the team in one loop."""
    simulation = TeamSimulation(scenario.team_members(), scenario.dt_ns)
    cpu, start = cpu_seconds(), time.perf_counter()
    simulation.run(scenario.steps)
    return Sample(time.perf_counter() - start, cpu_seconds() - cpu, scenario.steps)


def time_graph(scenario: Scenario, composed: bool, run_dir: Path) -> Sample:
    """One lockstep run of the node graph (start-up excluded from the wall time)."""
    cpu = cpu_seconds()
    result = run_scenario(scenario, RunOptions(composed=composed, run_dir=run_dir,
                                               progress=False))
    return Sample(result.wall_time, cpu_seconds() - cpu, result.steps, result.step_walls,
                  result.rss_bytes)


def figures(layout: str, scenario: Scenario, samples: list[Sample]) -> Figures:
    wall = statistics.median(s.wall / s.steps for s in samples)
    cpu = statistics.median(s.cpu / s.steps for s in samples)
    walls = np.concatenate([s.step_walls for s in samples if s.step_walls] or [[math.nan]])
    return Figures(layout, len(scenario.robots), samples[0].steps, scenario.dt / wall,
                   1e3 * wall, 1e3 * cpu, 1e3 * float(np.percentile(walls, 50)),
                   1e3 * float(np.percentile(walls, 99)),
                   statistics.median(s.rss_bytes for s in samples) / 2 ** 20)


def table(rows: list[Figures]) -> str:
    lines = [f'{"layout":<11}{"robots":>7}{"steps":>7}{"RTF":>9}{"wall ms/step":>14}'
             f'{"CPU ms/step":>13}{"p50 ms":>9}{"p99 ms":>9}{"RSS MB":>9}']
    lines += [f'{r.layout:<11}{r.robots:>7}{r.steps:>7}{r.real_time_factor:>8.2f}x'
              f'{r.wall_ms_per_step:>14.3f}{r.cpu_ms_per_step:>13.3f}{r.wall_ms_p50:>9.3f}'
              f'{r.wall_ms_p99:>9.3f}{r.rss_mb:>9.1f}' for r in rows]
    return '\n'.join(lines)


def bench_command(args: argparse.Namespace) -> int:
    """Run the benchmark and print (and optionally save) its table."""
    path = args.scenario or config_file('wedge.yaml')
    base = load_scenario(path).with_overrides(duration=args.duration, clock='lockstep')
    teams = [generated_team(base, n) for n in args.robots] if args.robots else [base]
    rows = []
    with tempfile.TemporaryDirectory(prefix='formation-bench-') as scratch:
        for scenario in teams:
            for layout in LAYOUTS:
                samples = []
                for repeat in range(args.repeats):
                    if layout == 'core':
                        samples.append(time_core(scenario))
                    else:
                        samples.append(time_graph(
                            scenario, layout == 'composed',
                            Path(scratch) / f'{scenario.name}_{layout}{repeat}'))
                rows.append(figures(layout, scenario, samples))
                print(f'{scenario.name} {layout}: done', flush=True)
    print(f'{base.name}, lockstep, dt = {base.dt:g} s, {args.duration:g} s simulated, '
          f'recording on, median of {args.repeats}')
    print(table(rows))
    if args.json:
        plain = [{key: None if isinstance(value, float) and math.isnan(value) else value
                  for key, value in asdict(row).items()} for row in rows]
        args.json.write_text(json.dumps(plain, indent=2))
    return 0
