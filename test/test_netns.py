"""A run is localhost only: a participant on another network interface never meets it.

The intruder runs in a network namespace joined to this one by a veth pair (198.18.0.0/15, the
benchmarking range): UDP only (no shared memory, which namespaces share), listening on its veth
address and sending its discovery to the host side's. It reports every endpoint it discovers.
"""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

import pytest

from formation_ros.orchestrator.processes import remove_stale_shared_memory
from run_support import BIN, finish, Isolated, isolated_environment, stop, wait_for

pytestmark = pytest.mark.ros
HOST, GUEST = '198.18.0.1', '198.18.0.2'
LISTEN = 15.0  # [s] the intruder's search: its own announcements and the run's, several times

INTRUDER_PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>veth_only</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>120</maxInitialPeersRange>
        <interfaceWhiteList><address>{GUEST}</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="intruder" is_default_profile="true">
      <rtps>
        <builtin>
          <initialPeersList>
            <locator><udpv4><address>{HOST}</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <userTransports><transport_id>veth_only</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
"""

# Prints the topics it discovered publishers or subscribers of (besides its own) and the other
# nodes, as JSON, as soon as there is one, or after LISTEN seconds.
INTRUDER = """
import json, sys, time
import rclpy
rclpy.init()
node = rclpy.create_node('intruder')
own = {'/rosout', '/parameter_events'}
deadline = time.monotonic() + float(sys.argv[1])
found = []
nodes = []
while time.monotonic() < deadline and not (found or nodes):
    rclpy.spin_once(node, timeout_sec=0.2)
    found = sorted(topic for topic, _ in node.get_topic_names_and_types() if topic not in own
                   and (node.count_publishers(topic) or node.count_subscribers(topic)))
    nodes = [name for name in node.get_node_names() if name != 'intruder']
print(json.dumps({'topics': found, 'nodes': nodes}), flush=True)
"""


def ip(*args: str) -> None:
    subprocess.run(['ip', *args], check=True, capture_output=True, text=True)


@pytest.fixture
def netns(tmp_path: Path):
    """A network namespace joined by a veth pair: host side HOST, namespace side GUEST."""
    if os.geteuid() != 0 or shutil.which('ip') is None:
        reason = 'needs root and iproute2 (ip) to make a network namespace'
        print(f'skipped: {reason}')
        pytest.skip(reason)
    name, host, guest = f'frns{os.getpid()}', f'frh{os.getpid()}', f'frg{os.getpid()}'
    try:
        ip('netns', 'add', name)
    except subprocess.CalledProcessError as error:
        reason = f'cannot make a network namespace here: {error.stderr.strip()}'
        print(f'skipped: {reason}')
        pytest.skip(reason)
    try:
        ip('link', 'add', host, 'type', 'veth', 'peer', 'name', guest)
        ip('link', 'set', guest, 'netns', name)
        ip('addr', 'add', f'{HOST}/24', 'dev', host)
        ip('link', 'set', host, 'up')
        ip('netns', 'exec', name, 'ip', 'addr', 'add', f'{GUEST}/24', 'dev', guest)
        ip('netns', 'exec', name, 'ip', 'link', 'set', guest, 'up')
        yield name
    finally:
        subprocess.run(['ip', 'link', 'delete', host], capture_output=True)
        subprocess.run(['ip', 'netns', 'delete', name], capture_output=True)


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def intrude(iso: Isolated, namespace: str) -> dict:
    """What the intruder in the namespace discovers of the run's domain."""
    profile = iso.tmp / 'intruder.xml'
    profile.write_text(INTRUDER_PROFILE)
    env = {**iso.env, 'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT'}
    env.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)
    command = ['ip', 'netns', 'exec', namespace, sys.executable, '-c', INTRUDER, str(LISTEN)]
    process = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               start_new_session=True)
    result = finish(process, LISTEN + 60.0)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def discovered_by_intruder(iso: Isolated, namespace: str, *options: str) -> dict:
    """Start a long composed run (with `options`), let the intruder search, stop the run."""
    run_dir, started = iso.tmp / f'run{len(options)}', time.time()
    process = iso.start([str(BIN / 'formation'), 'run', str(iso.scenario('wedge.yaml',
                         duration=300.0)), '--composed', '--quiet', '--run-dir', str(run_dir),
                         *options])
    try:
        mcap = run_dir / 'bag' / 'bag.mcap'
        wait_for(lambda: mcap.exists() and mcap.stat().st_size > 0 or process.poll() is not None,
                 120.0, 'the run to start')
        assert process.poll() is None, process.communicate()
        return intrude(iso, namespace)
    finally:
        stop(process)
        remove_stale_shared_memory(iso.domain, started)


def test_netns_a_participant_on_another_interface_meets_no_endpoint_of_a_run(
        iso: Isolated, netns: str) -> None:
    found = discovered_by_intruder(iso, netns)
    assert found == {'topics': [], 'nodes': []}


def test_netns_with_network_discovery_the_participant_meets_the_run(
        iso: Isolated, netns: str) -> None:
    # the positive control: the intruder can see a run that lets it
    found = discovered_by_intruder(iso, netns, '--network-discovery')
    assert found['topics'], found
