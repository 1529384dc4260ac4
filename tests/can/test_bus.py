"""Bus specifications and what stops udp_multicast from opening, said with the command that
mends it (inside private network namespaces made for the test: never the host's)."""
import os
import shutil
import subprocess
import sys

import pytest

from hil.can.bus import BusError, parse_bus

needs_netns = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("unshare") is None,
                                 reason="needs root and unshare(1) to make a private network namespace")


@pytest.mark.parametrize("spec, reason", [
    ("can0x", "unknown bus 'can0x'"),
    ("socketcan", "missing channel"),
    ("socketcan:nosuch9", "no network interface 'nosuch9' (create it: ip link add dev nosuch9 type vcan"),
    ("udp_multicast:10.0.0.1", "10.0.0.1 is not a multicast address"),
    ("udp_multicast:banana", "'banana' is not an IP address"),
])
def test_bad_bus_specs_are_refused_with_the_reason(spec, reason):
    with pytest.raises(BusError, match="^--bus .*" + reason.replace("(", r"\(").replace(")", r"\)")):
        parse_bus(spec)


def _open_in_netns(setup: str) -> subprocess.CompletedProcess:
    code = ("from hil.can.bus import open_bus, parse_bus\n"
            "bus = open_bus(parse_bus('udp_multicast:239.74.163.2'))\n"
            "bus.shutdown()\n")
    return subprocess.run(["unshare", "-n", "sh", "-c", f"{setup} && exec {sys.executable} -c \"$0\"", code],
                          capture_output=True, text=True, timeout=120)


@needs_netns
@pytest.mark.parametrize("setup, says", [
    ("true", "loopback is down: run `ip link set lo up`, then `ip route add 224.0.0.0/4 dev lo`"),
    ("ip link set lo up", "no route for the multicast group 239.74.163.2: run `ip route add 224.0.0.0/4 dev lo`"),
])
def test_udp_multicast_in_a_namespace_without_its_route_says_what_is_missing(setup, says):
    r = _open_in_netns(setup)
    assert r.returncode != 0
    assert f"BusError: --bus udp_multicast:239.74.163.2: cannot open ({says})" in r.stderr
    assert "not properly shut down" not in r.stderr  # python-can's half-built bus stays quiet


@needs_netns
def test_udp_multicast_opens_once_the_route_is_there():
    r = _open_in_netns("ip link set lo up && ip route add 224.0.0.0/4 dev lo")
    assert r.returncode == 0, r.stderr


class _SocketBus:
    """What enlarge_receive_buffer needs of a python-can bus: its socket's descriptor."""

    def __init__(self, sock):
        self.sock = sock

    def fileno(self):
        return self.sock.fileno()


@pytest.mark.skipif(os.geteuid() != 0, reason="SO_RCVBUFFORCE needs CAP_NET_ADMIN")
def test_the_recorders_receive_buffer_goes_past_rmem_max_as_root():
    import socket

    from hil.can.bus import enlarge_receive_buffer

    rmem_max = int(open("/proc/sys/net/core/rmem_max").read())
    want = 2 * rmem_max + (1 << 20)  # more than SO_RCVBUF could ever grant
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        granted = enlarge_receive_buffer(_SocketBus(s), want)
        assert granted == 2 * want  # the kernel doubles what it is given for its bookkeeping
    assert enlarge_receive_buffer(object()) == 0  # the virtual bus: no socket
