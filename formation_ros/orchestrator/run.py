"""Run a scenario through the node graph, in one of three process layouts.

`node`: one process per node. `robot`: one process per robot (its plant, controller and sensor),
the team's nodes (recorder, obstacles) in this process, the base station. `composed`: every node
in this process, on the driver's executor. The topics, and in lockstep the recorded data, are
the same in all three. With `record_at` hosts (robot and node layouts) each process records
its own nodes' topics and the parts are merged into the bag at the end (orchestrator/parts).
With `netns`, each robot's processes run in a network namespace of their own and talk UDP to the
base station and to each other over veth links (orchestrator.netns).
With `hosts_elsewhere` (robot layout), this process is the base station alone: it prints each
robot's host command, for that robot's computer to run, and waits for them at the start-up barrier.
"""

import importlib.util
import os
from pathlib import Path
import shlex
import socket
import sys
import time
from typing import Callable

import rclpy
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from formation_ros.bag.recovery import needs_recovery, recover_bag, RecoveryError
from formation_ros.nodes import intra
from formation_ros.nodes.common import import_type_support_without_generator, make_executor
from formation_ros.orchestrator.driver import Driver
from formation_ros.orchestrator.graph import (check_process_limit, clock_readers, graph_nodes,
                                              in_this_process, node_arguments, NodeSpec,
                                              recorder_parts, recording_at_hosts,
                                              write_params_file)
from formation_ros.orchestrator.host import host_command, HostedNode, write_host_file
from formation_ros.orchestrator.netns import create as create_namespaces
from formation_ros.orchestrator.netns import delete as delete_namespaces
from formation_ros.orchestrator.netns import (LinkMeter, NETNS_FILE, NetnsError, NetnsTeam,
                                              unavailable)
from formation_ros.orchestrator.netns import plan as plan_namespaces
from formation_ros.orchestrator.options import DEFAULT_WINDOW, LAYOUTS, LiveOptions, MAX_DOMAIN_ID
from formation_ros.orchestrator.parts import (keep_scenario_with_parts, merge_run_bag,
                                              parts_directory, record_at)
from formation_ros.orchestrator.processes import (Child, cpu_seconds, executable_command,
                                                  isolated_environment,
                                                  profile_environment, Reaper,
                                                  remove_stale_shared_memory, resident_bytes,
                                                  SharedMemoryLedger, start_child, stop_children)
from formation_ros.orchestrator.results import (check_run_dir, default_run_dir, keep_scenario,
                                                make_run_dir, progress_line, RunFailure,
                                                RunOptions, RunResult, RunSetupError,
                                                ScenarioMetrics, StopFlag, write_summary)
from formation_ros.scenario.model import Scenario

_CHECK_PERIOD = 0.05  # [s] wall time between checks of timeouts and children
_PROGRESS_PERIOD = 0.5  # [s] on a terminal; 10x that otherwise
_SHM_NOTE_PERIOD = 1.0  # [s] during the start-up, between notes of the processes' shared memory
# what a robot's host needs of its environment, printed with its command (hosts_elsewhere)
HOST_ENVIRONMENT = ('ROS_DOMAIN_ID', 'RMW_IMPLEMENTATION', 'RMW_FASTRTPS_PUBLICATION_MODE',
                    'OPENBLAS_NUM_THREADS', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS',
                    'FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
                    'PYTHONUNBUFFERED')
# [s] realtime, a process lost: the others run on this long, recorded, so that the controllers
# that lost their inputs with it brake (leader_timeout, odom_timeout: 0.5 s by default)
BRAKE_WAIT = 1.0


class ProcessExited(RunFailure):
    """A process of the run exited before the run's end."""


def domain_from_environment() -> int | None:
    """$ROS_DOMAIN_ID as a domain id, None when unset; refused (RunSetupError) when not one."""
    text = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if not text:
        return None
    if not (text.isdigit() and int(text) <= MAX_DOMAIN_ID):
        raise RunSetupError(f'ROS_DOMAIN_ID={text!r} (from the environment): must be an integer '
                            f'in 0..{MAX_DOMAIN_ID}; set it so, or pass --domain-id')
    return int(text)


def check_live(live: LiveOptions, bag: Path | None) -> None:
    """Refuse a live view without its package, without the recorder, or where it cannot serve."""
    if importlib.util.find_spec('foxglove') is None:
        raise RunSetupError('--foxglove: the live view needs the foxglove-sdk package (pip '
                            'install foxglove-sdk==0.30.3)')
    if bag is None:
        raise RunSetupError('--foxglove serves what the recorder takes: drop --no-record')
    with socket.socket(socket.AF_INET6 if ':' in live.host else socket.AF_INET) as probe:
        try:
            probe.bind((live.host, live.port))
        except OSError as error:
            raise RunSetupError(f'--foxglove: cannot serve on {live.host}:{live.port}: '
                                f'{error.strerror}') from None


def run_scenario(scenario: Scenario, options: RunOptions = RunOptions()) -> RunResult:
    """Run the scenario's node graph to its end. Raises RunFailure or RunInterrupted."""
    if options.layout not in LAYOUTS:
        raise RunSetupError(f'layout: unknown {options.layout!r}; expected one of {LAYOUTS}')
    if options.hosts_elsewhere and options.layout != 'robot':
        raise RunSetupError('--hosts-elsewhere leaves each robot host to its computer: give '
                            f'--layout robot (not {options.layout})')
    if options.window is not None and scenario.clock != 'lockstep':
        raise RunSetupError('--lockstep-window: how far the lockstep clock may lead; the clock '
                            f'of this run is {scenario.clock}')
    try:
        where = record_at(options.record_at, options.layout, options.record,
                          options.live is not None, options.hosts_elsewhere, options.netns)
    except ValueError as error:
        raise RunSetupError(str(error)) from None
    if not options.ignore_process_limit:
        check_process_limit(scenario, options.layout, options.record)
    called = time.monotonic()
    team = _netns_team(options, scenario)
    run_dir = Path(options.run_dir or default_run_dir(scenario))
    bag = Path(options.bag or run_dir / 'bag') if options.record else None
    if options.live is not None:
        check_live(options.live, bag)
    domain_id = options.domain_id if options.domain_id is not None else domain_from_environment()
    check_run_dir(run_dir)
    if bag is not None and bag.exists():
        raise RunSetupError(f'{bag}: exists already; a bag is never overwritten')
    if bag is not None and where == 'hosts' and parts_directory(bag).exists():
        raise RunSetupError(f'{parts_directory(bag)}: exists already (the parts of another '
                            "run's bag?); give another --record")
    make_run_dir(run_dir)
    nodes = graph_nodes(scenario, run_dir / 'params', bag, options.live)
    parts: list[Path] = []  # record_at hosts: the recorders' bags, merged into `bag` at the end
    if bag is not None and where == 'hosts':
        nodes = recording_at_hosts(scenario, nodes, options.layout, parts_directory(bag))
        parts = recorder_parts(nodes)
        keep_scenario_with_parts(bag, scenario)
    hosted = [HostedNode(node.fqn, node.executable,
                         node_arguments(node, write_params_file(node, run_dir / 'params')))
              for node in nodes]
    env = isolated_environment(domain_id, options.network_discovery, run_dir)
    hosts: dict[str, dict[str, str]] = {}  # netns: each robot's environment
    if team is not None:
        hosts = _netns_environments(team, env, run_dir, _peers_range(options.layout, nodes))
        env = hosts.pop('')
    os.environ.update(env)  # this process hosts the driver (and, composed, every node)
    import_type_support_without_generator()
    started = time.time()
    collector = ScenarioMetrics(scenario)
    stop = StopFlag()
    children: list[Child] = []
    ledger = SharedMemoryLedger()
    own_nodes: list[Node] = []  # this process's: the driver, then the nodes composed here
    context = rclpy.context.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    process = intra.enable(context)
    executor = make_executor(context)
    reaper = Reaper(int(env['ROS_DOMAIN_ID']), started, bag,  # cleans up if this is killed
                    team.namespaces if team is not None else ())
    meter = LinkMeter(team) if team is not None else None
    try:
        if team is not None:
            _make_namespaces(team, run_dir)
        driver = Driver([node.fqn for node in nodes],
                        [robot.name for robot in scenario.robots],
                        [robot.name for robot in scenario.leaders()],
                        clock_readers(scenario, nodes), scenario.dt_ns,
                        scenario.steps, scenario.clock == 'lockstep', collector,
                        options.timeouts, recorder=bag is not None, context=context,
                        window=options.window or DEFAULT_WINDOW)
        own_nodes.append(driver)
        here = [in_this_process(options.layout, node) for node in nodes]
        _compose([item for item, local in zip(hosted, here) if local], context, own_nodes,
                 stop.check)
        process.connect()
        for node in own_nodes:
            executor.add_node(node)
        outside = [pair for pair, local in zip(zip(nodes, hosted), here) if not local]
        commands = _process_commands(options.layout, outside, run_dir)
        if options.hosts_elsewhere:
            print('formation: start each robot host on its computer (the start-up waits '
                  f'{options.timeouts.startup:g} s for them; stop them after the run):',
                  file=sys.stderr, flush=True)
        for name, command in commands:
            stop.check()  # a signal stops the spawning at once; the finally stops the started
            robot = name.strip('/').split('/')[0] if team is not None else ''
            if options.hosts_elsewhere:
                print(elsewhere_command(name, command, hosts.get(robot, env)), flush=True)
                continue
            if robot in hosts:
                command = team.command(robot, command)
            children.append(start_child(name, command, hosts.get(robot, env), run_dir / 'logs',
                                        (reaper.liveness,)))
        pids = [os.getpid()] + [child.process.pid for child in children]
        wall_time, cpu_time = _loop(driver, lambda: process.spin_once(executor, _CHECK_PERIOD),
                                    children, stop, options.progress, scenario,
                                    lambda: cpu_seconds(pids), lambda: ledger.note(pids),
                                    lambda: keep_scenario(bag, scenario),
                                    meter.start if meter is not None else lambda: None)
        driver.check_heard_at_end()
        ended = time.monotonic()
        links = meter.stop(driver.index if driver.lockstep else 0) if meter is not None else {}
        rss = resident_bytes(pids)
    except RunFailure as failure:
        if isinstance(failure, ProcessExited) and scenario.clock == 'realtime':
            _let_others_brake(lambda: process.spin_once(executor, _CHECK_PERIOD), stop)
        message = _with_logs(str(failure), failure.nodes, children)
        raise RunFailure(message, failure.nodes) from None
    finally:
        ledger.note([os.getpid()] + [child.process.pid for child in children])
        try:
            _close_this_process(own_nodes, executor, context)
        finally:
            stopped = stop_children(children, before_kill=lambda alive: ledger.note(
                [child.process.pid for child in alive]))
        all_stopped = time.monotonic()
        remove_stale_shared_memory(int(env['ROS_DOMAIN_ID']), started, ledger)
        if team is not None:
            delete_namespaces(team.namespaces, team.base_interface)
        reached = own_nodes[0].sim_time if own_nodes else 0.0
        unclosed = _close_bag(scenario, parts, bag, reached)
        reaper.done()
        stop.restore()  # a signal until here is noted: the clean-up and the bag are finished
    if unclosed:  # only the shutdown is left: a recorder killed then
        raise RunFailure(f'{", ".join(unclosed)} did not close its bag after the last instant '
                         '(killed during the shutdown?): the bag lacks up to its last second')
    if stopped:
        print(f'warning: {", ".join(stopped)} needed SIGKILL to stop', file=sys.stderr)
    final = collector.history[-1][1] if collector.history else {
        robot: state for robot, (_, state) in driver.latest.items()}
    steps = driver.index if driver.lockstep else round(wall_time / scenario.dt)
    times = driver.answered_at
    result = RunResult(scenario, collector.finish(), collector.history, final, steps, wall_time,
                       run_dir, bag, tuple(b - a for a, b in zip(times, times[1:])), rss,
                       cpu_time, driver.started - called, all_stopped - ended,
                       dict(driver.dropped), driver.stale_inputs(), links, options.layout,
                       driver.window if driver.lockstep else None)
    write_summary(result)
    return result


def _netns_team(options: RunOptions, scenario: Scenario) -> NetnsTeam | None:
    """The namespaces a run asks for (none made yet); RunSetupError when it cannot have them."""
    if not options.netns:
        return None
    if options.layout == 'composed':
        raise RunSetupError('--netns: the composed layout runs every node in one process; '
                            'give --layout robot (or node)')
    if options.network_discovery:
        raise RunSetupError("--netns sets the discovery itself (unicast to the team's "
                            'addresses): drop --network-discovery')
    reason = unavailable()
    if reason is not None:
        raise RunSetupError(f'--netns: {reason}')
    try:
        return plan_namespaces([robot.name for robot in scenario.robots])
    except NetnsError as error:
        raise RunSetupError(f'--netns: {error}') from None


def _peers_range(layout: str, nodes: list[NodeSpec]) -> int:
    """Participants per address to probe: the most processes on one address, and a spare."""
    if layout == 'robot':
        return 2
    per_robot = [sum(node.group == group for node in nodes) for group in {n.group for n in nodes}]
    return max(per_robot) + 2  # the base station: the orchestrator besides the team's nodes


def _netns_environments(team: NetnsTeam, env: dict[str, str], run_dir: Path,
                        peers_range: int) -> dict[str, dict[str, str]]:
    """The environment of each robot's processes, and of the base station's ('')."""
    (run_dir / 'netns').mkdir()
    hosts = {link.robot: profile_environment(env, run_dir / 'netns' / f'{link.robot}.xml',
                                             team.profile(link.robot, peers_range))
             for link in team.links}
    hosts[''] = profile_environment(env, run_dir / 'fastdds_profile.xml',
                                    team.profile(None, peers_range))
    return hosts


def _make_namespaces(team: NetnsTeam, run_dir: Path) -> None:
    """Make the run's namespaces and say where they are (RUN_DIR/netns.json)."""
    try:
        create_namespaces(team)
    except NetnsError as error:
        raise RunFailure(f'--netns: cannot make the namespaces: {error}') from None
    team.write(run_dir / NETNS_FILE)


def _close_bag(scenario: Scenario, parts: list[Path], bag: Path | None,
               reached: float) -> list[str]:
    """Merge the recorders' parts, keep the scenario, recover an unclosed bag, saying so.

    Returns the recorders that did not close their bag or part (recovered, or not recoverable).
    """
    merged = merge_run_bag(scenario, parts, bag, reached) if parts else ()
    keep_scenario(bag, scenario)
    unclosed = [f'the recorder of part {recovery.bag.name}' for recovery in merged or ()]
    if _recover_unclosed_bag(bag, reached):
        unclosed.append('the recorder')
    return unclosed


def _recover_unclosed_bag(bag: Path | None, reached: float) -> bool:
    """Rebuild the bag of a recorder that died before it closed it, and say so; True if it had."""
    if bag is None or not needs_recovery(bag):
        return False
    try:
        recovery = recover_bag(bag)
    except (RecoveryError, OSError) as error:
        print(f'formation: the recorder did not close its bag, which cannot be recovered: '
              f'{error}', file=sys.stderr)
        return True
    if recovery is not None:
        print(f'formation: the recorder did not close its bag; {recovery.describe()} (the run '
              f'had reached t = {reached:.3f} s)', file=sys.stderr)
    return True


def _close_this_process(nodes: list[Node], executor: Executor,
                        context: rclpy.context.Context) -> None:
    """Destroy this process's nodes, then its context, before the children are stopped.

    In that order Fast DDS never waits on a child: a node left to the garbage collector hung it
    at exit, and a child killed while it held a shared-memory port's lock hung the destruction
    of a node that still sent to that port (docs/benchmarks.md).
    """
    for node in nodes:
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    rclpy.try_shutdown(context=context)


def _compose(hosted: list[HostedNode], context: rclpy.context.Context, made: list[Node],
             check: Callable[[], None]) -> None:
    """Create every node in this process into `made`, calling check() before each.

    A constructor's failure is a RunFailure naming the node; whoever made `made` destroys them.
    """
    for node in hosted:
        check()
        try:
            made.append(node.factory(context)())
        except Exception as error:
            raise RunFailure(f'{node.name}: {error}') from error


def _process_commands(layout: str, nodes: list[tuple[NodeSpec, HostedNode]],
                      run_dir: Path) -> list[tuple[str, list[str]]]:
    """(name, command) of each process: one per node, or one host per robot."""
    groups: dict[str, list[tuple[NodeSpec, HostedNode]]] = {}
    for node, item in nodes:
        key = (node.beside or node.fqn) if layout == 'node' else node.namespace
        groups.setdefault(key, []).append((node, item))
    if layout == 'node' and all(len(members) == 1 for members in groups.values()):
        return [(node.fqn, executable_command(node.executable, node.module) + item.arguments)
                for node, item in nodes]
    (run_dir / 'hosts').mkdir(exist_ok=True)
    return [(name, host_command(write_host_file(
        run_dir / 'hosts' / f'{name.strip("/").replace("/", "_")}.json',
        [item for _, item in members]))) for name, members in groups.items()]


def elsewhere_command(name: str, command: list[str], env: dict[str, str]) -> str:
    """`<robot>: env K=V ... COMMAND`: a host's command with the environment it needs."""
    needed = [f'{key}={env[key]}' for key in HOST_ENVIRONMENT if key in env]
    return f'{name.strip("/")}: {shlex.join(["env", *needed, *command])}'


def _loop(driver: Driver, spin_once: Callable[[], None], children: list[Child],
          stop: StopFlag, progress: bool, scenario: Scenario, cpu: Callable[[], float],
          note_shared_memory: Callable[[], None], check: Callable[[], None],
          at_start: Callable[[], None]) -> tuple[float, float]:
    """Spin until the run is done; returns the wall and `cpu` time from the clock's start.

    `check` is called with each check of the children, `at_start` once the clock starts.
    """
    last_check = last_progress = last_note = 0.0
    cpu_start: float | None = None
    period = _PROGRESS_PERIOD if sys.stderr.isatty() else 10 * _PROGRESS_PERIOD
    while not driver.done:
        stop.check()
        spin_once()
        now = time.monotonic()
        if now - last_check < _CHECK_PERIOD:
            continue
        last_check = now
        driver.poll()
        if cpu_start is None and driver.started is not None:
            cpu_start = cpu()
            at_start()
            note_shared_memory()  # every node is ready: each process has made its segments
        _check_children(children)
        check()
        if driver.started is None and now - last_note >= _SHM_NOTE_PERIOD:
            last_note = now
            note_shared_memory()
        if progress and now - last_progress >= period:
            last_progress = now
            _show_progress(driver, scenario)
    if progress:
        _show_progress(driver, scenario)
        print(file=sys.stderr)
    return time.monotonic() - driver.started, cpu() - (cpu_start or 0.0)


def _with_logs(message: str, nodes: tuple[str, ...], children: list[Child]) -> str:
    """The failure message followed by the last lines the nodes at fault printed."""
    for child in children:
        if any(node == child.name or node.startswith(child.name + '/') for node in nodes):
            message += f'\n--- {child.name} ({child.log_path}):\n{child.log_tail(3)}'
    return message


def _let_others_brake(spin_once: Callable[[], None], stop: StopFlag) -> None:
    """Go on spinning BRAKE_WAIT seconds (a signal ends that at once)."""
    deadline = time.monotonic() + BRAKE_WAIT
    while time.monotonic() < deadline:
        stop.check()
        spin_once()


def _check_children(children: list[Child]) -> None:
    for child in children:
        code = child.exit_code()
        if code is not None:
            raise ProcessExited(f'{child.name} exited with code {code}; its log '
                                f'({child.log_path}) ends with:\n{child.log_tail()}')


def _show_progress(driver: Driver, scenario: Scenario) -> None:
    elapsed = time.monotonic() - driver.started if driver.started else 0.0
    rtf = driver.sim_time / elapsed if elapsed > 0 else 0.0
    state = 'running' if driver.started else 'waiting for nodes'
    end = '\r' if sys.stderr.isatty() else '\n'
    print(progress_line(scenario, state, driver.sim_time, rtf), end=end, file=sys.stderr,
          flush=True)
