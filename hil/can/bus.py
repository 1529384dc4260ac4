"""Bus specifications: `socketcan:vcan0`, `virtual`, `udp_multicast:239.74.163.2`.

`parse_bus(spec)` validates a command-line bus string and returns a `BusSpec`; `open_bus`
turns it into a python-can bus. Every transport goes through `can.Bus(interface=..., channel=...)`.

udp_multicast runs only inside a private network namespace made for the run (DESIGN.md section
2): a multicast CAN transport on a host's real interfaces would put the rig's frames on a LAN.
`check_private_netns` refuses unless this process is in a network namespace other than the
init process's and that namespace has no interface but loopback.
"""
from __future__ import annotations

import fcntl
import ipaddress
import os
import socket
import struct
from dataclasses import dataclass
from pathlib import Path

import can

from blocks.errors import InputError

TRANSPORTS = ("socketcan", "virtual", "udp_multicast")
DEFAULT_UDP_GROUP = "239.74.163.2"
VIRTUAL_CHANNEL = "amt-hil"
_SIOCGIFFLAGS = 0x8913  # linux/sockios.h
_IFF_UP = 0x1  # linux/if.h


class BusError(InputError):
    """A bus specification is invalid or the bus cannot be used here (one-line reason)."""


@dataclass(frozen=True)
class BusSpec:
    interface: str  # python-can interface name
    channel: str

    @property
    def cross_process(self) -> bool:
        """True when the two nodes can (and do) run in separate processes on this bus."""
        return self.interface != "virtual"

    def __str__(self) -> str:
        return self.interface if self.interface == "virtual" else f"{self.interface}:{self.channel}"


def parse_bus(spec: str) -> BusSpec:
    """Parse `--bus`: 'socketcan:CHANNEL', 'virtual', or 'udp_multicast:GROUP'."""
    name, _, channel = spec.partition(":")
    if name not in TRANSPORTS:
        raise BusError(f"--bus {spec!r}: unknown bus '{name}' (use socketcan:vcan0, virtual or udp_multicast:{DEFAULT_UDP_GROUP})")
    if name == "virtual":
        return BusSpec("virtual", channel or VIRTUAL_CHANNEL)
    if not channel:
        raise BusError(f"--bus {spec!r}: missing channel (e.g. {name}:{'vcan0' if name == 'socketcan' else DEFAULT_UDP_GROUP})")
    if name == "udp_multicast":
        try:
            addr = ipaddress.ip_address(channel)
        except ValueError:
            raise BusError(f"--bus {spec!r}: '{channel}' is not an IP address") from None
        if not addr.is_multicast:
            raise BusError(f"--bus {spec!r}: {channel} is not a multicast address (224.0.0.0/4 or ff00::/8)")
    if name == "socketcan" and not os.path.exists(f"/sys/class/net/{channel}"):
        raise BusError(f"--bus {spec!r}: no network interface '{channel}' (create it: ip link add dev {channel} type vcan && ip link set up {channel})")
    return BusSpec(name, channel)


def check_private_netns() -> None:
    """Raise BusError unless this process runs in a loopback-only (private) network namespace."""
    try:  # where the init process's namespace is visible, being in it is a refusal by itself
        if os.stat("/proc/self/ns/net").st_ino == os.stat("/proc/1/ns/net").st_ino:
            raise BusError("udp_multicast: refusing to run in the host's network namespace; run inside a private one "
                           "(e.g. `unshare -n`, then `ip link set lo up` and `ip route add 224.0.0.0/4 dev lo`)")
    except OSError:
        pass  # not visible (as in this sandbox): the interface check below decides
    # if_nameindex asks the kernel about this namespace (/sys/class/net shows the namespace
    # sysfs was mounted in, which `unshare -n` does not change)
    others = sorted({name for _, name in socket.if_nameindex()} - {"lo"})
    if others:
        raise BusError(f"udp_multicast: refusing: this network namespace has interfaces other than lo ({', '.join(others)}); "
                       "run inside a private one (e.g. `unshare -n`, then `ip link set lo up` and `ip route add 224.0.0.0/4 dev lo`)")


def multicast_problem(group: str) -> str | None:
    """What keeps this network namespace from carrying IPv4 multicast to `group` on loopback
    (lo down, no route), with the command that mends it; None if nothing seen.

    Asks the kernel of this namespace: interface flags by ioctl, routes from /proc/net/route
    (a view of the current namespace, unlike /sys/class/net)."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            raw = fcntl.ioctl(s.fileno(), _SIOCGIFFLAGS, struct.pack("16sH", b"lo", 0))
        flags = struct.unpack("16sH", raw[:18])[1]
    except OSError:
        return "there is no loopback interface here"
    if not flags & _IFF_UP:
        return "loopback is down: run `ip link set lo up`, then `ip route add 224.0.0.0/4 dev lo`"
    addr = int(ipaddress.IPv4Address(group))
    try:
        lines = Path("/proc/net/route").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        f = line.split()
        if len(f) < 8:
            continue
        dest, mask = (int.from_bytes(bytes.fromhex(x), "little") for x in (f[1], f[7]))
        if addr & mask == dest:
            return None
    return f"no route for the multicast group {group}: run `ip route add 224.0.0.0/4 dev lo`"


def _mark_half_built_shut(exc: BaseException) -> None:
    """A bus whose __init__ raised never opened, but python-can's BusABC.__del__ would log
    "... was not properly shut down" when it is collected (at exit): mark it shut."""
    tb = exc.__traceback__
    while tb is not None:
        obj = tb.tb_frame.f_locals.get("self")
        if isinstance(obj, can.BusABC):
            obj._is_shutdown = True
        tb = tb.tb_next


RECORDER_RCVBUF_BYTES = 8 << 20  # a recorder descheduled for ~0.5 s of 8000 frames/s loses none


# Python's socket module does not export it (3.11); Linux's value (asm-generic/socket.h). Without
# it the request fell back to SO_RCVBUF, capped at net.core.rmem_max: 212992 bytes on a stock
# kernel, which the vcan VM's recorder overflowed (a trace 35 frames short of candump's)
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)


def enlarge_receive_buffer(bus: can.BusABC, nbytes: int = RECORDER_RCVBUF_BYTES) -> int:
    """Ask the kernel for an `nbytes` receive buffer on the bus's socket (socketcan,
    udp_multicast; nothing for the virtual bus) and return what it granted (0: no socket).
    SO_RCVBUFFORCE goes past net.core.rmem_max where we may (root), else SO_RCVBUF."""
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError):
        return 0
    if fd is None or fd < 0:
        return 0
    s = socket.socket(fileno=os.dup(fd))  # the same socket, through a descriptor we may close
    try:
        for opt in (SO_RCVBUFFORCE, socket.SO_RCVBUF):
            try:
                s.setsockopt(socket.SOL_SOCKET, opt, nbytes)
                break
            except OSError:
                continue
        return s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    finally:
        s.close()


def echoes_own_frames(bus: can.BusABC) -> bool:
    """True for a bus that hands a node its own frames back: python-can's udp_multicast (its
    receive_own_messages is unsupported: the group's loopback reaches the sender's socket too).
    The virtual bus (opened without receive_own_messages) and socketcan do not."""
    from can.interfaces.udp_multicast import UdpMulticastBus

    return isinstance(bus, UdpMulticastBus)


def open_bus(spec: BusSpec, **kwargs) -> can.BusABC:
    """Open the python-can bus for `spec` (extra kwargs go to can.Bus)."""
    if spec.interface == "udp_multicast":
        check_private_netns()
    if spec.interface == "virtual":
        kwargs.setdefault("receive_own_messages", False)
    try:
        return can.Bus(interface=spec.interface, channel=spec.channel, **kwargs)
    except (OSError, can.CanError, ImportError) as exc:
        reason = str(exc)
        if spec.interface == "udp_multicast" and ipaddress.ip_address(spec.channel).version == 4:
            reason = multicast_problem(spec.channel) or reason
        _mark_half_built_shut(exc)
        raise BusError(f"--bus {spec}: cannot open ({reason})") from None
