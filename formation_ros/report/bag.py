"""Read a recorded bag: per robot time series of the SPEC topics, and the scenario it ran.

A robot is a namespace with an `odom` topic: `/robot1/odom` is robot1, `/odom` the robot '/' of a
single-robot bag in the root namespace. Samples are placed at their header stamps [ns] (in lockstep
every message of one instant carries the same stamp). The scenario is the `scenario.yaml` the
orchestrator keeps in the bag directory; a real robot's bag has none. The odometry of a robot
whose scenario sets `odom_origin` is in its own frame, and is read into world with it.

/formation/obstacles (visualization_msgs/MarkerArray, recorded in obstacle runs; optional) gives
the obstacle shapes at each instant, read by conversions.obstacles_from_message and placed at the
stamp of their markers (every marker of one message carries the instant; a message without
markers, i.e. no obstacles, at its log time).
"""

from dataclasses import dataclass, replace
from functools import lru_cache
import math
from pathlib import Path
import re
from typing import Callable, Iterable

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import get_typestore, Stores
from rosbags.typesys.store import Typestore

from formation_ros.bag.recovery import needs_recovery
from formation_ros.conversions import (ns_from_time, obstacles_from_message, robot_state,
                                       target_pose, WheelJoints)
from formation_ros.core.geometry import FramePose, RobotState, world_from_odom
from formation_ros.core.obstacles import Shape
from formation_ros.core.timing import seconds
from formation_ros.scenario.model import load_scenario, Scenario, SCENARIO_FILE, ScenarioError
from formation_ros.topics import FORMATION_TARGET, OBSTACLES, ODOM, SCAN, Topic, WHEEL_TORQUES

METADATA_FILE = 'metadata.yaml'
ROOT = '/'  # the name of a robot in the root namespace
# What a damaged file provokes in the MCAP reader and the CDR decoder.
_DAMAGE = (ReaderError, SerdeError, OverflowError, ValueError)


class ReportError(Exception):
    """A bag, option or output directory the report cannot use (the message says which)."""


@dataclass(frozen=True)
class Series:
    """Samples of one topic: a row of values per message, in stamp order."""

    stamps: np.ndarray  # [ns] int64
    values: np.ndarray  # one row per stamp

    def at(self, stamps: np.ndarray) -> np.ndarray:
        """Index of the latest sample at or before each stamp (-1 before the first)."""
        return np.searchsorted(self.stamps, stamps, side='right') - 1


@dataclass(frozen=True)
class RobotData:
    """The recorded series of one robot."""

    name: str
    odom: Series  # base_link x [m], y [m], yaw [rad]
    target: Series | None  # formation/target x [m], y [m], yaw [rad]
    torques: Series | None  # wheel_torques τ_left, τ_right [N·m] (torque commands only)
    clearance: Series | None  # nearest valid range of each scan [m], inf when none

    def pose(self, index: int) -> RobotState:
        """The base_link pose of odom sample `index` (velocities left at 0)."""
        return RobotState(*map(float, self.odom.values[index]))


@dataclass(frozen=True)
class ObstacleSeries:
    """/formation/obstacles: every obstacle's shape at each recorded instant, in stamp order."""

    stamps: np.ndarray  # [ns] int64
    shapes: tuple[tuple[Shape, ...], ...]  # one tuple per stamp; obstacle k is marker k

    def at(self, stamps: np.ndarray) -> np.ndarray:
        """Index of the latest obstacles at or before each stamp (-1 before the first)."""
        return np.searchsorted(self.stamps, stamps, side='right') - 1


@dataclass(frozen=True)
class Bag:
    """A bag read for the report."""

    path: Path
    robots: dict[str, RobotData]  # in natural order of their names
    scenario: Scenario | None
    message_counts: dict[str, int]  # per topic, as the bag lists them
    start: int  # [ns] the first odom stamp
    end: int  # [ns] the last odom stamp
    obstacles: ObstacleSeries | None = None  # None: no /formation/obstacles in the bag

    @property
    def duration(self) -> float:
        """[s] from the first odom sample to the last."""
        return seconds(self.end - self.start)

    def info(self) -> dict:
        """JSON-ready description of the bag."""
        return {'path': str(self.path), 'start_ns': self.start, 'duration_s': self.duration,
                'scenario': self.scenario.name if self.scenario else None,
                'message_counts': self.message_counts}


def topic_name(robot: str, suffix: str) -> str:
    """The topic of a robot: /robot1/odom, or /odom in the root namespace."""
    return f'/{suffix}' if robot == ROOT else f'/{robot}/{suffix}'


def natural_key(name: str) -> list:
    """Sort key that puts robot2 before robot10."""
    return [int(part) if part.isdigit() else part for part in re.split(r'(\d+)', name)]


def _pose_row(msg: object) -> tuple[float, ...]:
    state = robot_state(msg)
    return (state.x, state.y, state.yaw)


def _torque_row(msg: object) -> tuple[float, ...] | None:
    """(τ_left, τ_right) by joint name; None for a velocity command or other joints."""
    efforts = dict(zip(msg.name, msg.effort))
    joints = WheelJoints()
    if len(msg.effort) != len(msg.name) or not set(joints.names) <= efforts.keys():
        return None
    return (float(efforts[joints.left]), float(efforts[joints.right]))


def _clearance_row(msg: object) -> tuple[float, ...]:
    """The nearest return within [range_min, range_max], inf when there is none.

    REP 117: -inf is an obstacle too close to measure, so it counts as range_min; other values
    outside the limits (NaN, +inf, a driver's out-of-range readings) are no return.
    """
    ranges = np.asarray(msg.ranges, dtype=float)
    valid = ranges[(ranges >= msg.range_min) & (ranges <= msg.range_max)]
    if np.any(ranges == -np.inf):
        return (float(msg.range_min),)
    return (float(valid.min()) if valid.size else float('inf'),)


def _obstacles_row(msg: object, log_time: int) -> tuple[int, tuple[Shape, ...]]:
    """(stamp, shapes) of a /formation/obstacles message; ReportError when it is not one."""
    stamp = ns_from_time(msg.markers[0].header.stamp) if msg.markers else log_time
    try:
        return stamp, tuple(obstacles_from_message(msg))
    except (ValueError, IndexError) as error:
        msg = (f'{OBSTACLES.name}: the message of t = {seconds(stamp):g} s is not a list of '
               f'obstacles: {error}')
        raise ReportError(msg) from None


OBSTACLES_KEY = ('', 'obstacles')  # the (robot, suffix) key of /formation/obstacles
# The robot topics the report reads, and the row of each message (None: no row).
_READ: dict[Topic, Callable[[object], tuple[float, ...] | None]] = {
    ODOM: _pose_row, FORMATION_TARGET: target_pose, WHEEL_TORQUES: _torque_row,
    SCAN: _clearance_row}
_ROWS = {topic.name: row for topic, row in _READ.items()}  # by suffix
_TYPES = {topic.name: topic.msgtype for topic in _READ}


def _check_layout(path: Path) -> None:
    if not path.is_dir():
        msg = f'{path}: no such bag directory'
        raise ReportError(msg)
    if not (path / METADATA_FILE).is_file():
        hint = f' (the bag of a run is its bag/: {path / "bag"})' if (
            path / 'bag' / METADATA_FILE).is_file() else ''
        if needs_recovery(path):
            hint = f' (its recorder did not close it: `formation bag recover {path}`)'
        msg = f'{path}: no {METADATA_FILE}, so not a rosbag2 bag directory{hint}'
        raise ReportError(msg)


def _scenario(path: Path) -> Scenario | None:
    file = path / SCENARIO_FILE
    if not file.is_file():
        return None
    try:
        return load_scenario(file)
    except ScenarioError as error:  # the file's own problems start with its name
        msg = str(error) if str(error).startswith(f'{file}: ') else f'{file}: {error}'
        raise ReportError(msg) from None


def _split_topic(topic: str) -> tuple[str, str] | None:
    """(robot, suffix) of a topic the report reads, else None."""
    for suffix in _ROWS:
        if topic == f'/{suffix}':
            return (ROOT, suffix)
        if topic.endswith(f'/{suffix}') and len(topic) > len(suffix) + 2:
            return (topic[1:-len(suffix) - 1], suffix)
    return None


def _wanted(connections: Iterable[Connection]) -> dict[int, tuple[str, str]]:
    """Connection id -> (robot, suffix) of the topics the report reads; checks their types."""
    wanted = {}
    for connection in connections:
        split = OBSTACLES_KEY if connection.topic == OBSTACLES.name else _split_topic(
            connection.topic)
        if split is None:
            continue
        expected = OBSTACLES.msgtype if split == OBSTACLES_KEY else _TYPES[split[1]]
        if connection.msgtype != expected:
            msg = f'{connection.topic}: has type {connection.msgtype}, expected {expected}'
            raise ReportError(msg)
        wanted[connection.id] = split
    return wanted


@lru_cache(maxsize=1)
def jazzy_typestore() -> Typestore:
    """The Jazzy typestore of rosbags, which decodes the SPEC topics (built at first use)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _check_finite(topic: str, stamp: int, row: tuple[float, ...]) -> None:
    """Raise ReportError unless every value of a row is finite (a scan row may be inf)."""
    if not all(map(math.isfinite, row)) and not topic.endswith(f'/{SCAN.name}'):
        msg = (f'{topic}: the message of t = {seconds(stamp):g} s holds a non-finite value '
               f'{row}: no metric is measured from it')
        raise ReportError(msg)


def _rows(reader: Reader, wanted: dict[int, tuple[str, str]]) -> dict[tuple[str, str], list]:
    """(robot, suffix) -> [(stamp, row), ...]; checks that every listed message was read."""
    rows: dict[tuple[str, str], list] = {key: [] for key in wanted.values()}
    counts = dict.fromkeys(wanted, 0)
    connections = [c for c in reader.connections if c.id in wanted]
    if not connections:
        return rows  # (messages() of no connections would be those of all)
    typestore = jazzy_typestore()
    for connection, log_time, raw in reader.messages(connections=connections):
        msg = typestore.deserialize_cdr(raw, connection.msgtype)
        counts[connection.id] += 1
        if wanted[connection.id] == OBSTACLES_KEY:
            rows[OBSTACLES_KEY].append(_obstacles_row(msg, log_time))
            continue
        row = _ROWS[wanted[connection.id][1]](msg)
        if row is not None:
            stamp = ns_from_time(msg.header.stamp)
            _check_finite(connection.topic, stamp, row)
            rows[wanted[connection.id]].append((stamp, row))
    for connection in connections:
        if counts[connection.id] != connection.msgcount:
            msg = (f'{connection.topic}: read {counts[connection.id]} of the '
                   f'{connection.msgcount} messages the bag lists (truncated or corrupt)')
            raise ReportError(msg)
    return rows


def _series(rows: list) -> Series | None:
    if not rows:
        return None
    stamps = np.array([stamp for stamp, _ in rows], dtype=np.int64)
    order = np.argsort(stamps, kind='stable')
    return Series(stamps[order], np.array([row for _, row in rows], dtype=float)[order])


def _obstacles(rows: list) -> ObstacleSeries | None:
    if not rows:
        return None
    order = sorted(range(len(rows)), key=lambda k: rows[k][0])  # stable
    return ObstacleSeries(np.array([rows[k][0] for k in order], dtype=np.int64),
                          tuple(rows[k][1] for k in order))


def _robots(rows: dict[tuple[str, str], list]) -> dict[str, RobotData]:
    names = sorted({robot for robot, _ in rows}, key=natural_key)
    series = {key: _series(value) for key, value in rows.items()}
    without = [name for name in names if series.get((name, 'odom')) is None]
    if without:
        msg = (f'no odometry ({", ".join(topic_name(name, "odom") for name in without)}) of '
               f'{", ".join(without)}, whose other topics the bag has')
        raise ReportError(msg)
    return {name: RobotData(name, odom=series[(name, 'odom')],
                            target=series.get((name, 'formation/target')),
                            torques=series.get((name, 'wheel_torques')),
                            clearance=series.get((name, 'scan')))
            for name in names}


def _read(path: Path) -> tuple[dict[str, RobotData], ObstacleSeries | None, dict[str, int]]:
    """The robots' series, the obstacles and the message count of every topic."""
    try:
        with Reader(path) as reader:
            rows = _rows(reader, _wanted(reader.connections))
            counts = {c.topic: c.msgcount for c in reader.connections}
    except _DAMAGE as error:
        msg = f'cannot read the bag (truncated or corrupt?): {error}'
        raise ReportError(msg) from None
    obstacles = _obstacles(rows.pop(OBSTACLES_KEY, []))
    robots = _robots(rows)
    if not robots:
        msg = (f'no robot odometry (/<robot>/odom, {ODOM.msgtype}) in the bag; its topics: '
               f'{", ".join(sorted(counts)) or "none"}')
        raise ReportError(msg)
    return robots, obstacles, counts


def _poses_in_world(odom: Series, origin: FramePose) -> Series:
    """An odom series of (x, y, yaw) in a robot's own frame, in world."""
    rows = [world_from_odom(RobotState(*map(float, row)), origin) for row in odom.values]
    return Series(odom.stamps, np.array([(s.x, s.y, s.yaw) for s in rows]).reshape(
        odom.values.shape))


def _in_world(robots: dict[str, RobotData], scenario: Scenario | None) -> dict[str, RobotData]:
    """The robots' data with the odometry of those whose scenario odom_origin is set in world."""
    origins = {robot.name: robot.odom_origin for robot in (scenario.robots if scenario else ())
               if not robot.odom_origin.is_identity}
    return {name: replace(data, odom=_poses_in_world(data.odom, origins[name]))
            if name in origins else data for name, data in robots.items()}


def read_bag(path: Path) -> Bag:
    """Read the series the report needs. Raises ReportError naming what is wrong."""
    _check_layout(path)
    scenario = _scenario(path)
    try:
        robots, obstacles, counts = _read(path)
    except ReportError as error:
        msg = f'{path}: {error}'
        raise ReportError(msg) from None
    robots = _in_world(robots, scenario)
    starts, ends = zip(*((r.odom.stamps[0], r.odom.stamps[-1]) for r in robots.values()))
    return Bag(path, robots, scenario, counts, int(min(starts)), int(max(ends)), obstacles)
