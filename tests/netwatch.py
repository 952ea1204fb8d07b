"""Watch network interfaces for RTPS (DDS) packets while a test runs (Linux, root: AF_PACKET).

Every RTPS datagram starts with the magic b"RTPS" at the start of the UDP
payload, so counting those frames on an interface tells whether DDS traffic
crossed it, with no capture tool installed.
"""

from __future__ import annotations

import os
import select
import socket
import struct
import threading
from dataclasses import dataclass, field

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4


def interfaces() -> list[str]:
    """Interfaces that can carry traffic (a down interface sends nothing and cannot be bound)."""
    names = []
    for name in sorted(os.listdir("/sys/class/net")):
        with open(f"/sys/class/net/{name}/operstate") as f:
            if f.read().strip() in ("up", "unknown"):
                names.append(name)
    return names


def _rtps_udp(frame: bytes, link_header: int) -> bool:
    ip = frame[link_header:]
    if len(ip) < 20:
        return False
    version = ip[0] >> 4
    if version == 4:
        ihl = (ip[0] & 0x0F) * 4
        if ip[9] != 17:  # UDP
            return False
        payload = ip[ihl + 8 :]
    elif version == 6:
        if ip[6] != 17:
            return False
        payload = ip[40 + 8 :]
    else:
        return False
    return payload[:4] == b"RTPS"


@dataclass
class RtpsWatch:
    """Counts RTPS frames per interface in a background thread; use as a context manager."""

    names: list[str]
    outgoing_only: bool = False
    counts: dict[str, int] = field(default_factory=dict)

    def __enter__(self) -> RtpsWatch:
        self._stop = threading.Event()
        self._socks = {}
        for name in self.names:
            s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
            s.bind((name, 0))
            s.setblocking(False)
            self._socks[s] = name
            self.counts[name] = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select(list(self._socks), [], [], 0.1)
            for s in ready:
                try:
                    frame, addr = s.recvfrom(65535)
                except BlockingIOError:
                    continue
                except OSError:  # the interface went down: nothing more can cross it
                    del self._socks[s]
                    continue
                name = self._socks[s]
                if self.outgoing_only and addr[2] != PACKET_OUTGOING:
                    continue
                # Loopback frames carry a 14-byte Ethernet-style header too on Linux.
                if _rtps_udp(frame, 14):
                    self.counts[name] += 1

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        for s in self._socks:
            s.close()


def send_rtps_probe_on_loopback(port: int = 7399) -> None:
    """A UDP datagram with an RTPS-looking payload to 127.0.0.1 only: proves the watcher sees RTPS."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(b"RTPS" + struct.pack("!HH", 0x0203, 0x010F) + b"\0" * 12, ("127.0.0.1", port))
