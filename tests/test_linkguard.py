"""The UDP framing guard in front of MAVSDK: only whole MAVLink frames pass."""

from __future__ import annotations

import asyncio
import random
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightapp.linkguard import LinkGuard, guarded_url, whole_frames


def frames() -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    return [
        mavlink2.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3).pack(mav),
        mavlink2.MAVLink_attitude_message(5, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav),
        mavlink2.MAVLink_local_position_ned_message(5, 1.0, 2.0, -3.0, 0, 0, 0).pack(mav),
    ]


def v1_heartbeat() -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    mav.WIRE_PROTOCOL_VERSION = "1.0"
    return bytes(
        mavlink2.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3).pack(mav, force_mavlink1=True)
    )


def test_whole_frames_pass_alone_and_back_to_back() -> None:
    hb, att, pos = frames()
    assert whole_frames(hb) and whole_frames(att + pos + hb)
    assert whole_frames(v1_heartbeat())


@pytest.mark.parametrize("cut", [1, 2, 5, -1, -3])
def test_a_cut_frame_is_refused(cut: int) -> None:
    hb, att, _ = frames()
    assert not whole_frames(hb[:cut])
    assert not whole_frames(att + hb[:cut])


def test_a_wrong_length_byte_trailing_bytes_or_garbage_are_refused() -> None:
    hb = bytearray(frames()[0])
    hb[1] += 3
    assert not whole_frames(bytes(hb))
    assert not whole_frames(frames()[0] + b"\x00")
    assert not whole_frames(b"hello world")
    assert not whole_frames(b"")


def test_a_payload_byte_flipped_keeps_the_framing_mavsdk_drops_it_by_crc() -> None:
    hb = bytearray(frames()[0])
    hb[12] ^= 0xFF
    assert whole_frames(bytes(hb))


def test_only_udp_urls_are_guarded() -> None:
    assert guarded_url("udpin://0.0.0.0:14540") == ("udpin", ("0.0.0.0", 14540), None)
    assert guarded_url("udpout://127.0.0.1:14550") == ("udpout", None, ("127.0.0.1", 14550))
    assert guarded_url("serial:///dev/ttyAMA0:921600") is None
    assert guarded_url("tcpout://127.0.0.1:5760") is None


def test_the_guard_relays_whole_frames_both_ways_and_drops_the_rest() -> None:
    async def main() -> None:
        vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        vehicle.bind(("127.0.0.1", 0))
        app = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # stands in for MAVSDK
        app.bind(("127.0.0.1", 0))
        vehicle.settimeout(2.0)
        app.settimeout(2.0)
        try:
            async with LinkGuard(f"udpout://127.0.0.1:{vehicle.getsockname()[1]}") as guard:
                inner = int(guard.inner_url.rsplit(":", 1)[1])
                app.sendto(frames()[0], ("127.0.0.1", inner))  # MAVSDK speaks first
                await asyncio.sleep(0.05)
                data, outer = await asyncio.to_thread(vehicle.recvfrom, 65535)
                assert data == frames()[0]
                rng = random.Random(3)
                good = 0
                for i in range(200):
                    f = rng.choice(frames())
                    if i % 2:
                        vehicle.sendto(f[: rng.randrange(1, len(f))], outer)
                    else:
                        vehicle.sendto(f, outer)
                        good += 1
                await asyncio.sleep(0.2)
                got = 0
                app.settimeout(0.2)
                while True:
                    try:
                        pkt = app.recv(65535)
                    except TimeoutError:
                        break
                    assert whole_frames(pkt)
                    got += 1
                assert got == good
                assert guard.stats.dropped == 200 - good and guard.stats.forwarded == good
        finally:
            vehicle.close()
            app.close()

    asyncio.run(main())
