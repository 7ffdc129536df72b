"""The mission's checks before arming, and the two switches out of OFFBOARD a disarmed PX4 needs.

The judgements are pure (``flightapp.preflight``); this module does the I/O: it waits for the
vehicle's health, reads (and with ``check --fix`` sets) the failsafe parameters, waits for a
camera frame, and refuses with ``PreflightError`` naming what was wrong.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from typing import Any

from flightapp import preflight
from flightapp.config import AppConfig
from flightapp.errors import FlightappError, PreflightError, WaitTimeout
from flightapp.mission_io import CameraLike, Clock, VehicleLike

log = logging.getLogger("flightapp.mission")

DISARM_CONFIRM_S = 3.0
"""After our disarm, how long telemetry may take to show it."""
CAMERA_WAIT_FACTOR = 3
"""The camera must deliver a frame within this many ``safety.camera_timeout_s``."""

EventLog = Callable[..., None]
"""``event(kind, **fields)``: one line in the flight's event log, stamped by the mission."""


def disarmed(c: Any) -> bool:
    return bool(c.armed is not None and not c.armed.value)


def disarmed_in_offboard(c: Any) -> bool:
    return disarmed(c) and bool(c.flight_mode and c.flight_mode.value == "OFFBOARD")


async def leave_offboard(vehicle: VehicleLike, event: EventLog, why: str) -> None:
    """Switch a disarmed vehicle out of OFFBOARD to HOLD (logged; a refusal is logged too)."""
    event("leave_offboard", reason=why)
    try:
        await vehicle.hold()
    except FlightappError as e:
        event("warning", text=f"HOLD refused: {e}")


async def leave_offboard_after_landing(vehicle: VehicleLike, event: EventLog) -> None:
    """Disarmed on the deck in OFFBOARD, PX4 stays there and refuses the next arming
    (docs/FACTS.md §7): once the disarm shows in telemetry, switch to HOLD."""
    with contextlib.suppress(WaitTimeout):
        await vehicle.wait_until("disarmed", disarmed, DISARM_CONFIRM_S)
    if disarmed_in_offboard(vehicle.cache):
        await leave_offboard(vehicle, event, "landed: PX4 would stay in OFFBOARD, unable to arm")


class Preflight:
    """Every check up to arming; ``await run()`` raises ``PreflightError`` or returns."""

    def __init__(
        self,
        cfg: AppConfig,
        vehicle: VehicleLike,
        camera: CameraLike,
        clock: Clock,
        event: EventLog,
        camera_timeout_s: float,
        fix_params: bool = False,
    ) -> None:
        self.cfg, self.vehicle, self.camera, self.clock = cfg, vehicle, camera, clock
        self.event, self.camera_timeout_s, self.fix_params = event, camera_timeout_s, fix_params

    async def run(self) -> None:
        await self._wait_ready_to_arm()
        await self._check_one_vehicle()
        await self._audit_failsafes()
        await self._wait_for_a_frame()
        cache = self.vehicle.cache
        if cache.armed is not None and cache.armed.value:
            raise PreflightError("the vehicle is already armed: refusing to take over a flight")

    async def _wait_ready_to_arm(self) -> None:
        """Wait for the health flags; a vehicle left disarmed in OFFBOARD (PX4 after a landing in
        offboard, docs/FACTS.md §7) is first switched to HOLD, or it could never arm."""
        v, timeout = self.vehicle, self.cfg.vehicle.health_timeout_s
        deadline = self.clock.now() + timeout
        left_offboard = False
        while not preflight.healthy(v.cache):
            if not left_offboard and disarmed_in_offboard(v.cache):
                left_offboard = True
                await leave_offboard(v, self.event, "disarmed in OFFBOARD before arming")
            if self.clock.now() >= deadline:
                problems = "; ".join(preflight.health_problems(v.cache))
                raise PreflightError(
                    f"vehicle health: not ready to arm within {timeout:g} s: {problems}"
                )
            await self.clock.sleep(0.05)

    async def _check_one_vehicle(self) -> None:
        """Refuse an ambiguous link: several autopilots and none chosen, or telemetry that two
        vehicles with one system id would send (MAVSDK merges them into one)."""
        conflict = self.vehicle.cache.recent_conflict(self.clock.now())
        if conflict is not None:
            raise PreflightError(
                f"conflicting telemetry ({conflict}): two vehicles with the same system id?"
            )
        ids = await self.vehicle.autopilot_ids()
        if len(ids) > 1 and self.cfg.vehicle.target_system_id is None:
            raise PreflightError(
                f"autopilots with system ids {ids} on the link: set vehicle.target_system_id"
            )

    async def _audit_failsafes(self) -> None:
        """Read and judge the autopilot's failsafe parameters; refuse what would come down
        blind over water; with ``fix_params`` first set the recommended values."""
        v, autopilot = self.vehicle, self.cfg.vehicle.autopilot.value
        params = await v.read_failsafe_params()
        self.event("failsafe_params", **params)
        fixes = preflight.recommended_fixes(autopilot, params) if self.fix_params else {}
        if fixes:
            self.event("failsafe_fix", **fixes)
            for name, value in fixes.items():
                log.warning("setting %s = %s (was %s)", name, value, params.get(name))
                await v.set_param_int(name, value)
            params = await v.read_failsafe_params()
            self.event("failsafe_params", **params)
        audit = preflight.failsafe_audit(autopilot, params)
        for warning in audit.warnings:
            self.event("warning", text=warning)
        if not audit.ok:
            raise PreflightError("unsafe failsafe parameters: " + "; ".join(audit.refusals))

    async def _wait_for_a_frame(self) -> None:
        deadline = self.clock.now() + self.camera_timeout_s * CAMERA_WAIT_FACTOR
        while self.camera.latest() is None:
            if self.clock.now() > deadline:
                raise PreflightError(f"the camera delivered no frame ({self.cfg.camera.source})")
            await self.clock.sleep(0.05)
