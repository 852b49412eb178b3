"""The simulated lidars of one process cast as one team (core.obstacles.ScanSensor.sense_among).

A sensor node whose inputs of an instant are in hands its cast to its process's `Lidars` instead
of casting at once. When the process's current batch of deliveries is done (nodes.intra:
`after_batch`), every waiting cast with the same sensor parameters, instant, obstacles and robot
bodies is cast in one `sense_among` call, as the pure core casts its team (core.team); then each
request's scan is handed back in the order the requests came. Each scan is the one its robot cast
alone gives (`sense_team`), so this changes no result, only the cost: one cast per instant
instead of one per robot. A node outside an in-process delivery (no `intra.of`) casts at once.

The sensor publishes each scan's LaserScan bytes with a `SensedScan` for the subscribers of its
process that take it (intra.create_subscription's local_callback): the follower uses the core
Scan as it is instead of decoding the bytes and measuring the scan again. Every field of the
scan is float32 already, so it is the scan the bytes decode to.
"""

from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Sequence
from weakref import WeakKeyDictionary

from rclpy.node import Node

from formation_ros.core.geometry import RobotState
from formation_ros.core.obstacles import Circle, Scan, ScanSensor, Shape
from formation_ros.nodes import intra


class SensedScan(NamedTuple):
    """A simulated lidar's scan and its stamp, as wire.LaserScanValues of its LaserScan gives."""

    stamp_ns: int
    value: Scan

    def scan(self) -> Scan:
        """The core Scan, as LaserScanValues.scan makes it from the bytes."""
        return self.value


World = tuple[ScanSensor, int, tuple[Shape, ...], tuple[tuple[str, Circle], ...]]


@dataclass(frozen=True)
class CastRequest:
    """One robot's scan of one instant to cast, and what takes it once cast."""

    sensor: ScanSensor
    stamp: int  # [ns]
    robot: str  # the noise's seed part
    state: RobotState  # world, finite
    front_offset: float  # [m] where the lidar sits
    obstacles: tuple[Shape, ...]
    bodies: tuple[tuple[str, Circle], ...]  # robot_circles of the robots seen and its own, or ()
    done: Callable[[int, Scan], None] = field(compare=False)  # (stamp, scan)

    @property
    def world(self) -> World:
        """What the requests cast together share: the sensor, the instant, what is there."""
        return self.sensor, self.stamp, self.obstacles, self.bodies


def cast(requests: Sequence[CastRequest]) -> list[Scan]:
    """The scan of each request, those of one `world` cast in one call."""
    groups: dict[World, list[int]] = {}
    for index, request in enumerate(requests):
        groups.setdefault(request.world, []).append(index)
    scans: dict[int, Scan] = {}
    for members in groups.values():
        team = [requests[index] for index in members]
        first = team[0]
        sensed = first.sensor.sense_among(
            first.obstacles, dict(first.bodies), [request.state for request in team],
            [request.front_offset for request in team], [request.robot for request in team],
            first.stamp, with_index=False)
        for index, (scan, _) in zip(members, sensed):
            scans[index] = scan
    return [scans[index] for index in range(len(requests))]


class Lidars:
    """The cast requests of one process's lidars, cast at the end of each batch of deliveries."""

    def __init__(self) -> None:
        self.waiting: list[CastRequest] = []

    def request(self, request: CastRequest) -> None:
        """Cast `request` with the others at the end of the current batch."""
        self.waiting.append(request)

    def cast(self) -> None:
        """Cast every waiting request, then hand each its scan, in the order they came."""
        if not self.waiting:
            return
        requests, self.waiting = self.waiting, []
        for request, scan in zip(requests, cast(requests)):
            request.done(request.stamp, scan)


_LIDARS: 'WeakKeyDictionary[intra.IntraProcess, Lidars]' = WeakKeyDictionary()


def of(node: Node) -> Lidars | None:
    """The lidars of the node's process (made with it), None outside an in-process delivery."""
    process = intra.of(node)
    if process is None:
        return None
    lidars = _LIDARS.get(process)
    if lidars is None:
        lidars = _LIDARS[process] = Lidars()
        process.after_batch.append(lidars.cast)
    return lidars
