"""The pure core's CPU time per step: the obstacle wedge's over the plain wedge's.

`python3 scripts/core_ratio.py LABEL` steps config/wedge.yaml for 1000 instants and
config/wedge_obstacles.yaml for its whole run (2700 instants) in the pure core
(`load_scenario(path).simulation().run(steps)`), each `--repeats` times, and prints the least CPU
time per step of each and their ratio. It measures the formation_ros it imports: to compare two
versions in one sitting, run it alternately with each version's checkout first on PYTHONPATH
(docs/benchmarks.md).
"""

import argparse
from pathlib import Path
import time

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


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('label', nargs='?', default='core', help='printed first')
    parser.add_argument('--plain-steps', type=int, default=1000)
    parser.add_argument('--obstacle-steps', type=int, default=2700)
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args(argv)
    plain = cpu_per_step(CONFIG / 'wedge.yaml', args.plain_steps, args.repeats)
    obstacles = cpu_per_step(CONFIG / 'wedge_obstacles.yaml', args.obstacle_steps, args.repeats)
    line = (f'{args.label}: plain {plain * 1e3:.3f} ms  obstacles {obstacles * 1e3:.3f} ms  '
            f'ratio {obstacles / plain:.2f}')
    print(line)
    return line


if __name__ == '__main__':
    main()
