"""Malformed MAVLink for hostile-input tests: real frames in a vehicle's name, cut short or with
bytes overwritten (the length byte too), as a broken radio or a hostile sender would deliver
them. Used by the flight tests (``tests/test_flights.py``) and the fault campaign's
``mavlink_fuzz`` (``benchmarks/fault_campaign.py``)."""

from __future__ import annotations

import random

from pymavlink.dialects.v20 import common as mavlink2


def malformed_mavlink(sysid: int, count: int, seed: int) -> list[bytes]:
    """``count`` datagrams, seeded: every odd one a frame cut short, every even one a frame
    with 1–4 bytes changed. The frames: a heartbeat, an attitude, a local position. (Overwriting
    a byte with a random value left about 1 frame in 300 intact: a valid frame in the vehicle's
    name with another position, which the app rightly counted as a telemetry conflict.)"""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    frames = [
        mavlink2.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3).pack(mav),
        mavlink2.MAVLink_attitude_message(0, 0.1, 0.1, 0.1, 0, 0, 0).pack(mav),
        mavlink2.MAVLink_local_position_ned_message(0, 1, 2, -3, 0, 0, 0).pack(mav),
    ]
    rng = random.Random(seed)
    out = []
    for i in range(count):
        f = bytearray(rng.choice(frames))
        if i % 2:
            f = f[: rng.randrange(1, len(f))]
        else:
            for _ in range(rng.randint(1, 4)):  # a byte always changes: no frame stays valid
                at = rng.randrange(len(f))
                f[at] = (f[at] + rng.randrange(1, 256)) % 256
        out.append(bytes(f))
    return out
