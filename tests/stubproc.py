"""Start ``python -m sitl_stub`` as a subprocess for a test, read its ground truth, always end it.

The launcher is ``sitl_stub.process`` (shared with the benchmarks and the fault campaign); this
module keeps the names the tests import. Each stub gets a free UDP port (never 14540/14550:
another vehicle on the host could be there and MAVSDK would merge it into our System) and a
system id no other stub in this run uses. The stub sends to the port (``udpout``); the test's
MAVSDK listens on it with ``udpin://``.

By default the stub has no camera (``--no-camera``); ``camera=True`` starts its rendered camera
on a free HTTP port instead, and ``StubProcess.camera_url`` is the stream's URL from the ready
line (``post_fault`` injects a fault through the same server).
"""

from __future__ import annotations

from sitl_stub.ports import free_udp_port
from sitl_stub.process import (
    SNAPSHOT_TIMEOUT_S,
    START_TIMEOUT_S,
    STOP_TIMEOUT_S,
    StubError,
    StubProcess,
    next_sysid,
    start_stub,
)

__all__ = [
    "SNAPSHOT_TIMEOUT_S",
    "START_TIMEOUT_S",
    "STOP_TIMEOUT_S",
    "StubError",
    "StubProcess",
    "free_udp_port",
    "next_sysid",
    "start_stub",
]
