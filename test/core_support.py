"""The pure core's runs of the shipped configs, shared by a session's tests; its bags compared."""

from functools import cache
from pathlib import Path

from rosbags.rosbag2 import Reader

from formation_ros.core.team import StepRecord
from formation_ros.orchestrator.core_run import NOT_RECORDED
from formation_ros.scenario.model import load_scenario


@cache
def core_records(config: Path) -> tuple[StepRecord, ...]:
    """A shipped config stepped by the pure core for its whole duration, once per session."""
    scenario = load_scenario(config)
    return tuple(scenario.simulation().run(scenario.steps))


def bag_contents(bag: Path) -> tuple[dict, dict]:
    """(topic, stamp) -> the CDR bytes of each message, and topic -> its type and definition."""
    messages, connections = {}, {}
    with Reader(bag) as reader:
        for connection in reader.connections:
            connections[connection.topic] = (connection.msgtype, connection.msgdef,
                                             connection.digest)
        for connection, stamp, data in reader.messages():
            messages.setdefault((connection.topic, stamp), []).append(bytes(data))
    return messages, connections


def assert_core_bag_is_the_graphs(graph: Path, core: Path) -> set[str]:
    """A core layout's bag holds the graph's (lockstep) messages, bytes and stamps; its topics.

    /diagnostics (each node's report on itself) has no node to come from in the core layout.
    """
    graph_messages, graph_connections = bag_contents(graph)
    core_messages, core_connections = bag_contents(core)
    assert {topic: kind for topic, kind in graph_connections.items()
            if topic not in NOT_RECORDED} == core_connections
    graph_messages = {key: data for key, data in graph_messages.items()
                      if key[0] not in NOT_RECORDED}
    assert sorted(core_messages) == sorted(graph_messages)
    differing = sorted({topic for (topic, stamp), data in graph_messages.items()
                        if core_messages[(topic, stamp)] != data})
    assert not differing, f'CDR bytes differ on {differing}'
    return {topic for topic, _ in graph_messages}
