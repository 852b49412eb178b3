"""`formation report BAG_DIR`: the metrics table (terminal, metrics.json), figures, index.html.

index.html (report/page.py) shows the table, the figures, the scenario and the run's summary.

Exit codes: 0 the report was written; 2 any error, with a message on stderr.
"""

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Callable, Sequence

from formation_ros.report.analysis import (analyse, Analysis, DEFAULT_BODY_RADIUS,
                                           DEFAULT_FRONT_OFFSET, team_of, TeamOptions)
from formation_ros.report.bag import read_bag, ReportError
from formation_ros.report.page import PAGE_FILE, write_page

METRICS_FILE = 'metrics.json'


def finite_number(minimum: float, strict: bool) -> Callable[[str], float]:
    """An argparse type: a finite number > minimum (strict) or >= minimum."""
    relation = '>' if strict else '>='

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
        if not math.isfinite(value) or value < minimum or (strict and value == minimum):
            raise argparse.ArgumentTypeError(
                f'must be a finite number {relation} {minimum:g}, got {text}')
        return value
    return parse


def leader_pair(text: str) -> tuple[str, str]:
    """An argparse type: FOLLOWER=LEADER."""
    follower, equals, leader = text.partition('=')
    if not (equals and follower and leader):
        raise argparse.ArgumentTypeError(f'expected FOLLOWER=LEADER, got {text!r}')
    return (follower, leader)


def add_report_parser(subparsers: argparse._SubParsersAction) -> None:
    """The `report` verb of the `formation` command."""
    report = subparsers.add_parser(
        'report', help='metrics and figures of a recorded bag',
        description='Metrics (terminal and metrics.json), PNG figures and index.html (a page '
                    'of both, the scenario and the run summary) of a bag. Who follows whom, '
                    'each d and the transient come from the scenario.yaml the orchestrator '
                    'keeps in the bag; a bag without one needs --leader for its followers.')
    report.add_argument('bag', type=Path, metavar='BAG_DIR',
                        help='rosbag2 bag directory (a run keeps it in <run dir>/bag)')
    report.add_argument('--out', type=Path, metavar='DIR',
                        help='directory to write, new or empty (default: BAG_DIR/../report)')
    report.add_argument('--compare', type=Path, nargs='+', default=[], metavar='BAG_DIR',
                        help='bags to overlay on BAG_DIR (comparison_*.png)')
    report.add_argument('--follower', metavar='NAME',
                        help='whose desired separation and bearing to plot (default: the first '
                             'follower of a follower, else the first follower)')
    report.add_argument('--leader', type=leader_pair, action='append', default=[],
                        metavar='FOLLOWER=LEADER',
                        help='without scenario.yaml: the leader of a follower (once per follower)')
    report.add_argument('--front-offset', type=finite_number(0.0, strict=True), metavar='D',
                        help='without scenario.yaml: the front-point offset d of every robot [m] '
                             f'(default {DEFAULT_FRONT_OFFSET:g})')
    report.add_argument('--body-radius', type=finite_number(0.0, strict=True), metavar='R',
                        help='without scenario.yaml: the radius of every robot body around '
                             'base_link -> front point, for the body clearance to the recorded '
                             f'/formation/obstacles [m] (default {DEFAULT_BODY_RADIUS:g})')
    report.add_argument('--transient', type=finite_number(0.0, strict=False), metavar='S',
                        help="statistics skip t < S [s] (default: the scenario's, else a third "
                             'of the bag)')


def default_out(bag: Path) -> Path:
    """BAG_DIR/../report: next to the bag, i.e. <run dir>/report for a run's bag."""
    return bag.resolve().parent / 'report'


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        msg = f'{out}: exists and is not a directory'
        raise ReportError(msg)
    if out.is_dir() and any(out.iterdir()):
        msg = f'{out}: exists and is not empty; a report is never overwritten (choose --out)'
        raise ReportError(msg)


def _follower(analysis: Analysis, name: str | None) -> str | None:
    """The follower whose desired separation and bearing are plotted."""
    if name is None:
        return analysis.team.default_follower()
    if name not in analysis.followers:
        msg = (f'--follower {name}: not a follower in {analysis.bag.path} '
               f'(followers: {", ".join(analysis.followers) or "none"})')
        raise ReportError(msg)
    return name


def write_report(bags: Sequence[Path], out: Path, options: TeamOptions = TeamOptions(),
                 follower: str | None = None) -> list[Analysis]:
    """Analyse the bags, then write metrics.json, the figures (and overlays) and index.html."""
    # matplotlib is imported here, not at the top: it is half of `formation`'s start-up time
    # (1.3 of 2.9 s on a slow day), which every `formation run` without a report would pay.
    from formation_ros.report.figures import write_comparison, write_figures

    _check_out(out)
    analyses = [analyse(bag, team_of(bag, options)) for bag in map(read_bag, bags)]
    chosen = _follower(analyses[0], follower)
    try:
        out.mkdir(parents=True, exist_ok=True)
        metrics = {**analyses[0].as_dict(), 'compare': [a.as_dict() for a in analyses[1:]]}
        (out / METRICS_FILE).write_text(json.dumps(metrics, indent=2))
        figures = write_figures(analyses[0], chosen, out)
        if len(analyses) > 1:
            figures += write_comparison(analyses, out)
        write_page(out, metrics, figures)
    except OSError as error:
        msg = f'{out}: cannot write the report: {error.strerror or error}'
        raise ReportError(msg) from None
    return analyses


def _report(bags: Sequence[Path], out: Path, options: TeamOptions, follower: str | None,
            show: bool) -> int:
    try:
        analyses = write_report(bags, out, options, follower)
    except ReportError as error:
        print(f'formation report: {error}', file=sys.stderr)
        return 2
    for analysis in analyses if show else ():
        print(f'{analysis.label}: {analysis.bag.path} ({analysis.bag.duration:g} s)')
        print(analysis.table())
    print(f'report: {out} (open {out / PAGE_FILE})')
    return 0


def report_command(args: argparse.Namespace) -> int:
    """`formation report`: print the tables and write the report."""
    options = TeamOptions(tuple(args.leader), args.front_offset, args.transient,
                          args.body_radius)
    return _report([args.bag, *args.compare], args.out or default_out(args.bag), options,
                   args.follower, show=True)


def report_after_run(bag: Path, out: Path) -> int:
    """`formation run --report`: write the report of the bag just recorded and say where."""
    return _report([bag], out, TeamOptions(), None, show=False)
