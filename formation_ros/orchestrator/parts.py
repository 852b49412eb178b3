"""`--record-at`: where a run's bag is recorded, and the merge of a bag recorded at the hosts.

`base`: the team's recorder takes every topic, over DDS from the other processes (the bag of a
real team, recorded at the base station). `hosts` (robot layout by default, node layout when
asked): each process records what its own nodes publish, in-process (graph.recording_at_hosts),
and at the end of the run the parts are merged into the same bag (bag/merge), with what the
recorder draws (TF, the scene, the paths: formation_ros/drawing) drawn there from the merged
messages: in lockstep a drawing depends only on the messages of its stamp, so it is the same
bytes as the recorder's.
"""

from pathlib import Path
import sys
from typing import Callable

import yaml

from formation_ros.bag.merge import Derive, merge_parts, MergeError
from formation_ros.bag.recovery import Recovery
from formation_ros.drawing import Drawing, RobotView, SceneParams
from formation_ros.nodes.qos import qos_of
from formation_ros.nodes.recorder import bag_qos
from formation_ros.orchestrator.graph import TEAM
from formation_ros.orchestrator.options import RECORD_AT
from formation_ros.scenario.model import load_scenario, Scenario, SCENARIO_FILE
from formation_ros.topics import OBSTACLES
from formation_ros.wire import stamp_ns


def record_at(asked: str | None, layout: str, record: bool, live: bool,
              hosts_elsewhere: bool, netns: bool) -> str:
    """Where the run records: `asked`, else hosts in the robot layout, the base otherwise.

    The base station records when the run is composed (one process), not recorded, served live
    (the live view is the recorder's stream) or its hosts run elsewhere (their files are on the
    robots' computers); by default too with `netns`, which stands for robots on other computers,
    whose bag a real team records at the base station (and whose links then carry it). Raises
    ValueError naming why `asked` cannot be had.
    """
    if asked is not None and asked not in RECORD_AT:
        raise ValueError(f'--record-at: unknown {asked!r}; expected one of {RECORD_AT}')
    reason = ('the composed layout has one process' if layout == 'composed'
              else "--foxglove serves the base recorder's stream" if live
              else "--hosts-elsewhere: the robots' files are on their computers"
              if hosts_elsewhere else None)
    if asked == 'hosts' and reason is not None:
        raise ValueError(f'--record-at hosts: {reason}; record at the base')
    if asked is not None:
        return asked
    return 'hosts' if layout == 'robot' and reason is None and record and not netns else 'base'


def drawing(scenario: Scenario) -> Callable[[set[str]], Derive]:
    """Given the topics of the parts, what the scenario's recorder draws from each message."""
    views = [RobotView(robot.name, float(robot.model.front_offset), robot.leader or '',
                       (robot.odom_origin.x, robot.odom_origin.y, robot.odom_origin.yaw))
             for robot in scenario.robots]

    def derivation(topics: set[str]) -> Derive:
        whole = Drawing(views, 'world', SceneParams(body_radius=float(scenario.body_radius)),
                        scenario.clock == 'lockstep', OBSTACLES.name)
        whole.expect(sorted(topics))  # as the recorder: the topics that carried messages

        def derive(topic: str, _log_time: int, data: bytes) -> list:
            stamp = stamp_ns(data, 8 if topic == OBSTACLES.name else 4)
            return [(drawn, msgtype, message, [bag_qos(qos_of(kind))])
                    for drawn, msgtype, message, kind in whole.take(topic, stamp, data)]
        return derive
    return derivation


def parts_directory(bag: Path) -> Path:
    """Where the recorder parts of `bag` are written: `<bag>.parts`, beside it."""
    return bag.with_name(bag.name + '.parts')


def keep_scenario_with_parts(bag: Path, scenario: Scenario) -> None:
    """Write the scenario beside the parts (at the start): what a reaper's merge draws with."""
    folder = parts_directory(bag)
    folder.mkdir(parents=True)
    (folder / SCENARIO_FILE).write_text(yaml.safe_dump(scenario.data, sort_keys=False))


def merge_run_bag(scenario: Scenario, parts: list[Path], bag: Path, reached: float | None,
                  who: str = 'formation') -> tuple[Recovery, ...] | None:
    """Merge the recorder parts of a run into its bag, saying what was recovered; None if not.

    Returns the recoveries of the parts whose recorder did not close them. A failed merge is
    reported on stderr, its parts kept. `reached`: the run's sim time [s].
    """
    try:
        merged = merge_parts(parts, bag, drawing(scenario))
    except MergeError as error:
        print(f'{who}: the bag was not merged: {error}', file=sys.stderr)
        return None
    folder = parts_directory(bag)
    (folder / SCENARIO_FILE).unlink(missing_ok=True)
    if folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
    at = f' (the run had reached t = {reached:.3f} s)' if reached is not None else ''
    for recovery in merged.recovered:
        print(f'{who}: a recorder did not close its part of the bag; '  # merged, then deleted
              f'{recovery.describe(kept=False)}{at}', file=sys.stderr)
    return merged.recovered


def merge_left_parts(bag: Path) -> None:
    """The reaper's merge of the parts of a killed run (team's part first), if there are any."""
    folder = parts_directory(bag)
    if bag.exists() or not (folder / SCENARIO_FILE).is_file():
        return
    scenario = load_scenario(folder / SCENARIO_FILE)
    parts = sorted((part for part in folder.iterdir() if part.is_dir()),
                   key=lambda part: (part.name != f'{TEAM}_recorder', part.name))
    if merge_run_bag(scenario, parts, bag, None, 'formation reaper') is not None:
        (bag / SCENARIO_FILE).write_text(yaml.safe_dump(scenario.data, sort_keys=False))
        print(f'formation reaper: formation run was killed; its {len(parts)} recorder parts '
              f'were merged into {bag}', file=sys.stderr)
