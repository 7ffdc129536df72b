"""Which telemetry message is due when: PX4-like default rates, changed by SET_MESSAGE_INTERVAL."""

from __future__ import annotations

import math
from collections.abc import Iterable

DEFAULT_RATES_HZ: dict[int, float] = {
    0: 1.0,  # HEARTBEAT
    1: 1.0,  # SYS_STATUS
    24: 5.0,  # GPS_RAW_INT
    30: 20.0,  # ATTITUDE
    31: 20.0,  # ATTITUDE_QUATERNION
    32: 20.0,  # LOCAL_POSITION_NED
    33: 20.0,  # GLOBAL_POSITION_INT
    132: 10.0,  # DISTANCE_SENSOR (downward rangefinder)
    141: 10.0,  # ALTITUDE
    147: 1.0,  # BATTERY_STATUS
    242: 0.5,  # HOME_POSITION
    245: 5.0,  # EXTENDED_SYS_STATE
}
"""docs/FACTS.md §3 "Streams the stub sends by default", plus the rangefinder."""

MIN_INTERVAL_S = 0.005
"""Faster than the stub's 100 Hz loop makes no sense; 200 Hz caps a silly request."""


class StreamSchedule:
    """Per message id: an interval (None = off) and the time it is next due."""

    def __init__(
        self, streamable: Iterable[int], defaults_hz: dict[int, float] | None = None
    ) -> None:
        self._streamable = frozenset(streamable)
        self._defaults = {
            k: 1.0 / hz
            for k, hz in (defaults_hz or DEFAULT_RATES_HZ).items()
            if k in self._streamable
        }
        self._interval: dict[int, float | None] = dict(self._defaults)
        self._next: dict[int, float] = dict.fromkeys(self._interval, 0.0)

    def can_stream(self, msgid: int) -> bool:
        return msgid in self._streamable

    def set_interval(self, msgid: int, interval_us: float, now_s: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, >0 µs. False if not streamable."""
        if msgid not in self._streamable or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            self._interval[msgid] = None
        elif interval_us == 0:
            self._interval[msgid] = self._defaults.get(msgid)
        else:
            self._interval[msgid] = max(interval_us * 1e-6, MIN_INTERVAL_S)
        self._next[msgid] = now_s
        return True

    def interval_us(self, msgid: int) -> int:
        """For MESSAGE_INTERVAL: -1 when off, 0 when not streamable."""
        if msgid not in self._streamable:
            return 0
        iv = self._interval.get(msgid)
        return -1 if iv is None else int(iv * 1e6)

    def due(self, now_s: float) -> list[int]:
        """Ids to send now; each stream keeps its phase, but never bursts to catch up."""
        out = []
        for msgid, iv in self._interval.items():
            if iv is None or now_s < self._next[msgid]:
                continue
            out.append(msgid)
            nxt = self._next[msgid] + iv
            self._next[msgid] = nxt if nxt > now_s else now_s + iv
        return out


ARDUPILOT_DEFAULT_RATES_HZ: dict[int, float] = {0: 1.0}
"""ArduCopter streams nothing but its HEARTBEAT until asked (docs/FACTS.md §7: default stream
rates 0; STATUSTEXT and answers to requests still come)."""

ARDUPILOT_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    2: (1, 24),  # MAV_DATA_STREAM_EXTENDED_STATUS: SYS_STATUS, GPS_RAW_INT
    6: (32, 33),  # POSITION: LOCAL_POSITION_NED, GLOBAL_POSITION_INT
    10: (30,),  # EXTRA1: ATTITUDE
    12: (132, 147),  # EXTRA3: DISTANCE_SENSOR, BATTERY_STATUS
}
"""REQUEST_DATA_STREAM's groups, as far as the stub has their messages (ArduCopter's grouping,
read in its source, not measured here). MAV_DATA_STREAM_ALL (0) is every group."""


def data_stream_ids(stream_id: int) -> tuple[int, ...]:
    """The message ids REQUEST_DATA_STREAM ``req_stream_id`` covers (empty: none the stub has)."""
    if stream_id == 0:
        return tuple(m for ids in ARDUPILOT_STREAM_GROUPS.values() for m in ids)
    return ARDUPILOT_STREAM_GROUPS.get(stream_id, ())
