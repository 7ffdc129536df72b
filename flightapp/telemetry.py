"""The telemetry cache: the latest value of each stream with the time it arrived.

One long-lived subscription per stream feeds it (re-subscribing in MAVSDK leaks threads and
silently replaces the first subscriber); readers take values synchronously and judge their
staleness from the stamp. Units and frames are in the names; all conversion from MAVSDK types
happens in ``flightapp.vehicle``.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class Stamped(Generic[T]):
    value: T
    t_s: float
    """Monotonic time at which it arrived."""

    def age_s(self, now_s: float) -> float:
        return now_s - self.t_s


@dataclass(frozen=True)
class PositionNed:
    """Local position and velocity (the autopilot's EKF frame)."""

    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float


@dataclass(frozen=True)
class Attitude:
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclass(frozen=True)
class Health:
    armable: bool
    global_position_ok: bool
    local_position_ok: bool
    home_ok: bool


@dataclass(frozen=True)
class Battery:
    remaining_frac: float | None
    voltage_v: float | None


@dataclass
class TelemetryCache:
    """Latest values; ``None`` until the first message of that stream."""

    position: Stamped[PositionNed] | None = None
    relative_alt_m: Stamped[float] | None = None
    rangefinder_m: Stamped[float] | None = None
    attitude: Stamped[Attitude] | None = None
    landed_state: Stamped[str] | None = None
    """MAVSDK LandedState name: ON_GROUND, IN_AIR, TAKING_OFF, LANDING, UNKNOWN."""
    in_air: Stamped[bool] | None = None
    armed: Stamped[bool] | None = None
    flight_mode: Stamped[str] | None = None
    """MAVSDK FlightMode name (OFFBOARD, HOLD, POSCTL, LAND, RETURN_TO_LAUNCH, ...)."""
    health: Stamped[Health] | None = None
    battery: Stamped[Battery] | None = None
    connected: Stamped[bool] | None = None
    status_texts: collections.deque[Stamped[str]] = field(
        default_factory=lambda: collections.deque(maxlen=50)
    )

    def newest_s(self) -> float | None:
        """Arrival time of the newest position or attitude message (the fast streams)."""
        stamps = [s.t_s for s in (self.position, self.attitude) if s is not None]
        return max(stamps) if stamps else None

    def height_m(self, now_s: float, max_age_s: float = 0.5) -> float | None:
        """Best height above what is below: a fresh rangefinder reading, else relative altitude.

        PX4's relative altitude is noisy for minutes after start (docs/FACTS.md §7); over a boat
        it is also the wrong reference (the deck is not at home height), so the rangefinder wins.
        """
        rf = self.rangefinder_m
        if rf is not None and rf.age_s(now_s) <= max_age_s and math.isfinite(rf.value):
            return rf.value
        ra = self.relative_alt_m
        if ra is not None and ra.age_s(now_s) <= max_age_s and math.isfinite(ra.value):
            return ra.value
        return None


def finite_or_none(x: float | None) -> float | None:
    """MAVSDK fills fields it has not received with NaN."""
    return x if x is not None and math.isfinite(x) else None
