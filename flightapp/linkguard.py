"""A framing guard in front of MAVSDK's UDP link: only whole MAVLink frames reach its parser.

Why: MAVSDK parses every datagram of a connection with one parser state. A datagram whose frame
is cut short or whose length byte is wrong leaves that parser inside a frame at the datagram's
end, and it then swallows the start of the next datagrams — the vehicle's own. Measured against
the stub (2026-12-15): 2,000 truncated or byte-mutated frames sent to the app's port mid-descent
made the app declare "link lost: no heartbeat for 2.5 s" and abandon the landing (2 of 2 runs);
the same number of frames mutated only after the length byte (CRC failures, which the parser
drops cleanly) did nothing (1 of 1). So malformed MAVLink could count as a lost heartbeat.

The guard owns the socket the config names (``udpin://HOST:PORT`` binds it; ``udpout://HOST:PORT``
sends to it) and relays between it and MAVSDK, which talks to the guard over loopback. A
datagram from the vehicle side is forwarded only if it is a sequence of complete MAVLink v1/v2
frames whose lengths tile it exactly; anything else is dropped and counted. It does not check
CRCs or system ids (MAVSDK does), nor lock to one sender (a router may forward several).
Outgoing datagrams go to every address a valid datagram came from (as MAVSDK's ``udpin``
does), or to the fixed address for ``udpout``.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass, field
from urllib.parse import urlsplit

log = logging.getLogger("flightapp.linkguard")

V1_MAGIC, V2_MAGIC = 0xFE, 0xFD
V1_OVERHEAD = 8
"""magic, len, seq, sys, comp, msgid (6) + CRC (2)."""
V2_OVERHEAD = 12
"""magic, len, incompat, compat, seq, sys, comp, msgid×3 (10) + CRC (2)."""
V2_SIGNATURE = 13
V2_SIGNED_FLAG = 0x01
MAX_REMOTES = 8
"""Peers remembered for replies (``udpin``); the oldest is forgotten first."""
Address = tuple[str, int]


def whole_frames(data: bytes) -> bool:
    """True if ``data`` is one or more complete MAVLink frames back to back, nothing more."""
    i, n = 0, len(data)
    if n == 0:
        return False
    while i < n:
        magic = data[i]
        if i + 2 > n:
            return False
        length = data[i + 1]
        if magic == V2_MAGIC:
            if i + 3 > n:
                return False
            size = V2_OVERHEAD + length + (V2_SIGNATURE if data[i + 2] & V2_SIGNED_FLAG else 0)
        elif magic == V1_MAGIC:
            size = V1_OVERHEAD + length
        else:
            return False
        i += size
    return i == n


@dataclass
class GuardStats:
    forwarded: int = 0
    dropped: int = 0
    sent: int = 0
    remotes: list[Address] = field(default_factory=list)


def guarded_url(url: str) -> tuple[str, Address | None, Address | None] | None:
    """``(mode, bind, remote)`` for a UDP URL the guard can stand in front of, else None."""
    parts = urlsplit(url)
    if parts.scheme not in ("udpin", "udpout") or parts.hostname is None or parts.port is None:
        return None
    address = (parts.hostname, parts.port)
    if parts.scheme == "udpin":
        return "udpin", address, None
    return "udpout", None, address


class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: object) -> None:
        self.on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.on_datagram(data, addr)  # type: ignore[operator]

    def error_received(self, exc: Exception) -> None:
        log.debug("link guard socket error: %s", exc)


class LinkGuard:
    """``async with LinkGuard(url) as guard:`` then give MAVSDK ``guard.inner_url``."""

    def __init__(self, url: str) -> None:
        found = guarded_url(url)
        if found is None:
            raise ValueError(f"the link guard needs a udpin:// or udpout:// URL, not {url!r}")
        self.mode, self._bind, self._fixed_remote = found
        self.stats = GuardStats()
        self._outer: _Side | None = None
        self._inner: _Side | None = None
        self._mavsdk_addr: Address | None = None
        self.inner_url = ""

    async def __aenter__(self) -> LinkGuard:
        loop = asyncio.get_running_loop()
        outer = _Side(self._from_vehicle)
        outer.transport, _ = await loop.create_datagram_endpoint(
            lambda: outer, local_addr=self._bind or ("0.0.0.0", 0)
        )
        inner = _Side(self._from_mavsdk)
        try:
            inner.transport, _ = await loop.create_datagram_endpoint(
                lambda: inner, local_addr=("127.0.0.1", 0)
            )
        except BaseException:
            outer.transport.close()
            raise
        self._outer, self._inner = outer, inner
        port = inner.transport.get_extra_info("sockname")[1]
        self.inner_url = f"udpout://127.0.0.1:{port}"
        return self

    async def __aexit__(self, *exc: object) -> None:
        for side in (self._outer, self._inner):
            if side is not None and side.transport is not None:
                side.transport.close()
        if self.stats.dropped:
            log.warning("link guard dropped %d malformed datagrams", self.stats.dropped)

    def _from_vehicle(self, data: bytes, addr: Address) -> None:
        if not whole_frames(data):
            self.stats.dropped += 1
            if self.stats.dropped in (1, 10, 100, 1000) or self.stats.dropped % 10000 == 0:
                log.warning(
                    "link guard: %d malformed datagrams dropped (latest from %s:%d)",
                    self.stats.dropped,
                    *addr,
                )
            return
        if self.mode == "udpin" and addr not in self.stats.remotes:
            self.stats.remotes.append(addr)
            del self.stats.remotes[:-MAX_REMOTES]
        if self._mavsdk_addr is None or self._inner is None or self._inner.transport is None:
            return  # MAVSDK has not spoken yet: nowhere to deliver (the vehicle repeats itself)
        self.stats.forwarded += 1
        self._inner.transport.sendto(data, self._mavsdk_addr)

    def _from_mavsdk(self, data: bytes, addr: Address) -> None:
        self._mavsdk_addr = addr
        if self._outer is None or self._outer.transport is None:
            return
        targets = [self._fixed_remote] if self._fixed_remote else self.stats.remotes
        for remote in targets:
            if remote is not None:
                self.stats.sent += 1
                self._outer.transport.sendto(data, remote)
