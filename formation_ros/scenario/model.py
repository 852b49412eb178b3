"""Scenario files: a team of robots with their controllers, plants and references, read from YAML.

    name: wedge               # optional, default: the file's stem
    dt: 0.01                  # control period [s], in (0, 0.1]
    duration: 30.0            # [s], >= dt
    clock: lockstep           # lockstep | realtime (default lockstep)
    physics_substeps: 10      # RK4 substeps per period, integer >= 1 (default 10)
    transient: 10.0           # [s] metrics ignore t < transient, < duration (default duration / 3)
    tolerance:                # how far off its slot a follower may be once it has reached it,
      separation: 0.5         # [m] > 0 (default 0.5); else `formation run` exits 3
      bearing_deg: 30.0       # [deg] in (0, 180] (default 30)
    friction_seed: 0          # integer >= 0 for `friction: random` plants (default 0)
    defaults:                 # optional, under every robot's own keys (mappings merge key by key)
      preset: jackal          # a real robot's keys (config/robots/: jackal, turtlebot3_burger,
                              # turtlebot4), under the keys of the mapping that names it
      mode: computed_torque   # computed_torque | kinematic | nn | case1 (default computed_torque)
      plant: sim              # sim | external: driven by a real robot or another simulator
      actuation: torque       # torque (wheel_torques) | velocity (cmd_vel; a sim plant is then
                              # a velocity base, core/base.py; mode computed_torque or kinematic)
      limits: {}              # any core.limits.Limits fields: max_speed, max_yaw_rate,
                              # max_acceleration, max_yaw_acceleration, max_wheel_speed (off)
      cmd_vel: {}             # actuation velocity: stamp (clock | zero), stamped, timeout [s]
      velocity_base: {}       # actuation velocity, plant sim: time_constant [s] (0.05)
      model: {mass: 5.0}      # any RobotModel fields; friction is a list of 4 (μ1..μ4)
      plant_model: {}         # RobotModel fields the simulated plant has differently (mismatch);
                              # friction: random draws μ1..μ4 for each robot (below)
      leader_gains: {}        # any LeaderGains fields (k1..k4)
      follower_gains: {}      # any FollowerGains fields (k1..k4, kv)
      disturbance: {amplitude: [0.0, 0.0], frequency: 0.5}
      nn: {hidden: 10}        # any core.nn.NNParams fields, for mode nn (types as their defaults)
    robots:                   # at least one leader
      - name: robot1          # unique ROS name token [A-Za-z][A-Za-z0-9_]*
        role: leader          # leader | follower
        pose: {x: 0.0, y: 0.0, yaw_deg: 0.0}   # base_link (rear axle), each default 0
        reference: {type: line, speed: 1.0}    # leaders only, required
      - name: robot2
        role: follower
        leader: robot1        # followers only, required: another robot, no cycles
        separation: 2.0       # L_ijd [m] > 0
        bearing_deg: 120.0    # ψ_ijd [deg] in [-180, 180]
        pose: {x: -1.45, y: 1.732}   # in its slot (front point 2 m from robot1 at 120°); robots
                                     # whose bodies touch at t = 0 are refused

A robot may set any key of `defaults` (gains of its own role only). Its odometry frame
(`odom_origin`), imperfect odometry (`odometry`) and leader link (`link`): scenario.sensing.

Reshaping while running (core.formation.Reshape): `events: [{t: 2.0, robot: robot2,
separation: 3.0, bearing_deg: 150.0, s_d: 1.0}, ...]` give a follower a new slot (and avoidance
distance) from t [s] in [0, duration]; each needs t, robot (a follower) and one of the others,
what it leaves out keeps its value; the set point moves there at core.formation.SlotRate.

Actuation velocity runs each controller's kinematic layer only and sends cmd_vel; its followers
read its formation/accel (docs/theory.md, Velocity actuation and limits). Limits default to +inf
(off); they are known to the robot's controller and kept by its simulated plant.

Modes: computed_torque (Paper 1, the controller's model known), kinematic (perfect velocity
tracking), nn (Paper 2's neural-network law: only B̄, i.e. wheel_radius, half_track, and
max_wheel_torque of `model` are used; its tuning law is integrated over dt) and case1 (Paper 2
§IV's baseline B̄⁻¹ M̄ v̇_c: no velocity feedback, no friction compensation).

Unknown plants (Paper 2 §IV): `plant_model: {friction: random}` (in defaults or per robot) gives
robot k (its index in `robots`, from 0) the friction μ1..μ4 =
numpy.random.default_rng([friction_seed, k]).uniform(0, 1, 4): in [0, 1), different per robot,
reproducible, and unchanged when other robots are added after it. `model` (what the controller
assumes) needs numbers. Mass and inertia errors are plant_model's mass and inertia; a bounded
disturbance τ̄_d is `disturbance`.

Reference types and their (required) parameters, speed [m/s] > 0 in all:

    line        speed
    turn        speed, yaw_rate [rad/s]
    accel_turn  speed, turn_start [s], turn_angle_deg, angular_acceleration [rad/s²] > 0,
                max_yaw_rate [rad/s] > 0
    waypoints   speed, points [[x, y], ...], turn_rate [rad/s] > 0; optional
                stop_deceleration [m/s²] > 0: brake on the last leg to rest on the last point

A line's speed may instead be a speed profile [[t, v], ...]: v(t) [m/s] >= 0 piecewise linear
through the knots, t [s] from 0 increasing, the last v held after the last t (0: the cart stops).

line, turn and accel_turn take an optional `start: {x, y, yaw_deg}` for the cart, by default the
leader's initial front point and heading; a waypoint path starts at points[0] heading to points[1].

A follower deeper than SAFE_CHAIN_DEPTH leader links from its formation leader loads with a
warning on stderr: errors grow with the rank in a chain (docs/theory.md, string instability).

Every error is a ScenarioError whose message starts with the path of the field at fault, e.g.
`robots[2].leader: unknown robot 'robot9' (known: robot1, robot2)`. Write exponents with a dot
and a sign (`1.0e-3`, `1.0e+6`): YAML 1.1 reads `1e-3` and `1.0e6` as strings. A number that
becomes a node parameter must be in that parameter's range (formation_ros.scenario.ranges, the
table the nodes declare from); positions, velocities, friction and disturbance amplitudes within
±1e6, yaw_deg within ±360; robot names at most NAME_MAX characters; robots' bodies must not touch
at t = 0. A file is read as UTF-8 text and a key given twice in a mapping is refused.
"""

from copy import deepcopy
from dataclasses import dataclass, field, fields, replace
import math
from pathlib import Path
import re
import reprlib
import sys
from typing import Callable, Mapping, NoReturn, Sequence, TypeVar

import numpy as np
import yaml

from formation_ros.core.avoidance import AvoidanceParams
from formation_ros.core.base import ACTUATIONS, BaseResponse, CmdVel
from formation_ros.core.build import (ControllerConfig, follower_controller, FollowerConfig,
                                      leader_controller, LeaderConfig, plant, PlantConfig)
from formation_ros.core.control import CONTROL_MODES, VELOCITY_MODES
from formation_ros.core.follower import check_reshape
from formation_ros.core.formation import FollowerGains, Reshape, Slot, SlotEvent
from formation_ros.core.geometry import FramePose, RobotState
from formation_ros.core.leader import LeaderGains
from formation_ros.core.limits import Limits
from formation_ros.core.metrics import Tolerance
from formation_ros.core.model import Disturbance, PlantState, RobotModel
from formation_ros.core.nn import NNParams
from formation_ros.core.obstacles import (check_initial_poses, Circle, DETECTION, Motion, Obstacle,
                                          Polygon, RobotBody, ScanSensor, Segment,
                                          segment_segment_distance, Shape)
from formation_ros.core.sensing import LinkSpec, OdometrySpec
from formation_ros.core.team import Controller, TeamMember, TeamSimulation
from formation_ros.core.timing import period_ns
from formation_ros.core.trajectory import (reference_trajectory, REFERENCE_TYPES,
                                           ReferenceTrajectory)
from formation_ros.scenario.errors import ScenarioError
from formation_ros.scenario.presets import PRESET_KEY, PresetError, with_preset
from formation_ros.scenario.ranges import PARAMETERS, Range
from formation_ros.scenario.sensing import sensing_fields, SENSING_KEYS

T = TypeVar('T')
Pose = tuple[float, float, float]  # x [m], y [m], yaw [rad]

ROLES = ('leader', 'follower')
CLOCKS = ('lockstep', 'realtime')
PLANTS = ('sim', 'external')
SCENARIO_FILE = 'scenario.yaml'  # the scenario of a run, kept in its bag directory

_TOP_KEYS = ('name', 'dt', 'duration', 'clock', 'physics_substeps', 'transient',
             'friction_seed', 'defaults', 'robots', 'obstacles', 'sensor', 'body_radius',
             'tolerance', 'events')
_CHOICES = {'mode': CONTROL_MODES, 'plant': PLANTS, 'actuation': ACTUATIONS}
_SECTIONS = {'model': RobotModel, 'plant_model': RobotModel, 'leader_gains': LeaderGains,
             'follower_gains': FollowerGains, 'disturbance': Disturbance, 'nn': NNParams,
             'avoidance': AvoidanceParams, 'limits': Limits, 'cmd_vel': CmdVel,
             'velocity_base': BaseResponse}
_BUILTIN = {'mode': ControllerConfig.mode, 'plant': 'sim', 'actuation': ControllerConfig.actuation}
_ROLE_KEYS = {'leader': ('reference', 'leader_gains'),
              'follower': ('leader', 'separation', 'bearing_deg', 'follower_gains',
                           'avoidance')}
_REQUIRED = {'leader': ('reference',), 'follower': ('leader', 'separation', 'bearing_deg')}
_ROBOT_KEYS = ('name', 'role', 'pose', 'mode', 'plant', 'actuation', 'model', 'plant_model',
               'disturbance', 'nn', 'limits', 'cmd_vel', 'velocity_base', 'lidar',
               *_ROLE_KEYS['leader'], *_ROLE_KEYS['follower'], *SENSING_KEYS)
NO_AVOIDANCE = 'none'  # avoidance.law of a follower that ignores its scan
_REFERENCE_PARAMS = {
    'line': ('speed',),
    'turn': ('speed', 'yaw_rate'),
    'accel_turn': ('speed', 'turn_start', 'turn_angle_deg', 'angular_acceleration',
                   'max_yaw_rate'),
    'waypoints': ('speed', 'points', 'turn_rate'),
}
_OPTIONAL_REFERENCE_PARAMS = {'waypoints': ('stop_deceleration',)}
_NAME = re.compile(r'[A-Za-z][A-Za-z0-9_]*')
# A robot name is a namespace and a part of file names (params/<name>_obstacle_sensor.yaml): this
# keeps every name derived from it well inside ROS's (245 for a namespace) and the file system's
# (255) limits.
NAME_MAX = 64
MAX_FILE_BYTES = 16 * 2 ** 20  # far more than any scenario; a larger file is not one
# What YAML 1.1 reads as a string, not a float: an exponent without a dot or without a sign
_BARE_EXPONENT = re.compile(r'([-+]?\d+)(\.\d*)?[eE]([-+]?)(\d+)')
_CORE_PREFIXES = {'gains.': '', 'nn.': '', 'disturbance_': '', 'limits.': '',
                  'waypoints': 'points'}  # core name -> key
RANDOM = 'random'  # plant_model.friction drawn from friction_seed
SAFE_CHAIN_DEPTH = 2  # leader links; deeper followers err ~10x more on 90° corners (theory.md)


def _fail(path: str, message: str) -> NoReturn:
    raise ScenarioError(f'{path}: {message}')


def _join(path: str, key: str) -> str:
    return f'{path}.{key}' if path else key


@dataclass(frozen=True)
class _Range:
    """The numbers a field accepts."""

    low: float = -math.inf
    high: float = math.inf
    open_low: bool = False

    def meet(self, bounds: Range) -> '_Range':
        """The numbers both this range and a node parameter's `bounds` accept."""
        return _Range(max(self.low, bounds.low), min(self.high, bounds.high),
                      self.open_low and self.low >= bounds.low)

    def check(self, value: float, path: str) -> float:
        """Return value, or fail when it is outside the range."""
        above = value > self.low if self.open_low else value >= self.low
        if not (above and value <= self.high):
            _fail(path, f'must be {self}, got {_shown(value)}')
        return value

    def __str__(self) -> str:
        low, high = (str(x) if isinstance(x, int) else f'{x:g}' for x in (self.low, self.high))
        if math.isinf(self.high):
            return f'{">" if self.open_low else ">="} {low}'
        return f'in {"(" if self.open_low else "["}{low}, {high}]'


def _shown(value: float) -> str:
    """A number for a message: %g unless it rounds (180.0000001), an integer's shortened digits."""
    if isinstance(value, int):
        return reprlib.repr(value)
    short = f'{value:g}'
    return short if math.isnan(value) or float(short) == value else repr(value)


_ANY = _Range()
_POSITIVE = _Range(0.0, open_low=True)
_NON_NEGATIVE = _Range(0.0)
# Positions [m], velocities [m/s], friction and disturbance amplitudes: in this range nothing the
# robots compute from them overflows (a pose of 1e308 m gives NaN states).
_WORLD = _Range(-1e6, 1e6)
_YAW_DEG = _Range(-360.0, 360.0)
_DURATION = _Range(0.0, 1e6, open_low=True)  # [s] 11.6 days


def _node(parameter: str, degrees: bool = False) -> Range:
    """The range of a node parameter (ranges.PARAMETERS), in degrees for an angle in radians."""
    bounds = PARAMETERS[parameter]
    return Range(math.degrees(bounds.low), math.degrees(bounds.high)) if degrees else bounds


def _within(parameter: str, bounds: _Range = _ANY, degrees: bool = False) -> _Range:
    """`bounds` and the range of the node parameter a scenario key sets (none: `bounds`)."""
    return bounds.meet(_node(parameter, degrees)) if parameter in PARAMETERS else bounds


# The node parameters of a section's fields: <prefix><field> (ranges.PARAMETERS)
_NODE_PREFIXES = {'model': '', 'plant_model': '', 'leader_gains': '', 'follower_gains': '',
                  'disturbance': 'disturbance_', 'nn': 'nn.', 'avoidance': 'avoidance.',
                  'limits': 'limits.', 'cmd_vel': 'cmd_vel_', 'velocity_base': ''}
_PARAM_RANGES = {'speed': _POSITIVE, 'yaw_rate': _ANY, 'turn_start': _NON_NEGATIVE,
                 'turn_angle_deg': _ANY, 'angular_acceleration': _POSITIVE,
                 'max_yaw_rate': _POSITIVE, 'turn_rate': _POSITIVE,
                 'stop_deceleration': _POSITIVE}


def _describe(value: object) -> str:
    if value is None:
        return 'null'
    text = f'{type(value).__name__} {reprlib.repr(value)}'
    exponent = _BARE_EXPONENT.fullmatch(value) if isinstance(value, str) else None
    if exponent:
        mantissa, point, sign, digits = exponent.groups()
        text += (f' (YAML 1.1 reads an exponent without a dot or a sign as a string: write '
                 f'{mantissa}{point or ".0"}e{sign or "+"}{digits})')
    return text


def _mapping(value: object, path: str) -> dict:
    if not isinstance(value, dict):
        _fail(path, f'must be a mapping, got {_describe(value)}')
    for key in value:
        if not isinstance(key, str):
            _fail(path, f'keys must be strings, got {_describe(key)}')
    return value


def _known(data: Mapping[str, object], path: str, allowed: Sequence[str]) -> None:
    for key in data:
        if key not in allowed:
            _fail(_join(path, key), f'unknown key (allowed: {", ".join(allowed)})')


def _require(data: Mapping[str, object], path: str, required: Sequence[str]) -> None:
    for key in required:
        if key not in data:
            _fail(_join(path, key), 'required key is missing')


def _list(value: object, path: str) -> list | tuple:
    if not isinstance(value, (list, tuple)):
        _fail(path, f'must be a list, got {_describe(value)}')
    return value


def _number(value: object, path: str, bounds: _Range = _ANY) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(path, f'must be a number, got {_describe(value)}')
    if not abs(value) <= sys.float_info.max:  # nan, ±inf or an integer beyond every float
        beyond = ' (beyond every float)' if isinstance(value, int) else ''
        _fail(path, f'must be finite, got {_shown(value)}{beyond}')
    return bounds.check(float(value), path)


def _numbers(value: object, path: str, count: int,
             bounds: _Range = _WORLD) -> tuple[float, ...]:
    items = _list(value, path)
    if len(items) != count:
        _fail(path, f'must be a list of {count} numbers, got {len(items)}')
    return tuple(_number(item, f'{path}[{index}]', bounds) for index, item in enumerate(items))


def _integer(value: object, path: str, bounds: _Range) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(path, f'must be an integer, got {_describe(value)}')
    bounds.check(value, path)
    return value


def _choice(value: object, path: str, options: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in options:
        _fail(path, f'must be one of {", ".join(options)}, got {_describe(value)}')
    return value


def _name(value: object, path: str) -> str:
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        _fail(path, f'must be a name [A-Za-z][A-Za-z0-9_]* (a ROS name token), '
                    f'got {_describe(value)}')
    if len(value) > NAME_MAX:
        _fail(path, f'must be at most {NAME_MAX} characters, got {len(value)}')
    return value


def _locate(message: str, path: str, origins: Mapping[str, str]) -> str:
    """A core ValueError's message ('mass: must be > 0') with the path of the field it names."""
    name, sep, text = message.partition(': ')
    if not sep or ' ' in name:
        return f'{path}: {message}'
    for prefix, key in _CORE_PREFIXES.items():
        if name.startswith(prefix):
            name = key + name.removeprefix(prefix)
    key = re.match(r'\w*', name).group()  # the name may carry an index: points[2]
    return f'{_join(origins.get(key, path), name)}: {text}'


def _built(build: Callable[[], T], path: str, origins: Mapping[str, str] | None = None) -> T:
    """build(), with a core ValueError re-raised as a ScenarioError naming the field."""
    try:
        return build()
    except ValueError as error:
        raise ScenarioError(_locate(str(error), path, origins or {})) from None


@dataclass(frozen=True)
class _Values:
    """Validated fields of a core dataclass and the path of the mapping that set each."""

    values: dict[str, object]
    origins: dict[str, str]

    def over(self, top: '_Values') -> '_Values':
        """These values with `top`'s on top."""
        return _Values({**self.values, **top.values}, {**self.origins, **top.origins})

    def build(self, cls: Callable[..., T], path: str) -> T:
        """cls(**values); a field not set by any mapping is reported under `path`."""
        return _built(lambda: cls(**self.values), path, self.origins)


def _typed(default: object, value: object, path: str, bounds: _Range = _ANY) -> object:
    """A field value typed like its default, a number in `bounds`.

    A number (also for a None default), a list of as many numbers as a tuple default, an integer,
    a boolean or a string.
    """
    if isinstance(default, tuple):
        return _numbers(value, path, len(default))
    if isinstance(default, bool):
        if not isinstance(value, bool):
            _fail(path, f'must be true or false, got {_describe(value)}')
        return value
    if isinstance(default, int):
        return _integer(value, path, bounds)
    if isinstance(default, str):
        if not isinstance(value, str):
            _fail(path, f'must be a string, got {_describe(value)}')
        return value
    return _number(value, path, bounds)


def _overrides(cls: type, value: object, path: str, prefix: str) -> _Values:
    """A mapping of some of the fields of dataclass `cls`, typed like the fields' defaults.

    Each number in the range of node parameter <prefix><field> when there is one.
    """
    data = _mapping(value, path)
    defaults = {item.name: item.default for item in fields(cls)}
    _known(data, path, tuple(defaults))
    values = {key: _typed(defaults[key], item, _join(path, key), _within(prefix + key))
              for key, item in data.items()}
    return _Values(values, dict.fromkeys(values, path))


def _plant_overrides(cls: type, value: object, path: str, prefix: str) -> _Values:
    """plant_model: RobotModel fields, where friction may also be `random`."""
    data = _mapping(value, path)
    if data.get('friction') != RANDOM:
        return _overrides(cls, data, path, prefix)
    rest = _overrides(cls, {key: item for key, item in data.items() if key != 'friction'}, path,
                      prefix)
    return rest.over(_Values({'friction': RANDOM}, {'friction': path}))


def random_friction(seed: int, index: int) -> tuple[float, float, float, float]:
    """μ1..μ4 of robot `index` (file order) for friction: random, uniform in [0, 1)."""
    mu = np.random.default_rng([seed, index]).uniform(0.0, 1.0, 4)
    return (float(mu[0]), float(mu[1]), float(mu[2]), float(mu[3]))


@dataclass(frozen=True)
class _Shared:
    """The keys `defaults` and a robot share, validated, before merging."""

    choices: dict[str, str]
    sections: dict[str, _Values]

    def over(self, top: '_Shared') -> '_Shared':
        """These keys with `top`'s on top."""
        return _Shared({**self.choices, **top.choices},
                       {key: values.over(top.sections[key])
                        for key, values in self.sections.items()})

    def build(self, key: str, path: str) -> object:
        """The core dataclass of section `key` of the robot at `path`."""
        return self.sections[key].build(_SECTIONS[key], f'{path}.{key}')


def _shared(data: Mapping[str, object], path: str) -> _Shared:
    if isinstance(data.get('model'), dict) and data['model'].get('friction') == RANDOM:
        _fail(_join(path, 'model.friction'), f'{RANDOM} is only for plant_model (what the '
                                             'plant has); the controller model needs numbers')
    return _Shared({key: _choice(data[key], _join(path, key), options)
                    for key, options in _CHOICES.items() if key in data},
                   {key: (_plant_overrides if key == 'plant_model' else _overrides)(
                       cls, data.get(key, {}), _join(path, key), _NODE_PREFIXES[key])
                    for key, cls in _SECTIONS.items()})


def _pose(value: object, path: str) -> Pose:
    data = _mapping(value, path)
    _known(data, path, ('x', 'y', 'yaw_deg'))
    x, y, yaw_deg = (_number(data.get(key, 0.0), _join(path, key), bounds)
                     for key, bounds in (('x', _WORLD), ('y', _WORLD), ('yaw_deg', _YAW_DEG)))
    return (x, y, math.radians(yaw_deg))


@dataclass(frozen=True)
class ReferenceSpec:
    """A leader's reference cart: a type of trajectory.REFERENCE_TYPES and its parameters."""

    type: str  # noqa: A003  line | turn | accel_turn | waypoints
    params: dict  # keyword arguments of trajectory.reference_trajectory (SI, rad), no start
    start: Pose | None = None  # the cart's start when the scenario fixes it (waypoints always do)

    def kwargs(self) -> dict:
        """The keyword arguments of trajectory.reference_trajectory but `start`."""
        return {'kind': self.type, **self.params}

    def build(self, start: Pose) -> ReferenceTrajectory:
        """The trajectory of a cart starting at `start` (a waypoint path ignores it)."""
        return reference_trajectory(start=start, **self.kwargs())


def _reference_param(key: str, value: object, path: str) -> tuple[str, object]:
    """A keyword argument of reference_trajectory: points as waypoints, *_deg in radians."""
    if key == 'points':
        pairs = (_numbers(item, f'{path}[{index}]', 2)
                 for index, item in enumerate(_list(value, path)))
        return 'waypoints', tuple(pairs)
    if key == 'speed' and isinstance(value, (list, tuple)):  # a speed profile [[t, v], ...]
        return key, tuple(_numbers(item, f'{path}[{index}]', 2)
                          for index, item in enumerate(value))
    number = _number(value, path, _within(f'reference.{key.removesuffix("_deg")}',
                                          _PARAM_RANGES[key], key.endswith('_deg')))
    if key.endswith('_deg'):
        return key.removesuffix('_deg'), math.radians(number)
    return key, number


def _reference(value: object, path: str) -> ReferenceSpec:
    data = _mapping(value, path)
    _require(data, path, ('type',))
    kind = _choice(data['type'], f'{path}.type', REFERENCE_TYPES)
    names = _REFERENCE_PARAMS[kind]
    optional = _OPTIONAL_REFERENCE_PARAMS.get(kind, ())
    _known(data, path, ('type', *names, *optional) if kind == 'waypoints'
           else ('type', *names, 'start'))
    _require(data, path, names)
    params = dict(_reference_param(key, data[key], _join(path, key))
                  for key in (*names, *optional) if key in data)
    start = _pose(data['start'], f'{path}.start') if 'start' in data else None
    spec = ReferenceSpec(kind, params, start)
    trajectory = _built(lambda: spec.build(start or (0.0, 0.0, 0.0)), path)
    if kind != 'waypoints':
        return spec
    first = trajectory.sample(0.0)
    return replace(spec, start=(first.x, first.y, first.yaw))


OBSTACLE_SHAPES = ('circle', 'segment', 'polygon')
_SHAPE_KEYS = {'circle': ('center', 'radius'), 'segment': ('a', 'b'), 'polygon': ('vertices',)}


def _shape(data: Mapping[str, object], kind: str, path: str) -> Shape:
    if kind == 'circle':
        center = _numbers(data['center'], f'{path}.center', 2)
        radius = _number(data['radius'], f'{path}.radius', _WORLD)
        return _built(lambda: Circle(center, radius), path)
    if kind == 'segment':
        a, b = (_numbers(data[key], f'{path}.{key}', 2) for key in ('a', 'b'))
        return _built(lambda: Segment(a, b), path)
    vertices = tuple(_numbers(item, f'{path}.vertices[{index}]', 2)
                     for index, item in enumerate(_list(data['vertices'], f'{path}.vertices')))
    return _built(lambda: Polygon(vertices), path)


def _motion(data: Mapping[str, object], path: str) -> Motion:
    velocity = _numbers(data.get('velocity', [0.0, 0.0]), f'{path}.velocity', 2)
    start = data.get('start', 0.0)
    if start != DETECTION:
        start = _number(start, f'{path}.start', _NON_NEGATIVE)
    duration = data.get('duration', math.inf)
    if duration != math.inf:
        duration = _number(duration, f'{path}.duration', _POSITIVE)
    return _built(lambda: Motion(velocity, start, duration), path)


def _obstacle(value: object, path: str) -> Obstacle:
    data = _mapping(value, path)
    _require(data, path, ('type',))
    kind = _choice(data['type'], f'{path}.type', OBSTACLE_SHAPES)
    _known(data, path, ('type', 'name', *_SHAPE_KEYS[kind], 'velocity', 'start', 'duration'))
    _require(data, path, _SHAPE_KEYS[kind])
    name = data.get('name', path)
    if not isinstance(name, str) or not name:
        _fail(f'{path}.name', f'must be a non-empty string, got {_describe(name)}')
    return Obstacle(_shape(data, kind, path), _motion(data, path), name)


def parse_obstacles(value: object, path: str = 'obstacles') -> tuple[Obstacle, ...]:
    """Validate an `obstacles:` list of circles, segments and polygons, each optionally moving.

    Circles are {center, radius}, segments {a, b} and polygons {vertices}. A moving one has
    velocity [vx, vy] m/s from `start` (a time [s], or 'detection': when any robot's lidar
    first returns from it) for `duration` [s].
    """
    return tuple(_obstacle(item, f'{path}[{index}]')
                 for index, item in enumerate(_list(value, path)))


@dataclass(frozen=True)
class RobotSpec:
    """One robot of a scenario, every default applied."""

    name: str
    role: str  # leader | follower
    leader: str | None  # the robot it follows (followers)
    slot: Slot | None  # L_ijd, ψ_ijd (followers)
    pose: RobotState  # initial base_link pose, at rest
    mode: str  # one of control.CONTROL_MODES
    model: RobotModel  # what its controller assumes
    plant_model: RobotModel  # what its simulated plant has
    disturbance: Disturbance
    leader_gains: LeaderGains | None  # leaders
    follower_gains: FollowerGains | None  # followers
    plant: str  # sim | external
    reference: ReferenceSpec | None  # leaders
    nn: NNParams = NNParams()  # the network of mode nn
    lidar: bool = True  # carries a simulated lidar when there are obstacles (obstacle_sensor)
    avoidance: AvoidanceParams | None = None  # followers with a lidar: how they avoid
    actuation: str = ControllerConfig.actuation  # torque | velocity (cmd_vel)
    limits: Limits = Limits()  # known to its controller, respected by its simulated plant
    cmd_vel: CmdVel = CmdVel()  # how its velocity commands travel (actuation velocity)
    velocity_base: BaseResponse = BaseResponse()  # its simulated velocity base's response
    odom_origin: FramePose = FramePose()  # where its odometry's frame is in world (sensing.py)
    odometry: OdometrySpec = OdometrySpec()  # what its simulated odometry gets wrong
    link: LinkSpec = LinkSpec()  # followers: how the leader's samples reach it
    events: tuple[SlotEvent, ...] = ()  # followers: the slots it is given while it runs, by t


def _leader_fields(data: Mapping[str, object], path: str, shared: _Shared) -> dict[str, object]:
    return {'leader': None, 'slot': None, 'leader_gains': shared.build('leader_gains', path),
            'follower_gains': None,
            'reference': _reference(data['reference'], f'{path}.reference')}


def _follower_fields(data: Mapping[str, object], path: str,
                     shared: _Shared) -> dict[str, object]:
    separation = _number(data['separation'], f'{path}.separation', _within('separation'))
    bearing = _number(data['bearing_deg'], f'{path}.bearing_deg',
                      _within('bearing', _Range(-180.0, 180.0), degrees=True))
    return {'leader': _name(data['leader'], f'{path}.leader'),
            'slot': _built(lambda: Slot(separation, math.radians(bearing)), path),
            'leader_gains': None, 'follower_gains': shared.build('follower_gains', path),
            'reference': None, 'avoidance': _avoidance(shared, path)}


def _avoidance(shared: _Shared, path: str) -> AvoidanceParams | None:
    section = shared.sections['avoidance']
    if section.values.get('law') == NO_AVOIDANCE:
        return None
    return shared.build('avoidance', path)


_ROLE_FIELDS = {'leader': _leader_fields, 'follower': _follower_fields}


def _robot(value: object, path: str, inherited: _Shared, index: int,
           friction_seed: int, defaults: Mapping[str, object]) -> RobotSpec:
    data = _expanded(_mapping(value, path), path)
    _known(data, path, _ROBOT_KEYS)
    _require(data, path, ('name', 'role'))
    name = _name(data['name'], f'{path}.name')
    role = _choice(data['role'], f'{path}.role', ROLES)
    (other,) = (candidate for candidate in ROLES if candidate != role)
    for key in _ROLE_KEYS[other]:
        if key in data:
            _fail(_join(path, key), f'not allowed for a {role}, only for a {other}')
    _require(data, path, _REQUIRED[role])
    shared = inherited.over(_shared(data, path))
    model = shared.build('model', path)
    plant = shared.sections['plant_model']
    if plant.values.get('friction') == RANDOM:
        plant = replace(plant, values={**plant.values,
                                       'friction': random_friction(friction_seed, index)})
    actuation, mode = shared.choices['actuation'], shared.choices['mode']
    if actuation == 'velocity' and mode not in VELOCITY_MODES:
        _fail(_join(path, 'mode'), f'{mode} needs actuation torque; with actuation velocity '
                                   f'only the kinematic layer runs (modes '
                                   f'{", ".join(VELOCITY_MODES)})')
    return RobotSpec(
        name=name, role=role, pose=RobotState(*_pose(data.get('pose', {}), f'{path}.pose')),
        mode=mode, model=model, actuation=actuation, limits=shared.build('limits', path),
        cmd_vel=shared.build('cmd_vel', path),
        velocity_base=shared.build('velocity_base', path),
        plant_model=_built(lambda: replace(model, **plant.values), f'{path}.plant_model',
                           plant.origins),
        disturbance=shared.build('disturbance', path), nn=shared.build('nn', path),
        plant=shared.choices['plant'], lidar=_lidar(data, path),
        **_ROLE_FIELDS[role](data, path, shared),
        **sensing_fields(defaults, data, path, role, index, shared.choices['plant']))


def _lidar(data: Mapping[str, object], path: str) -> bool:
    value = data.get('lidar', True)
    if not isinstance(value, bool):
        _fail(f'{path}.lidar', f'must be true or false, got {_describe(value)}')
    return value


def _names(robots: Sequence[RobotSpec]) -> str:
    return ', '.join(robot.name for robot in robots)


def _check_names(robots: Sequence[RobotSpec]) -> None:
    first: dict[str, int] = {}
    for index, robot in enumerate(robots):
        if robot.name in first:
            _fail(f'robots[{index}].name', f'duplicate robot name {robot.name!r} '
                                           f'(first at robots[{first[robot.name]}])')
        first[robot.name] = index


def _check_leaders(robots: Sequence[RobotSpec]) -> None:
    if not any(robot.role == 'leader' for robot in robots):
        _fail('robots', 'no robot has role leader')
    known = {robot.name for robot in robots}
    for index, robot in enumerate(robots):
        path = f'robots[{index}].leader'
        if robot.leader == robot.name:
            _fail(path, f'{robot.name} cannot lead itself')
        if robot.leader is not None and robot.leader not in known:
            _fail(path, f'unknown robot {robot.leader!r} (known: {_names(robots)})')


def _check_cycles(robots: Sequence[RobotSpec]) -> None:
    """Refuse the first robot (file order) on a leader cycle, naming the cycle from it.

    Each leader chain is walked once: a robot whose chain ends at a formation leader, or runs
    into a cycle it is not on, is not walked again.
    """
    by_name = {robot.name: robot for robot in robots}
    settled: set[str] = set()  # robots known not to be on a cycle
    for index, robot in enumerate(robots):
        chain: dict[str, None] = {}  # the robots walked from this one, in order
        name = robot.name
        while name is not None and name not in settled and name not in chain:
            chain[name] = None
            name = by_name[name].leader
        if name == robot.name and chain:  # back to itself
            _fail(f'robots[{index}].leader', f'leader cycle {" -> ".join((*chain, name))}')
        walked = list(chain)  # into a cycle further on: the robots before it are off it
        settled.update(walked[:walked.index(name)] if name in chain else walked)


def _expanded(data: Mapping[str, object], path: str) -> Mapping[str, object]:
    """The mapping with the robot preset it names expanded (scenario.presets)."""
    try:
        return with_preset(data)
    except PresetError as error:
        _fail(_join(path, PRESET_KEY), str(error))


def _team(top: Mapping[str, object]) -> tuple[RobotSpec, ...]:
    """The robots of a scenario mapping, defaults applied, leaders checked."""
    defaults = _expanded(_mapping(top.get('defaults', {}), 'defaults'), 'defaults')
    _known(defaults, 'defaults', (*_CHOICES, *_SECTIONS, *SENSING_KEYS))
    inherited = _shared(_BUILTIN, '').over(_shared(defaults, 'defaults'))
    friction_seed = _integer(top.get('friction_seed', 0), 'friction_seed', _NON_NEGATIVE)
    items = _list(top['robots'], 'robots')
    if not items:
        _fail('robots', 'must list at least one robot')
    robots = tuple(_robot(item, f'robots[{index}]', inherited, index, friction_seed, defaults)
                   for index, item in enumerate(items))
    for check in (_check_names, _check_leaders, _check_cycles):
        check(robots)
    return robots


@dataclass(frozen=True)
class Scenario:
    """A validated scenario."""

    name: str
    dt: float  # control period [s]
    duration: float  # [s]
    clock: str  # lockstep | realtime
    physics_substeps: int
    transient: float  # [s] metrics ignore t < transient
    robots: tuple[RobotSpec, ...]
    source: str  # the file (or label) it was read from
    data: dict = field(repr=False, compare=False)  # the mapping it was parsed from
    obstacles: tuple[Obstacle, ...] = ()
    sensor: ScanSensor = ScanSensor()  # the lidar of every robot with `lidar` (obstacles only)
    body_radius: float = RobotBody.radius  # [m] robot bodies for clearances (obstacles.RobotBody)
    robots_visible: bool = False  # sensor.see_robots: lidars also return from the other robots
    tolerance: Tolerance = Tolerance()  # beyond it `formation run` exits 3

    def lidar_robots(self) -> tuple[RobotSpec, ...]:
        """The robots that carry a lidar: none without obstacles."""
        return tuple(robot for robot in self.robots if robot.lidar) if self.obstacles else ()

    def detecting_robots(self) -> tuple[RobotSpec, ...]:
        """The robots whose detections start an obstacle: the lidar robots, if one waits.

        Those whose odometry the obstacles node reads; with every obstacle static or on a timed
        start, the obstacles of an instant depend on its time only, and it reads none.
        """
        waits = any(obstacle.motion.start == DETECTION for obstacle in self.obstacles)
        return self.lidar_robots() if waits else ()

    def bodies(self) -> dict[str, RobotBody]:
        """Every robot's body, in file order (front offset of its controller model)."""
        return {robot.name: RobotBody(robot.model.front_offset, self.body_radius)
                for robot in self.robots}

    def simulation(self) -> TeamSimulation:
        """The scenario stepped by the pure core, obstacles and lidars included."""
        return TeamSimulation(self.team_members(), self.dt_ns, self.obstacles or None,
                              self.sensor if self.obstacles else None,
                              [robot.name for robot in self.lidar_robots()], self.body_radius,
                              robots_visible=self.robots_visible)

    @property
    def dt_ns(self) -> int:
        """The control period in integer nanoseconds."""
        return period_ns(self.dt)

    @property
    def steps(self) -> int:
        """Sampling instants in the run."""
        return round(self.duration / self.dt)

    def robot(self, name: str) -> RobotSpec:
        """The robot called `name`."""
        for robot in self.robots:
            if robot.name == name:
                return robot
        raise ScenarioError(f'robots: no robot named {name!r} (known: {_names(self.robots)})')

    def leaders(self) -> tuple[RobotSpec, ...]:
        """The formation leaders, in file order."""
        return self._with_role('leader')

    def followers(self) -> tuple[RobotSpec, ...]:
        """The followers, in file order."""
        return self._with_role('follower')

    def _with_role(self, role: str) -> tuple[RobotSpec, ...]:
        return tuple(robot for robot in self.robots if robot.role == role)

    def _path(self, robot: RobotSpec) -> str:
        return f'robots[{self.robots.index(robot)}]'

    def reference_start(self, robot: RobotSpec) -> Pose:
        """Where a leader's cart starts: its reference's start, else the leader's front point."""
        if robot.reference is None:
            _fail(f'{self._path(robot)}.reference', f'{robot.name} is a follower')
        if robot.reference.start is not None:
            return robot.reference.start
        return (*robot.pose.front_point(robot.model.front_offset), robot.pose.yaw)

    def _controller_fields(self, robot: RobotSpec) -> dict:
        """The ControllerConfig fields of a robot."""
        return {'model': robot.model, 'mode': robot.mode, 'actuation': robot.actuation,
                'dt': self.dt, 'nn': robot.nn, 'limits': robot.limits, 'cmd_vel': robot.cmd_vel}

    def leader_config(self, robot: RobotSpec) -> LeaderConfig:
        """What a leader's controller is built from (core.build)."""
        return LeaderConfig(**self._controller_fields(robot), gains=robot.leader_gains)

    def follower_config(self, robot: RobotSpec) -> FollowerConfig:
        """What a follower's controller is built from (core.build)."""
        leader = self.robot(robot.leader)
        avoids = robot.avoidance is not None and robot in self.lidar_robots()
        return FollowerConfig(**self._controller_fields(robot), gains=robot.follower_gains,
                              slot=robot.slot, leader_model=leader.model,
                              leader_actuation=leader.actuation,
                              avoidance=robot.avoidance if avoids else None,
                              events=robot.events)

    def plant_config(self, robot: RobotSpec) -> PlantConfig:
        """What a robot's simulated plant is built from (core.build)."""
        return PlantConfig(model=robot.plant_model, interface=robot.actuation,
                           substeps=self.physics_substeps, disturbance=robot.disturbance,
                           limits=robot.limits, response=robot.velocity_base,
                           cmd_vel=robot.cmd_vel)

    def controller(self, robot: RobotSpec) -> Controller:
        """The core controller of a robot."""
        if robot.role == 'leader':
            return leader_controller(self.leader_config(robot), robot.reference.build(
                self.reference_start(robot)))
        return follower_controller(self.follower_config(robot))

    def reshape(self, robot: RobotSpec) -> Reshape | None:
        """The moving set point of a follower with events (None without)."""
        return Reshape(robot.slot, events=robot.events) if robot.events else None

    def planned_slots(self) -> dict[str, Callable[[float], Slot]]:
        """Per follower, its slot at t [s] from the start as its events move it (t increasing)."""
        return {robot.name: (reshape.advance if (reshape := self.reshape(robot)) is not None
                             else lambda t, slot=robot.slot: slot)
                for robot in self.followers()}

    def team_members(self) -> list[TeamMember]:
        """The scenario as a core TeamSimulation team (every plant must be 'sim')."""
        for robot in self.robots:
            if robot.plant != 'sim':
                _fail(f'{self._path(robot)}.plant', f'{robot.name} has an {robot.plant} plant, '
                                                    'which cannot be simulated by the core')
        return [TeamMember(robot.name, self.controller(robot), plant(self.plant_config(robot)),
                           PlantState(robot.pose), robot.leader, robot.odometry, robot.link,
                           robot.odom_origin)
                for robot in self.robots]

    def with_overrides(self, duration: float | None = None,
                       clock: str | None = None) -> 'Scenario':
        """The scenario re-read with command-line overrides (a default transient follows)."""
        overrides = {key: value for key, value in (('duration', duration), ('clock', clock))
                     if value is not None}
        return parse_scenario({**self.data, **overrides}, self.source)


def parse_scenario(data: object, source: str = '<scenario>') -> Scenario:
    """Validate a scenario mapping (as yaml.safe_load returns it)."""
    top = _mapping(data, source)
    _known(top, '', _TOP_KEYS)
    _require(top, '', ('dt', 'duration', 'robots'))
    name = top.get('name', Path(source).stem)
    if not isinstance(name, str) or not name:
        _fail('name', f'must be a non-empty string, got {_describe(name)}')
    if len(name) > NAME_MAX or '/' in name or not name.isprintable():
        _fail('name', f'must be at most {NAME_MAX} printable characters but / (it names the run '
                      f"directory; default: the file's stem), got {_describe(name)}")
    dt = _number(top['dt'], 'dt', _within('dt', _Range(0.0, 0.1, open_low=True)))
    _built(lambda: period_ns(dt), '')
    duration = _number(top['duration'], 'duration', _DURATION)
    if duration < dt:
        _fail('duration', f'must be >= dt = {dt:g}, got {duration:g}')
    transient = _number(top.get('transient', duration / 3.0), 'transient', _NON_NEGATIVE)
    if transient >= duration:
        _fail('transient', f'must be < duration = {duration:g}, got {transient:g}')
    clock = _choice(top.get('clock', 'lockstep'), 'clock', CLOCKS)
    substeps = _integer(top.get('physics_substeps', PlantConfig.substeps), 'physics_substeps',
                        _within('physics_substeps', _Range(1)))
    robots = _with_events(_team(top), top.get('events', []), duration)
    obstacles = parse_obstacles(top.get('obstacles', []))
    body_radius = _number(top.get('body_radius', RobotBody.radius), 'body_radius',
                          _within('body_radius', _POSITIVE))
    _check_start_clear(robots, obstacles, body_radius)
    _check_bodies_apart(robots, body_radius)
    sensor = top.get('sensor', {})
    return Scenario(name, dt, duration, clock, substeps, transient, robots, source,
                    deepcopy(top), obstacles, _sensor(sensor), body_radius,
                    _robots_visible(sensor), _tolerance(top.get('tolerance', {})))


_EVENT_KEYS = ('t', 'robot', 'separation', 'bearing_deg', 's_d')


def _event(value: object, path: str, robots: Mapping[str, RobotSpec],
           duration: float) -> tuple[str, float, dict[str, float]]:
    """(robot, t, the changed fields) of one item of `events`."""
    data = _mapping(value, path)
    _known(data, path, _EVENT_KEYS)
    _require(data, path, ('t', 'robot'))
    if not any(key in data for key in _EVENT_KEYS[2:]):
        _fail(path, f'changes nothing: give one of {", ".join(_EVENT_KEYS[2:])}')
    name = data['robot']
    if name not in robots:
        _fail(f'{path}.robot', f'unknown robot {_describe(name)} (known: '
                               f'{_names(tuple(robots.values()))})')
    if robots[name].role != 'follower':
        _fail(f'{path}.robot', f'{name} is a leader; events give followers new slots')
    t = _number(data['t'], f'{path}.t', _Range(0.0, duration))
    changes = {}
    if 'separation' in data:
        changes['separation'] = _number(data['separation'], f'{path}.separation',
                                        _within('separation', _POSITIVE))
    if 'bearing_deg' in data:
        changes['bearing'] = math.radians(_number(
            data['bearing_deg'], f'{path}.bearing_deg',
            _within('bearing', _Range(-180.0, 180.0), degrees=True)))
    if 's_d' in data:
        changes['s_d'] = _number(data['s_d'], f'{path}.s_d', _within('avoidance.s_d', _POSITIVE))
    return name, t, changes


def _with_events(robots: tuple[RobotSpec, ...], value: object,
                 duration: float) -> tuple[RobotSpec, ...]:
    """The robots with their `events` (each a whole slot: what an event leaves keeps its value).

    events: [{t [s] in [0, duration], robot: a follower, separation [m], bearing_deg, s_d [m]
    (its avoidance distance)}, ...], at least one of the last three; equal times apply in file
    order. A follower that avoids gets s_d in every event (its own until an event changes it).
    """
    by_name = {robot.name: robot for robot in robots}
    items = [(*_event(item, f'events[{index}]', by_name, duration), index)
             for index, item in enumerate(_list(value, 'events'))]
    events: dict[str, list[SlotEvent]] = {}
    for name, t, changes, index in sorted(items, key=lambda item: (item[1], item[3])):
        robot = by_name[name]
        s_d = robot.avoidance.s_d if robot.avoidance is not None else None
        last = events[name][-1] if events.get(name) else SlotEvent(0.0, robot.slot, s_d)
        slot = Slot(changes.get('separation', last.slot.separation),
                    changes.get('bearing', last.slot.bearing))
        event = SlotEvent(t, slot, changes.get('s_d', last.s_d))
        _built(lambda: check_reshape(slot, robot.avoidance, event.s_d), f'events[{index}]')
        events.setdefault(name, []).append(event)
    return tuple(replace(robot, events=tuple(events.get(robot.name, ()))) for robot in robots)


_TOLERANCE_KEYS = ('separation', 'bearing_deg')


def _tolerance(value: object) -> Tolerance:
    """tolerance: {separation [m] > 0, bearing_deg in (0, 180]}, each defaulted."""
    data = _mapping(value, 'tolerance')
    _known(data, 'tolerance', _TOLERANCE_KEYS)
    d = Tolerance()
    separation = _number(data.get('separation', d.separation), 'tolerance.separation',
                         _POSITIVE)
    bearing = _number(data.get('bearing_deg', math.degrees(d.bearing)), 'tolerance.bearing_deg',
                      _Range(0.0, 180.0, open_low=True))
    if math.radians(bearing) == 0.0:  # 5e-324 deg: the core's bearing must be > 0 [rad]
        _fail('tolerance.bearing_deg', f'must be in (0, 180], got {bearing!r}: 0 in radians')
    return Tolerance(separation, math.radians(bearing))


_SENSOR_KEYS = ('fov_deg', 'beams', 'range_min', 'range_max', 'noise_std', 'seed', 'see_robots')


def _robots_visible(value: object) -> bool:
    see = _mapping(value, 'sensor').get('see_robots', False)
    if not isinstance(see, bool):
        _fail('sensor.see_robots', f'must be true or false, got {_describe(see)}')
    return see


def _sensor(value: object) -> ScanSensor:
    data = _mapping(value, 'sensor')
    _known(data, 'sensor', _SENSOR_KEYS)
    d = ScanSensor()
    fov = math.radians(_number(data.get('fov_deg', math.degrees(d.fov)), 'sensor.fov_deg',
                               _within('sensor.fov', degrees=True)))
    numbers = {key: _number(data.get(key, getattr(d, key)), f'sensor.{key}',
                            _within(f'sensor.{key}'))
               for key in ('range_min', 'range_max', 'noise_std')}
    integers = {key: _integer(data.get(key, getattr(d, key)), f'sensor.{key}',
                              _within(f'sensor.{key}', _Range(0)))
                for key in ('beams', 'seed')}
    return _built(lambda: ScanSensor(fov=fov, **numbers, **integers), 'sensor')


def _check_start_clear(robots: Sequence[RobotSpec], obstacles: Sequence[Obstacle],
                       radius: float) -> None:
    """No robot may start touching an obstacle."""
    for index, robot in enumerate(robots):
        try:
            check_initial_poses({robot.name: robot.pose}, obstacles,
                                RobotBody(robot.model.front_offset, radius))
        except ValueError as error:
            _fail(f'robots[{index}].pose', str(error))


def chain_depth(scenario: Scenario, robot: RobotSpec) -> int:
    """Leader links from `robot` to its formation leader (0 for a leader)."""
    return 0 if robot.leader is None else 1 + chain_depth(scenario, scenario.robot(robot.leader))


def warn_deep_chains(scenario: Scenario) -> None:
    """A warning on stderr naming the deepest follower when it is beyond SAFE_CHAIN_DEPTH."""
    depth, index = max((chain_depth(scenario, robot), index)
                       for index, robot in enumerate(scenario.robots))
    if depth > SAFE_CHAIN_DEPTH:
        robot = scenario.robots[index]
        print(f'warning: {scenario.source}: robots[{index}] ({robot.name}) is {depth} leader '
              f'links from its formation leader; beyond {SAFE_CHAIN_DEPTH} the slot errors grow '
              'several-fold with each link on sharp corners (string instability, docs/theory.md)'
              ': follow a robot nearer the formation leader, or slow down in the corners',
              file=sys.stderr)


def _check_bodies_apart(robots: Sequence[RobotSpec], radius: float) -> None:
    """No two simulated robots may start with their bodies (obstacles.RobotBody) touching.

    An external plant's pose is where its own odometry says, not the scenario's.
    """
    cores = [RobotBody(robot.model.front_offset, radius).core(robot.pose) for robot in robots]
    spans = [(min(a[0], b[0]), max(a[0], b[0])) for a, b in cores]  # x extent of each core
    order = sorted((k for k, robot in enumerate(robots) if robot.plant == 'sim'),
                   key=lambda k: spans[k])
    for position, j in enumerate(order):  # only pairs whose x extents overlap can touch
        for i in order[position + 1:]:
            if spans[i][0] - spans[j][1] > 2.0 * radius:
                break
            gap = segment_segment_distance(*cores[i], *cores[j]) - 2.0 * radius
            if gap <= 0.0:
                first, second = sorted((i, j))
                _fail(f'robots[{second}].pose', f'{robots[second].name} starts touching '
                      f'{robots[first].name} (robots[{first}]): body gap {gap:.3f} m, body '
                      f'radius {radius:g} m')


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader refusing a key given twice in a mapping (SafeLoader keeps the last)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[object, yaml.Node] = {}
        for key_node, _ in node.value if isinstance(node, yaml.MappingNode) else ():
            if key_node.tag == 'tag:yaml.org,2002:merge':
                continue  # `<<: *anchor` keys are overridden by the mapping's own: YAML's rule
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.setdefault(key, key_node)
            except TypeError:
                continue  # an unhashable key, which SafeLoader refuses
            if first is not key_node:
                raise _DuplicateKey(f'line {key_node.start_mark.line + 1}: {key}: key given '
                                    f'twice (first on line {first.start_mark.line + 1})')
        return super().construct_mapping(node, deep)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        """An integer; a YAML error where it has more digits than Python converts."""
        try:
            return super().construct_yaml_int(node)
        except ValueError:  # sys.get_int_max_str_digits(): no number of a scenario is one
            raise yaml.constructor.ConstructorError(
                None, None, f'an integer of {len(node.value)} characters, more than any number '
                f'of a scenario', node.start_mark) from None


_UniqueKeyLoader.add_constructor('tag:yaml.org,2002:int', _UniqueKeyLoader.construct_yaml_int)


class _DuplicateKey(yaml.YAMLError):
    """A mapping with a key given twice."""


def _scenario_text(path: Path) -> str:
    """The text of a scenario file; ScenarioError unless it is a readable UTF-8 text file."""
    if path.exists() and not path.is_file():  # a directory, or a FIFO that would block
        raise ScenarioError(f'{path}: not a regular file, so not a scenario')
    try:
        size = path.stat().st_size
        data = path.read_bytes() if size <= MAX_FILE_BYTES else b''
    except OSError as error:
        raise ScenarioError(f'{path}: cannot read the scenario: {error.strerror}') from None
    if size > MAX_FILE_BYTES:
        raise ScenarioError(f'{path}: {size} bytes, larger than any scenario (at most '
                            f'{MAX_FILE_BYTES})')
    if b'\0' in data:
        raise ScenarioError(f'{path}: a binary file (NUL byte at offset {data.index(0)}), '
                            'not a YAML text')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as error:
        raise ScenarioError(f'{path}: not UTF-8 text (byte 0x{data[error.start]:02x} at offset '
                            f'{error.start}), so not a YAML scenario') from None


def _yaml_problem(error: yaml.YAMLError) -> str:
    """A YAML error on one line: where, and what is wrong."""
    mark = getattr(error, 'problem_mark', None)
    if mark is None:
        return str(error).replace('\n', ' ')
    what = ', '.join(filter(None, (getattr(error, 'context', None), error.problem)))
    return f'line {mark.line + 1}, column {mark.column + 1}: {what}'


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (warning about chains deeper than SAFE_CHAIN_DEPTH)."""
    path = Path(path)
    text = _scenario_text(path)
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader
    except _DuplicateKey as error:
        raise ScenarioError(f'{path}: {error}') from None
    except yaml.YAMLError as error:
        raise ScenarioError(f'{path}: not valid YAML: {_yaml_problem(error)}') from None
    except RecursionError:
        raise ScenarioError(f'{path}: not a scenario: nested too deeply') from None
    scenario = parse_scenario(data, str(path))
    warn_deep_chains(scenario)
    return scenario
