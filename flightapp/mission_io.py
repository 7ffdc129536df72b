"""What the mission talks to (protocols, so tests can fly it against fakes) and the pure part of a
control tick: the proposed setpoint from the detection, the controller and the descent rule."""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from numpy.typing import NDArray

from flightapp.config import AppConfig
from flightapp.errors import ModelOutputError
from flightapp.landing_target import DeckFix
from flightapp.policy.interface import Controller
from flightapp.safety.config import SafetyConfig
from flightapp.safety.pilot import announced_hold_s, announces_failsafe
from flightapp.safety.types import VehicleSnapshot, VelocitySetpoint
from flightapp.telemetry import TelemetryCache
from flightapp.vision.detection import Detection
from flightapp.vision.frames import Frame

log = logging.getLogger("flightapp.mission")

HEIGHT_GAIN_PER_S = 0.5
"""Climb/descend toward the search height at this rate per metre of error (then limited)."""


class Clock(Protocol):
    def now(self) -> float: ...

    async def sleep(self, seconds: float) -> None: ...


class MonotonicClock:
    def now(self) -> float:
        return time.monotonic()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(seconds)


class VehicleLike(Protocol):
    cache: TelemetryCache

    async def prepare_to_arm(self) -> None: ...
    async def arm(self) -> None: ...
    async def disarm(self) -> None: ...
    async def takeoff(self, altitude_m: float) -> None: ...
    async def hold(self) -> None: ...
    async def return_to_launch(self) -> None: ...
    async def land(self) -> None: ...
    async def send_velocity(self, sp: VelocitySetpoint) -> None: ...
    async def start_offboard(self) -> None: ...
    async def stop_offboard(self) -> None: ...
    # controller.kind landing_target only (flightapp/mission_precland.py)
    @property
    def precision_land_mode(self) -> str: ...
    async def start_precision_land(self) -> None: ...
    async def send_landing_target(self, fix: DeckFix) -> None: ...
    async def read_precland_params(self) -> dict[str, float | int | None]: ...
    async def read_failsafe_params(self) -> dict[str, float | int | None]: ...
    async def set_param_int(self, name: str, value: int) -> None: ...
    async def autopilot_ids(self) -> list[int]: ...
    async def wait_until(
        self,
        what: str,
        check: Callable[[TelemetryCache], bool],
        timeout_s: float,
        period_s: float = 0.02,
    ) -> None: ...


class CameraLike(Protocol):
    def latest(self) -> Frame | None: ...


class DetectorLike(Protocol):
    def detect(self, image: NDArray[Any]) -> Detection | None: ...


@dataclass(frozen=True)
class TickInputs:
    detection: Detection | None
    """The newest detection if it is fresh enough to steer on, else None."""
    snapshot: VehicleSnapshot
    cfg: AppConfig
    safety: SafetyConfig


def propose(
    inputs: TickInputs,
    controller: Controller,
    search_ne_m_s: tuple[float, float] | None,
    new_detection: bool = True,
) -> VelocitySetpoint | None:
    """The setpoint the mission would like; the supervisor has the last word (it also pauses
    the descent while the boat is off-centre or the detection is old).

    With the boat in view: the controller's horizontal velocity and the constant descent rate.
    The controller is given each detection once (``new_detection``), as training gives it one
    per step; on a tick without a new one it gets None and bridges the gap itself (its
    observation builder's ``max_missed``: it holds the last command). Without the boat in view:
    the search pattern at the search height, or None (the supervisor's lost-target logic then
    stops and climbs).
    """
    cfg, snap, det = inputs.cfg, inputs.snapshot, inputs.detection
    heading = snap.heading_deg if snap.heading_deg is not None else math.nan
    if det is None:
        return search_setpoint(snap, inputs.safety, search_ne_m_s)
    try:
        hv = controller.act(det if new_detection else None, snap.height_m)
    except ModelOutputError as e:
        # Not a crash: a non-finite proposal is the supervisor's NaN guard's input (STOP this
        # tick, HOLD when it repeats).
        log.warning("controller output refused: %s", e)
        return VelocitySetpoint(math.nan, math.nan, math.nan, heading)
    return VelocitySetpoint.from_horizontal(hv, cfg.mission.descent_rate_m_s, heading)


def search_setpoint(
    snap: VehicleSnapshot, safety: SafetyConfig, search_ne_m_s: tuple[float, float] | None
) -> VelocitySetpoint | None:
    """No boat to steer on: the search pattern's velocity at the search height, or None."""
    if search_ne_m_s is None:
        return None
    heading = snap.heading_deg if snap.heading_deg is not None else math.nan
    down = toward_height(snap, safety)
    return VelocitySetpoint(search_ne_m_s[0], search_ne_m_s[1], down, heading)


def toward_height(snap: VehicleSnapshot, safety: SafetyConfig) -> float:
    """Down velocity (m/s, + down) toward the search height above home."""
    down = HEIGHT_GAIN_PER_S * (snap.altitude_m - safety.search_altitude_m)
    return max(-safety.climb_speed_m_s, min(safety.max_descent_speed_m_s, down))


def snapshot_of(
    cache: TelemetryCache, now: float, home_ned: tuple[float, float, float]
) -> VehicleSnapshot:
    """The supervisor's view of the vehicle, from the telemetry cache. Positions are the local
    position (the autopilot's EKF) from home, the point where the vehicle armed; PX4's relative
    altitude is not used: it is off by up to 1.7 m for minutes after start (docs/FACTS.md §7)."""
    nan = math.nan
    p = cache.position.value if cache.position else None
    pos = (
        (p.north_m - home_ned[0], p.east_m - home_ned[1], p.down_m - home_ned[2])
        if p
        else (nan, nan, nan)
    )
    vel = (p.vn_m_s, p.ve_m_s, p.vd_m_s) if p else (nan, nan, nan)
    att = cache.attitude.value if cache.attitude else None
    h = cache.health.value if cache.health else None
    b = cache.battery.value if cache.battery else None
    newest = cache.position.t_s if cache.position else None
    mode = cache.flight_mode.value if cache.flight_mode else "UNKNOWN"
    landed = bool(cache.landed_state and cache.landed_state.value == "ON_GROUND")
    return VehicleSnapshot(
        t_s=now,
        position_ned_m=pos,
        velocity_ned_m_s=vel,
        heading_deg=att.yaw_deg if att else None,
        height_m=cache.height_m(now, home_ned[2]),
        armed=bool(cache.armed and cache.armed.value),
        flight_mode=mode,
        in_air=bool(cache.in_air and cache.in_air.value),
        landed=landed,
        battery_frac=b.remaining_frac if b else None,
        battery_v=b.voltage_v if b else None,
        position_ok=bool(h and h.position_ok),
        home_ok=bool(h and h.home_ok),
        link_ok=bool(cache.connected is None or cache.connected.value),
        telemetry_age_s=math.inf if newest is None else now - newest,
        heartbeat_age_s=_heartbeat_age(cache, now),
        telemetry_conflict=cache.recent_conflict(now),
        **_announcement(cache),
    )


def _announcement(cache: TelemetryCache) -> dict[str, float]:
    """The autopilot's newest failsafe announcement: when, and the hold it said comes first."""
    for s in reversed(cache.status_texts):
        if announces_failsafe(s.value):
            return {"failsafe_said_t": s.t_s, "failsafe_hold_s": announced_hold_s(s.value)}
    return {}


def _heartbeat_age(cache: TelemetryCache, now: float) -> float:
    """MAVSDK calls the armed and flight-mode subscribers on every HEARTBEAT (measured: 4
    callbacks each in 4.2 s at 1 Hz), so their newest stamp is the last heartbeat."""
    stamps = [s.t_s for s in (cache.armed, cache.flight_mode) if s is not None]
    return now - max(stamps) if stamps else math.inf
