"""`formation run`, `formation sweep` and `formation bench`: the commands that run scenarios.

The graph layouts and the benchmark import rclpy, imported at their first use: `formation run
--layout core` (orchestrator.core_run) runs where ROS is not installed. Exit codes as in
orchestrator.cli.
"""

import argparse
import sys

from formation_ros.orchestrator.failures import exit_code, Failure
from formation_ros.orchestrator.layouts import run_layout
from formation_ros.orchestrator.options import LiveOptions, Timeouts
from formation_ros.orchestrator.results import (RunFailure, RunInterrupted, RunOptions,
                                                RunSetupError)
from formation_ros.orchestrator.sweep import sweep_command
from formation_ros.report.cli import report_after_run
from formation_ros.scenario.model import load_scenario, ScenarioError

OUT_OF_TOLERANCE = 3  # exit code: the run completed, but not within its tolerance
LAYOUT_NAMES = {'node': 'one process per node', 'robot': 'one process per robot',
                'composed': 'composed', 'core': 'the pure core, no ROS'}


def run_command(args: argparse.Namespace) -> int:
    if args.report and args.no_record:
        raise RunSetupError('--report needs the bag: drop --no-record')
    scenario = load_scenario(args.scenario).with_overrides(duration=args.duration,
                                                           clock=args.clock)
    timeouts = Timeouts(startup=args.startup_timeout, step=args.step_timeout,
                        resend_after=min(Timeouts.resend_after, args.step_timeout / 2))
    options = RunOptions(layout=args.layout, run_dir=args.run_dir,
                         record=not args.no_record, bag=args.record,
                         domain_id=args.domain_id, network_discovery=args.network_discovery,
                         timeouts=timeouts, progress=not args.quiet,
                         ignore_process_limit=args.ignore_process_limit, netns=args.netns,
                         hosts_elsewhere=args.hosts_elsewhere, record_at=args.record_at,
                         window=args.lockstep_window,
                         live=None if args.foxglove is None else LiveOptions(
                             args.foxglove, args.foxglove_host))
    result = run_layout(scenario, options)
    print(f'{scenario.name}: {result.steps} steps of {result.scenario.dt:g} s, '
          f'{result.scenario.clock}, {LAYOUT_NAMES[args.layout]}, real-time factor '
          f'{result.real_time_factor:.2f}x')
    print(result.metrics.table())
    if result.dropped:
        print('stale odometry samples dropped: ' + ', '.join(
            f'{robot} {count}' for robot, count in result.dropped.items()))
    gaps = {robot: sum(end - start for start, end, _ in stale)
            for robot, stale in result.stale.items() if stale}
    if gaps:
        print('inputs stale (braked): ' + ', '.join(
            f'{robot} {seconds:.2f} s in {len(result.stale[robot])} gap(s)'
            for robot, seconds in gaps.items()))
    for robot, link in result.links.items():
        print(f'link of {robot}: sent {link["sent_bytes_per_s"]:.0f} B/s, received '
              f'{link["received_bytes_per_s"]:.0f} B/s'
              + (f', {link["packets_per_step"]:.1f} packets per step'
                 if scenario.clock == 'lockstep' else ''))
    print(f'run directory: {result.run_dir}')
    if result.bag is not None:
        print(f'bag: {result.bag}')
    code = report_after_run(result.bag, result.run_dir / 'report') if args.report else 0
    if not result.metrics.within_tolerance:
        print(f'formation: run completed; {result.metrics.verdict()}', file=sys.stderr)
        return code or OUT_OF_TOLERANCE
    return code


_RUN_FAILURES = (Failure(ScenarioError, 'scenario error: {error}', 2),
                 Failure(RunSetupError, '{error}', 2),
                 Failure(RunFailure, 'run failed: {error}', 1),
                 Failure(RunInterrupted, '{error}; every node was stopped', 130))


def run_or_bench(args: argparse.Namespace) -> int:
    """`formation run`, `formation sweep` or `formation bench`: the exit code, errors printed."""
    return exit_code(lambda: _VERBS[args.verb](args), _RUN_FAILURES)


def _bench(args: argparse.Namespace) -> int:
    """`formation bench`, whose module is imported only for it."""
    from formation_ros.orchestrator.bench import bench_command
    return bench_command(args)


_VERBS = {'run': run_command, 'sweep': sweep_command, 'bench': _bench}
