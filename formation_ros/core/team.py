"""The whole team stepped in one loop by the pure core: the reference the node graph must match.

At each sampling instant t_k every plant reports its state (yaw passed through a quaternion, as a
message carries it), controllers run leaders first, each follower with its leader's state and torque
of t_k (Assumption 5), then every plant integrates over [t_k, t_k+1) with the command of t_k held.
"""

from dataclasses import dataclass
from typing import Sequence

from formation_ros.core.follower import FollowerController, FollowerOutput
from formation_ros.core.geometry import RobotState
from formation_ros.core.leader import LeaderController, LeaderOutput
from formation_ros.core.model import Plant, PlantState, TorqueCommand
from formation_ros.core.timing import seconds

Controller = LeaderController | FollowerController
Output = LeaderOutput | FollowerOutput


@dataclass(frozen=True)
class TeamMember:
    """One robot of a simulated team."""

    name: str
    controller: Controller
    plant: Plant
    initial: PlantState
    leader: str | None = None  # the name of its leader, None for a formation leader


@dataclass(frozen=True)
class StepRecord:
    """Everything the graph publishes at one sampling instant."""

    stamp_ns: int
    states: dict[str, RobotState]  # as observed (odom, formation/state)
    outputs: dict[str, Output]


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


def torque_of(output: Output) -> TorqueCommand | None:
    """The torque a controller reports to its followers (None when it commands velocities)."""
    return output.command if isinstance(output.command, TorqueCommand) else None


class TeamSimulation:
    """Lockstep simulation of a team without any middleware."""

    def __init__(self, members: Sequence[TeamMember], dt_ns: int) -> None:
        self.members = control_order(members)
        self.dt_ns = dt_ns
        self.step_index = 0
        self.plants = {member.name: member.initial for member in self.members}

    def control(self) -> StepRecord:
        """Compute every controller's output for the current instant."""
        stamp = self.step_index * self.dt_ns
        t = seconds(stamp)
        states = {name: plant.robot.observed() for name, plant in self.plants.items()}
        outputs: dict[str, Output] = {}
        for member in self.members:
            own = states[member.name]
            if member.leader is None:
                outputs[member.name] = member.controller.update(t, own)
            else:
                outputs[member.name] = member.controller.update(
                    own, states[member.leader], torque_of(outputs[member.leader]))
        return StepRecord(stamp, states, outputs)

    def advance(self, record: StepRecord) -> None:
        """Integrate every plant over one period with the commands of `record`."""
        t = seconds(record.stamp_ns)
        dt = seconds(self.dt_ns)
        for member in self.members:
            self.plants[member.name] = member.plant.step(
                self.plants[member.name], record.outputs[member.name].command, t, dt)
        self.step_index += 1

    def run(self, steps: int) -> list[StepRecord]:
        """Run `steps` sampling instants; returns what was published at each."""
        records = []
        for _ in range(steps):
            record = self.control()
            self.advance(record)
            records.append(record)
        return records
