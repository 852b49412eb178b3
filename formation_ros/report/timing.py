"""Real-time behaviour of a recorded realtime run: sampling jitter, command latency, misses.

In realtime each plant stamps its odom with the wall time of its timer tick, each controller
stamps its wheel_torques with the odom stamp it answers, and the recorder logs every message at
its receipt. From those, per robot and over the instants after its controller's first command:
- period jitter: |stamp_k+1 - stamp_k - dt| of odom (how regular the sampling instants are);
- latency: receipt of wheel_torques(t_k) - t_k (sample to command, through two hops);
- missed: instants whose command the plant did not apply over the next period: the effort its
  joint_states(t_k+1) reports is not wheel_torques(t_k) saturated at the robot's torque limit,
  so the plant held an older command (or zero torque). For velocity commands (no effort to compare)
  an instant is missed when it is late;
- late: instants whose command the recorder received after the next instant, or never. The
  recorder is one more subscriber of the same topics, so late >= missed when the plant is in
  the recorder's process, and it may count a stall of the recorder alone otherwise;
- skipped: periods longer than 1.5 dt.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
from rosbags.rosbag2 import Reader

from formation_ros.wire import decode_joint_state, stamp_ns

_SKIP = 1.5  # a period longer than this many dt skipped an instant
Efforts = tuple[float, ...]


@dataclass(frozen=True)
class RealtimeTiming:
    """Timing figures of one realtime run, over every robot [ms]."""

    robots: int
    instants: int
    jitter_ms_p50: float
    jitter_ms_p99: float
    jitter_ms_max: float
    latency_ms_p50: float
    latency_ms_p99: float
    latency_ms_max: float
    missed: int
    late: int
    skipped: int


@dataclass
class _Robot:
    odom: list[int] = field(default_factory=list)  # stamps [ns]
    receipts: dict[int, int] = field(default_factory=dict)  # wheel_torques stamp -> receipt [ns]
    commanded: dict[int, Efforts] = field(default_factory=dict)  # wheel_torques stamp -> efforts
    applied: dict[int, Efforts] = field(default_factory=dict)  # joint_states stamp -> efforts


def _messages(bag: Path) -> dict[str, _Robot]:
    robots: dict[str, _Robot] = {}
    with Reader(bag) as reader:
        wanted = [c for c in reader.connections
                  if c.topic.endswith(('/odom', '/wheel_torques', '/joint_states'))]
        for connection, log_time, data in reader.messages(connections=wanted):
            robot, kind = connection.topic.rsplit('/', 1)
            entry = robots.setdefault(robot, _Robot())
            if kind == 'odom':
                entry.odom.append(stamp_ns(data))
                continue
            joints = decode_joint_state(data)
            if kind == 'joint_states':
                entry.applied.setdefault(joints.stamp_ns, joints.effort)
            elif joints.stamp_ns not in entry.receipts:
                entry.receipts[joints.stamp_ns] = log_time
                entry.commanded[joints.stamp_ns] = joints.effort
    return robots


def _applied_as_commanded(applied: Efforts | None, commanded: Efforts, limit: float) -> bool:
    """Whether the plant applied the commanded efforts, each saturated at `limit` (model.Plant)."""
    if applied is None or len(applied) != len(commanded):
        return False
    return all(a == min(max(c, -limit), limit) for a, c in zip(applied, commanded))


def _missed(robot: _Robot, stamp: int, next_stamp: int, late: bool, limit: float) -> bool:
    """Whether the plant did not apply the command of `stamp` over the period to `next_stamp`."""
    commanded = robot.commanded.get(stamp)
    if not commanded:  # never recorded, or a velocity command: no effort to compare
        return late
    return not _applied_as_commanded(robot.applied.get(next_stamp), commanded, limit)


def _robot_figures(robot: _Robot, dt_ns: int,
                   limit: float) -> tuple[np.ndarray, np.ndarray, int, int, int]:
    """Jitter [ns], latencies [ns], missed, late and skipped instants of one robot."""
    if not robot.receipts:
        return np.zeros(0), np.zeros(0), 0, 0, 0
    first = min(robot.receipts)
    stamps = np.array(sorted(s for s in set(robot.odom) if s >= first), dtype=np.int64)
    if len(stamps) < 2:
        return np.zeros(0), np.zeros(0), 0, 0, 0
    periods = np.diff(stamps)
    answered = stamps[:-1]  # the last instant's command may come after the recording ended
    receipts = np.array([robot.receipts.get(int(s), -1) for s in answered], dtype=np.int64)
    is_late = (receipts < 0) | (receipts >= stamps[1:])
    missed = sum(_missed(robot, int(a), int(b), bool(late), limit)
                 for a, b, late in zip(answered, stamps[1:], is_late))
    latencies = (receipts - answered)[receipts >= 0]
    return (np.abs(periods - dt_ns), latencies, int(missed), int(np.sum(is_late)),
            int(np.sum(periods > _SKIP * dt_ns)))


def realtime_timing(bag: Path, dt: float, torque_limits: Mapping[str, float]) -> RealtimeTiming:
    """The timing figures of the realtime run recorded in `bag` (sampling period dt [s]).

    torque_limits: each robot's wheel torque limit [N m] by name (robot1), where its plant
    saturates the commands.
    """
    dt_ns = round(dt * 1e9)
    per_robot = [_robot_figures(robot, dt_ns, torque_limits[name.strip('/')])
                 for name, robot in _messages(bag).items()]
    jitter = np.concatenate([p[0] for p in per_robot] or [np.zeros(0)]) * 1e-6
    latency = np.concatenate([p[1] for p in per_robot] or [np.zeros(0)]) * 1e-6

    def stats(values: np.ndarray) -> tuple[float, float, float]:
        if not len(values):
            return (float('nan'),) * 3
        return (float(np.percentile(values, 50)), float(np.percentile(values, 99)),
                float(values.max()))
    return RealtimeTiming(len(per_robot), len(jitter), *stats(jitter), *stats(latency),
                          *(sum(p[i] for p in per_robot) for i in (2, 3, 4)))
