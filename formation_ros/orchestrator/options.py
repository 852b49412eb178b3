"""What `formation run` and `formation bench` can be asked for: layouts, timeouts, the live view.

Apart from run, driver and bench, which import rclpy, so that the command line is built without
it (`formation report` imports no rclpy).
"""

from dataclasses import dataclass

# The processes of a run: one per node, one per robot, or every node composed in one.
LAYOUTS = ('node', 'robot', 'composed')
# `formation bench` layouts: the pure-core floor, then the run layouts, fewest processes first.
BENCH_LAYOUTS = ('core', *reversed(LAYOUTS))
# Where a run's bag is recorded: by the team's recorder at the base station, or by each process
# of its own nodes' topics, merged at the end (orchestrator/parts)
RECORD_AT = ('base', 'hosts')
# `formation run --layout`: those of the graph, or core: the pure core steps the team, no ROS.
RUN_LAYOUTS = (*LAYOUTS, 'core')
# lockstep: the instants in flight by default (`--lockstep-window`): the strict step, /clock t_k+1
# only once every controller answered t_k (docs/interface.md, Clock modes; docs/benchmarks.md)
DEFAULT_WINDOW = 1


@dataclass(frozen=True)
class Timeouts:
    """Wall-clock limits of the barrier and of each lockstep instant [s]."""

    startup: float = 30.0
    resend_after: float = 1.0
    step: float = 10.0


DEFAULT_PORT = 8765  # Foxglove's default for a WebSocket connection


@dataclass(frozen=True)
class LiveOptions:
    """Where the recorder serves the run to the Foxglove app (nodes/live)."""

    port: int = DEFAULT_PORT  # 0: any free port
    host: str = '127.0.0.1'


MAX_DOMAIN_ID = 232  # the largest ROS domain whose Fast DDS ports fit (SPEC: 0..232)
