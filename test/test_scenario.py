"""Scenario files: validation messages, merging, references, the core team and the configs."""

import copy
import dataclasses
from dataclasses import replace
from functools import cache
import math
from pathlib import Path
import re

import pytest
import yaml

from core_support import core_records
from formation_ros.core.avoidance import AvoidanceParams
from formation_ros.core.contact import RobotClearance
from formation_ros.core.control import ComputedTorque, PerfectVelocityTracking
from formation_ros.core.follower import FollowerController
from formation_ros.core.formation import FollowerGains, Slot, SlotEvent, target_point
from formation_ros.core.geometry import rear_from_front, RobotState, wrap_angle
from formation_ros.core.leader import LeaderController, LeaderGains
from formation_ros.core.metrics import FormationMetrics, slot_errors, Tolerance
from formation_ros.core.model import Disturbance, RobotModel
from formation_ros.core.nn import Case1, NNParams, NNTorque
from formation_ros.core.team import TeamSimulation
from formation_ros.core.timing import seconds
from formation_ros.orchestrator.graph import graph_nodes, reference_parameters
from formation_ros.scenario.model import (_check_cycles, load_scenario, parse_scenario,
                                          random_friction, RobotSpec, SAFE_CHAIN_DEPTH,
                                          Scenario, ScenarioError)
from formation_ros.scenario.ranges import PARAMETERS, Range

CONFIG = Path(__file__).resolve().parents[1] / 'config'
DELETE = object()
MINIMAL = {
    'dt': 0.01,
    'duration': 1.0,
    'robots': [
        {'name': 'robot1', 'role': 'leader', 'reference': {'type': 'line', 'speed': 1.0}},
        {'name': 'robot2', 'role': 'follower', 'leader': 'robot1', 'separation': 2.0,
         'bearing_deg': 120.0, 'pose': {'x': -2.0, 'y': 2.0}},
        {'name': 'robot3', 'role': 'follower', 'leader': 'robot2', 'separation': 2.0,
         'bearing_deg': -120.0, 'pose': {'x': -4.0, 'y': 0.0}},
    ],
}


def scenario_data(*changes: tuple[tuple, object]) -> dict:
    """A deep copy of MINIMAL with values set (or DELETEd) at key paths."""
    data = copy.deepcopy(MINIMAL)
    for path, value in changes:
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        if value is DELETE:
            del parent[path[-1]]
        else:
            parent[path[-1]] = value
    return data


def parse(*changes: tuple[tuple, object]) -> Scenario:
    return parse_scenario(scenario_data(*changes))


FOLLOWER_OF_3 = {'name': 'robot1', 'role': 'follower', 'leader': 'robot3', 'separation': 2.0,
                 'bearing_deg': 180.0}
REFERENCE = ('robots', 0, 'reference')
BAD = [
    # top level
    (('colour',), 'red', r'^colour: unknown key \(allowed: name, dt, duration, clock, '),
    (('dt',), DELETE, r'^dt: required key is missing'),
    (('dt',), '0.01', r"^dt: must be a number, got str '0.01'"),
    (('dt',), True, r'^dt: must be a number, got bool'),
    (('dt',), math.nan, r'^dt: must be finite, got nan'),
    (('dt',), 0.0, r'^dt: must be in \[0.0001, 0.1\], got 0'),
    (('dt',), 0.5, r'^dt: must be in \[0.0001, 0.1\], got 0.5'),
    (('dt',), 1e-7, r'^dt: must be in \[0.0001, 0.1\], got 1e-07'),
    (('duration',), -math.inf, r'^duration: must be finite'),
    (('duration',), 0.005, r'^duration: must be >= dt = 0.01, got 0.005'),
    (('clock',), 'fast', r"^clock: must be one of lockstep, realtime, got str 'fast'"),
    (('physics_substeps',), 0, r'^physics_substeps: must be in \[1, 10000\], got 0'),
    (('physics_substeps',), 2.5, r'^physics_substeps: must be an integer, got float 2.5'),
    (('transient',), 1.0, r'^transient: must be < duration = 1, got 1'),
    (('transient',), -0.1, r'^transient: must be >= 0'),
    (('name',), '', r'^name: must be a non-empty string'),
    (('robots',), [], r'^robots: must list at least one robot'),
    (('robots',), {'robot1': {}}, r'^robots: must be a list, got dict'),
    # defaults
    (('defaults',), [], r'^defaults: must be a mapping, got list'),
    (('defaults',), {'speed': 1.0}, r'^defaults.speed: unknown key \(allowed: mode, plant, '),
    (('defaults',), {'mode': 'magic'},
     r"^defaults.mode: must be one of computed_torque, kinematic, nn, case1, got str 'magic'"),
    (('defaults',), {'model': {'mass': -1.0}},
     r'^defaults.model.mass: must be in \[0.001, 10000\], got -1$'),
    (('defaults',), {'model': {'weight': 1.0}},
     r'^defaults.model.weight: unknown key \(allowed: mass, inertia, wheel_radius, '),
    (('defaults',), {'leader_gains': {'k1': 0.0}},
     r'^defaults.leader_gains.k1: must be in \[1e-09, 1e\+06\], got 0$'),
    (('defaults',), {'follower_gains': {'kv': '1'}},
     r'^defaults.follower_gains.kv: must be a number, got str'),
    (('defaults',), {'disturbance': {'amplitude': [1.0]}},
     r'^defaults.disturbance.amplitude: must be a list of 2 numbers, got 1'),
    # robots
    (('robots', 0, 'colour'), 'red', r'^robots\[0\].colour: unknown key \(allowed: name, role, '),
    (('robots', 1), 'robot2', r"^robots\[1\]: must be a mapping, got str 'robot2'"),
    (('robots', 1, 'name'), DELETE, r'^robots\[1\].name: required key is missing'),
    (('robots', 1, 'name'), 'robot-2', r"^robots\[1\].name: must be a name .*got str 'robot-2'"),
    (('robots', 2, 'name'), 'robot1',
     r"^robots\[2\].name: duplicate robot name 'robot1' \(first at robots\[0\]\)"),
    (('robots', 1, 'role'), 'boss', r'^robots\[1\].role: must be one of leader, follower'),
    (('robots', 0, 'leader'), 'robot2', r'^robots\[0\].leader: not allowed for a leader'),
    (('robots', 0, 'follower_gains'), {}, r'^robots\[0\].follower_gains: not allowed for a lea'),
    (('robots', 1, 'reference'), {}, r'^robots\[1\].reference: not allowed for a follower'),
    (REFERENCE, DELETE, r'^robots\[0\].reference: required key is missing'),
    (('robots', 1, 'leader'), DELETE, r'^robots\[1\].leader: required key is missing'),
    (('robots', 1, 'separation'), DELETE, r'^robots\[1\].separation: required key is missing'),
    (('robots', 1, 'bearing_deg'), DELETE, r'^robots\[1\].bearing_deg: required key is missing'),
    (('robots', 1, 'separation'), -1.0,
     r'^robots\[1\].separation: must be in \[0.001, 10000\], got -1$'),
    (('robots', 1, 'bearing_deg'), 200.0, r'^robots\[1\].bearing_deg: must be in \[-180, 180\]'),
    (('robots', 1, 'bearing_deg'), math.inf, r'^robots\[1\].bearing_deg: must be finite'),
    (('robots', 2, 'leader'), 'robot9',
     r"^robots\[2\].leader: unknown robot 'robot9' \(known: robot1, robot2, robot3\)"),
    (('robots', 2, 'leader'), 'robot3', r'^robots\[2\].leader: robot3 cannot lead itself'),
    (('robots', 1, 'leader'), 'robot3',
     r'^robots\[1\].leader: leader cycle robot2 -> robot3 -> robot2'),
    (('robots', 0), FOLLOWER_OF_3, r'^robots: no robot has role leader'),
    (('robots', 1, 'pose'), {'x': 1.0, 'z': 0.0},
     r'^robots\[1\].pose.z: unknown key \(allowed: x, y, yaw_deg\)'),
    (('robots', 1, 'pose'), {'yaw_deg': math.nan}, r'^robots\[1\].pose.yaw_deg: must be finite'),
    (('robots', 1, 'pose'), {'x': None}, r'^robots\[1\].pose.x: must be a number, got null'),
    (('robots', 1, 'model'), {'friction': [0.5, 0.25, 0.75]},
     r'^robots\[1\].model.friction: must be a list of 4 numbers, got 3'),
    (('robots', 1, 'model'), {'friction': [0.5, 0.25, 0.75, 'x']},
     r'^robots\[1\].model.friction\[3\]: must be a number'),
    (('robots', 1, 'model'), {'friction': [0.5, 0.25, 0.75, -1.0]},
     r'^robots\[1\].model.friction: coefficients must be finite and >= 0'),
    (('robots', 0, 'model'), {'mass': -1.0},
     r'^robots\[0\].model.mass: must be in \[0.001, 10000\], got -1$'),
    (('robots', 0, 'model'), {'inertia': 1.0}, r'^robots\[0\].model.inertia: must exceed'),
    (('robots', 0, 'model'), {'sign_band': '1e-3'},
     r"^robots\[0\].model.sign_band: must be a number, got str '1e-3' \(YAML 1.1"),
    (('robots', 0, 'plant_model'), {'mass': 20.0},
     r'^robots\[0\].plant_model.inertia: must exceed mass \* front_offset'),
    (('robots', 0, 'plant_model'), {'mass': 0.0},
     r'^robots\[0\].plant_model.mass: must be in \[0.001, 10000\], got 0$'),
    (('robots', 0, 'disturbance'), {'frequency': -1.0},
     r'^robots\[0\].disturbance.frequency: must be in \[0, 1000\], got -1$'),
    (('robots', 0, 'disturbance'), {'phase': 1.0},
     r'^robots\[0\].disturbance.phase: unknown key \(allowed: amplitude, frequency\)'),
    (('robots', 0, 'leader_gains'), {'k4': -1.0},
     r'^robots\[0\].leader_gains.k4: must be in \[1e-09, 1e\+06\], got -1$'),
    (('robots', 1, 'follower_gains'), {'k5': 1.0},
     r'^robots\[1\].follower_gains.k5: unknown key \(allowed: k1, k2, k3, k4, kv\)'),
    (('robots', 0, 'mode'), 'neural', r'^robots\[0\].mode: must be one of computed_torque, kin'),
    (('robots', 0, 'plant'), 'gazebo', r'^robots\[0\].plant: must be one of sim, external'),
    # unknown dynamics: random plant friction and the NN parameters
    (('friction_seed',), -1, r'^friction_seed: must be >= 0, got -1'),
    (('friction_seed',), 1.5, r'^friction_seed: must be an integer, got float 1.5'),
    (('defaults',), {'model': {'friction': 'random'}},
     r'^defaults.model.friction: random is only for plant_model'),
    (('robots', 1, 'model'), {'friction': 'random'},
     r'^robots\[1\].model.friction: random is only for plant_model'),
    (('robots', 1, 'plant_model'), {'friction': 'randm'},
     r"^robots\[1\].plant_model.friction: must be a list, got str 'randm'"),
    (('robots', 1, 'plant_model'), {'friction': 'random', 'mass': -1.0},
     r'^robots\[1\].plant_model.mass: must be in \[0.001, 10000\]'),
    (('defaults',), {'nn': []}, r'^defaults.nn: must be a mapping, got list'),
    (('defaults',), {'nn': {'neurons': 5}},
     r'^defaults.nn.neurons: unknown key \(allowed: hidden, seed, gain, kappa, first_layer, '),
    (('defaults',), {'nn': {'hidden': 0}}, r'^defaults.nn.hidden: must be in \[1, 10000\], got 0'),
    (('robots', 0, 'nn'), {'hidden': 2.5}, r'^robots\[0\].nn.hidden: must be an integer, got '),
    (('robots', 1, 'nn'), {'seed': -3},
     r'^robots\[1\].nn.seed: must be in \[0, 2147483647\], got -3'),
    (('robots', 1, 'nn'), {'kappa': 0.0},
     r'^robots\[1\].nn.kappa: must be in \[1e-09, 1e\+09\], got 0'),
    (('robots', 1, 'nn'), {'gain': 'big'}, r'^robots\[1\].nn.gain: must be a number, got str'),
    (('robots', 1, 'nn'), {'bias': 'yes'}, r'^robots\[1\].nn.bias: must be true or false, got s'),
    (('robots', 1, 'nn'), {'first_layer': 3},
     r'^robots\[1\].nn.first_layer: must be a string, got int 3'),
    (('robots', 1, 'nn'), {'first_layer': 'cauchy'},
     r"^robots\[1\].nn.first_layer: must be one of uniform, normal, got 'cauchy'"),
    (('robots', 2, 'nn'), {'weight_bound': -1.0},
     r'^robots\[2\].nn.weight_bound: must be in \[0, 1e\+09\], got -1'),
    # references
    (REFERENCE, {'speed': 1.0}, r'^robots\[0\].reference.type: required key is missing'),
    (REFERENCE, {'type': 'spiral'},
     r'^robots\[0\].reference.type: must be one of line, turn, accel_turn, waypoints'),
    (REFERENCE, {'type': 'line', 'speed': 1.0, 'yaw_rate': 0.1},
     r'^robots\[0\].reference.yaw_rate: unknown key \(allowed: type, speed, start\)'),
    (REFERENCE, {'type': 'line'}, r'^robots\[0\].reference.speed: required key is missing'),
    (REFERENCE, {'type': 'line', 'speed': 0.0},
     r'^robots\[0\].reference.speed: must be in \(0, 1e\+06\], got 0'),
    (REFERENCE, {'type': 'line', 'speed': 1.0, 'start': {'x': 'a'}},
     r'^robots\[0\].reference.start.x: must be a number'),
    (REFERENCE, {'type': 'turn', 'speed': 1.0},
     r'^robots\[0\].reference.yaw_rate: required key is missing'),
    (REFERENCE, {'type': 'accel_turn', 'speed': 1.0, 'turn_start': 2.0, 'turn_angle_deg': 90.0,
                 'angular_acceleration': 0.0, 'max_yaw_rate': 0.2},
     r'^robots\[0\].reference.angular_acceleration: must be in \(0, 1e\+06\]'),
    (REFERENCE, {'type': 'accel_turn', 'speed': 1.0, 'turn_start': -2.0, 'turn_angle_deg': 90.0,
                 'angular_acceleration': 0.1, 'max_yaw_rate': 0.2},
     r'^robots\[0\].reference.turn_start: must be in \[0, 1e\+06\]'),
    (REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5, 'points': [[0, 0], [1, 0]],
                 'start': {}},
     r'^robots\[0\].reference.start: unknown key \(allowed: type, speed, points, turn_rate, '
     r'stop_deceleration\)'),
    (REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5, 'points': [[0, 0]]},
     r'^robots\[0\].reference.points: need at least two points'),
    (REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5, 'points': [[0, 0], [1]]},
     r'^robots\[0\].reference.points\[1\]: must be a list of 2 numbers, got 1'),
    (REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5, 'points': 'a'},
     r'^robots\[0\].reference.points: must be a list'),
    (REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5,
                 'points': [[0, 0], [0, 0]]},
     r'^robots\[0\].reference.points\[1\]: repeats the previous point'),
    (REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5,
                 'points': [[0, 0], [1, 0], [1, 1]]},
     r'^robots\[0\].reference.points\[0\]..\[1\]: the leg is 1 m but'),
    (REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.0, 'points': [[0, 0], [1, 0]]},
     r'^robots\[0\].reference.turn_rate: must be in \(0, 1e\+06\]'),
    # references that stop
    (REFERENCE, {'type': 'line', 'speed': [[0, 0], [2, 1], [1, 0]]},
     r'^robots\[0\].reference.speed\[2\]: times must increase, got 1.0 after 2.0'),
    (REFERENCE, {'type': 'line', 'speed': [[0, 0], [2, -1]]},
     r'^robots\[0\].reference.speed\[1\]: v must be >= 0'),
    (REFERENCE, {'type': 'line', 'speed': [[1, 0]]},
     r'^robots\[0\].reference.speed\[0\]: the profile starts at t = 0'),
    (REFERENCE, {'type': 'line', 'speed': []},
     r'^robots\[0\].reference.speed: a speed profile needs at least one'),
    (REFERENCE, {'type': 'line', 'speed': [[0, 0], [2]]},
     r'^robots\[0\].reference.speed\[1\]: must be a list of 2 numbers, got 1'),
    (REFERENCE, {'type': 'line', 'speed': [[0, 0], [2, '.5']]},
     r"^robots\[0\].reference.speed\[1\]\[1\]: must be a number, got str '.5'"),
    (REFERENCE, {'type': 'line', 'speed': [[0, 0], [2, float('nan')]]},
     r'^robots\[0\].reference.speed\[1\]\[1\]: must be finite'),
    (REFERENCE, {'type': 'turn', 'speed': [[0, 1]], 'yaw_rate': 0.2},
     r'^robots\[0\].reference.speed: a speed profile is for a line only'),
    (REFERENCE, {'type': 'line', 'speed': 1.0, 'stop_deceleration': 0.5},
     r'^robots\[0\].reference.stop_deceleration: unknown key \(allowed: type, speed, start\)'),
    (REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5, 'points': [[0, 0], [1, 0]],
                 'stop_deceleration': 0.0},
     r'^robots\[0\].reference.stop_deceleration: must be in \(0, 1e\+06\]'),
    (REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5, 'points': [[0, 0], [1, 0]],
                 'stop_deceleration': 0.1},
     r'^robots\[0\].reference.stop_deceleration: stopping from 1 m/s at 0.1 m/s\^2 needs 5 m'),
]


@pytest.mark.parametrize(('path', 'value', 'match'), BAD)
def test_bad_field_is_named(path: tuple, value: object, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse((path, value))


def test_minimal_scenario_defaults() -> None:
    scenario = parse()
    assert scenario.name == '<scenario>'
    assert (scenario.clock, scenario.physics_substeps) == ('lockstep', 10)
    assert scenario.transient == pytest.approx(1.0 / 3.0)
    assert (scenario.dt_ns, scenario.steps) == (10_000_000, 100)
    leader, follower, _ = scenario.robots
    assert leader == RobotSpec(
        name='robot1', role='leader', leader=None, slot=None, pose=RobotState(0.0, 0.0, 0.0),
        mode='computed_torque', model=RobotModel(), plant_model=RobotModel(),
        disturbance=Disturbance(), leader_gains=LeaderGains(), follower_gains=None, plant='sim',
        reference=leader.reference)
    assert (follower.leader, follower.slot) == ('robot1', Slot(2.0, math.radians(120.0)))
    assert (follower.leader_gains, follower.follower_gains) == (None, FollowerGains())


@pytest.mark.parametrize('data', [[], None, 'dt: 1', 3.0])
def test_not_a_mapping_names_the_source(data: object) -> None:
    with pytest.raises(ScenarioError, match=r'^my.yaml: must be a mapping'):
        parse_scenario(data, 'my.yaml')


def test_non_string_key() -> None:
    with pytest.raises(ScenarioError, match=r'^robots\[0\].pose: keys must be strings'):
        parse((('robots', 0, 'pose'), {1: 2.0}))


def test_defaults_merge_key_by_key() -> None:
    scenario = parse(
        (('defaults',), {'mode': 'kinematic', 'model': {'mass': 6.0, 'inertia': 4.0},
                         'plant_model': {'max_wheel_torque': 50.0},
                         'leader_gains': {'k1': 11.0}, 'follower_gains': {'kv': 2.0},
                         'disturbance': {'amplitude': [1.0, 2.0]}}),
        (('robots', 0, 'leader_gains'), {'k2': 6.0}),
        (('robots', 1, 'mode'), 'computed_torque'),
        (('robots', 1, 'model'), {'inertia': 5.0}),
        (('robots', 1, 'disturbance'), {'frequency': 2.0}),
        (('robots', 2, 'plant_model'), {'mass': 7.0}))
    robot1, robot2, robot3 = scenario.robots
    assert [robot.mode for robot in scenario.robots] == ['kinematic', 'computed_torque',
                                                         'kinematic']
    assert robot1.model == robot3.model == RobotModel(mass=6.0, inertia=4.0)
    assert robot2.model == RobotModel(mass=6.0, inertia=5.0)
    assert robot1.plant_model == replace(robot1.model, max_wheel_torque=50.0)
    assert robot3.plant_model == RobotModel(mass=7.0, inertia=4.0, max_wheel_torque=50.0)
    assert robot1.leader_gains == LeaderGains(k1=11.0, k2=6.0)
    assert robot2.follower_gains == robot3.follower_gains == FollowerGains(kv=2.0)
    assert robot1.disturbance == Disturbance((1.0, 2.0))
    assert robot2.disturbance == Disturbance((1.0, 2.0), 2.0)


def test_merged_model_error_names_where_each_field_was_set() -> None:
    with pytest.raises(ScenarioError, match=r'^robots\[0\].model.inertia: must exceed'):
        parse((('defaults',), {'model': {'mass': 20.0}}))
    with pytest.raises(ScenarioError, match=r'^defaults.model.inertia: must exceed'):
        parse((('defaults',), {'model': {'inertia': 0.5}}))
    with pytest.raises(ScenarioError, match=r'^robots\[1\].model.inertia: must exceed'):
        parse((('defaults',), {'model': {'mass': 20.0}}),
              (('robots', 0, 'model'), {'inertia': 5.0}))


def test_pose_and_slot_in_radians() -> None:
    scenario = parse((('robots', 1, 'pose'), {'x': 1.0, 'y': -2.0, 'yaw_deg': -90.0}),
                     (('robots', 2, 'bearing_deg'), -180.0))
    assert scenario.robot('robot2').pose == RobotState(1.0, -2.0, -math.pi / 2)
    assert scenario.robot('robot3').slot == Slot(2.0, -math.pi)


def test_lookups() -> None:
    scenario = parse()
    assert [robot.name for robot in scenario.leaders()] == ['robot1']
    assert [robot.name for robot in scenario.followers()] == ['robot2', 'robot3']
    assert scenario.robot('robot3') is scenario.robots[2]
    with pytest.raises(ScenarioError, match=r"^robots: no robot named 'robot4'"):
        scenario.robot('robot4')


def test_with_overrides() -> None:
    scenario = parse()
    shorter = scenario.with_overrides(duration=0.5)
    assert (shorter.duration, shorter.steps) == (0.5, 50)
    assert shorter.transient == pytest.approx(0.5 / 3.0)  # a default transient follows
    assert shorter.robots == scenario.robots
    assert scenario.with_overrides(clock='realtime').clock == 'realtime'
    assert scenario.with_overrides() == scenario
    assert scenario.duration == 1.0


@pytest.mark.parametrize(('overrides', 'match'), [
    ({'duration': 0.0}, r'^duration: must be in \(0, 1e\+06\], got 0'),
    ({'duration': 0.001}, r'^duration: must be >= dt'),
    ({'duration': 0.2}, r'^transient: must be < duration = 0.2, got 0.5'),
    ({'clock': 'fast'}, r'^clock: must be one of lockstep, realtime'),
])
def test_with_overrides_is_validated(overrides: dict, match: str) -> None:
    scenario = parse((('transient',), 0.5))
    with pytest.raises(ScenarioError, match=match):
        scenario.with_overrides(**overrides)


def test_with_overrides_is_independent_of_the_input_mapping() -> None:
    data = scenario_data()
    scenario = parse_scenario(data)
    data['dt'] = 'broken'
    assert scenario.with_overrides(duration=2.0).dt == 0.01


def test_reference_starts_at_the_leaders_front_point() -> None:
    scenario = parse((('robots', 0, 'pose'), {'x': 1.0, 'y': 2.0, 'yaw_deg': 90.0}))
    leader = scenario.robot('robot1')
    start = scenario.reference_start(leader)
    assert start == pytest.approx((1.0, 2.45, math.pi / 2))
    sample = leader.reference.build(start).sample(1.0)
    assert (sample.x, sample.y, sample.yaw) == pytest.approx((1.0, 3.45, math.pi / 2))


def test_reference_start_given() -> None:
    scenario = parse(((*REFERENCE, 'start'), {'x': 3.0, 'y': 4.0, 'yaw_deg': 180.0}))
    assert scenario.reference_start(scenario.robot('robot1')) == pytest.approx((3.0, 4.0,
                                                                                math.pi))


def test_reference_start_of_waypoints_is_the_first_point() -> None:
    scenario = parse((REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5,
                                  'points': [[1.0, 1.0], [1.0, 5.0]]}))
    assert scenario.reference_start(scenario.robot('robot1')) == pytest.approx((1.0, 1.0,
                                                                                math.pi / 2))


def test_follower_has_no_reference_start() -> None:
    scenario = parse()
    with pytest.raises(ScenarioError, match=r'^robots\[1\].reference: robot2 is a follower'):
        scenario.reference_start(scenario.robot('robot2'))


@pytest.mark.parametrize(('reference', 'params', 't', 'v', 'w'), [
    ({'type': 'line', 'speed': 2.0}, {'speed': 2.0}, 1.0, 2.0, 0.0),
    ({'type': 'turn', 'speed': 1.0, 'yaw_rate': -0.5}, {'speed': 1.0, 'yaw_rate': -0.5}, 1.0,
     1.0, -0.5),
    ({'type': 'accel_turn', 'speed': 1.0, 'turn_start': 1.0, 'turn_angle_deg': 90.0,
      'angular_acceleration': 0.1, 'max_yaw_rate': 0.2},
     {'speed': 1.0, 'turn_start': 1.0, 'turn_angle': math.pi / 2, 'angular_acceleration': 0.1,
      'max_yaw_rate': 0.2}, 3.0, 1.0, 0.2),
    ({'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5, 'points': [[0, 0], [10, 0], [10, 10]]},
     {'speed': 1.0, 'turn_rate': 0.5, 'waypoints': ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0))}, 9.0,
     1.0, 0.5),
])
def test_reference_types(reference: dict, params: dict, t: float, v: float, w: float) -> None:
    spec = parse((REFERENCE, reference)).robot('robot1').reference
    assert (spec.type, spec.params) == (reference['type'], pytest.approx(params))
    sample = spec.build((0.0, 0.0, 0.0)).sample(t)
    assert (sample.v, sample.w) == pytest.approx((v, w))


def test_team_members() -> None:
    scenario = parse((('physics_substeps',), 4), (('robots', 2, 'mode'), 'kinematic'),
                     (('robots', 1, 'plant_model'), {'mass': 6.0}))
    members = scenario.team_members()
    assert [(m.name, m.leader) for m in members] == [('robot1', None), ('robot2', 'robot1'),
                                                     ('robot3', 'robot2')]
    leader, follower, kinematic = (member.controller for member in members)
    assert isinstance(leader, LeaderController) and isinstance(follower, FollowerController)
    assert leader.law == ComputedTorque(RobotModel(), LeaderGains().k4)
    assert kinematic.law == PerfectVelocityTracking()
    assert follower.leader_model == scenario.robot('robot1').model
    assert members[1].plant.model == RobotModel(mass=6.0)
    assert follower.model == RobotModel()
    assert all(member.plant.substeps == 4 for member in members)
    assert members[2].initial.robot == scenario.robot('robot3').pose


def test_random_plant_friction_per_robot_from_one_seed() -> None:
    random_plants = (('defaults',), {'plant_model': {'friction': 'random'}})
    scenario = parse((('friction_seed',), 7), random_plants,
                     (('robots', 2, 'plant_model'), {'mass': 6.0}))
    frictions = [robot.plant_model.friction for robot in scenario.robots]
    assert frictions == [random_friction(7, index) for index in range(3)]
    assert len(set(frictions)) == 3
    assert all(0.0 <= mu < 1.0 for friction in frictions for mu in friction)
    assert all(robot.model == RobotModel() for robot in scenario.robots)  # the controller's
    assert scenario.robot('robot3').plant_model.mass == 6.0
    assert parse((('friction_seed',), 7), random_plants).robots == parse(
        (('friction_seed',), 7), random_plants).robots
    other_seed = parse(random_plants)
    assert [robot.plant_model.friction for robot in other_seed.robots] == [
        random_friction(0, index) for index in range(3)]  # friction_seed defaults to 0
    assert other_seed.robots[0].plant_model.friction != frictions[0]


def test_random_friction_merges_like_any_key() -> None:
    fixed = [0.1, 0.2, 0.3, 0.4]
    scenario = parse((('defaults',), {'plant_model': {'friction': 'random'}}),
                     (('robots', 1, 'plant_model'), {'friction': fixed}))
    assert scenario.robot('robot2').plant_model.friction == tuple(fixed)
    assert scenario.robot('robot3').plant_model.friction == random_friction(0, 2)
    scenario = parse((('defaults',), {'plant_model': {'friction': fixed}}),
                     (('robots', 1, 'plant_model'), {'friction': 'random'}))
    assert scenario.robot('robot2').plant_model.friction == random_friction(0, 1)
    assert scenario.robot('robot1').plant_model.friction == tuple(fixed)
    # a robot's draw depends on its index only: a robot added at the end changes no other
    longer = scenario_data((('defaults',), {'plant_model': {'friction': 'random'}}))
    longer['robots'].append({'name': 'robot4', 'role': 'follower', 'leader': 'robot1',
                             'separation': 3.0, 'bearing_deg': 180.0, 'pose': {'x': -3.0}})
    shorter = parse((('defaults',), {'plant_model': {'friction': 'random'}}))
    assert [robot.plant_model for robot in parse_scenario(longer).robots[:3]] == [
        robot.plant_model for robot in shorter.robots]


def test_nn_section_merges_and_reaches_the_law() -> None:
    scenario = parse((('dt',), 0.004),
                     (('defaults',), {'mode': 'nn', 'nn': {'hidden': 5, 'bias': False}}),
                     (('robots', 1, 'nn'), {'seed': 3, 'first_layer': 'normal', 'kappa': 0.2}),
                     (('robots', 2, 'mode'), 'case1'))
    assert scenario.robot('robot1').nn == NNParams(hidden=5, bias=False)
    assert scenario.robot('robot2').nn == NNParams(hidden=5, bias=False, seed=3,
                                                   first_layer='normal', kappa=0.2)
    assert parse().robot('robot1').nn == NNParams()
    leader, follower, case1 = (member.controller for member in scenario.team_members())
    assert isinstance(leader.law, NNTorque) and isinstance(follower.law, NNTorque)
    assert (follower.law.params, follower.law.dt, follower.law.k4) == (
        scenario.robot('robot2').nn, 0.004, FollowerGains().k4)
    assert leader.law.k4 == LeaderGains().k4
    assert case1.law == Case1(RobotModel())


def test_external_plant_is_rejected_only_by_team_members() -> None:
    scenario = parse((('robots', 1, 'plant'), 'external'))
    assert scenario.robot('robot2').plant == 'external'
    with pytest.raises(ScenarioError, match=r'^robots\[1\].plant: .*cannot be simulated by the '):
        scenario.team_members()
    with pytest.raises(ScenarioError, match=r'^robots\[0\].plant: '):
        parse((('defaults',), {'plant': 'external'})).team_members()


def test_load_scenario_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r'missing.yaml: cannot read the scenario'):
        load_scenario(tmp_path / 'missing.yaml')
    for text, match in (('dt: [1, 2', 'not valid YAML'), ('- 1\n- 2\n', 'must be a mapping'),
                        ('', 'must be a mapping, got null')):
        path = tmp_path / 'bad.yaml'
        path.write_text(text)
        with pytest.raises(ScenarioError, match=rf'^{path}: {match}'):
            load_scenario(path)


def test_load_scenario_names_it_after_the_file(tmp_path: Path) -> None:
    path = tmp_path / 'my_run.yaml'
    path.write_text('dt: 0.01\nduration: 2.0\nrobots:\n'
                    '  - {name: robot1, role: leader, reference: {type: line, speed: .5}}\n')
    scenario = load_scenario(path)
    assert (scenario.name, scenario.source) == ('my_run', str(path))


@pytest.mark.parametrize('path', sorted(CONFIG.glob('*.yaml')), ids=lambda path: path.stem)
def test_config_loads(path: Path) -> None:
    assert load_scenario(path).name == path.stem


def nominal_pose(scenario: Scenario, robot: RobotSpec) -> RobotState:
    """A robot's base_link in its slot when every robot heads along +x (leaders: their pose)."""
    if robot.leader is None:
        return robot.pose
    front = target_point(nominal_pose(scenario, scenario.robot(robot.leader)), robot.slot)
    return RobotState(*rear_from_front(*front, 0.0, robot.model.front_offset), 0.0)


@pytest.mark.parametrize(('name', 'low', 'high'), [
    ('wedge', 0.3, 0.6), ('wedge_fast', 0.3, 0.6), ('wedge_kinematic', 0.3, 0.6),
    ('column', 0.3, 0.3)])
def test_config_followers_start_off_their_slots(name: str, low: float, high: float) -> None:
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    assert scenario.followers()
    for robot in scenario.followers():
        slot = nominal_pose(scenario, robot)
        offset = math.hypot(robot.pose.x - slot.x, robot.pose.y - slot.y)
        assert low - 1e-3 <= offset <= high + 1e-3, robot.name
        assert 10.0 <= abs(math.degrees(robot.pose.yaw)) <= 20.0, robot.name


def test_wedge_configs() -> None:
    wedge = load_scenario(CONFIG / 'wedge.yaml')
    assert {robot.name: robot.leader for robot in wedge.followers()} == {
        'robot2': 'robot1', 'robot3': 'robot2', 'robot4': 'robot1', 'robot5': 'robot4'}
    assert [round(math.degrees(robot.slot.bearing)) for robot in wedge.followers()] == [
        120, 120, -120, -120]
    assert {robot.slot.separation for robot in wedge.followers()} == {2.0}
    assert all(robot.model == RobotModel(max_wheel_torque=30.0) for robot in wedge.robots)
    kinematic = load_scenario(CONFIG / 'wedge_kinematic.yaml')
    assert kinematic.robots == tuple(replace(robot, mode='kinematic') for robot in wedge.robots)
    fast = load_scenario(CONFIG / 'wedge_fast.yaml')
    assert fast.robot('robot1').reference.params['speed'] == 5.0
    assert fast.robot('robot3').model.max_wheel_torque == 100.0


@pytest.mark.parametrize(('name', 'duration', 'window'), [
    ('wedge', None, None), ('wedge_kinematic', None, None), ('column', None, None),
    ('wedge_fast', 5.0, 2.0)])
def test_config_forms_its_formation(name: str, duration: float | None,
                                    window: float | None) -> None:
    scenario = load_scenario(CONFIG / f'{name}.yaml').with_overrides(duration=duration)
    records = (core_records(CONFIG / f'{name}.yaml') if duration is None  # the shipped run
               else TeamSimulation(scenario.team_members(), scenario.dt_ns).run(scenario.steps))
    tail = records[-round((window or scenario.duration / 3.0) / scenario.dt):]
    assert tail and scenario.followers()
    for robot in scenario.followers():
        outputs = [record.outputs[robot.name] for record in tail]
        assert max(abs(out.separation - robot.slot.separation) for out in outputs) < 0.05
        assert max(abs(wrap_angle(out.bearing - robot.slot.bearing))
                   for out in outputs) < math.radians(2.0)


# ---- obstacles, lidar and avoidance (issue 4)

ROCK = {'type': 'circle', 'center': [10.0, 0.0], 'radius': 0.5}
BAD_OBSTACLES = [
    ([dict(ROCK, radius=0.0)], r'^obstacles\[0\]\.radius: must be > 0'),
    ([dict(ROCK, radius=-1.0)], r'^obstacles\[0\]\.radius: must be > 0'),
    ([{'type': 'polygon', 'vertices': [[0, 5], [1, 5], [2, 5]]}],
     r'^obstacles\[0\]\.vertices: polygon has zero area'),
    ([{'type': 'polygon', 'vertices': [[0, 5], [1, 5]]}], r'^obstacles\[0\]\.vertices: '),
    ([{'type': 'segment', 'a': [0, 5], 'b': [0, 5]}], r'^obstacles\[0\]'),
    ([{'type': 'blob'}], r'^obstacles\[0\]\.type: must be one of circle, segment, polygon'),
    ([dict(ROCK, start='later')], r'^obstacles\[0\]\.start: must be a number'),
    ([dict(ROCK, colour='red')], r'^obstacles\[0\]\.colour: unknown key'),
    ('rock', r'^obstacles: must be a list'),
]


@pytest.mark.parametrize(('obstacles', 'match'), BAD_OBSTACLES)
def test_bad_obstacles_are_named(obstacles: object, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse((('obstacles',), obstacles))


def test_a_robot_starting_inside_an_obstacle_is_refused() -> None:
    with pytest.raises(ScenarioError, match=r'^robots\[0\]\.pose: robot1: starts touching '
                                            r'obstacle boulder'):
        parse((('obstacles',), [{'name': 'boulder', 'type': 'circle', 'center': [0.2, 0.0],
                                 'radius': 0.3}]))


def test_obstacles_give_every_robot_a_lidar_unless_it_opts_out() -> None:
    plain = parse()
    assert plain.obstacles == () and plain.lidar_robots() == ()
    scenario = parse((('obstacles',), [ROCK]), (('robots', 2, 'lidar'), False),
                     (('sensor',), {'fov_deg': 180.0, 'beams': 90, 'range_max': 3.0}))
    assert [robot.name for robot in scenario.lidar_robots()] == ['robot1', 'robot2']
    assert (scenario.sensor.beams, scenario.sensor.range_max) == (90, 3.0)
    assert scenario.sensor.fov == pytest.approx(math.pi)
    members = {member.name: member for member in scenario.team_members()}
    assert members['robot2'].controller.avoidance is not None
    assert members['robot3'].controller.avoidance is None  # no lidar, nothing to avoid with


@pytest.mark.parametrize(('start', 'read'), [(0.0, []), (2.0, []),
                                             ('detection', ['robot1', 'robot2'])],
                         ids=['static', 'timed', 'on-detection'])
def test_the_obstacles_node_reads_the_lidar_robots_odometry_only_for_a_detection(
        tmp_path: Path, start: object, read: list[str]) -> None:
    # the obstacles of an instant depend on its time alone unless one starts on a detection
    moving = {**ROCK, 'velocity': [0.0, 0.1], 'start': start}
    scenario = parse((('obstacles',), [ROCK, moving]), (('robots', 2, 'lidar'), False))
    [world] = [node for node in graph_nodes(scenario, tmp_path) if node.executable == 'obstacles']
    assert world.parameters['robots'] == read
    assert len(world.parameters['front_offsets']) == len(read)
    assert [robot.name for robot in scenario.detecting_robots()] == read


@pytest.mark.parametrize(('changes', 'match'), [
    ((('robots', 1, 'avoidance'), {'law': 'swerve'}), r'^robots\[1\]\.avoidance\.law: '),
    ((('robots', 1, 'avoidance'), {'s_d': -1.0}), r'^robots\[1\]\.avoidance\.s_d: '),
    ((('robots', 0, 'avoidance'), {'law': 'paper'}), r'^robots\[0\]\.avoidance: not allowed '
                                                     r'for a leader'),
    ((('robots', 1, 'lidar'), 'yes'), r'^robots\[1\]\.lidar: must be true or false'),
    ((('sensor',), {'beams': 0}), r'^sensor'),
    ((('sensor',), {'range': 4.0}), r'^sensor\.range: unknown key'),
])
def test_bad_avoidance_and_sensor_are_named(changes: tuple, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse((('obstacles',), [ROCK]), changes)


def test_avoidance_law_none_turns_avoidance_off() -> None:
    scenario = parse((('obstacles',), [ROCK]), (('robots', 1, 'avoidance'), {'law': 'none'}))
    assert scenario.robot('robot2').avoidance is None


def test_a_speed_profile_reaches_the_leader_node_as_flat_knots() -> None:
    scenario = parse((REFERENCE, {'type': 'line', 'speed': [[0, 0], [2, 1.5], [4, 0]]}))
    leader = scenario.robot('robot1')
    assert leader.reference.params == {'speed': ((0.0, 0.0), (2.0, 1.5), (4.0, 0.0))}
    parameters = reference_parameters(leader.reference, scenario.reference_start(leader))
    assert parameters['reference.speed_profile'] == [0.0, 0.0, 2.0, 1.5, 4.0, 0.0]
    assert 'reference.speed' not in parameters  # the node's default, which a profile replaces
    assert leader.reference.build((0.0, 0.0, 0.0)).sample(3.0).v == pytest.approx(0.75)


def test_a_braking_waypoint_path_rests_on_its_last_point() -> None:
    scenario = parse((REFERENCE, {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5,
                                  'points': [[0, 0], [5, 0]], 'stop_deceleration': 0.5}))
    leader = scenario.robot('robot1')
    assert leader.reference.params['stop_deceleration'] == 0.5
    rest = leader.reference.build((0.0, 0.0, 0.0)).sample(100.0)
    assert (rest.x, rest.y, rest.v) == pytest.approx((5.0, 0.0, 0.0), abs=1e-9)


def column_of(followers: int) -> dict:
    """A leader and a column of `followers`, each following the robot ahead."""
    robots = [{'name': 'robot1', 'role': 'leader', 'reference': {'type': 'line', 'speed': 1.0}}]
    robots += [{'name': f'robot{k}', 'role': 'follower', 'leader': f'robot{k - 1}',
                'separation': 1.5, 'bearing_deg': 180.0, 'pose': {'x': -1.95 * (k - 1)}}
               for k in range(2, followers + 2)]
    return {'dt': 0.01, 'duration': 1.0, 'robots': robots}


def test_a_chain_deeper_than_the_safe_depth_loads_with_a_warning(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / 'long_column.yaml'
    path.write_text(yaml.safe_dump(column_of(SAFE_CHAIN_DEPTH + 1)))
    scenario = load_scenario(path)
    assert len(scenario.robots) == SAFE_CHAIN_DEPTH + 2  # loaded, not refused
    err = capsys.readouterr().err
    assert err.startswith(f'warning: {path}: robots[{SAFE_CHAIN_DEPTH + 1}] '
                          f'(robot{SAFE_CHAIN_DEPTH + 2}) is {SAFE_CHAIN_DEPTH + 1} leader links')
    assert 'string instability, docs/theory.md' in err


def test_chains_within_the_safe_depth_load_silently(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / 'column.yaml'
    path.write_text(yaml.safe_dump(column_of(SAFE_CHAIN_DEPTH)))
    load_scenario(path)
    for config in sorted(CONFIG.glob('*.yaml')):
        load_scenario(config)
    assert capsys.readouterr().err == ''


# ---- tolerance (the verdict of `formation run`)

@pytest.mark.parametrize(('value', 'match'), [
    ({'separation': 0.0}, r'^tolerance.separation: must be > 0, got 0'),
    ({'separation': -0.5}, r'^tolerance.separation: must be > 0'),
    ({'separation': float('nan')}, r'^tolerance.separation: must be finite'),
    ({'bearing_deg': float('inf')}, r'^tolerance.bearing_deg: must be finite'),
    ({'bearing_deg': 0.0}, r'^tolerance.bearing_deg: must be in \(0, 180\]'),
    ({'bearing_deg': 181.0}, r'^tolerance.bearing_deg: must be in \(0, 180\]'),
    ({'separation': '1e-3'}, r'^tolerance.separation: must be a number, got str .*1.0e-3'),
    ({'sep': 0.5}, r'^tolerance.sep: unknown key \(allowed: separation, bearing_deg\)'),
    ({'bearing': 30.0}, r'^tolerance.bearing: unknown key'),
    (0.5, r'^tolerance: must be a mapping, got float'),
    (None, r'^tolerance: must be a mapping, got null'),
])
def test_a_bad_tolerance_is_named(value: object, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse((('tolerance',), value))


def test_tolerance_defaults_and_each_key_overrides() -> None:
    assert parse().tolerance == Tolerance(0.5, math.radians(30.0))
    assert parse((('tolerance',), {'separation': 0.2})).tolerance == Tolerance(
        0.2, math.radians(30.0))
    assert parse((('tolerance',), {'bearing_deg': 10})).tolerance == Tolerance(
        0.5, math.radians(10.0))


@cache
def core_verdict(path: Path) -> FormationMetrics:
    """The verdict the orchestrator gives a shipped config in lockstep, from the pure core.

    Computed once per session: the tests only read it.
    """
    scenario = load_scenario(path)
    metrics = FormationMetrics(scenario.transient, tolerance=scenario.tolerance,
                               clearance=RobotClearance(scenario.bodies()))
    slots = scenario.planned_slots()
    for record in core_records(path):
        t, states = seconds(record.stamp_ns), record.states
        for robot in scenario.followers():
            metrics.add_follower(robot.name, t, slot_errors(
                states[robot.leader], states[robot.name], slots[robot.name](t),
                robot.model.front_offset))
        metrics.clearance.add(t, states)
    return metrics


@pytest.mark.parametrize('path', sorted(CONFIG.glob('*.yaml')), ids=lambda path: path.stem)
def test_every_config_runs_within_its_tolerance_and_without_contact(path: Path) -> None:
    scenario = load_scenario(path)
    metrics = core_verdict(path)
    assert metrics.followers and metrics.within_tolerance, metrics.verdict()
    # every shipped team keeps its distance: a gap of at least one body radius between robots
    assert metrics.clearance.minimum.distance > scenario.body_radius


def test_nn_holds_the_wedge_with_unknown_friction_and_case_1_does_not() -> None:
    # after the 2 s learning transient (docs/theory.md); the graph runs both in test_examples
    nn = core_verdict(CONFIG / 'wedge_nn.yaml').followers
    assert nn and all(stats.separation.peak < 0.05 and stats.bearing.peak < math.radians(2.0)
                      for stats in nn.values()), nn
    case1 = core_verdict(CONFIG / 'wedge_case1.yaml').followers
    assert max(stats.separation.peak for stats in case1.values()) > 0.5, case1


def test_a_turn_over_before_the_transient_still_shows_in_the_held_errors() -> None:
    # wedge_fast turns at 5 m/s from t = 2 s; its transient is 6.7 s (a third of 20 s)
    metrics = core_verdict(CONFIG / 'wedge_fast.yaml')
    robot3 = metrics.followers['robot3']
    assert robot3.separation.peak < 1e-3  # after the transient: as if nothing happened
    assert robot3.in_slot < 2.0 and robot3.held_separation.peak > 0.02  # then the turn
    assert 'robot3' in metrics.table() and metrics.within_tolerance


# ---- one table of ranges (formation_ros.scenario.ranges): what a node refuses, the loader refuses

def _numeric_fields(instance: object) -> dict:
    """The int and float fields of a core dataclass instance, at their defaults."""
    return {f.name: getattr(instance, f.name) for f in dataclasses.fields(instance)
            if type(getattr(instance, f.name)) in (int, float)}


# Every key that may set a node parameter, given explicitly: leaders of every reference type, a
# follower with avoidance and a lidar that sees the other robots.
FULL = {
    'dt': 0.01, 'duration': 1.0, 'physics_substeps': 10, 'body_radius': 0.25,
    'defaults': {
        'model': _numeric_fields(RobotModel()), 'plant_model': _numeric_fields(RobotModel()),
        'leader_gains': _numeric_fields(LeaderGains()),
        'follower_gains': _numeric_fields(FollowerGains()),
        'disturbance': _numeric_fields(Disturbance()),
        'nn': {**_numeric_fields(NNParams()), 'weight_bound': 10.0},
        'avoidance': _numeric_fields(AvoidanceParams()),
        'limits': {'max_speed': 2.0, 'max_yaw_rate': 4.0, 'max_acceleration': 20.0,
                   'max_yaw_acceleration': 25.0, 'max_wheel_speed': 25.0},
        'cmd_vel': {'timeout': 0.5}, 'velocity_base': {'time_constant': 0.05},
    },
    'sensor': {'fov_deg': 270.0, 'beams': 180, 'range_min': 0.1, 'range_max': 5.0,
               'noise_std': 0.01, 'seed': 3, 'see_robots': True},
    'obstacles': [{'type': 'circle', 'center': [100.0, 100.0], 'radius': 0.5}],
    'robots': [
        {'name': 'robot1', 'role': 'leader',
         'reference': {'type': 'accel_turn', 'speed': 1.0, 'turn_start': 2.0,
                       'turn_angle_deg': 90.0, 'angular_acceleration': 0.1,
                       'max_yaw_rate': 0.2}},
        {'name': 'robot2', 'role': 'follower', 'leader': 'robot1', 'separation': 2.0,
         'bearing_deg': 120.0, 'pose': {'x': -2.0, 'y': 2.0}},
        {'name': 'robot3', 'role': 'leader', 'pose': {'y': 20.0},
         'reference': {'type': 'turn', 'speed': 1.0, 'yaw_rate': 0.1}},
        {'name': 'robot4', 'role': 'leader', 'pose': {'y': 40.0},
         'reference': {'type': 'waypoints', 'speed': 1.0, 'turn_rate': 0.5,
                       'points': [[0.0, 40.0], [5.0, 40.0]]}},
    ],
}


def _leaves(value: object, path: str = '') -> list[str]:
    """The key paths (`robots[1].separation`) of every number in a scenario mapping."""
    if isinstance(value, dict):
        return [leaf for key, item in value.items() for leaf in _leaves(item, _join(path, key))]
    if isinstance(value, list):
        return [leaf for index, item in enumerate(value)
                for leaf in _leaves(item, f'{path}[{index}]')]
    return [path] if type(value) in (int, float) else []


def _join(path: str, key: str) -> str:
    return f'{path}.{key}' if path else key


def _with(data: dict, path: str, value: object) -> dict:
    """A deep copy of data with the number at key path `path` set to value."""
    data = copy.deepcopy(data)
    keys = [int(key) if key.isdigit() else key for key in re.split(r'\.|\[|\]\.?', path) if key]
    parent = data
    for key in keys[:-1]:
        parent = parent[key]
    parent[keys[-1]] = value
    return data


def _get(data: dict, path: str) -> object:
    keys = [int(key) if key.isdigit() else key for key in re.split(r'\.|\[|\]\.?', path) if key]
    for key in keys:
        data = data[key]
    return data


def _ranged_parameters(data: dict, directory: Path) -> dict[tuple[str, str], float]:
    """(node, parameter) -> value of every parameter the graph gives that has a node range."""
    nodes = graph_nodes(parse_scenario(data), directory)
    return {(node.fqn, name): value for node in nodes for name, value in node.parameters.items()
            if name in PARAMETERS}


def _setters(directory: Path) -> dict[str, list[tuple[tuple[str, str], float]]]:
    """Key path -> the ranged (node, parameter)s its number sets and d(parameter)/d(number).

    Found by changing each number of FULL a little and seeing which node parameters change.
    """
    base = _ranged_parameters(FULL, directory)
    found: dict[str, list[tuple[tuple[str, str], float]]] = {}
    for leaf in _leaves(FULL):
        value = _get(FULL, leaf)
        for step in ((1, -1) if isinstance(value, int) else (1e-3, -1e-3)):
            try:
                changed = _ranged_parameters(_with(FULL, leaf, value + step), directory)
                break
            except ScenarioError:
                continue  # at the edge of its range: step the other way
        found[leaf] = [(key, (changed[key] - base[key]) / step) for key in base
                       if changed[key] != base[key]]
    return found


def test_every_ranged_node_parameter_a_scenario_sets_has_its_key(tmp_path: Path) -> None:
    set_by_keys = {key[1] for setters in _setters(tmp_path).values() for key, _ in setters}
    given = {name for _, name in _ranged_parameters(FULL, tmp_path)}
    # the plants' sampling phases spread over the period are the orchestrator's, no key's
    assert given - set_by_keys == {'sampling_phase'}


def _outside(bounds: Range, base: float, slope: float, value: object) -> list[object]:
    """Key values that give a node parameter just below and just above its range."""
    values = []
    for edge, sign in ((bounds.low, -1), (bounds.high, 1)):
        if math.isinf(edge):
            continue  # nothing lies beyond (a limit's high: +inf, no limit)
        margin = 1 if isinstance(value, int) else max(1e-3 * abs(edge), 1e-6)
        number = value + (edge + sign * margin - base) / slope
        values.append(round(number) if isinstance(value, int) else number)
    return values


def test_the_loader_refuses_every_value_a_node_would_refuse(tmp_path: Path) -> None:
    base = _ranged_parameters(FULL, tmp_path)
    checked = set()
    for leaf, setters in _setters(tmp_path).items():
        for key, slope in setters:
            name = key[1]
            for bad in _outside(PARAMETERS[name], base[key], slope, _get(FULL, leaf)):
                assert not PARAMETERS[name].low <= base[key] + (
                    bad - _get(FULL, leaf)) * slope <= PARAMETERS[name].high, (leaf, bad)
                with pytest.raises(ScenarioError, match=rf'^{re.escape(leaf)}: '):
                    parse_scenario(_with(FULL, leaf, bad))
                checked.add(name)
    assert checked == {name for _, name in base} - {'sampling_phase'}


AVOIDS = (('robots', 1, 'avoidance'), {'law': 'bounded'})


@pytest.mark.parametrize('events, match', [
    ({'t': 0.5}, r'^events: must be a list'),
    ([{'t': 0.5, 'robot': 'robot9', 'separation': 3.0}],
     r"^events\[0\]\.robot: unknown robot str 'robot9' \(known: robot1, robot2, robot3\)"),
    ([{'t': 0.5, 'robot': 'robot1', 'separation': 3.0}],
     r'^events\[0\]\.robot: robot1 is a leader'),
    ([{'t': 1.5, 'robot': 'robot2', 'separation': 3.0}],
     r'^events\[0\]\.t: must be in \[0, 1\], got 1.5'),
    ([{'t': -0.1, 'robot': 'robot2', 'separation': 3.0}], r'^events\[0\]\.t: must be in'),
    ([{'t': 0.5, 'robot': 'robot2', 'bearing': 3.0}], r'^events\[0\]\.bearing: unknown key'),
    ([{'t': 0.5, 'robot': 'robot2'}], r'^events\[0\]: changes nothing'),
    ([{'robot': 'robot2', 'separation': 3.0}], r'^events\[0\]\.t: required key is missing'),
    ([{'t': 0.5, 'robot': 'robot2', 'separation': 0.0}], r'^events\[0\]\.separation: must be'),
    ([{'t': 0.5, 'robot': 'robot2', 'bearing_deg': 190.0}],
     r'^events\[0\]\.bearing_deg: must be in \[-180, 180\]'),
])
def test_a_bad_event_is_named(events: object, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse((('events',), events))


def test_an_event_the_avoidance_cannot_hold_is_named() -> None:
    with pytest.raises(ScenarioError, match=r'^events\[0\]\.s_d: this follower does not avoid'):
        parse((('robots', 1, 'avoidance'), {'law': 'none'}),
              (('events',), [{'t': 0.5, 'robot': 'robot2', 's_d': 1.0}]))
    with pytest.raises(ScenarioError, match=r'^events\[0\]\.separation: must be > avoidance'):
        parse(AVOIDS, (('events',), [{'t': 0.5, 'robot': 'robot2', 'separation': 0.4}]))
    with pytest.raises(ScenarioError, match=r'^events\[0\]\.s_d: 0.01 refused'):
        parse(AVOIDS, (('events',), [{'t': 0.5, 'robot': 'robot2', 's_d': 0.01}]))


def test_events_give_each_follower_whole_slots_in_time_order() -> None:
    scenario = parse(AVOIDS, (('events',), [
        {'t': 0.8, 'robot': 'robot2', 'bearing_deg': 180.0},
        {'t': 0.2, 'robot': 'robot2', 'separation': 3.0, 's_d': 2.0},
        {'t': 0.5, 'robot': 'robot3', 'separation': 2.5}]))
    assert scenario.robot('robot2').events == (
        SlotEvent(0.2, Slot(3.0, math.radians(120.0)), 2.0),
        SlotEvent(0.8, Slot(3.0, math.pi), 2.0))
    assert scenario.robot('robot3').events == (
        SlotEvent(0.5, Slot(2.5, math.radians(-120.0)), 1.5),)  # its own s_d
    assert scenario.robot('robot1').events == () and parse().robot('robot2').events == ()


class CountedRobot:
    """A robot of `_check_cycles` that counts the reads of its leader."""

    def __init__(self, name: str, leader: str | None, reads: list[int]) -> None:
        self.name, self._leader, self._reads = name, leader, reads

    @property
    def leader(self) -> str | None:
        self._reads[0] += 1
        return self._leader


def test_leader_chains_are_walked_once_however_long_the_team():
    reads = [0]
    n = 400  # one chain, listed from its tail: each robot's walk would go over those ahead
    robots = [CountedRobot(f'r{k}', f'r{k - 1}' if k else None, reads)
              for k in reversed(range(n))]
    _check_cycles(robots)
    assert reads[0] <= 2 * n  # not ~n²/2


def test_the_first_robot_on_a_cycle_is_named_after_robots_that_lead_into_it():
    reads = [0]
    leaders = {'t1': 't2', 't2': 'c1', 'c2': 'c3', 'c1': 'c2', 'c3': 'c1', 'x': None}
    robots = [CountedRobot(name, leader, reads) for name, leader in leaders.items()]
    cycle = r'^robots\[2\]\.leader: leader cycle c2 -> c3 -> c1 -> c2$'
    with pytest.raises(ScenarioError, match=cycle):
        _check_cycles(robots)
