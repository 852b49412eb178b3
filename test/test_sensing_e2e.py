"""End to end: odometry in each robot's own frame and imperfect sensing, through the nodes."""

from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader
import yaml


from formation_ros.orchestrator.graph import graph_nodes
from formation_ros.report.bag import jazzy_typestore, read_bag
from formation_ros.scenario.model import parse_scenario
from run_support import CONFIG, Isolated, isolated_environment, summary

pytestmark = pytest.mark.ros

IMPERFECT = {  # robot -> its keys: every kind of imperfection on some robot
    'robot2': {'odometry': {'noise': {'x': 0.002, 'y': 0.002, 'yaw_deg': 0.1, 'v': 0.01},
                            'seed': 7}},
    'robot3': {'odometry': {'wheel_scale': [0.99, 1.01]}, 'link': {'delay_steps': 3}},
    'robot4': {'link': {'drop_probability': 0.3, 'seed': 5}},
}


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def wedge(origins: bool, imperfect: bool) -> dict:
    """config/wedge.yaml for 1 s, every robot's odometry in a frame of its own when `origins`."""
    data = yaml.safe_load((CONFIG / 'wedge.yaml').read_text())
    data['duration'] = 1.0
    data['tolerance'] = {'separation': 5.0, 'bearing_deg': 90.0}  # 1 s: still forming
    for k, robot in enumerate(data['robots']):
        if origins:
            robot['odom_origin'] = {'x': 3.0 * k - 5.0, 'y': 2.0 - k, 'yaw_deg': 50.0 * k - 100.0}
        if imperfect:
            robot.update(IMPERFECT.get(robot['name'], {}))
    return data


def core_final_states(data: dict) -> dict[str, list[float]]:
    """The states the robots report at the last instant, stepped by the pure core."""
    scenario = parse_scenario(data)
    last = scenario.simulation().run(scenario.steps)[-1]
    return {name: [s.x, s.y, s.yaw, s.v, s.w] for name, s in last.states.items()}


def test_own_odom_frames_and_imperfect_sensing_run_as_in_the_core(iso: Isolated) -> None:
    data = wedge(origins=True, imperfect=True)
    path = iso.tmp / 'wedge_frames.yaml'
    path.write_text(yaml.safe_dump(data))
    run_dir = iso.tmp / 'run'
    result, reference = iso.formation_while(
        lambda: core_final_states(wedge(origins=False, imperfect=True)), 'run', str(path),
        '--composed', '--run-dir', str(run_dir), '--quiet')
    assert result.returncode == 0, result.stderr
    finals = summary(run_dir)['final_states']  # formation/state: in world
    assert finals.keys() == reference.keys()
    for name, state in finals.items():
        assert state == pytest.approx(reference[name], abs=1e-9), name
    # the imperfections are in the run: the exact team ends elsewhere
    exact = core_final_states(wedge(origins=False, imperfect=False))
    assert all(abs(a - b) > 1e-6 for name in IMPERFECT
               for a, b in zip(exact[name][:2], reference[name][:2]))
    # the plants published in <robot>/odom, which the report reads into world
    bag = read_bag(run_dir / 'bag')
    for name, state in finals.items():
        assert tuple(bag.robots[name].odom.values[-1]) == pytest.approx(state[:3], abs=1e-9)
    with Reader(run_dir / 'bag') as reader:
        odom = [c for c in reader.connections if c.topic == '/robot3/odom']
        _, _, raw = next(reader.messages(connections=odom))
    assert jazzy_typestore().deserialize_cdr(raw, odom[0].msgtype).header.frame_id == \
        'robot3/odom'
    assert len(bag.robots['robot1'].odom.stamps) == 100


def test_every_node_that_reads_a_robots_odometry_gets_its_origin(tmp_path: Path) -> None:
    # its obstacles start on a detection: the obstacles node reads every lidar robot's odometry
    data = yaml.safe_load((CONFIG / 'wedge_moving_obstacles.yaml').read_text())
    data['sensor'] = {'see_robots': True}
    data['robots'][2]['odom_origin'] = {'x': 1.0, 'y': -2.0, 'yaw_deg': 90.0}
    data['robots'][2]['odometry'] = {'noise': {'x': 0.01}, 'seed': 3}
    data['robots'][3]['link'] = {'delay_steps': 4}
    nodes = {(node.group, node.executable): node.parameters
             for node in graph_nodes(parse_scenario(data), tmp_path)}
    origin = [1.0, -2.0, pytest.approx(1.5707963267948966)]
    for executable in ('plant', 'follower', 'obstacle_sensor'):
        assert nodes[('robot3', executable)]['odom_origin'] == origin, executable
        assert 'odom_origin' not in nodes[('robot2', executable)], executable
    world = [0.0, 0.0, 0.0]
    assert nodes[('formation', 'obstacles')]['odom_origins'] == [
        *world, *world, *origin, *world, *world]
    assert nodes[('robot1', 'obstacle_sensor')]['odom_origins'] == [  # the robots it sees
        *world, *origin, *world, *world]
    assert nodes[('robot3', 'plant')]['odometry.noise'] == [0.01, 0.0, 0.0, 0.0, 0.0]
    assert nodes[('robot3', 'plant')]['odometry.stream'] == 2
    assert 'odometry.noise' not in nodes[('robot2', 'plant')]
    assert nodes[('robot4', 'follower')]['link.delay_steps'] == 4
    assert 'link.delay_steps' not in nodes[('robot2', 'follower')]
