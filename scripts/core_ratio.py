"""The pure core's CPU time per step: the obstacle wedge's over the plain wedge's.

`python3 scripts/core_ratio.py LABEL` steps config/wedge.yaml for 1000 instants and
config/wedge_obstacles.yaml for its whole run (2700 instants) in the pure core
(`load_scenario(path).simulation().run(steps)`), each `--repeats` times, and prints the least CPU
time per step of each and their ratio. With `--interleave` the two are stepped in turn in each
repeat (about 1000 plain steps spread over the 2700) and each instant's CPU time is the least
over the repeats: both see the machine as it is at the same moments, which a shared machine's
swings make matter. It measures the formation_ros it imports: to compare two versions in one
sitting, run it alternately with each version's checkout first on PYTHONPATH
(docs/benchmarks.md).
"""

import argparse
from pathlib import Path
import time

from formation_ros.core.team import TeamSimulation
from formation_ros.scenario.model import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def cpu_per_step(config: Path, steps: int, repeats: int) -> float:
    """The least CPU time [s] per step of `repeats` runs of `steps` instants of a config."""
    scenario = load_scenario(config)
    times = []
    for _ in range(repeats):
        simulation = scenario.simulation()
        start = time.process_time()
        simulation.run(steps)
        times.append((time.process_time() - start) / steps)
    return min(times)


def timed_step(simulation: TeamSimulation) -> float:
    """CPU time [s] of one instant of a simulation."""
    start = time.process_time()
    simulation.advance(simulation.control())
    return time.process_time() - start


def interleaved_per_step(plain_steps: int, obstacle_steps: int, repeats: int
                         ) -> tuple[float, float]:
    """(plain, obstacles): the mean over instants of each instant's least CPU time [s]."""
    plain_scenario = load_scenario(CONFIG / 'wedge.yaml')
    obstacle_scenario = load_scenario(CONFIG / 'wedge_obstacles.yaml')
    plain, obstacles = [float('inf')] * plain_steps, [float('inf')] * obstacle_steps
    for _ in range(repeats):
        plain_run, obstacle_run = plain_scenario.simulation(), obstacle_scenario.simulation()
        done = 0
        for k in range(obstacle_steps):
            obstacles[k] = min(obstacles[k], timed_step(obstacle_run))
            while done < plain_steps and done * obstacle_steps <= k * plain_steps:
                plain[done] = min(plain[done], timed_step(plain_run))
                done += 1
    return sum(plain) / plain_steps, sum(obstacles) / obstacle_steps


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('label', nargs='?', default='core', help='printed first')
    parser.add_argument('--plain-steps', type=int, default=1000)
    parser.add_argument('--obstacle-steps', type=int, default=2700)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--interleave', action='store_true',
                        help="step both in turn, each instant's least CPU time")
    args = parser.parse_args(argv)
    if args.interleave:
        plain, obstacles = interleaved_per_step(args.plain_steps, args.obstacle_steps,
                                                args.repeats)
    else:
        plain = cpu_per_step(CONFIG / 'wedge.yaml', args.plain_steps, args.repeats)
        obstacles = cpu_per_step(CONFIG / 'wedge_obstacles.yaml', args.obstacle_steps,
                                 args.repeats)
    line = (f'{args.label}: plain {plain * 1e3:.3f} ms  obstacles {obstacles * 1e3:.3f} ms  '
            f'ratio {obstacles / plain:.2f}')
    print(line)
    return line


if __name__ == '__main__':
    main()
