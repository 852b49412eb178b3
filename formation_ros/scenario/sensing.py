"""Scenario keys of a robot's frames, odometry and leader link (in `defaults` or per robot).

    odom_origin: {x: 0.0, y: 0.0, yaw_deg: 0.0}  # pose of <robot>/odom in world: the robot's
                                                # odometry is in that frame (each default 0)
    odometry:                                   # what the simulated odometry gets wrong
      noise: {x: 0.0, y: 0.0, yaw_deg: 0.0, v: 0.0, w: 0.0}   # Gaussian σ [m, m, deg, m/s, rad/s]
      wheel_scale: [1.0, 1.01]                  # dead reckoning with radii s_L r, s_R r, in
                                                # [0.5, 2] (absent: the simulated pose exactly)
      seed: 0                                   # integer >= 0
    link:                                       # followers: how the leader's samples arrive
      delay_steps: 0                            # integer >= 0: use the leader's of t_(k - delay)
      drop_probability: 0.0                     # in [0, 1): a lost sample keeps the last one
      seed: 0                                   # integer >= 0

A robot's mapping merges over the one in `defaults` key by key (a robot's `noise` replaces the
default `noise` whole). Draws are keyed by (seed, robot index in `robots`, instant):
core.sensing. `link` in `defaults` applies to the followers only, `odometry` to the simulated
plants only (an external plant's odometry is its own).
"""

import math
import reprlib
import sys
from typing import Mapping, NoReturn

from formation_ros.core.geometry import FramePose
from formation_ros.core.sensing import LinkSpec, NOISE_FIELDS, OdometrySpec
from formation_ros.scenario.errors import ScenarioError
from formation_ros.scenario.ranges import NODE

SENSING_KEYS = ('odom_origin', 'odometry', 'link')
_ODOMETRY_KEYS = ('noise', 'wheel_scale', 'seed')
_NOISE_KEYS = tuple('yaw_deg' if name == 'yaw' else name for name in NOISE_FIELDS)
_LINK_KEYS = ('delay_steps', 'drop_probability', 'seed')
_WORLD = 1e6  # [m] |x|, |y| of an origin
_SEED_MAX = int(NODE['odometry.seed'].high)
_DELAY_MAX = int(NODE['link.delay_steps'].high)


def _fail(path: str, message: str) -> NoReturn:
    raise ScenarioError(f'{path}: {message}')


def _mapping(value: object, path: str, allowed: tuple[str, ...]) -> dict:
    if not isinstance(value, dict):
        _fail(path, f'must be a mapping, got {type(value).__name__} {value!r}')
    for key in value:
        if key not in allowed:
            _fail(f'{path}.{key}', f'unknown key (allowed: {", ".join(allowed)})')
    return value


def _number(value: object, path: str, low: float, high: float, open_high: bool = False) -> float:
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not abs(value) <= sys.float_info.max):  # nan, ±inf or an integer no float holds
        _fail(path, f'must be a finite number, got {reprlib.repr(value)}')
    if not (low <= value and (value < high if open_high else value <= high)):
        _fail(path, f'must be in [{low:g}, {high:g}{")" if open_high else "]"}, got {value:g}')
    return float(value)


def _integer(value: object, path: str, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= high:
        _fail(path, f'must be an integer in [0, {high}], got {value!r}')
    return value


def merged(defaults: Mapping[str, object], robot: Mapping[str, object], key: str,
           path: str) -> tuple[dict, str]:
    """The robot's mapping of `key` over the defaults' one, and the path to report errors at."""
    base = defaults.get(key, {})
    own = robot.get(key, {})
    for value, where in ((base, f'defaults.{key}'), (own, f'{path}.{key}')):
        if not isinstance(value, dict):
            _fail(where, f'must be a mapping, got {type(value).__name__} {value!r}')
    return {**base, **own}, (f'{path}.{key}' if key in robot else f'defaults.{key}')


def odom_origin(data: Mapping[str, object], path: str) -> FramePose:
    """odom_origin: the pose of the robot's odom frame in world."""
    data = _mapping(data, path, ('x', 'y', 'yaw_deg'))
    x, y = (_number(data.get(key, 0.0), f'{path}.{key}', -_WORLD, _WORLD) for key in 'xy')
    yaw = _number(data.get('yaw_deg', 0.0), f'{path}.yaw_deg', -360.0, 360.0)
    return FramePose(x, y, math.radians(yaw))


def odometry(data: Mapping[str, object], path: str, stream: int) -> OdometrySpec:
    """odometry: noise σ per field, wheel_scale, seed."""
    data = _mapping(data, path, _ODOMETRY_KEYS)
    noise = _mapping(data.get('noise', {}), f'{path}.noise', _NOISE_KEYS)
    sigma = tuple(_number(noise.get(key, 0.0), f'{path}.noise.{key}', 0.0, 1e3)
                  for key in _NOISE_KEYS)
    sigma = (*sigma[:2], math.radians(sigma[2]), *sigma[3:])
    scale = data.get('wheel_scale')
    if scale is not None:
        if not isinstance(scale, (list, tuple)) or len(scale) != 2:
            _fail(f'{path}.wheel_scale', f'must be a list [left, right] of 2 numbers, got '
                                         f'{scale!r}')
        scale = tuple(_number(s, f'{path}.wheel_scale[{k}]', 0.5, 2.0)
                      for k, s in enumerate(scale))
    seed = _integer(data.get('seed', 0), f'{path}.seed', _SEED_MAX)
    return OdometrySpec(sigma, seed, stream, scale)


def link(data: Mapping[str, object], path: str, stream: int) -> LinkSpec:
    """link: delay_steps, drop_probability, seed of a follower's leader samples."""
    data = _mapping(data, path, _LINK_KEYS)
    return LinkSpec(_integer(data.get('delay_steps', 0), f'{path}.delay_steps', _DELAY_MAX),
                    _number(data.get('drop_probability', 0.0), f'{path}.drop_probability', 0.0,
                            1.0, open_high=True),
                    _integer(data.get('seed', 0), f'{path}.seed', _SEED_MAX), stream)


# key -> its parser of (mapping, path, the robot's index)
_PARSERS = {'odom_origin': lambda data, path, _: odom_origin(data, path), 'odometry': odometry,
            'link': link}


def sensing_fields(defaults: Mapping[str, object], robot: Mapping[str, object], path: str,
                   role: str, index: int, plant: str) -> dict[str, object]:
    """The odom_origin, odometry and link fields of RobotSpec for robot `index` (at `path`).

    `odometry` is refused for an external plant, whose odometry is its own (one in `defaults`
    applies to the simulated plants only); `link` is a follower's only.
    """
    if role != 'follower' and 'link' in robot:
        _fail(f'{path}.link', f'not allowed for a {role}, only for a follower')
    if plant != 'sim' and 'odometry' in robot:
        _fail(f'{path}.odometry', f'only for a simulated plant (plant: sim), this robot has '
                                  f'plant: {plant}')
    for key, parse in _PARSERS.items():  # a bad default is reported where it is written
        if key in defaults:
            parse(defaults[key], f'defaults.{key}', index)
    return {key: parse(*merged(defaults, robot, key, path), index)
            for key, parse in _PARSERS.items()
            if (key != 'link' or role == 'follower') and (key != 'odometry' or plant == 'sim')}
