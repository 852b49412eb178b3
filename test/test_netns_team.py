"""A team across network namespaces (`formation run --layout robot --netns`) and its faults.

Each robot's host runs in a network namespace of its own on a veth link to a bridge, DDS over UDP
between them; the faults are those of docs/faults_netns.md, injected by the same code
(orchestrator.netns_faults) on shorter runs. Needs root and iproute2; skipped otherwise, with
the reason printed.
"""

from dataclasses import replace
from pathlib import Path
from xml.etree import ElementTree

import pytest
from rosbags.rosbag2 import Reader

from formation_ros.orchestrator.cli import main
from formation_ros.orchestrator.netns_faults import (FAULTS, NetFault, NetOutcome, run_dir_of,
                                                     run_with_fault)
from formation_ros.orchestrator.processes import peers_profile
from formation_ros.report.bag import jazzy_typestore
from run_support import BIN, CONFIG, finish, Isolated, summary

pytestmark = pytest.mark.ros
FAULT = {(fault.name, fault.clock): fault for fault in FAULTS}


def faulted(iso: Isolated, fault: NetFault) -> NetOutcome:
    """A run with the fault; nothing of it outlives it."""
    outcome = run_with_fault(fault, iso.domain, iso.tmp)
    assert outcome.left == 'nothing', outcome.row()
    return outcome


def test_netns_profile_is_udp_on_its_own_address_with_the_team_as_peers() -> None:
    profile = peers_profile('198.19.7.3', ['198.19.7.1', '198.19.7.2', '198.19.7.3'], 2)
    ns = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    used = ElementTree.fromstring(profile).findall('.//dds:userTransports/dds:transport_id', ns)
    assert [element.text for element in used] == ['formation_udp']  # no shared memory
    assert '127.0.0.1' not in profile
    assert '<interfaceWhiteList><address>198.19.7.3</address></interfaceWhiteList>' in profile
    assert profile.count('<locator>') == 4  # its metatraffic locator and the 3 peers
    assert '<maxInitialPeersRange>2</maxInitialPeersRange>' in profile


def test_netns_composed_is_refused_before_anything_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code = main(['run', str(CONFIG / 'column.yaml'), '--composed', '--netns', '--run-dir',
                 str(tmp_path / 'run')])
    assert code == 2
    assert '--netns: the composed layout' in capsys.readouterr().err
    assert not (tmp_path / 'run').exists()


def test_netns_lockstep_waits_out_a_cut_link_and_ends_bit_identical_to_composed(
        netns_iso: Isolated) -> None:
    fault = FAULT[('link down 1 s', 'lockstep')]
    composed_dir = netns_iso.tmp / 'composed'
    composed = netns_iso.start([str(BIN / 'formation'), 'run', str(
        netns_iso.scenario('column.yaml', duration=fault.duration)), '--composed', '--quiet',
        '--no-record', '--run-dir', str(composed_dir)])
    outcome = faulted(netns_iso, fault)
    assert finish(composed, 120.0).returncode == 0
    assert outcome.exit_code == 0, outcome.row()
    assert outcome.summary['final_states'] == summary(composed_dir)['final_states']
    stderr = run_dir_of(fault, netns_iso.tmp).with_suffix('.stderr').read_text()
    # the run waited for robot2, then resumed: the clock re-sent an instant, or (a cut that
    # came while a loaded machine was still starting the team) the start-up barrier waited
    assert 're-sending it' in stderr or 'waiting for' in stderr, stderr[-2000:]
    # every robot's traffic went over its veth link, lockstep's packets counted per instant
    for robot, link in outcome.summary['links'].items():
        assert link['sent_bytes_per_s'] > 1000 and link['packets_per_step'] > 1, (robot, link)


def test_netns_lockstep_link_down_past_the_step_timeout_fails_naming_the_robot(
        netns_iso: Isolated) -> None:
    outcome = faulted(netns_iso, replace(FAULT[('link down 3 s, --step-timeout 1', 'lockstep')],
                                         duration=30.0))  # the cut lands mid-run
    assert outcome.exit_code == 1, outcome.row()
    assert 'lockstep: no formation/state from robot2' in outcome.said, outcome.said
    assert 'within 1 s' in outcome.said


def test_netns_realtime_barrier_waits_for_a_late_host_then_a_cut_link_brakes_and_reforms(
        netns_iso: Isolated) -> None:
    fault = NetFault('late, then link down 1 s', 'realtime', 8.0, (('late', 3.0), ('link', 1.0)))
    outcome = faulted(netns_iso, fault)
    assert [event.kind for event in outcome.events] == ['late', 'link'], outcome.events
    late = outcome.events[0]
    run_dir = run_dir_of(fault, netns_iso.tmp)
    assert started_at(run_dir) > late.back  # the barrier waited
    # robot2 braked for want of robot1's data, robot3 of robot2's: 1 m behind, out of tolerance
    assert outcome.exit_code == 3 and 'robot2 separation error' in outcome.said, outcome.row()
    logs = run_dir / 'logs'
    for robot, leader in (('robot2', 'robot1'), ('robot3', 'robot2')):
        gaps = input_gaps((logs / f'{robot}.log').read_text(), f'leader /{leader}')
        assert len(gaps) == 1 and 0.5 < gaps[0] < 3.0, (robot, gaps)  # 1 s down, timeout 0.5 s
    assert not input_gaps((logs / 'robot1.log').read_text(), 'odometry')
    # what reached the base station of the controllers' marks is what they logged
    for robot, marks in outcome.summary['stale_inputs'].items():
        logged = input_gaps((logs / f'{robot}.log').read_text(), marks[0][2]) if marks else []
        assert [round(end - start, 2) for start, end, _ in marks] == logged, (robot, marks)
    assert outcome.recovery[0] is not None, outcome.row()  # back in the slots for good


def input_gaps(log: str, what: str) -> list[float]:
    """The gaps in the input `what` that a controller's log reports [s]."""
    marker = f'{what} fresh again after a gap of '
    return [float(line.split(marker)[1].split()[0]) for line in log.splitlines()
            if marker in line]


def started_at(run_dir: Path) -> float:
    """When robot1's controller heard the start of the run (its log line's time) [s]."""
    line = next(line for line in (run_dir / 'logs' / 'robot1.log').read_text().splitlines()
                if 'the run has started' in line)
    return float(line.split('] [')[1])


def last_wheel_torques(bag: Path, robot: str) -> list[float]:
    """The efforts of the robot's last wheel_torques in the bag."""
    typestore = jazzy_typestore()
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == f'/{robot}/wheel_torques']
        messages = [typestore.deserialize_cdr(raw, c.msgtype)
                    for c, _, raw in reader.messages(connections=connections)]
    return list(messages[-1].effort)


def test_netns_realtime_host_killed_fails_naming_it_its_follower_brakes_bag_intact(
        netns_iso: Isolated) -> None:
    fault = replace(FAULT[('host SIGKILLed', 'realtime')], duration=6.0)
    outcome = faulted(netns_iso, fault)
    assert outcome.exit_code == 1, outcome.row()
    assert outcome.said.startswith('formation: run failed: /robot2 exited with code -9')
    bag = run_dir_of(fault, netns_iso.tmp) / 'bag'
    assert (bag / 'metadata.yaml').is_file()  # the base station closed it: no recovery needed
    assert 'recovered' not in outcome.data and 'messages' in outcome.data, outcome.data
    # robot3 lost its leader and braked before the run stopped it; the leader drove on
    assert 'leader /robot2 silent' in (bag.parent / 'logs' / 'robot3.log').read_text()
    assert last_wheel_torques(bag, 'robot1') != [0.0, 0.0]


def test_netns_barrier_waits_for_a_host_started_with_its_link_down(netns_iso: Isolated) -> None:
    # Fast DDS binds only interfaces running when its participant is made: the host must wait
    # for its link, else it stays deaf once the link is up (links.wait_for_links)
    fault = NetFault('link down at start', 'lockstep', 1.0, (('down-at-start', 1.0),),
                     options=('--startup-timeout', '30'))
    outcome = faulted(netns_iso, fault)
    assert outcome.exit_code == 0, outcome.row()
    log = (run_dir_of(fault, netns_iso.tmp) / 'logs' / 'robot2.log').read_text()
    assert 'waiting for the network link of 198.19.' in log, log[-2000:]
