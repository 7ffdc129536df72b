"""UDP transport for the MAVLink link, with fault injection (loss, latency, cut) both ways.

``udpout:HOST:PORT``: the stub sends to HOST:PORT (the app listens with MAVSDK ``udpin://``), as
PX4's offboard link does. ``udpin:HOST:PORT``: the stub binds HOST:PORT and replies to whoever sent
last (port 0 picks a free port; see ``UdpLink.local_port``). The socket never blocks; faults use the
caller's clock (the stub's sim time) and a seeded RNG, so a run is reproducible.
"""

from __future__ import annotations

import enum
import heapq
import ipaddress
import itertools
import logging
import random
import socket
from dataclasses import dataclass

log = logging.getLogger("sitl_stub.link")

MAX_DATAGRAM = 65535
MAX_READS_PER_POLL = 2000
"""Bounds one poll's work; MAVSDK in a tight loop can send ~15 k messages/s (docs/FACTS.md §5)."""


class EndpointKind(enum.StrEnum):
    UDPOUT = "udpout"
    UDPIN = "udpin"


@dataclass(frozen=True)
class Endpoint:
    kind: EndpointKind
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"

    @property
    def is_loopback(self) -> bool:
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return self.host == "localhost"


def parse_endpoint(text: str) -> Endpoint:
    """``udpout:127.0.0.1:14540`` → Endpoint; raises ValueError naming what is wrong."""
    parts = text.replace("://", ":").split(":")
    if len(parts) != 3:
        raise ValueError(f"--mavlink {text!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
    kind, host, port_s = parts
    try:
        ekind = EndpointKind(kind.lower())
    except ValueError:
        raise ValueError(
            f"--mavlink {text!r}: unknown transport {kind!r} (expected udpout or udpin)"
        ) from None
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"--mavlink {text!r}: port {port_s!r} is not a number") from None
    low = 0 if ekind == EndpointKind.UDPIN else 1
    if not low <= port <= 65535 or not host:
        raise ValueError(f"--mavlink {text!r}: expected a host and a port in {low}..65535")
    return Endpoint(ekind, host, port)


@dataclass
class LinkFaults:
    """Active impairments; ``*_until_s`` are absolute times (inf = for the rest of the run)."""

    loss_prob: float = 0.0
    loss_until_s: float = 0.0
    latency_s: float = 0.0
    latency_jitter_s: float = 0.0
    """Each packet's latency is ``latency_s`` plus a uniform draw in [0, this): packets reorder."""
    latency_until_s: float = 0.0
    cut_until_s: float = 0.0
    uplink_cut_until_s: float = 0.0
    """Nothing that arrives reaches the vehicle before this; what it sends still goes out."""


class UdpLink:
    """A non-blocking UDP socket that moves whole datagrams, passing them through the faults."""

    def __init__(self, endpoint: Endpoint, seed: int = 0) -> None:
        self.endpoint = endpoint
        self.faults = LinkFaults()
        self._rng = random.Random(seed)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._peer: tuple[str, int] | None = None
        if endpoint.kind == EndpointKind.UDPIN:
            self._sock.bind((endpoint.host, endpoint.port))
        else:
            self._peer = (socket.gethostbyname(endpoint.host), endpoint.port)
            self._sock.bind(("127.0.0.1" if endpoint.is_loopback else "0.0.0.0", 0))
        self._delayed_in: list[tuple[float, int, bytes]] = []
        self._delayed_out: list[tuple[float, int, bytes]] = []
        self._seq = itertools.count()
        self.sent = self.received = self.dropped = 0

    @property
    def local_port(self) -> int:
        return int(self._sock.getsockname()[1])

    @property
    def url(self) -> str:
        """The endpoint as given, with a picked port filled in."""
        port = self.local_port if self.endpoint.kind == EndpointKind.UDPIN else self.endpoint.port
        return f"{self.endpoint.kind}:{self.endpoint.host}:{port}"

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    # -- faults ----------------------------------------------------------------------------------
    def set_loss(self, prob: float, until_s: float) -> None:
        self.faults.loss_prob, self.faults.loss_until_s = min(max(prob, 0.0), 1.0), until_s

    def set_latency(self, latency_s: float, until_s: float, jitter_s: float = 0.0) -> None:
        f = self.faults
        f.latency_s = max(latency_s, 0.0)
        f.latency_jitter_s = jitter_s if jitter_s > 0 else 0.0  # NaN too: no jitter
        f.latency_until_s = until_s

    def cut(self, until_s: float) -> None:
        self.faults.cut_until_s = max(self.faults.cut_until_s, until_s)

    def cut_uplink(self, until_s: float) -> None:
        """A one-way failure: what arrives is lost, the vehicle's own datagrams still go out."""
        self.faults.uplink_cut_until_s = max(self.faults.uplink_cut_until_s, until_s)

    def _passes(self, now_s: float) -> bool:
        f = self.faults
        if now_s < f.cut_until_s:
            return False
        return not (now_s < f.loss_until_s and self._rng.random() < f.loss_prob)

    def _delay(self, now_s: float) -> float:
        f = self.faults
        if now_s >= f.latency_until_s:
            return 0.0
        if not f.latency_jitter_s:  # no draw: the loss draws stay as they were without jitter
            return f.latency_s
        return f.latency_s + f.latency_jitter_s * self._rng.random()

    # -- I/O -------------------------------------------------------------------------------------
    def receive(self, now_s: float) -> list[bytes]:
        """Every datagram that has arrived and passed the faults (delayed ones once due)."""
        out: list[bytes] = []
        for _ in range(MAX_READS_PER_POLL):
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as e:  # e.g. ICMP port unreachable reported on a later call
                log.debug("recv: %s", e)
                break
            if now_s < self.faults.uplink_cut_until_s:  # never arrived: nothing learnt of it
                self.dropped += 1
                continue
            if self.endpoint.kind == EndpointKind.UDPIN:
                self._peer = addr
            if not self._passes(now_s):
                self.dropped += 1
                continue
            delay = self._delay(now_s)
            if delay > 0.0:
                heapq.heappush(self._delayed_in, (now_s + delay, next(self._seq), data))
            else:
                out.append(data)
        late = self._due(self._delayed_in, now_s)
        if now_s < self.faults.uplink_cut_until_s:
            self.dropped += len(late)  # in flight when the uplink failed: lost with it
        else:
            out.extend(late)
        self.received += len(out)
        return out

    def send(self, data: bytes, now_s: float) -> None:
        if not self._passes(now_s):
            self.dropped += 1
            return
        delay = self._delay(now_s)
        if delay > 0.0:
            heapq.heappush(self._delayed_out, (now_s + delay, next(self._seq), data))
        else:
            self._sendto(data)

    def flush_delayed(self, now_s: float) -> None:
        """Send the outgoing datagrams whose latency has passed."""
        for data in self._due(self._delayed_out, now_s):
            self._sendto(data)

    def _sendto(self, data: bytes) -> None:
        if self._peer is None:
            return  # udpin before anyone has spoken to us
        try:
            self._sock.sendto(data, self._peer)
            self.sent += 1
        except (BlockingIOError, InterruptedError):
            self.dropped += 1  # the kernel buffer is full: a real radio drops too
        except OSError as e:  # nobody listening yet (ECONNREFUSED), unreachable, ...
            log.debug("send: %s", e)

    @staticmethod
    def _due(queue: list[tuple[float, int, bytes]], now_s: float) -> list[bytes]:
        out = []
        while queue and queue[0][0] <= now_s:
            out.append(heapq.heappop(queue)[2])
        return out
