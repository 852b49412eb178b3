"""`formation bench`: lockstep speed of a scenario per layout, against the pure-core floor.

Layouts: `core` (the scenario stepped by core.team in one loop, no middleware: the floor),
`composed` (every node in one process and executor) and `processes` (one process per node).
Figures are medians over the repeats: real-time factor, wall and CPU time per step.
"""

import argparse
from dataclasses import asdict, dataclass
import json
from pathlib import Path
import resource
import statistics
import tempfile
import time

from formation_ros.core.team import TeamSimulation
from formation_ros.orchestrator.run import run_scenario, RunOptions
from formation_ros.orchestrator.scenario import load_scenario, Scenario
from formation_ros.resources import config_file

LAYOUTS = ('core', 'composed', 'processes')


@dataclass(frozen=True)
class Sample:
    """One timed run."""

    wall: float  # [s] from the first instant to the last
    cpu: float  # [s] of every process involved
    steps: int


@dataclass(frozen=True)
class Figures:
    """Medians of one layout."""

    layout: str
    robots: int
    steps: int
    real_time_factor: float
    wall_ms_per_step: float
    cpu_ms_per_step: float


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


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
    return Sample(result.wall_time, cpu_seconds() - cpu, result.steps)


def figures(layout: str, scenario: Scenario, samples: list[Sample]) -> Figures:
    wall = statistics.median(s.wall / s.steps for s in samples)
    cpu = statistics.median(s.cpu / s.steps for s in samples)
    return Figures(layout, len(scenario.robots), samples[0].steps, scenario.dt / wall,
                   1e3 * wall, 1e3 * cpu)


def table(rows: list[Figures]) -> str:
    lines = [f'{"layout":<11}{"robots":>7}{"steps":>7}{"RTF":>9}{"wall ms/step":>14}'
             f'{"CPU ms/step":>13}']
    lines += [f'{r.layout:<11}{r.robots:>7}{r.steps:>7}{r.real_time_factor:>8.2f}x'
              f'{r.wall_ms_per_step:>14.3f}{r.cpu_ms_per_step:>13.3f}' for r in rows]
    return '\n'.join(lines)


def bench_command(args: argparse.Namespace) -> int:
    """Run the benchmark and print (and optionally save) its table."""
    path = args.scenario or config_file('wedge.yaml')
    scenario = load_scenario(path).with_overrides(duration=args.duration, clock='lockstep')
    rows = []
    with tempfile.TemporaryDirectory(prefix='formation-bench-') as scratch:
        for layout in LAYOUTS:
            samples = []
            for repeat in range(args.repeats):
                if layout == 'core':
                    samples.append(time_core(scenario))
                else:
                    samples.append(time_graph(scenario, layout == 'composed',
                                              Path(scratch) / f'{layout}{repeat}'))
            rows.append(figures(layout, scenario, samples))
            print(f'{layout}: done', flush=True)
    print(f'{scenario.name}, lockstep, dt = {scenario.dt:g} s, {args.duration:g} s simulated, '
          f'median of {args.repeats}')
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps([asdict(row) for row in rows], indent=2))
    return 0
