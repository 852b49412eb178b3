"""`formation`: run a scenario through the node graph, report on a bag, or benchmark it.

Exit codes: 0 the run completed within tolerance; 1 it failed (a node died or stopped answering);
2 bad usage or scenario; 3 the run completed but a follower was out of tolerance or two robots'
bodies touched; 130 interrupted. `formation bag recover`: 0 recovered or nothing to recover, 2 not
a bag.
"""

import argparse
from pathlib import Path
from typing import Callable, NoReturn, Sequence

from formation_ros.bag.recovery import METADATA_FILE, recover_bag, RecoveryError
from formation_ros.entry import skip_collection_at_exit
from formation_ros.orchestrator.failures import exit_code, Failure
from formation_ros.orchestrator.options import (BENCH_LAYOUTS, DEFAULT_PORT, DEFAULT_WINDOW,
                                                MAX_DOMAIN_ID, RECORD_AT, RUN_LAYOUTS, Timeouts)
from formation_ros.orchestrator.sweep_grid import add_sweep_parser
from formation_ros.report.cli import add_report_parser, report_command
from formation_ros.topics import MAX_WINDOW


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not (value > 0.0 and value != float('inf')):
        raise argparse.ArgumentTypeError(f'must be a finite number > 0, got {text}')
    return value


def integer_in(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [low, high] (no upper bound without `high`)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'not an integer: {text!r}') from None
        if value < low or (high is not None and value > high):
            bounds = f'>= {low}' if high is None else f'in {low}..{high}'
            raise argparse.ArgumentTypeError(f'must be {bounds}, got {value}')
        return value
    return parse


team_size = integer_in(1)  # a number of robots
domain_id = integer_in(0, MAX_DOMAIN_ID)  # a ROS domain id
port = integer_in(0, 65535)  # a TCP port; 0: any free one
window = integer_in(1, MAX_WINDOW)  # lockstep: instants in flight
WINDOW_HELP = (f'lockstep: instants in flight at once, /clock leading the slowest robot by W - 1 '
               f'(1..{MAX_WINDOW}, default {DEFAULT_WINDOW}: t_k+1 only once every controller '
               'answered t_k)')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='formation', description=__doc__.splitlines()[0])
    verbs = parser.add_subparsers(dest='verb', required=True)
    run = verbs.add_parser('run', help='run a scenario file through the node graph')
    run.add_argument('scenario', type=Path, help='scenario YAML (see config/)')
    run.add_argument('--clock', choices=('lockstep', 'realtime'),
                     help='override the scenario clock mode')
    layout = run.add_mutually_exclusive_group()
    layout.add_argument('--layout', choices=RUN_LAYOUTS, default='node',
                        help='processes: one per node (default), one per robot (its plant, '
                             'controller and sensor), every node composed in this one, or '
                             'core: no ROS, the pure core steps the team in lockstep and '
                             'writes the same bag')
    layout.add_argument('--composed', action='store_const', const='composed', dest='layout',
                        help='the same as --layout composed')
    run.add_argument('--duration', type=positive_float, help='override the duration [s]')
    record = run.add_mutually_exclusive_group()
    record.add_argument('--record', type=Path, metavar='DIR',
                        help='bag directory to create (default <run dir>/bag); never overwritten')
    record.add_argument('--no-record', action='store_true', help='do not record a bag')
    run.add_argument('--record-at', choices=RECORD_AT,
                     help="hosts: each process records its own nodes' topics, merged into the "
                          "bag at the end (the default of --layout robot); base: the team's "
                          'recorder takes every topic (the default otherwise; the only choice '
                          'composed, with --foxglove or --hosts-elsewhere)')
    run.add_argument('--run-dir', type=Path,
                     help='where params, logs and summary.json go (default runs/<time>_<name>)')
    run.add_argument('--domain-id', type=domain_id,
                     help='ROS_DOMAIN_ID of the run (default: $ROS_DOMAIN_ID, else derived '
                          'from the process id)')
    run.add_argument('--network-discovery', action='store_true',
                     help='discover nodes on the network (default: this machine only)')
    run.add_argument('--netns', action='store_true',
                     help="each robot's processes in a network namespace of their own, on a "
                          'veth link to a bridge, DDS over UDP (root; --layout robot or node)')
    run.add_argument('--hosts-elsewhere', action='store_true',
                     help="--layout robot: start the base station alone; print each robot's "
                          "host command, for the robot's computer to run, and wait for them "
                          '(--startup-timeout)')
    run.add_argument('--step-timeout', type=positive_float, default=Timeouts.step,
                     help='lockstep: fail when an instant is unanswered this long [s]')
    run.add_argument('--startup-timeout', type=positive_float, default=Timeouts.startup,
                     help='fail when the nodes are not all ready after this long [s]')
    run.add_argument('--lockstep-window', type=window, metavar='W', help=WINDOW_HELP)
    run.add_argument('--ignore-process-limit', action='store_true',
                     help='start the run even when its processes are more than this machine '
                          'can start (32 per core, ~100 MB each; otherwise exit 2)')
    run.add_argument('--foxglove', type=port, nargs='?', const=DEFAULT_PORT, metavar='PORT',
                     help='serve the running graph to the Foxglove app on this WebSocket port '
                          f'(default {DEFAULT_PORT}; 0: any free one, logged); needs the '
                          'foxglove-sdk package and the recorder')
    run.add_argument('--foxglove-host', default='127.0.0.1', metavar='ADDRESS',
                     help='address the live view listens on (default 127.0.0.1; 0.0.0.0: every '
                          'interface)')
    run.add_argument('--quiet', action='store_true', help='no progress line')
    run.add_argument('--report', action='store_true',
                     help='then write the report of the bag to <run dir>/report')
    bench = verbs.add_parser('bench', help='benchmark the lockstep wedge')
    bench.add_argument('scenario', type=Path, nargs='?', default=None,
                       help='scenario YAML (default: the installed config/wedge.yaml)')
    bench.add_argument('--repeats', type=integer_in(1), default=3,
                       help='runs per layout (median taken)')
    bench.add_argument('--duration', type=positive_float, default=10.0,
                       help='simulated seconds per run')
    bench.add_argument('--robots', type=team_size, nargs='+',
                       help='team sizes to generate from the scenario (e.g. 5 10 20)')
    bench.add_argument('--layouts', nargs='+', choices=BENCH_LAYOUTS, default=BENCH_LAYOUTS,
                       help='which layouts to run (default all: core is the pure-core floor)')
    bench.add_argument('--realtime', action='store_true',
                       help='measure the realtime timing (jitter, latency, missed instants) '
                            'of each layout instead; give --duration 60 for a full run')
    bench.add_argument('--record-at', choices=RECORD_AT,
                       help="where the robot and node layouts record (default: run's default)")
    bench.add_argument('--lockstep-window', type=window, metavar='W', help=WINDOW_HELP)
    bench.add_argument('--ignore-process-limit', action='store_true',
                       help='run the robot and node layouts even when their processes are more '
                            'than this machine can start (otherwise exit 2 before any run)')
    bench.add_argument('--json', type=Path, help='also write the figures as JSON here')
    bench.add_argument('--out', type=Path, help="keep each run's directory (its summary, "
                       "bag and every node's log) here (default: a temporary directory)")
    add_report_parser(verbs)
    add_sweep_parser(verbs)
    bag = verbs.add_parser('bag', help='bag maintenance').add_subparsers(dest='action',
                                                                         required=True)
    recover = bag.add_parser('recover', help='rebuild the bag of a recorder that did not close '
                             'it (killed): its summary and metadata.yaml, from its chunks')
    recover.add_argument('bag', type=Path, metavar='BAG_DIR', help='rosbag2 bag directory')
    return parser


_BAG_FAILURES = (Failure(RecoveryError, '{error}', 2),
                 Failure(OSError, 'cannot recover {bag}: {error}', 1))


def bag_command(args: argparse.Namespace) -> int:
    """`formation bag recover BAG_DIR`."""
    return exit_code(lambda: recover_and_say(args.bag), _BAG_FAILURES, bag=args.bag)


def recover_and_say(bag: Path) -> int:
    """Recover `bag` when it lacks its metadata, and say what was done."""
    recovery = recover_bag(bag)
    if recovery is None:
        print(f'{bag}: nothing to recover: the bag is complete ({METADATA_FILE} exists)')
    else:
        print(recovery.describe())
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console script entry point."""
    args = build_parser().parse_args(argv)
    if args.verb == 'report':
        return report_command(args)
    if args.verb == 'bag':
        return bag_command(args)
    # Imported here, not above: the graph layouts and the benchmark import rclpy (at their
    # first use), a report needs none.
    from formation_ros.orchestrator.commands import run_or_bench
    return run_or_bench(args)


def console_main() -> NoReturn:
    """The `formation` console script: main(), then an exit without the final collections."""
    code = main()
    skip_collection_at_exit()
    raise SystemExit(code)


if __name__ == '__main__':
    console_main()
