"""What a kinematic controller hands its torque law (Demand), and what a torque law is.

Shared by the laws of core/control.py and core/nn.py and by the leader and follower controllers.
"""

from dataclasses import dataclass
from typing import Protocol

from formation_ros.core.model import Command


@dataclass(frozen=True)
class Demand:
    """What a kinematic controller hands its torque law at one sampling instant."""

    v_c: float  # [m/s] commanded velocity v_c
    w_c: float  # [rad/s]
    v_c_dot: float  # [m/s²] its derivative v̇_c
    w_c_dot: float  # [rad/s²]
    v: float  # [m/s] measured velocity
    w: float  # [rad/s]
    features: tuple[float, ...] = ()  # NN input (P2 eq 32 / 48), for laws that need_features


class TorqueLaw(Protocol):
    """Maps a Demand to the command of one sampling instant (it may keep state)."""

    needs_features: bool  # whether the controller must fill Demand.features
    rejected: int  # instants whose demand it refused as not finite (zero torque then)

    def command(self, demand: Demand) -> Command:
        """The command to hold until the next sampling instant."""
