"""A node process loads its messages' type support without rosidl's code generator."""

import subprocess
import sys

import pytest

# In a fresh interpreter: load a message's C type support, serialise one, list the generator's
# modules then loaded, and import the generator itself.
LOAD = """
import sys
from formation_ros.nodes.common import import_type_support_without_generator
if {skip}:
    import_type_support_without_generator()
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
msg = Odometry()
msg.pose.pose.position.x = 1.5
assert deserialize_message(serialize_message(msg), Odometry) == msg
print(sorted({{'em', 'lark', 'rosidl_generator_py.generate_py_impl'}} & set(sys.modules)))
from rosidl_generator_py.generate_py_impl import generate_py
print('generator importable')
"""


GENERATOR = "['em', 'lark', 'rosidl_generator_py.generate_py_impl']"


@pytest.mark.parametrize('skip, loaded', [(True, '[]'), (False, GENERATOR)],
                         ids=['skipped', 'rosidl-default'])
def test_messages_work_without_the_code_generator_which_stays_importable(
        skip: bool, loaded: str) -> None:
    result = subprocess.run([sys.executable, '-c', LOAD.format(skip=skip)], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == [loaded, 'generator importable']
