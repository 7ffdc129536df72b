"""Free loopback UDP ports for stub runs (tests, benchmarks, the demo)."""

from __future__ import annotations

import socket

RESERVED_PORTS = frozenset({14540, 14550, 14580, 18570})
"""PX4 SITL's and the ground stations' well-known ports: another vehicle on the host may be
there, and MAVSDK would merge it into our System (docs/FACTS.md)."""


def free_udp_port() -> int:
    """A loopback UDP port nothing is bound to now, never one of ``RESERVED_PORTS``."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        if port not in RESERVED_PORTS:
            return port
