"""The node host's file: what it accepts and how it refuses a bad one (no ROS started)."""

from pathlib import Path

import pytest

from rclpy.node import Node

from formation_ros.orchestrator.host import (HostedNode, main, node_class, NODE_CLASSES,
                                             read_host_file, write_host_file)


def test_a_host_file_round_trips(tmp_path: Path) -> None:
    nodes = [HostedNode('/robot1/plant', 'plant', ['--ros-args', '-r', '__ns:=/robot1']),
             HostedNode('/robot1/leader', 'leader', ['--ros-args', '-r', '__ns:=/robot1'])]
    assert read_host_file(write_host_file(tmp_path / 'robot1.json', nodes)) == nodes


@pytest.mark.parametrize('text, message', [
    ('not json', 'not a host file'),
    ('[{"name": "/r/plant", "executable": "plant"}]', 'not a host file'),
    ('[{"name": "/r/x", "executable": "teleport", "arguments": []}]',
     "unknown executables \\['teleport'\\]")])
def test_a_bad_host_file_is_refused_naming_the_problem(tmp_path: Path, text: str,
                                                       message: str) -> None:
    path = tmp_path / 'bad.json'
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_host_file(path)
    with pytest.raises(SystemExit, match=f'host: {path}'):
        main([str(path)])


def test_the_host_takes_exactly_one_file() -> None:
    with pytest.raises(SystemExit, match='usage'):
        main([])


@pytest.mark.parametrize('executable', sorted(NODE_CLASSES))
def test_each_executable_is_the_node_class_of_its_console_script_module(executable: str) -> None:
    cls = node_class(executable)
    assert issubclass(cls, Node) and cls.__module__ == f'formation_ros.nodes.{executable}'
