"""Real-time behaviour of a recorded realtime run: sampling jitter, command latency, misses.

In realtime each plant stamps its odom with the wall time of its timer tick, each controller
stamps its wheel_torques with the odom stamp it answers, and the recorder logs every message at
its receipt. From those, per robot and over the instants after its controller's first command:
- period jitter: |stamp_k+1 - stamp_k - dt| of odom (how regular the sampling instants are);
- latency: receipt of wheel_torques(t_k) - t_k (sample to command, through two hops);
- missed: instants whose command was not received before the next instant (or never), which
  the plant then does not apply for its period; skipped: periods longer than 1.5 dt.
The recorder is one more subscriber of the same topics, so its receipt time stands for the
plant's (it is, if anything, later).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader

from formation_ros.wire import stamp_ns

_SKIP = 1.5  # a period longer than this many dt skipped an instant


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
    skipped: int


@dataclass
class _Robot:
    odom: list[int]  # stamps [ns]
    commands: dict[int, int]  # stamp -> receipt [ns]


def _messages(bag: Path) -> dict[str, _Robot]:
    robots: dict[str, _Robot] = {}
    with Reader(bag) as reader:
        wanted = [c for c in reader.connections if c.topic.endswith(('/odom', '/wheel_torques'))]
        for connection, log_time, data in reader.messages(connections=wanted):
            robot, kind = connection.topic.rsplit('/', 1)
            entry = robots.setdefault(robot, _Robot([], {}))
            if kind == 'odom':
                entry.odom.append(stamp_ns(data))
            else:
                entry.commands.setdefault(stamp_ns(data), log_time)
    return robots


def _robot_figures(robot: _Robot, dt_ns: int) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Jitter [ns], latencies [ns], missed and skipped instants of one robot."""
    if not robot.commands:
        return np.zeros(0), np.zeros(0), 0, 0
    first = min(robot.commands)
    stamps = np.array(sorted(s for s in set(robot.odom) if s >= first), dtype=np.int64)
    if len(stamps) < 2:
        return np.zeros(0), np.zeros(0), 0, 0
    periods = np.diff(stamps)
    answered = stamps[:-1]  # the last instant's command may come after the recording ended
    receipts = np.array([robot.commands.get(int(s), -1) for s in answered], dtype=np.int64)
    missed = int(np.sum((receipts < 0) | (receipts >= stamps[1:])))
    latencies = (receipts - answered)[receipts >= 0]
    return (np.abs(periods - dt_ns), latencies, missed,
            int(np.sum(periods > _SKIP * dt_ns)))


def realtime_timing(bag: Path, dt: float) -> RealtimeTiming:
    """The timing figures of the realtime run recorded in `bag` (sampling period dt [s])."""
    dt_ns = round(dt * 1e9)
    per_robot = [_robot_figures(robot, dt_ns) for robot in _messages(bag).values()]
    jitter = np.concatenate([p[0] for p in per_robot] or [np.zeros(0)]) * 1e-6
    latency = np.concatenate([p[1] for p in per_robot] or [np.zeros(0)]) * 1e-6

    def stats(values: np.ndarray) -> tuple[float, float, float]:
        if not len(values):
            return (float('nan'),) * 3
        return (float(np.percentile(values, 50)), float(np.percentile(values, 99)),
                float(values.max()))
    return RealtimeTiming(len(per_robot), len(jitter), *stats(jitter), *stats(latency),
                          sum(p[2] for p in per_robot), sum(p[3] for p in per_robot))
