"""Several nodes in one process on one executor: how the composed and robot layouts run them.

`python -m formation_ros.entry HOST.json` (or `python -m formation_ros.orchestrator.host
HOST.json`, whose imports a signal interrupts with a traceback: see formation_ros.entry) starts
the nodes HOST.json lists, each as
{"executable": "plant", "arguments": ["--ros-args", ...]}: the same node classes with the same
--ros-args as their console scripts. The orchestrator's `robot` layout writes one such file per
robot (its plant, controller and obstacle_sensor: what its onboard computer would run).
"""

from dataclasses import asdict, dataclass
from functools import partial
from importlib import import_module
import json
from pathlib import Path
import sys
from typing import Callable, Sequence

from rclpy.context import Context
from rclpy.node import Node

from formation_ros.nodes.common import run_nodes

# executable -> the name of its node class in formation_ros.nodes.<executable>, imported when a
# host makes such a node (a robot's host need not import the recorder's or the world's modules)
NODE_CLASSES = {'plant': 'PlantNode', 'leader': 'LeaderNode', 'follower': 'FollowerNode',
                'recorder': 'RecorderNode', 'obstacle_sensor': 'ObstacleSensorNode',
                'obstacles': 'ObstacleWorldNode'}


def node_class(executable: str) -> Callable[..., Node]:
    """The node class of an executable of NODE_CLASSES."""
    return getattr(import_module(f'formation_ros.nodes.{executable}'), NODE_CLASSES[executable])


@dataclass(frozen=True)
class HostedNode:
    """One node of a host: its fully qualified name, executable and --ros-args."""

    name: str
    executable: str
    arguments: list[str]

    def factory(self, context: Context | None = None) -> Callable[[], Node]:
        """Makes the node (in `context`, default rclpy's global one)."""
        return partial(node_class(self.executable), cli_args=self.arguments, context=context)


def host_command(path: Path) -> list[str]:
    """The command that runs the host file at `path` (stop handlers installed first)."""
    return [sys.executable, '-m', 'formation_ros.entry', str(path)]


def write_host_file(path: Path, nodes: Sequence[HostedNode]) -> Path:
    path.write_text(json.dumps([asdict(node) for node in nodes], indent=1))
    return path


def read_host_file(path: Path) -> list[HostedNode]:
    """The nodes of a host file; raises ValueError naming what is wrong with it."""
    try:
        entries = json.loads(path.read_text())
        nodes = [HostedNode(**entry) for entry in entries]
    except (OSError, ValueError, TypeError) as error:
        raise ValueError(f'{path}: not a host file ({error})') from None
    unknown = sorted({node.executable for node in nodes} - NODE_CLASSES.keys())
    if unknown:
        raise ValueError(f'{path}: unknown executables {unknown}; known: {sorted(NODE_CLASSES)}')
    return nodes


def main(argv: Sequence[str] | None = None) -> None:
    """Run the nodes of the host file given as the only argument."""
    args = sys.argv[1:] if argv is None else list(argv)
    if len(args) != 1:
        raise SystemExit(f'usage: python -m {__name__} HOST.json')
    try:
        nodes = read_host_file(Path(args[0]))
    except ValueError as error:
        raise SystemExit(f'host: {error}') from None
    raise SystemExit(run_nodes([(node.name, node.factory()) for node in nodes], args=[]))


if __name__ == '__main__':
    main()
