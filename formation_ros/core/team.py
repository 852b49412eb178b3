"""The whole team stepped in one loop by the pure core: the reference the node graph must match.

At each sampling instant t_k every plant reports its state (yaw passed through a quaternion, as a
message carries it), controllers run leaders first, each follower with its leader's state and
torque of t_k (Assumption 5), then every plant integrates over [t_k, t_k+1) with the command of t_k
held.

With obstacles, at t_k every scanned robot gets the scan of its sensor from its front point at its
reported pose, against the obstacles where they are at t_k, all robots in one cast
(core.obstacles.ScanSensor.sense_team); obstacles first seen in any of these scans are recorded as
detected at t_k (those that start moving on detection move from t_k on). A scan nothing reads (its
robot has no avoidance, record_scans is off and no obstacle waits for a detection) is not cast.
Followers get their scan (with avoidance) and t_k. Each record also holds every robot's body
clearance (core.obstacles.body_clearance of its true pose at t_k, all at once: body_clearances),
measured when first read: nothing the graph publishes needs it (the report measures it from the
bag), so a run that does not read it does not pay for it.
"""

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import Collection, Sequence

import numpy as np

from formation_ros.core.base import VelocityBase
from formation_ros.core.follower import FollowerController, FollowerOutput, LeaderCommand
from formation_ros.core.geometry import FramePose, odom_from_world, RobotState, world_from_odom
from formation_ros.core.leader import LeaderController, LeaderOutput
from formation_ros.core.model import (Acceleration, Command, Plant, PlantState, TorqueCommand,
                                      VelocityCommand)
from formation_ros.core.obstacles import (
    body_clearances, Obstacle, ObstacleField, robot_circles, RobotBody, Scan, ScanSensor, Shape)
from formation_ros.core.sensing import LeaderLink, LinkSpec, OdometrySensor, OdometrySpec
from formation_ros.core.timing import seconds

Controller = LeaderController | FollowerController
Output = LeaderOutput | FollowerOutput


@dataclass(eq=False)
class TeamMember:
    """One robot of a simulated team (not frozen: its controller keeps state between instants)."""

    name: str
    controller: Controller
    plant: Plant | VelocityBase
    initial: PlantState
    leader: str | None = None  # the name of its leader, None for a formation leader
    odometry: OdometrySpec | None = None  # what its odometry gets wrong (core.sensing)
    link: LinkSpec | None = None  # how its leader's samples reach it (core.sensing)
    odom_origin: FramePose = FramePose()  # the pose of its odometry's frame in world


class BodyClearances(Mapping[str, float]):
    """Every robot's body clearance [m] at one instant (body_clearances), measured when read."""

    def __init__(self, robots: dict[str, RobotState], bodies: Mapping[str, RobotBody],
                 shapes: Sequence[Shape]) -> None:
        self._inputs = (robots, bodies, shapes)
        self._gaps: dict[str, float] | None = None

    def _measured(self) -> dict[str, float]:
        if self._gaps is None:
            robots, bodies, shapes = self._inputs
            self._gaps = dict(zip(robots, body_clearances(
                list(robots.values()), [bodies[name] for name in robots], shapes)))
        return self._gaps

    def __getitem__(self, name: str) -> float:
        return self._measured()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._inputs[0])

    def __len__(self) -> int:
        return len(self._inputs[0])


@dataclass(frozen=True)
class StepRecord:
    """Everything the graph publishes at one sampling instant."""

    stamp_ns: int
    states: dict[str, RobotState]  # as observed (odom, formation/state)
    outputs: dict[str, Output]
    clearances: Mapping[str, float] = field(default_factory=dict)  # body clearance [m]
    scans: dict[str, Scan] = field(default_factory=dict)  # with record_scans only
    # with record_scans only: as measured, before the quaternion of a message (what odom carries)
    measured: dict[str, RobotState] = field(default_factory=dict)


def control_order(members: Sequence[TeamMember]) -> list[TeamMember]:
    """Members sorted so that every leader comes before its followers."""
    by_name = {member.name: member for member in members}
    ordered: list[TeamMember] = []
    placed: set[str] = set()

    def place(member: TeamMember, chain: tuple[str, ...]) -> None:
        if member.name in placed:
            return
        if member.name in chain:
            raise ValueError(f'leader cycle: {" -> ".join(chain + (member.name,))}')
        if member.leader is not None:
            place(by_name[member.leader], chain + (member.name,))
        placed.add(member.name)
        ordered.append(member)

    for member in members:
        place(member, ())
    return ordered


def leader_command(output: Output, actuation: str) -> LeaderCommand:
    """What a controller reports of its command to its followers (Assumption 5).

    Its torque (wheel_torques); with actuation velocity the acceleration it commanded
    (formation/accel); nothing in kinematic mode, whose wheel_torques carries wheel rates.
    """
    command = output.command
    if isinstance(command, TorqueCommand):
        return command
    if actuation == 'velocity':
        return Acceleration(command.v_dot, command.w_dot)
    return None


def _fresh(member: TeamMember) -> TeamMember:
    """The member with its follower avoidance, rest and reshape state new (each its own)."""
    states = {name: getattr(member.controller, name, None)
              for name in ('avoidance', 'rest', 'reshape')}
    fresh = {name: state.fresh() for name, state in states.items()
             if state is not None and hasattr(state, 'fresh')}
    return replace(member, controller=replace(member.controller, **fresh)) if fresh else member


class TeamSimulation:
    """Lockstep simulation of a team without any middleware.

    obstacles: the run's obstacles (an ObstacleField is copied with no detections); sensor: the
    scan every robot in `scanned` (default: all) carries, ScanSensor() by default when there are
    obstacles; body_radius: the RobotBody radius [m] for clearances (front_offset from each
    robot's controller model); robots_visible: the lidars also see the other robots' bodies
    (obstacles.robot_circles), while the detections that start moving obstacles count returns
    from obstacles only.
    """

    def __init__(self, members: Sequence[TeamMember], dt_ns: int,
                 obstacles: 'ObstacleField | Sequence[Obstacle | Shape] | None' = None,
                 sensor: ScanSensor | None = None, scanned: Collection[str] | None = None,
                 body_radius: float = RobotBody.radius, record_scans: bool = False,
                 robots_visible: bool = False) -> None:
        self.members = control_order([_fresh(member) for member in members])
        self.dt_ns = dt_ns
        self.step_index = 0
        self.plants = {member.name: member.initial for member in self.members}
        self.actuation = {member.name: 'velocity' if isinstance(member.plant, VelocityBase)
                          else 'torque' for member in self.members}  # of each robot
        items = obstacles.obstacles if isinstance(obstacles, ObstacleField) else obstacles
        self.field = ObstacleField(tuple(items)) if items is not None else None
        self.sensor = sensor if sensor is not None or self.field is None else ScanSensor()
        self.scanned = (set(scanned) if scanned is not None
                        else {member.name for member in self.members})
        self.bodies = {member.name: RobotBody(member.controller.model.front_offset, body_radius)
                       for member in self.members}
        self.record_scans = record_scans
        self.readers = {member.name for member in self.members  # whose controller reads a scan
                        if getattr(member.controller, 'avoidance', None) is not None}
        self.robots_visible = robots_visible
        self.odometry = {member.name: OdometrySensor(member.odometry, member.plant.model,
                                                     member.initial)
                         for member in self.members
                         if member.odometry is not None and not member.odometry.exact}
        self.links = {member.name: LeaderLink(member.link) for member in self.members
                      if member.link is not None and not member.link.perfect}

    def measured(self, name: str, plant: PlantState) -> RobotState:
        """What a robot's odometry measures at this instant (once per instant: noise is drawn)."""
        sensor = self.odometry.get(name)
        return plant.robot if sensor is None else sensor.report(plant, self.step_index)

    @staticmethod
    def read(member: TeamMember, measured: RobotState) -> RobotState:
        """The robot's state as its own nodes read it from its odometry message, in world.

        A message of its odometry's frame (odom_origin), decoded, then turned into world.
        """
        origin = member.odom_origin
        return world_from_odom(odom_from_world(measured, origin).observed(), origin)

    @staticmethod
    def relayed(member: TeamMember, state: RobotState) -> RobotState:
        """The state as its followers decode it from its formation/state.

        The odometry message itself with no odom_origin, else its world state in a new one.
        """
        return state if member.odom_origin.is_identity else state.observed()

    def leader_sample(self, member: TeamMember, states: dict[str, RobotState],
                      outputs: dict[str, Output]) -> tuple[RobotState, LeaderCommand]:
        """The leader's state and command as the member has them now (its link's delay, drops).

        `states`: the leaders' formation/state as decoded (relayed).
        """
        sample = (states[member.leader], self._leader_command(outputs, member))
        link = self.links.get(member.name)
        return sample if link is None else link.deliver(self.step_index, sample)

    def _sense(self, t: float, stamp: int, states: dict[str, RobotState]
               ) -> tuple[dict[str, Scan], Mapping[str, float]]:
        """Every scanned robot's scan and every robot's body clearance at t."""
        if self.field is None:
            return {}, {}
        shapes = self.field.shapes(t)
        scans: dict[str, Scan] = {}
        if self.sensor is not None:
            lidars = [member for member in self.members if member.name in self.scanned]
            read = [member for member in lidars
                    if self.record_scans or member.name in self.readers]
            detect = self.field.awaits_detection
            if detect:  # the detections see obstacles only, from every lidar
                sensed = self._cast(lidars, shapes, states, stamp, False, True)
                if sensed:
                    self.field.record_detections(t, np.concatenate(
                        [index for _, index in sensed]))
                scans = {member.name: scan for member, (scan, _) in zip(lidars, sensed)
                         if member in read}
            if self.robots_visible or not detect:
                sensed = self._cast(read, shapes, states, stamp, self.robots_visible, False)
                scans = {member.name: scan for member, (scan, _) in zip(read, sensed)}
        robots = {name: plant.robot for name, plant in self.plants.items()}  # true poses at t
        return scans, BodyClearances(robots, self.bodies, shapes)

    def _cast(self, lidars: Sequence[TeamMember], shapes: list[Shape],
              states: dict[str, RobotState], stamp: int, bodies: bool, with_index: bool
              ) -> list[tuple[Scan, np.ndarray | None]]:
        """The lidars' scans at their reported poses, of the other robots too with `bodies`."""
        names = [member.name for member in lidars]
        poses = [states[name] for name in names]
        offsets = [member.controller.model.front_offset for member in lidars]
        circles = robot_circles(states, self.bodies) if bodies else {}
        return self.sensor.sense_among(shapes, circles, poses, offsets, names, stamp,
                                       with_index)

    def _leader_command(self, outputs: dict[str, Output], member: TeamMember) -> LeaderCommand:
        """What `member` reads of its leader's command of this instant."""
        return leader_command(outputs[member.leader], self.actuation[member.leader])

    def control(self) -> StepRecord:
        """Compute every controller's output for the current instant."""
        stamp = self.step_index * self.dt_ns
        t = seconds(stamp)
        measured = {name: self.measured(name, plant) for name, plant in self.plants.items()}
        states = {member.name: self.read(member, measured[member.name])
                  for member in self.members}
        relayed = {member.name: self.relayed(member, states[member.name])
                   for member in self.members}
        scans, clearances = self._sense(t, stamp, states)
        outputs: dict[str, Output] = {}
        for member in self.members:
            own = states[member.name]
            if member.leader is None:
                outputs[member.name] = member.controller.update(t, own)
            else:
                outputs[member.name] = member.controller.update(
                    own, *self.leader_sample(member, relayed, outputs), scans.get(member.name),
                    t)
        return StepRecord(stamp, states, outputs, clearances,
                          scans if self.record_scans else {},
                          measured if self.record_scans else {})

    def advance(self, record: StepRecord) -> None:
        """Integrate every plant over one period with the commands of `record`."""
        t = seconds(record.stamp_ns)
        dt = seconds(self.dt_ns)
        for member in self.members:
            self.plants[member.name] = member.plant.step(
                self.plants[member.name], self.received(member, record.outputs[member.name]
                                                        .command), t, dt)
        self.step_index += 1

    @staticmethod
    def received(member: TeamMember, command: Command) -> Command:
        """The command as the member's plant reads it from the controller's message.

        A torque plant takes a kinematic command's (v, ω) as wheel_torques' wheel rates (of
        the controller's model), turned back into (v, ω) with its own model; else as sent.
        """
        if isinstance(command, VelocityCommand) and isinstance(member.plant, Plant):
            rates = member.controller.model.wheel_rates(command.v, command.w)
            return VelocityCommand(*member.plant.model.body_rates(*rates))
        return command

    def run(self, steps: int) -> list[StepRecord]:
        """Run `steps` sampling instants; returns what was published at each."""
        records = []
        for _ in range(steps):
            record = self.control()
            self.advance(record)
            records.append(record)
        return records
