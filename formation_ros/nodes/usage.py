"""`--help` of a node executable: what it does, its topics and its parameters.

Everything is read from the node itself, made with example values for the parameters it cannot
start without, in an rclpy context whose participant discovers nothing
(ROS_AUTOMATIC_DISCOVERY_RANGE=OFF): the same declarations, descriptors and topics the node
has when it runs, so the help cannot drift from the code.
"""

import os
from pathlib import Path
import sys
import tempfile
from typing import Callable, Sequence

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

HELP_FLAGS = ('-h', '--help')
HELP_NAMESPACE = '/robot2'  # topics of the node's own namespace are shown relative to it
_INTERNAL_TOPICS = ('/rosout', '/parameter_events')  # rclpy's own, on every node
_BUILTIN_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def help_requested(args: Sequence[str] | None) -> bool:
    """Whether -h or --help is among the arguments before any --ros-args."""
    args = list(sys.argv[1:] if args is None else args)
    if '--ros-args' in args:
        args = args[:args.index('--ros-args')]
    return any(arg in HELP_FLAGS for arg in args)


def example_parameters(node_class: type, scratch: Path) -> list[Parameter]:
    """Values for the parameters a node refuses to start without (a leader, a file, a bag)."""
    name = node_class.__name__
    if name == 'FollowerNode':
        return [Parameter('leader', value='robot1')]
    if name == 'ObstacleWorldNode':
        obstacles = scratch / 'obstacles.yaml'
        obstacles.write_text('obstacles: [{type: circle, center: [5.0, 5.0], radius: 1.0}]\n')
        return [Parameter('obstacles_file', value=str(obstacles))]
    if name == 'RecorderNode':
        return [Parameter('bag', value=str(scratch / 'bag')),
                Parameter('robots', value=['robot1'])]
    return []


def describe_node(node: Node, required: Sequence[str] = ()) -> str:
    """The topics and parameters of a constructed node, as help text."""
    lines = ["Topics (relative to the node's namespace, e.g. /robot2):"]
    for kind, entities in (('subscribes', node.subscriptions), ('publishes', node.publishers)):
        for entity in sorted(entities, key=lambda item: item.topic_name):
            if entity.topic_name not in _INTERNAL_TOPICS:
                lines.append(f'  {kind:<11} {_relative(entity.topic_name):<28} '
                             f'{_type_name(entity.msg_type)}')
    lines += ['', 'Parameters (--ros-args -p NAME:=VALUE):']
    parameters = node.get_parameters_by_prefix('')
    for name in sorted(parameters):
        if name in _BUILTIN_PARAMETERS:
            continue
        lines += _parameter_lines(node, parameters[name], name in required)
    return '\n'.join(lines)


def print_help(executable: str, node_class: Callable[..., Node]) -> int:
    """Print an executable's help (its module docstring, topics, parameters); returns 0."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'OFF'
    os.environ.pop('ROS_STATIC_PEERS', None)
    module = sys.modules[node_class.__module__]
    context = Context()
    rclpy.init(args=['--ros-args', '--log-level', 'fatal'], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        with tempfile.TemporaryDirectory(prefix=f'{executable}_help_') as scratch:
            examples = example_parameters(node_class, Path(scratch))
            node = node_class(context=context, namespace=HELP_NAMESPACE,
                              parameter_overrides=examples)
            try:
                body = describe_node(node, [parameter.name for parameter in examples])
            finally:
                if hasattr(node, 'close'):
                    node.close()
                node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    print(f'usage: {executable} [--help] [--ros-args -r FROM:=TO -p NAME:=VALUE ...]\n\n'
          f'{(module.__doc__ or executable).strip()}\n\n{body}')
    return 0


def _relative(topic: str) -> str:
    prefix = HELP_NAMESPACE + '/'
    return topic[len(prefix):] if topic.startswith(prefix) else topic


def _type_name(msg_type: type) -> str:
    package = msg_type.__module__.split('.')[0]
    return f'{package}/msg/{msg_type.__name__}'


def _parameter_lines(node: Node, parameter: Parameter, required: bool) -> list[str]:
    descriptor = node.describe_parameter(parameter.name)
    kind = parameter.type_.name.lower()
    default = 'required' if required else f'default {_shown(parameter.value)}'
    ranges = [f'[{r.from_value:g}, {r.to_value:g}]' for r in
              (*descriptor.floating_point_range, *descriptor.integer_range)]
    head = f'  {parameter.name} ({kind}, {default}{", range " + ranges[0] if ranges else ""})'
    return [head, f'      {descriptor.description}']


def _shown(value: object) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        return '[' + ', '.join(_shown(item) for item in list(value)) + ']'
    return f'{value:g}' if isinstance(value, float) else str(value)
