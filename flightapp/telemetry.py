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

MAX_SPEED_M_S = 30.0
"""No multirotor we fly moves faster (PX4's MPC_XY_VEL_MAX defaults to 12 m/s)."""
JUMP_SLACK_M = 3.0
"""Estimator resets and GPS glitches move the local position by a few metres at once."""
RESET_AFTER = 20
"""Refused positions in a row after which the new one is believed (a real, large reset)."""
FLIP_WINDOW_S = 1.5
"""A heartbeat value back to what it was within this long: two senders with one id (our own
mode changes are never undone that fast)."""
CONFLICT_MEMORY_S = 30.0
"""A conflict counts this long after it was last seen."""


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

    @property
    def position_ok(self) -> bool:
        """The position estimate, global and local (what PX4's Hold and Return need)."""
        return self.global_position_ok and self.local_position_ok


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
    conflicts: collections.deque[Stamped[str]] = field(
        default_factory=lambda: collections.deque(maxlen=20)
    )
    """Telemetry that no single vehicle could send (refused or flagged), newest last."""
    conflict_total: int = 0
    _refused_in_row: int = 0
    _previous: dict[str, Stamped[object]] = field(default_factory=dict)
    _changed: dict[str, Stamped[object]] = field(default_factory=dict)

    def offer_position(self, new: Stamped[PositionNed]) -> bool:
        """Take a position unless it jumps further than a vehicle can move; True if taken."""
        old = self.position
        if old is not None and self._refused_in_row < RESET_AFTER:
            dt = max(new.t_s - old.t_s, 0.0)
            jump = math.dist(
                (old.value.north_m, old.value.east_m, old.value.down_m),
                (new.value.north_m, new.value.east_m, new.value.down_m),
            )
            if not jump <= MAX_SPEED_M_S * dt + JUMP_SLACK_M:  # NaN is refused too
                self._refused_in_row += 1
                self.note_conflict(f"position jumped {jump:.1f} m in {dt:.2f} s", new.t_s)
                return False
        self._refused_in_row = 0
        self.position = new
        return True

    def offer_flipping(self, attr: str, new: Stamped[object]) -> None:
        """Set ``attr`` (armed, flight_mode); a value that returns to the one before the last
        change within ``FLIP_WINDOW_S`` is a conflict (set all the same: nothing better)."""
        current = getattr(self, attr)
        if current is None or current.value != new.value:
            before = self._previous.get(attr)
            since = self._changed.get(attr)  # when the current value first arrived
            if (
                current is not None
                and before is not None
                and since is not None
                and before.value == new.value
                and new.t_s - since.t_s <= FLIP_WINDOW_S
            ):
                self.note_conflict(
                    f"{attr} flipped {before.value} → {current.value} → {new.value} "
                    f"within {new.t_s - since.t_s:.2f} s",
                    new.t_s,
                )
            if current is not None:
                self._previous[attr] = current
            self._changed[attr] = new
        setattr(self, attr, new)

    def note_conflict(self, text: str, t_s: float) -> None:
        self.conflict_total += 1
        self.conflicts.append(Stamped(text, t_s))

    def recent_conflict(self, now_s: float) -> str | None:
        """The newest conflict if it is recent (two vehicles with one system id?), else None."""
        if self.conflicts and now_s - self.conflicts[-1].t_s <= CONFLICT_MEMORY_S:
            return self.conflicts[-1].value
        return None

    def newest_s(self) -> float | None:
        """Arrival time of the newest position or attitude message (the fast streams)."""
        stamps = [s.t_s for s in (self.position, self.attitude) if s is not None]
        return max(stamps) if stamps else None

    def height_m(
        self, now_s: float, home_down_m: float | None = None, max_age_s: float = 0.5
    ) -> float | None:
        """Best height above what is below: a fresh rangefinder reading, else the local
        position's height above home (``home_down_m``: the local down where it armed).

        Never PX4's relative altitude: it is off by up to 1.7 m for minutes after start and
        differed from the rangefinder by 1.7 m in a descent (docs/FACTS.md §7). Over a boat the
        fallback is the wrong reference too (the deck is not at home height), so the
        rangefinder wins whenever it is fresh.
        """
        rf = self.rangefinder_m
        if rf is not None and rf.age_s(now_s) <= max_age_s and math.isfinite(rf.value):
            return rf.value
        p = self.position
        if home_down_m is None or p is None or p.age_s(now_s) > max_age_s:
            return None
        height = home_down_m - p.value.down_m
        return height if math.isfinite(height) else None


def finite_or_none(x: float | None) -> float | None:
    """MAVSDK fills fields it has not received with NaN."""
    return x if x is not None and math.isfinite(x) else None
