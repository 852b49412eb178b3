"""Every topic of the package: its name, message type and QoS, as plain data (no ROS import).

A robot's topics are relative to its namespace (`/<robot>/odom`), the others global. The nodes make
their rclpy QoS profiles from these (nodes/qos); the recorder, the orchestrator and the report take
names and types from here. docs/interface.md says what each topic carries.
"""

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class Qos:
    """A topic's QoS: keep-last `depth`, reliability and durability (rmw's defaults otherwise)."""

    depth: int
    reliability: Literal['reliable', 'best_effort'] = 'reliable'
    durability: Literal['volatile', 'transient_local'] = 'volatile'


# SPEC QoS: reliable, keep-last; deep enough that lockstep and the recorder never drop a sample.
STATE = Qos(depth=100)
# Latched: a subscriber that comes late still gets each publisher's last message.
LATCHED = Qos(depth=1, durability='transient_local')
# Whoever listens to the barrier keeps every node's announcement, even when they come at once.
LATCHED_LISTENER = Qos(depth=1000, durability='transient_local')
# rmw's sensor-data profile: best effort, which also matches a reliable publisher.
SENSOR_DATA = Qos(depth=5, reliability='best_effort')


@dataclass(frozen=True)
class Topic:
    """A topic: its name, its message type (ROS name: 'nav_msgs/msg/Odometry') and its QoS."""

    name: str
    msgtype: str
    qos: Qos = STATE


# A robot's topics (SPEC, and the additions docs/interface.md lists).
ODOM = Topic('odom', 'nav_msgs/msg/Odometry')
JOINT_STATES = Topic('joint_states', 'sensor_msgs/msg/JointState')
WHEEL_TORQUES = Topic('wheel_torques', 'sensor_msgs/msg/JointState')
FORMATION_STATE = Topic('formation/state', 'nav_msgs/msg/Odometry')
FORMATION_TARGET = Topic('formation/target', 'geometry_msgs/msg/PoseStamped')
SCAN = Topic('scan', 'sensor_msgs/msg/LaserScan')
NN_WEIGHTS = Topic('formation/nn_weights', 'sensor_msgs/msg/JointState')
EFFORT_COMMANDS = Topic('effort_commands', 'std_msgs/msg/Float64MultiArray')
# actuation: velocity: the command (geometry_msgs/msg/Twist with cmd_vel_stamped: false) and the
# acceleration it commanded, which the robot's followers read instead of wheel_torques
CMD_VEL = Topic('cmd_vel', 'geometry_msgs/msg/TwistStamped')
FORMATION_ACCEL = Topic('formation/accel', 'geometry_msgs/msg/AccelStamped')
DROPPED = Topic('formation/dropped', 'std_msgs/msg/UInt64', LATCHED)
# realtime: a gap in a controller's inputs that it braked for
STALE = Topic('formation/stale', 'sensor_msgs/msg/TimeReference')
# What the recorder draws of each robot (nodes/scene): its path so far.
PATH = Topic('path', 'nav_msgs/msg/Path')
# Global topics.
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock')  # lockstep only
# lockstep: the most instants /clock may lead the oldest instant not yet answered by every
# controller (`formation run --lockstep-window`); well within STATE's depth
MAX_WINDOW = 8
# The start-up barrier: each node announces its name once its inputs are matched.
READY = Topic('/formation/ready', 'std_msgs/msg/String', LATCHED)
# realtime: the time at which the orchestrator released the barrier.
START = Topic('/formation/start', 'rosgraph_msgs/msg/Clock', LATCHED)
OBSTACLES = Topic('/formation/obstacles', 'visualization_msgs/msg/MarkerArray')
# The stamp up to which the recorder has written every topic.
RECORDED = Topic('/formation/recorded', 'rosgraph_msgs/msg/Clock')
# What the recorder draws (nodes/scene): the robots' frames and the 3D scene.
TF = Topic('/tf', 'tf2_msgs/msg/TFMessage')
# as tf2's static broadcaster offers it: each transform once, kept for late joiners
TF_STATIC = Topic('/tf_static', 'tf2_msgs/msg/TFMessage', LATCHED)
SCENE = Topic('/formation/scene', 'visualization_msgs/msg/MarkerArray')
# Every node's status once a second (nodes/diagnostics), at one of the levels below.
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
REPORT_PERIOD_NS = 1_000_000_000  # [ns] one report a second
OK, WARN, ERROR = 0, 1, 2  # DiagnosticStatus levels (a byte in the message)
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR'}

# What the recorder records of each robot; `scan` where a sensor runs, nn_weights where an NN does,
# stale where a realtime controller's inputs had gaps.
RECORDED_ROBOT_TOPICS = (ODOM, JOINT_STATES, WHEEL_TORQUES, CMD_VEL, FORMATION_ACCEL,
                         FORMATION_STATE, FORMATION_TARGET, SCAN, NN_WEIGHTS, STALE)
OPTIONAL_ROBOT_TOPICS = (SCAN, NN_WEIGHTS, STALE)


def scan_qos(lockstep: bool) -> Qos:
    """The QoS of `scan` subscriptions: reliable in lockstep, sensor-data in realtime.

    Lockstep may lose no scan; realtime takes sensor-data (best effort, which also matches a
    reliable publisher), as real lidars publish.
    """
    return SCAN.qos if lockstep else SENSOR_DATA
