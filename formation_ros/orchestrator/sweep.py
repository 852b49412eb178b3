"""`formation sweep`: one scenario run over a grid of values and seeds, in parallel.

    formation sweep SCENARIO --set KEY=V1,V2,... [--set ...] [--seeds N] [--jobs J]
                    [--out DIR] [--layout L] [--dask ADDRESS] [--metric NAME] [--record]

KEY is a dotted path into the scenario file (`dt`, `defaults.follower_gains.k4`,
`robots.2.separation`: a number indexes a list); each value is read as YAML (`0.01`, `random`,
`[0.5, 0.2, 0.7, 0.3]`, quoted when it holds a comma). Every point of the grid is parsed as a
scenario before anything runs: a bad key or value exits 2 naming it.

Seeds vary what a scenario says is random; seed s (0 .. N-1) adds s to each seed it holds:
`friction_seed` (the friction of `plant_model: {friction: random}` plants), `sensor.seed` (the
lidars' range noise, where `sensor.noise_std` > 0) and `nn.seed` (the NN's random first layer,
in `defaults` and per robot, where a robot runs mode nn). Seed 0 is the scenario as written.
Start poses are never drawn at random (no scenario key makes them so): sweep them with --set.
A scenario with none of these runs the same for every seed, and the sweep says so.

Each run is one `formation run` in the layout asked (core, the default: no ROS), with progress
on stderr; `--jobs J` runs J at once, each in a process of its own (graph runs each in its own
ROS domain, from --domain-id or $ROS_DOMAIN_ID on: base .. base + J - 1), `--dask ADDRESS` on
a Dask distributed cluster instead (dask and distributed are imported then only; graph layouts
need workers of one thread, each in a domain derived from its process id). The output
directory holds sweep.csv and sweep.json (one row per run: the values, the seed, success by the
scenario's tolerance, contact, the end-of-run metrics and the minimum clearances; the CSV holds
nothing that depends on timing, so lockstep sweeps give the same CSV for any --jobs), a figure
of the metric against the swept key (sweep.png; a heatmap for two keys, the mean over the
seeds), and runs/<run>/ for each run (its summary.json; its bag with --record).

Ctrl-C (SIGINT), SIGTERM or SIGHUP stops the sweep: no new run starts, the running ones are stopped
(each stops its nodes), the rows done so far are written, and the exit code is 130. Otherwise
the exit code is 0 when every run completed (in tolerance or not: that is in the rows), 1 when a
run failed.
"""

import argparse
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
import csv
import ctypes
from dataclasses import dataclass, field
import datetime
import importlib.util
import itertools
import json
import math
import multiprocessing
import os
from pathlib import Path
import signal
import socket
import sys
import threading
import time
from typing import Callable, Sequence

from formation_ros.orchestrator.graph import too_many_processes
from formation_ros.orchestrator.layouts import run_layout, run_logged
from formation_ros.orchestrator.options import MAX_DOMAIN_ID, RUN_LAYOUTS
from formation_ros.orchestrator.processes import process_limit
from formation_ros.orchestrator.results import (RunFailure, RunInterrupted, RunOptions,
                                                RunResult, RunSetupError, StopFlag)
from formation_ros.orchestrator.sweep_grid import (DEFAULT_METRIC, METRICS, random_keys, Setting,
                                                   SweepError, with_seed, with_value)
from formation_ros.scenario.model import (load_scenario, parse_scenario, Scenario,
                                          ScenarioError)

CSV_FILE, JSON_FILE, FIGURE_FILE = 'sweep.csv', 'sweep.json', 'sweep.png'
_POLL = 0.2  # [s] between checks for a stop while runs are under way
_ROWS_PERIOD = 1.0  # [s] the rows files are rewritten at most this often while runs end
_CONNECT_TIMEOUT = 5.0  # [s] for the Dask scheduler to accept a connection
_PROGRESS_PERIOD = 0.5  # [s] on a terminal (every run's end otherwise)
MAX_RUNS = 10_000  # in one sweep


@dataclass(frozen=True)
class Job:
    """One run of a sweep: what `run_job` needs, picklable."""

    index: int
    values: dict  # key -> value of this grid point
    seed: int
    data: dict  # the scenario mapping with the values and the seed set
    source: str
    layout: str
    run_dir: Path
    record: bool
    domain_id: int | None = None


def grid(base: Scenario, settings: Sequence[Setting], seeds: int, layout: str, out: Path,
         record: bool) -> list[Job]:
    """Every job of the sweep, each grid point validated. Raises SweepError naming a bad value.

    A point is validated at its first and last seed: a seed only adds to the scenario's seeds,
    whose ranges are intervals.
    """
    count = math.prod(len(setting.values) for setting in settings) * seeds
    if count > MAX_RUNS:
        raise SweepError(f'--set, --seeds: {count} runs; at most {MAX_RUNS} in one sweep (each '
                         'is a directory of runs/ and a row held until the end): split it')
    jobs = []
    for values in itertools.product(*(setting.values for setting in settings)):
        point = dict(zip((setting.key for setting in settings), values))
        data = base.data
        for key, value in point.items():
            data = with_value(data, key, value)
        keys = random_keys(data)
        for seed in range(seeds):
            seeded = with_seed(data, seed, keys)
            if seed in (0, seeds - 1):
                _validate(base, seeded, layout, point)
            jobs.append(Job(len(jobs), point, seed, seeded, base.source, layout,
                            out / 'runs' / f'{len(jobs):04d}', record))
    return jobs


def _validate(base: Scenario, data: dict, layout: str, point: dict) -> None:
    """Refuse the scenario of a grid point (SweepError naming its values)."""
    try:
        scenario = parse_scenario(data, base.source)
        if layout == 'core':
            scenario.team_members()  # an external plant cannot be simulated by the core
    except ScenarioError as error:
        given = ', '.join(f'{key}={value!r}' for key, value in point.items())
        raise SweepError(f'--set {given}: scenario error: {error}') from None


def metric_row(result: RunResult, scenario: Scenario) -> dict:
    """The end-of-run figures of a run, flat: worst over the followers first, then each robot."""
    figures = result.metrics.as_dict()
    held = figures['held']
    robot = figures['robot_clearance']
    row = {
        'success': result.metrics.within_tolerance,
        'contact': result.metrics.clearance.contact,
        'sep_max_m': max((h['separation_m']['max'] for h in held.values()), default=math.nan),
        'bear_max_deg': max((abs(h['bearing_deg']['max']) for h in held.values()),
                            default=math.nan),
        'sep_rms_m': max((f['separation_m']['rms'] for f in figures['followers'].values()),
                         default=math.nan),
        'track_rms_m': max((lead['tracking_m']['rms'] for lead in figures['leaders'].values()),
                           default=math.nan),
        'robot_clearance_m': robot['min_m'] if robot else math.nan,
        'obstacle_clearance_m': _obstacle_clearance(result) if scenario.obstacles else math.nan,
    }
    for name, h in held.items():
        row[f'{name}.sep_max_m'] = h['separation_m']['max']
        row[f'{name}.bear_max_deg'] = h['bearing_deg']['max']
    for name, lead in figures['leaders'].items():
        row[f'{name}.track_rms_m'] = lead['tracking_m']['rms']
    return row


def _obstacle_clearance(result: RunResult) -> float:
    """The smallest gap between a robot's body and an obstacle over the run [m], from its bag."""
    from formation_ros.report.analysis import body_clearances, team_of
    from formation_ros.report.bag import read_bag
    bag = read_bag(result.bag)
    gaps = body_clearances(bag, team_of(bag)) or {}
    return min((gap.distance for gap in gaps.values()), default=math.nan)


_stopping = threading.Event()  # in a worker process: the sweep is being stopped
_idle = threading.Event()  # in a worker process: no run under way
_idle.set()


def run_job(job: Job) -> dict:
    """Run one job; its row (values, seed, status, metrics) and wall time."""
    row = {'run': job.index, **job.values, 'seed': job.seed}
    if _stopping.is_set():
        return {**row, 'status': 'interrupted', 'wall_s': 0.0}
    _idle.clear()
    try:
        return _run(job, row)
    finally:
        _idle.set()


def _run(job: Job, row: dict) -> dict:
    scenario = parse_scenario(job.data, job.source)
    # A bag is needed for the obstacle clearances; it is removed after unless asked for.
    record = job.record or bool(scenario.obstacles)
    started = time.monotonic()
    try:
        options = RunOptions(layout=job.layout, run_dir=job.run_dir, record=record,
                             progress=False, domain_id=job.domain_id)
        # the nodes of a graph run here log to file descriptor 2: into the run's logs/
        result = (run_layout if job.layout == 'core' else run_logged)(scenario, options)
        row.update(status='ok', error='', **metric_row(result, scenario))
        if record and not job.record:
            _remove_bag(result.bag)
    except RunFailure as error:
        row.update(status='failed', error=str(error).splitlines()[0][:200])
    except RunInterrupted:
        row.update(status='interrupted', error='')
    row['wall_s'] = time.monotonic() - started
    return row


def _remove_bag(bag: Path | None) -> None:
    if bag is not None and bag.is_dir():
        for item in bag.iterdir():
            item.unlink()
        bag.rmdir()


def _init_worker(stop: ctypes.c_bool, domains: 'multiprocessing.Queue', quiet: bool,
                 sweep: int) -> None:
    """A worker process: the sweep's process `sweep` coordinates the stop; this one takes a domain.

    SIGINT is ignored outside a run (a terminal's Ctrl-C reaches every process of the group; a
    run's own handler stops it), SIGTERM then only marks the stop; when the sweep sets `stop` (a
    shared value without a lock: a multiprocessing.Event's set() waits for every waiter to wake,
    forever for a worker that was killed), the worker sends itself SIGTERM, which stops the run
    under way as `formation run` stops. When the sweep's process dies without setting it
    (SIGKILL), the worker stops its run the same way and exits once the run has stopped: nothing
    is left running.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda _signum, _frame: _stopping.set())
    _worker_domain[0] = domains.get()

    def watch() -> None:
        while not stop.value:
            if os.getppid() != sweep:  # the sweep's process is gone
                break
            time.sleep(_POLL)
        _stopping.set()
        os.kill(os.getpid(), signal.SIGTERM)
        if os.getppid() != sweep:
            _idle.wait()
            os._exit(1)  # nobody reads this worker's queue any more
    threading.Thread(target=watch, daemon=True).start()
    if quiet:
        sys.stderr = open(os.devnull, 'w')  # the runs' own warnings go to their logs


_worker_domain: list[int | None] = [None]


def _run_in_worker(job: Job) -> dict:
    """run_job in a pool worker, in the worker's ROS domain."""
    domain = _worker_domain[0]
    return run_job(job if domain is None else Job(**{**job.__dict__, 'domain_id': domain}))


@dataclass
class Progress:
    """The sweep's progress line on stderr."""

    total: int
    done: int = 0
    failed: int = 0
    started: float = field(default_factory=time.monotonic)
    last: float = 0.0

    def update(self, row: dict | None = None, force: bool = False) -> None:
        if row is not None:
            self.done += 1
            self.failed += row.get('status') == 'failed'
        now = time.monotonic()
        tty = sys.stderr.isatty()
        if not force and (tty and now - self.last < _PROGRESS_PERIOD or not tty and row is None):
            return
        self.last = now
        elapsed = now - self.started
        left = elapsed / self.done * (self.total - self.done) if self.done else math.nan
        width = 30
        bar = '#' * round(width * self.done / self.total)
        text = (f'[sweep] [{bar:<{width}}] {self.done}/{self.total} runs'
                f'{f", {self.failed} failed" if self.failed else ""}, {elapsed:.1f} s'
                f'{f", ~{left:.0f} s left" if self.done and self.done < self.total else ""}')
        print(f'\x1b[2K{text}' if tty else text, end='\r' if tty else '\n', file=sys.stderr,
              flush=True)


def _pool_row(future: Future, job: Job) -> dict:
    """The row of a job run in the pool; failed when a worker process died (killed, OOM).

    The pool is broken then: every job not done yet fails the same way.
    """
    try:
        return future.result()
    except BrokenProcessPool:
        return {'run': job.index, **job.values, 'seed': job.seed, 'status': 'failed',
                'error': 'a worker process of the sweep died (killed?)', 'wall_s': 0.0}


def run_local(jobs: list[Job], workers: int, base_domain: int | None,
              on_row: Callable[[dict], None], stop: StopFlag) -> None:
    """Run the jobs here (one worker) or in `workers` processes; on_row(row) as each ends.

    Raises RunInterrupted once `stop` caught a signal, after every run under way stopped.
    """
    if workers == 1:
        for job in jobs:
            stop.check()
            row = run_job(Job(**{**job.__dict__, 'domain_id': base_domain}))
            on_row(row)
            if row['status'] == 'interrupted':  # the run's own handler caught the signal
                raise RunInterrupted('stopped by a signal')
        return
    # fork: this process has imported the core and holds no thread, so a worker starts at once
    context = multiprocessing.get_context('fork')
    halt, domains = context.RawValue(ctypes.c_bool, False), context.Queue()
    for k in range(workers):
        domains.put(None if base_domain is None else base_domain + k)
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                             initargs=(halt, domains, True, os.getpid())) as pool:
        submitted = {pool.submit(_run_in_worker, job): job for job in jobs}
        pending: set[Future] = set(submitted)
        try:
            while pending:
                done, pending = wait(pending, timeout=_POLL, return_when=FIRST_COMPLETED)
                for future in done:
                    on_row(_pool_row(future, submitted[future]))
                stop.check()
        except BaseException:
            halt.value = True
            for future in pending:
                future.cancel()
            for future in pending:  # the runs under way stop, as `formation run` stops
                if not future.cancelled():
                    try:
                        on_row(future.result())
                    except Exception:  # a worker that died: nothing more to wait for
                        pass
            raise


def check_dask(address: str) -> None:
    """Refuse --dask without its package, or a tcp:// scheduler nothing answers at (Dask waits)."""
    if importlib.util.find_spec('distributed') is None:
        raise SweepError('--dask: needs the Dask distributed package (pip install '
                         'dask==2026.11.0 distributed==2026.11.0)')
    scheme, _, where = address.rpartition('://')
    host, _, port = where.rpartition(':')
    if scheme not in ('', 'tcp') or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip('[]') or 'localhost', int(port)),
                                 timeout=_CONNECT_TIMEOUT).close()
    except OSError as error:
        raise SweepError(f'--dask: no scheduler answers at {address}: '
                         f'{error.strerror or error}') from None


def run_dask(jobs: list[Job], address: str, on_row: Callable[[dict], None],
             stop: StopFlag) -> None:
    """Run the jobs on the Dask distributed scheduler at `address`."""
    from distributed import Client  # an optional dependency (check_dask)
    with Client(address, set_as_default=False) as client:
        pending = set(client.map(run_job, jobs, pure=False))
        try:
            while pending:
                done = {future for future in pending if future.done()}
                pending -= done
                for future in done:
                    on_row(future.result())
                if not done:
                    time.sleep(_POLL)
                stop.check()
        except BaseException:
            client.cancel(list(pending))
            raise


def write_rows(out: Path, base: Scenario, settings: Sequence[Setting],
               seeds: tuple[int, list[str]], layout: str, rows: list[dict], wall: float,
               jobs: int, metric: str) -> None:
    """sweep.csv and sweep.json, rows in run order, each file replaced whole (never half)."""
    seeds, seed_keys = seeds
    rows = sorted(rows, key=lambda row: row['run'])
    columns = _columns(rows, settings)
    partial = out / f'{CSV_FILE}.partial'
    with open(partial, 'w', newline='') as file:
        writer = csv.DictWriter(file, columns, extrasaction='ignore')
        writer.writeheader()
        for row in rows:
            writer.writerow({key: _cell(row.get(key)) for key in columns})
    partial.replace(out / CSV_FILE)
    partial = out / f'{JSON_FILE}.partial'
    partial.write_text(json.dumps({
        'scenario': base.name, 'source': base.source, 'layout': layout,
        'keys': {setting.key: list(setting.values) for setting in settings}, 'seeds': seeds,
        'seed_keys': seed_keys, 'metric': metric,
        'wall_s': wall, 'jobs': jobs, 'rows': [_json_row(row) for row in rows]}, indent=2))
    partial.replace(out / JSON_FILE)


def write_outputs(out: Path, base: Scenario, settings: Sequence[Setting],
                  seeds: tuple[int, list[str]], layout: str, rows: list[dict], wall: float,
                  jobs: int, metric: str) -> None:
    """sweep.csv, sweep.json and the figure; seeds: (N, the seed keys)."""
    write_rows(out, base, settings, seeds, layout, rows, wall, jobs, metric)
    ok = [row for row in rows if row.get('status') == 'ok']
    if ok:
        from formation_ros.orchestrator.sweep_figure import sweep_figure
        sweep_figure(ok, [s.key for s in settings if len(s.values) > 1] or [settings[0].key],
                     metric, f'{base.name}: {metric}, mean over {seeds} seed(s)',
                     out / FIGURE_FILE)


def _columns(rows: list[dict], settings: Sequence[Setting]) -> list[str]:
    first = ['run', *(setting.key for setting in settings), 'seed', 'status']
    rest = []
    for row in rows:
        rest += [key for key in row if key not in first and key not in rest and key != 'wall_s']
    return first + rest


def _cell(value: object) -> object:
    if isinstance(value, float):
        return repr(value)
    return '' if value is None else value


def _json_row(row: dict) -> dict:
    return {key: None if isinstance(value, float) and not math.isfinite(value) else value
            for key, value in row.items()}


def default_out(scenario: Scenario) -> Path:
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    return Path('runs') / f'sweep_{stamp}_{scenario.name}'


def sweep(base: Scenario, settings: Sequence[Setting], seeds: int = 1, jobs: int = 1,
          out: Path | None = None, layout: str = 'core', dask: str | None = None,
          domain_id: int | None = None, record: bool = False, metric: str = DEFAULT_METRIC,
          progress: bool = True) -> tuple[list[dict], Path]:
    """Run the sweep; its rows (in run order) and output directory.

    Raises SweepError before any run, RunInterrupted (the rows so far written) on a signal.
    """
    if seeds < 1:
        raise SweepError(f'--seeds: must be >= 1, got {seeds}')
    if jobs < 1:
        raise SweepError(f'--jobs: must be >= 1, got {jobs}')
    limit, reason = process_limit()
    if jobs > limit:
        raise SweepError(f'--jobs: at most {limit} here ({reason}), got {jobs}')
    if layout not in RUN_LAYOUTS:
        raise SweepError(f'--layout: unknown {layout!r}; expected one of {RUN_LAYOUTS}')
    refused = (too_many_processes(base, layout, record or bool(base.obstacles))
               if layout != 'core' else None)
    if refused is not None:  # each run would be refused: the sweep is, before any
        raise SweepError(refused)
    if not settings:
        raise SweepError('--set: give at least one KEY=V1,V2,...')
    keys = [setting.key for setting in settings]
    if len(set(keys)) != len(keys):
        raise SweepError(f'--set: a key is given twice in {keys}')
    if metric not in METRICS:
        raise SweepError(f'--metric: unknown {metric!r}; expected one of {sorted(METRICS)}')
    out = Path(out or default_out(base))
    if out.exists() and not out.is_dir():
        raise SweepError(f'{out}: exists and is not a directory (--out)')
    if out.exists() and any(out.iterdir()):
        raise SweepError(f'{out}: not empty; a sweep directory is never reused (--out)')
    if domain_id is None and os.environ.get('ROS_DOMAIN_ID') and layout != 'core':
        domain_id = int(os.environ['ROS_DOMAIN_ID'])
    if domain_id is not None and not 0 <= domain_id <= MAX_DOMAIN_ID - (jobs - 1):
        raise SweepError(f'--domain-id: {domain_id} .. {domain_id + jobs - 1} must be in '
                         f'0..{MAX_DOMAIN_ID}')
    if dask is not None:
        check_dask(dask)
    plan = grid(base, settings, seeds, layout, out, record)
    seed_keys = list(dict.fromkeys(key for job in plan if job.seed == 0
                                   for key in random_keys(job.data)))
    if seeds > 1 and not seed_keys:
        print(f'formation sweep: nothing in {base.name} is random (no friction: random, sensor '
              'noise or nn mode): every seed runs the same', file=sys.stderr)
    (out / 'runs').mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    meter = Progress(len(plan))
    written = [time.monotonic()]  # when the rows were last written

    def on_row(row: dict) -> None:
        rows.append(row)
        if progress:
            meter.update(row)
        now = time.monotonic()
        if now - written[0] >= _ROWS_PERIOD:  # a killed sweep keeps the rows done by then
            write_rows(out, base, settings, (seeds, seed_keys), layout, rows, now - started,
                       jobs, metric)
            written[0] = time.monotonic()

    stop = StopFlag()
    started = time.monotonic()
    try:
        if dask is not None:
            run_dask(plan, dask, on_row, stop)
        else:
            run_local(plan, min(jobs, len(plan)), domain_id, on_row, stop)
    finally:
        stop.restore()
        if progress and sys.stderr.isatty():
            meter.update(force=True)
            print(file=sys.stderr)
        write_outputs(out, base, settings, (seeds, seed_keys), layout, rows,
                      time.monotonic() - started, jobs, metric)
    return sorted(rows, key=lambda row: row['run']), out


def sweep_command(args: argparse.Namespace) -> int:
    """`formation sweep`: 0 every run completed, 1 a run failed, 2 bad usage, 130 stopped."""
    base = load_scenario(args.scenario)
    if args.duration is not None:
        base = base.with_overrides(duration=args.duration)
    try:
        rows, out = sweep(base, args.settings, args.seeds, args.jobs, args.out, args.layout,
                          args.dask, args.domain_id, args.record, args.metric,
                          not args.quiet)
    except SweepError as error:
        raise RunSetupError(str(error)) from None
    ok = [row for row in rows if row['status'] == 'ok']
    print(f'{base.name}: {len(rows)} runs ({len(ok)} completed, '
          f'{sum(row["success"] for row in ok)} within tolerance), {args.layout} layout')
    print(f'sweep: {out / CSV_FILE}, {out / JSON_FILE}'
          f'{f", {out / FIGURE_FILE}" if (out / FIGURE_FILE).exists() else ""}')
    return 0 if len(ok) == len(rows) else 1
