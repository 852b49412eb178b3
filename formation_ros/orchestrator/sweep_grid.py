"""The grid of `formation sweep`: its --set keys and values, its seeds, and its options.

Pure work on the scenario's YAML mapping (no run, no ROS), so that `formation`'s parser, which
every verb builds, imports nothing that runs a scenario. orchestrator.sweep runs the grid.
"""

import argparse
from copy import deepcopy
import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import yaml

from formation_ros.orchestrator.options import RUN_LAYOUTS

DEFAULT_METRIC = 'sep_max_m'
METRICS = ('sep_max_m', 'bear_max_deg', 'sep_rms_m', 'track_rms_m', 'robot_clearance_m',
           'obstacle_clearance_m')  # what --metric may plot


class SweepError(ValueError):
    """A sweep that cannot start as asked (the message names the option at fault)."""


@dataclass(frozen=True)
class Setting:
    """One --set: a dotted scenario key and its values."""

    key: str
    values: tuple


def _value(text: str) -> object:
    """One --set value: YAML, but a number however written (YAML 1.1 reads 1e-3 as a string).

    A value in YAML's quotes stays a string (the outer double quotes are the list's, csv).
    """
    value = yaml.safe_load(text)
    if isinstance(value, str) and text[:1] not in ('"', "'"):
        try:
            return float(value)
        except ValueError:
            pass
    return value


def parse_setting(text: str) -> Setting:
    """KEY=V1,V2,... -> Setting; each value read as YAML. Raises SweepError."""
    key, sep, values = text.partition('=')
    key = key.strip()
    if not sep or not key or not values.strip():
        raise SweepError(f'--set {text!r}: expected KEY=V1,V2,...')
    parts = [part.strip() for part in next(csv.reader([values], skipinitialspace=True))]
    try:
        parsed = tuple(_value(part) for part in parts)
    except yaml.YAMLError as error:
        raise SweepError(f'--set {key}: a value is not YAML: {error}') from None
    except ValueError as error:  # an integer of more digits than sys.get_int_max_str_digits()
        raise SweepError(f'--set {key}: a value is not a number Python reads: {error}') from None
    if any(value is None for value in parsed):
        raise SweepError(f'--set {key}: empty value in {values!r}')
    given = [repr(value) for value in parsed]
    twice = next((text for k, text in enumerate(given) if text in given[:k]), None)
    if twice is not None:
        raise SweepError(f'--set {key}: {twice} is given twice')
    return Setting(key, parsed)


def with_value(data: dict, key: str, value: object) -> dict:
    """A copy of the scenario mapping with the dotted `key` set to `value`. Raises SweepError.

    Mappings on the way are created where missing (`defaults.nn.seed`); a list is indexed by a
    number within it.
    """
    data = deepcopy(data)
    parts = key.split('.')
    node: object = data
    for depth, part in enumerate(parts):
        here = '.'.join(parts[:depth + 1])
        last = depth == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise SweepError(f'--set {key}: {here}: index {part!r} is not in the list of '
                                 f'{len(node)}')
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
        else:
            raise SweepError(f'--set {key}: {".".join(parts[:depth])} is a value, not a mapping '
                             'or list')
    return data


def _nn_robots(data: dict) -> list[dict]:
    robots = data.get('robots') or []
    default_mode = (data.get('defaults') or {}).get('mode')
    return [robot for robot in robots
            if isinstance(robot, dict) and robot.get('mode', default_mode) == 'nn']


def random_keys(data: dict) -> list[str]:
    """The seed keys of a scenario mapping that change its run (see the module doc)."""
    text = yaml.safe_dump(data)
    keys = ['friction_seed'] if 'friction: random' in text else []
    sensor = data.get('sensor') or {}
    if data.get('obstacles') and float(sensor.get('noise_std', 0.0) or 0.0) > 0.0:
        keys.append('sensor.seed')
    nn = _nn_robots(data)
    if nn:
        keys.append('defaults.nn.seed')
        keys += [f'robots.{data["robots"].index(robot)}.nn.seed' for robot in nn
                 if 'seed' in (robot.get('nn') or {})]
    return keys


def lookup(data: dict, key: str, default: object = None) -> object:
    """The value at the dotted `key` of a scenario mapping; `default` where it has none."""
    node: object = data
    for part in key.split('.'):
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            return default
    return node


def with_seed(data: dict, seed: int, keys: Sequence[str] | None = None) -> dict:
    """The mapping of seed `seed`: `seed` added to each of `keys` (default 0 where absent).

    keys: random_keys(data) unless given.
    """
    for key in random_keys(data) if keys is None else keys:
        data = with_value(data, key, int(lookup(data, key, 0)) + seed)
    return data


def add_sweep_parser(verbs: argparse._SubParsersAction) -> None:
    sweep_parser = verbs.add_parser(
        'sweep', help='run a scenario over a grid of values and seeds (see formation_ros.'
        'orchestrator.sweep)')
    sweep_parser.add_argument('scenario', type=Path, help='scenario YAML (see config/)')
    sweep_parser.add_argument('--set', dest='settings', action='append', default=[],
                              metavar='KEY=V1,V2,...', type=_setting,
                              help='a dotted scenario key and its values (repeatable)')
    sweep_parser.add_argument('--seeds', type=int, default=1,
                              help="seeds per grid point: each adds 0..N-1 to the scenario's "
                              'seeds (friction_seed, sensor.seed, nn.seed)')
    sweep_parser.add_argument('--jobs', type=int, default=1, help='runs at once (processes)')
    sweep_parser.add_argument('--out', type=Path, help='output directory (default '
                              'runs/sweep_<time>_<name>); never reused')
    sweep_parser.add_argument('--layout', choices=RUN_LAYOUTS, default='core',
                              help='the layout of every run (default core: no ROS)')
    sweep_parser.add_argument('--dask', metavar='ADDRESS',
                              help='run on this Dask distributed scheduler instead of local '
                              'processes (tcp://host:8786)')
    sweep_parser.add_argument('--domain-id', type=int,
                              help='graph layouts: the ROS domain of the first worker (default '
                              '$ROS_DOMAIN_ID, else each run derives its own)')
    sweep_parser.add_argument('--metric', default=DEFAULT_METRIC, choices=METRICS,
                              help="what the figure shows (default: the worst follower's "
                              'largest separation error once in its slot)')
    sweep_parser.add_argument('--duration', type=float, help='override the duration [s]')
    sweep_parser.add_argument('--record', action='store_true', help="keep each run's bag")
    sweep_parser.add_argument('--quiet', action='store_true', help='no progress line')


def _setting(text: str) -> Setting:
    try:
        return parse_setting(text)
    except SweepError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
