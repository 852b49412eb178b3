"""Node parameters at the ROS level.

The follower starts on the thesis' defaults, bad parameters are refused at start-up (exit code
2, the parameter named on stderr), every parameter is described and read-only but the follower's
slot and avoidance distance (reshaping while it runs, test_reshape_node).
"""

import math
import os
from pathlib import Path
import signal
import sys
import time
from typing import Sequence

from nav_msgs.msg import Odometry
import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.parameter import Parameter, parameter_value_to_python
import yaml

from formation_ros.nodes.follower import FollowerNode, LIVE
from formation_ros.nodes.leader import LeaderNode
from formation_ros.nodes.obstacle_sensor import ObstacleSensorNode
from formation_ros.nodes.obstacles import ObstacleWorldNode
from formation_ros.nodes.plant import PlantNode
from formation_ros.nodes.recorder import RecorderNode
from formation_ros.params import ParameterError
from formation_ros.scenario.ranges import PARAMETERS
from run_support import DomainLease, isolated_graph, NodeProcess

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = ('plant', 'leader', 'follower')
START_TIMEOUT = 20.0  # [s] generous: a loaded machine starts rclpy slowly
EXIT_PROMPTLY = 5.0  # [s] from SIGINT to exit
BUILTIN = {'use_sim_time', 'start_type_description_service'}

# SPEC "Robot model (paper defaults)" and Table I follower gains, written out independently of
# the code's defaults.
THESIS_DEFAULTS = {
    'mass': 5.0, 'inertia': 3.0, 'half_track': 0.175, 'wheel_radius': 0.08, 'front_offset': 0.45,
    'friction': [0.5, 0.25, 0.75, 0.3],
    'k1': 7.0, 'k2': 20.0, 'k3': 0.01, 'k4': 40.0, 'kv': 1.0,
    'leader_model.mass': 5.0, 'leader_model.inertia': 3.0, 'leader_model.half_track': 0.175,
    'leader_model.wheel_radius': 0.08, 'leader_model.front_offset': 0.45,
    'leader_model.friction': [0.5, 0.25, 0.75, 0.3],
    'mode': 'computed_torque', 'lockstep': False, 'use_sim_time': False,
}


def executable(name: str) -> str:
    path = BIN / name
    if not path.exists():
        pytest.fail(f'{path} missing: run `.venv/bin/pip install --no-deps --force-reinstall .`')
    return str(path)


@pytest.fixture
def processes():
    """Start node processes; each is stopped (SIGINT, then SIGKILL) and checked at teardown."""
    started: list[NodeProcess] = []
    leases: list = []

    def start(argv: list[str], domain_id: int | None = None) -> NodeProcess:
        if domain_id is None:
            leases.append(DomainLease())
            domain_id = leases[-1].domain_id
        process = NodeProcess(argv, domain_id, cwd=str(ROOT))
        started.append(process)
        return process
    yield start
    failures = []
    for process in started:  # stop every one, even when one of them fails its check
        try:
            process.stop()
        except AssertionError as error:
            failures.append(str(error))
    for lease in leases:
        lease.release()
    assert not failures, failures


def test_follower_starts_on_thesis_defaults_and_waits(processes, monkeypatch):
    with isolated_graph(monkeypatch) as graph:
        follower = processes([executable('follower'), '--ros-args', '-p', 'leader:=robot1',
                              '-r', '__ns:=/robot2'], graph.domain_id)
        follower.wait_for_output('waiting for', START_TIMEOUT)

        client = graph.tester.create_client(GetParameters, '/robot2/follower/get_parameters')
        graph.spin_until(client.service_is_ready, START_TIMEOUT,
                         '/robot2/follower/get_parameters')
        future = client.call_async(GetParameters.Request(names=list(THESIS_DEFAULTS)))
        graph.spin_until(future.done, 10.0, 'the get_parameters response')
        values = future.result().values
        assert all(value.type != ParameterType.PARAMETER_NOT_SET for value in values)
        got = {name: parameter_value_to_python(value)
               for name, value in zip(THESIS_DEFAULTS, values)}
        got = {name: list(value) if isinstance(value, (list, tuple)) or hasattr(value, 'tolist')
               else value for name, value in got.items()}
        assert got == THESIS_DEFAULTS
        graph.tester.destroy_client(client)

    assert follower.process.poll() is None, follower.output
    follower.interrupt()
    started = time.monotonic()
    code = follower.wait(EXIT_PROMPTLY)
    assert time.monotonic() - started < EXIT_PROMPTLY
    output = follower.output
    assert code == 0, output
    assert 'waiting for /robot2/odom, /robot1/formation/state, /robot1/wheel_torques' in output
    for bad in ('ERROR', 'FATAL', 'Traceback', 'WARN'):
        assert bad not in output, output


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_node_busy_in_a_callback_stops_cleanly_on_a_signal(processes, monkeypatch, signum):
    # the plant integrates nearly all the time (2 ms period, 3000 RK4 substeps a tick), so the
    # signal lands inside a callback: that callback finishes and publishes, then the node stops
    with isolated_graph(monkeypatch) as graph:
        odom = graph.recorder(Odometry, '/odom')
        plant = processes([executable('plant'), '--ros-args', '-p', 'dt:=0.002',
                           '-p', 'physics_substeps:=3000'], graph.domain_id)
        graph.spin_until(lambda: len(odom) >= 3, START_TIMEOUT, "the plant's odometry")
    os.killpg(plant.pgid, signum)
    started = time.monotonic()
    code = plant.wait(EXIT_PROMPTLY)
    assert time.monotonic() - started < EXIT_PROMPTLY
    assert code == 0, plant.output
    for bad in ('FATAL', 'Traceback', 'context is invalid'):
        assert bad not in plant.output, plant.output


FOLLOWER = ('-r', '__ns:=/robot2', '-p', 'leader:=robot1')
REFUSED = [
    ('plant', ('-p', 'mass:=-1.0'), 'mass'),
    ('follower', FOLLOWER + ('-p', 'mass:=-1.0'), 'mass'),
    ('leader', ('-p', 'mass:=-1.0'), 'mass'),
    ('follower', FOLLOWER + ('-p', 'inertia:=1.0'), 'inertia'),  # m d² = 1.0125
    ('plant', ('-p', 'inertia:=1.0'), 'inertia'),
    ('follower', FOLLOWER + ('-p', 'leader_model.inertia:=1.0'), 'leader_model.inertia'),
    ('follower', FOLLOWER + ('-p', 'mode:=pid'), 'mode'),
    ('leader', ('-p', 'mode:=pid'), 'mode'),
    ('follower', ('-r', '__ns:=/robot2'), 'leader'),
    ('follower', ('-r', '__ns:=/robot2', '-p', 'leader:=robot2'), 'leader'),
    ('follower', ('-r', '__ns:=/robot2', '-p', 'leader:=/robot2/'), 'leader'),
    ('follower', FOLLOWER + ('-p', 'separaton:=1.5'), 'separaton'),
    ('leader', ('-p', 'refrence.speed:=1.0'), 'refrence.speed'),
    ('leader', ('-p', 'reference.speed_profile:=[0.0, 0.0, 2.0]'), 'reference.speed_profile'),
    ('leader', ('-p', 'reference.speed_profile:=[0.0, 0.0, 2.0, -1.0]'),
     'reference.speed_profile: speed[1]: v must be >= 0'),
    ('leader', ('-p', 'reference.speed_profile:=[0.0, 0.0, 2.0, .nan]'),
     'reference.speed_profile: speed[1]: must be a finite'),
    ('leader', ('-p', 'reference.type:=turn', '-p', 'reference.speed_profile:=[0.0, 1.0]'),
     'reference.speed: a speed profile is for a line only'),
    ('leader', ('-p', 'reference.type:=waypoints', '-p', 'reference.waypoints:=[0.0, 0.0, 1.0, '
                '0.0]', '-p', 'reference.stop_deceleration:=0.1'),
     'reference.stop_deceleration: stopping from 1 m/s at 0.1 m/s^2 needs 5 m'),
    ('plant', ('-p', 'initial_pos:=[1.0, 2.0, 0.0]'), 'initial_pos'),
    ('plant', ('-p', 'dt:=0.0'), 'dt'),
    ('plant', ('-p', 'lockstep:=true'), 'lockstep'),
    ('leader', ('-p', 'lockstep:=true'), 'lockstep'),
    ('follower', FOLLOWER + ('-p', 'lockstep:=true'), 'lockstep'),
    ('plant', ('-p', 'friction:=[0.5, 0.25, 0.75]'), 'friction'),
    ('follower', FOLLOWER + ('-p', 'leader_model.friction:=[0.5, 0.25, 0.75]'),
     'leader_model.friction'),
]


def refusal(process: NodeProcess, program: str) -> str:
    """The one `<program>: refused: ...` line of a process that exited with code 2."""
    code = process.wait(START_TIMEOUT)
    stderr = ''.join(process.stderr)
    assert code == 2, process.output
    lines = [line for line in stderr.splitlines() if line.startswith(f'{program}: refused:')]
    assert len(lines) == 1, stderr
    assert 'Traceback' not in process.output
    return lines[0]


FACTORIES = {'plant': PlantNode, 'leader': LeaderNode, 'follower': FollowerNode}


def ros_arguments(args: Sequence[str]) -> tuple[str, list[Parameter]]:
    """The namespace and parameters of `-r __ns:=NS -p NAME:=VALUE ...`, VALUEs read as YAML."""
    namespace, parameters = '/', []
    for flag, assignment in zip(args[::2], args[1::2]):
        name, value = assignment.split(':=', 1)
        if flag == '-r':
            assert name == '__ns', assignment
            namespace = value
        else:
            parameters.append(Parameter(name, value=yaml.safe_load(value)))
    return namespace, parameters


@pytest.mark.parametrize('name, args, parameter', REFUSED,
                         ids=[f'{name}-{" ".join(args[-2:])}' for name, args, _ in REFUSED])
def test_refused_at_start_up(monkeypatch, name, args, parameter):
    # The node's construction refuses, in this process: run_nodes turns any refusal into exit 2
    # and the one `<program>: refused: ...` line, which test_console_script_refuses checks for
    # each of these executables as a process.
    namespace, parameters = ros_arguments(args)
    with isolated_graph(monkeypatch) as graph:
        with pytest.raises((ParameterError, ParameterException)) as refused:
            graph.add(FACTORIES[name](context=graph.context, namespace=namespace,
                                      parameter_overrides=parameters))
    assert parameter in str(refused.value)


@pytest.mark.parametrize('name, args, parameter', [
    ('plant', ('-p', 'dt:=0.0'), 'dt'),
    ('leader', ('-p', 'mode:=pid'), 'mode'),
    ('follower', ('-r', '__ns:=/robot2', '-p', 'leader:=robot2'), 'leader'),
])
def test_console_script_refuses(processes, name, args, parameter):
    process = processes([executable(name), '--ros-args', *args])
    assert parameter in refusal(process, name)


@pytest.mark.parametrize('factory, namespace, parameters', [
    (PlantNode, '/robot1', {}),
    (LeaderNode, '/robot1', {}),
    (FollowerNode, '/robot2', {'leader': 'robot1'}),
    (FollowerNode, '/robot2', {'leader': 'robot1', 'publish_effort_array': True}),
], ids=['plant', 'leader', 'follower', 'follower-effort-array'])
def test_every_parameter_is_described_and_read_only(monkeypatch, factory, namespace, parameters):
    live = set(LIVE) if factory is FollowerNode else set()
    with isolated_graph(monkeypatch) as graph:
        node = graph.start(factory, namespace, **parameters)
        names = [name for name in node.list_parameters([], 0).names if name not in BUILTIN]
        assert len(names) >= 10
        undescribed = [name for name in names if not node.describe_parameter(name)
                       .description.strip()]
        assert not undescribed
        writable = [name for name in names if not node.describe_parameter(name).read_only]
        assert set(writable) == live
        for name in names:  # every number has a range, every range contains its default
            descriptor = node.describe_parameter(name)
            try:
                value = node.get_parameter(name).value
            except ParameterUninitializedException:  # an array declared by type, empty
                continue
            if isinstance(value, float):
                (bounds,) = descriptor.floating_point_range
                assert bounds.from_value <= value <= bounds.to_value, name
                # finite, but for the limits.*, whose default +inf (no limit) ends their range
                assert math.isfinite(value) or (
                    name.startswith('limits.') and value == bounds.to_value == math.inf), name


def test_every_number_of_every_node_has_its_range_from_the_one_table(monkeypatch, tmp_path):
    # the scenario loader checks the same table (test_scenario: the loader refuses every value
    # a node would refuse)
    obstacles = tmp_path / 'obstacles.yaml'
    obstacles.write_text('obstacles: []\n')
    declared: dict[str, tuple] = {}
    with isolated_graph(monkeypatch) as graph:
        for factory, namespace, parameters in (
                (PlantNode, '/robot1', {}), (LeaderNode, '/robot1', {}),
                (FollowerNode, '/robot2', {'leader': 'robot1'}),
                (ObstacleSensorNode, '/robot1', {}),
                (ObstacleWorldNode, '/formation', {'obstacles_file': str(obstacles)}),
                (RecorderNode, '/formation', {'bag': str(tmp_path / 'bag'),
                                              'robots': ['robot1']})):
            node = graph.start(factory, namespace, **parameters)
            for name in node.list_parameters([], 0).names:
                descriptor = node.describe_parameter(name)
                bounds = [(item.from_value, item.to_value) for item in (
                    *descriptor.floating_point_range, *descriptor.integer_range)]
                if bounds:
                    assert bounds == [tuple(PARAMETERS[name])], name
                    declared[name] = bounds[0]
    assert set(declared) == set(PARAMETERS)  # and the table lists nothing no node declares
