"""Wait, before a process joins the graph, for the network links its Fast DDS profile names.

Fast DDS binds its UDP transport, once, when a process's participant is created, on the
interfaces of its profile's `interfaceWhiteList` that are running (up, with a carrier) then. A
process started while its link is down (a robot's Wi-Fi not yet associated, its cable or switch
port down) thus binds nothing and stays deaf for good, even once the link is back (measured:
a robot host started with its link down never joined its run). So before the first node is
made, run_nodes waits until every whitelisted address is on a running interface. Standard library
only: Linux's SIOCGIFADDR and SIOCGIFFLAGS ioctls on each interface (its primary address).
"""

import fcntl
import os
import socket
import struct
import sys
import time
from typing import Callable
from xml.etree import ElementTree

PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
_NS = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
_SIOCGIFADDR = 0x8915
_SIOCGIFFLAGS = 0x8913
_IFF_RUNNING = 0x40
POLL_PERIOD = 0.1  # [s]
REPORT_PERIOD = 10.0  # [s] between the log lines of a wait


def whitelisted_addresses(profile: str) -> list[str]:
    """The interfaceWhiteList addresses of a Fast DDS profile file (none: unreadable)."""
    try:
        root = ElementTree.parse(profile).getroot()
    except (OSError, ElementTree.ParseError):
        return []
    return [element.text.strip() for element in root.iterfind(
        './/dds:interfaceWhiteList/dds:address', _NS) if element.text]


def _ioctl(probe: socket.socket, request: int, interface: str) -> bytes:
    return fcntl.ioctl(probe.fileno(), request, struct.pack('256s', interface.encode()[:15]))


def interface_states() -> dict[str, bool]:
    """IPv4 address -> whether its interface is running (up, with a carrier)."""
    states = {}
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        for _, interface in socket.if_nameindex():
            try:
                address = socket.inet_ntoa(_ioctl(probe, _SIOCGIFADDR, interface)[20:24])
                flags = struct.unpack('H', _ioctl(probe, _SIOCGIFFLAGS, interface)[16:18])[0]
            except OSError:  # no IPv4 address, or gone meanwhile
                continue
            states[address] = bool(flags & _IFF_RUNNING)
    return states


def links_down(addresses: list[str]) -> list[str]:
    """Those of `addresses` on no running interface of this network namespace."""
    states = interface_states()
    return [address for address in addresses if not states.get(address, False)]


def wait_for_links(stop: Callable[[], bool], name: str) -> None:
    """Return once the profile's whitelisted addresses are on running interfaces, or on a stop.

    Logs on stderr, every REPORT_PERIOD s while it waits, which addresses it waits for.
    """
    profile = next((os.environ[key] for key in PROFILE_VARIABLES if os.environ.get(key)), None)
    addresses = whitelisted_addresses(profile) if profile else []
    if not addresses:  # nothing to wait for: no interface is read
        return
    reported = -REPORT_PERIOD
    start = time.monotonic()
    while not stop() and (down := links_down(addresses)):
        waited = time.monotonic() - start
        if waited - reported >= REPORT_PERIOD:
            print(f'{name}: waiting for the network link of {", ".join(down)} (no running '
                  f'interface holds it; Fast DDS binds only running ones), {waited:.0f} s',
                  file=sys.stderr, flush=True)
            reported = waited
        time.sleep(POLL_PERIOD)
