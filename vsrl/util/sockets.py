"""Which local addresses a process's sockets are bound to, read from /proc (Linux only).

The network rule (docs/ros.md): a vsrl ROS or Ray process may bind only 127.0.0.0/8 or ::1.
`sockets_of(pid)` lists every UDP and TCP socket the process holds (its /proc/<pid>/fd links
``socket:[inode]`` matched against /proc/net/{udp,udp6,tcp,tcp6}); `violations(pid)` keeps those
bound elsewhere (0.0.0.0, ::, an external address). Unix-domain and netlink sockets carry no IP
address and are not listed.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import struct
from dataclasses import dataclass
from pathlib import Path

_TABLES = ("udp", "udp6", "tcp", "tcp6")


@dataclass(frozen=True)
class BoundSocket:
    protocol: str  # "udp", "udp6", "tcp", "tcp6"
    address: str   # local address, e.g. "127.0.0.1" or "::"
    port: int
    inode: int

    @property
    def loopback(self) -> bool:
        address = ipaddress.ip_address(self.address)
        if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
            address = address.ipv4_mapped
        return address.is_loopback


def _decode_address(hex_address: str) -> str:
    """/proc/net hex (host byte order per 32-bit word) -> dotted / colon text."""
    raw = bytes.fromhex(hex_address)
    words = struct.unpack(f"<{len(raw) // 4}I", raw)
    packed = struct.pack(f">{len(words)}I", *words)
    family = socket.AF_INET if len(packed) == 4 else socket.AF_INET6
    return socket.inet_ntop(family, packed)


def _socket_inodes(pid: int) -> set[int]:
    inodes = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in os.listdir(fd_dir):
        try:
            target = os.readlink(fd_dir / fd)
        except OSError:  # closed between listdir and readlink
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[len("socket:["):-1]))
    return inodes


def sockets_of(pid: int) -> list[BoundSocket]:
    """Every UDP/TCP socket (IPv4 and IPv6) that process ``pid`` holds, with its local address.

    Reads the tables through /proc/<pid>/net so that a process in another network namespace is
    read in its own.
    """
    inodes = _socket_inodes(pid)
    found = []
    for table in _TABLES:
        path = Path(f"/proc/{pid}/net/{table}")
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            inode = int(fields[9])
            if inode in inodes:
                hex_address, hex_port = fields[1].split(":")
                found.append(BoundSocket(table, _decode_address(hex_address),
                                         int(hex_port, 16), inode))
    return found


def violations(pid: int) -> list[BoundSocket]:
    """The sockets of ``pid`` bound to anything but loopback (empty = the rule holds)."""
    return [s for s in sockets_of(pid) if not s.loopback]
