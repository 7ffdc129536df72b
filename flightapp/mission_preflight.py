"""The mission's checks before arming, the arming itself, and the switches out of OFFBOARD a
disarmed PX4 needs.

The judgements are pure (``flightapp.preflight``); this module does the I/O: it waits for the
vehicle's health, puts it in the mode it will arm in (ArduPilot: GUIDED, docs/FACTS.md §7),
reads (and with ``check --fix`` sets) the failsafe parameters, waits for a camera frame, and
refuses with ``PreflightError`` naming what was wrong. ``arm`` turns an arming the autopilot
refused into the same refusal (exit 4: nothing was armed), not into a handover.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from typing import Any

from flightapp import preflight
from flightapp.config import AppConfig, ControllerKind
from flightapp.errors import CommandFailed, FlightappError, PreflightError, WaitTimeout
from flightapp.landing_target import precland_audit
from flightapp.mission_io import CameraLike, Clock, VehicleLike

log = logging.getLogger("flightapp.mission")

DISARM_CONFIRM_S = 3.0
"""After our disarm, how long telemetry may take to show it."""
CAMERA_WAIT_FACTOR = 3
"""The camera must deliver a frame within this many ``safety.camera_timeout_s``."""
ARM_VERDICT_S = 2.5
"""After a failed arm, how long to wait for a heartbeat newer than the failure (they come at
1 Hz, docs/FACTS.md §3): only a fresh "disarmed" proves that nothing was armed."""
LAST_TEXTS = 3

EventLog = Callable[..., None]
"""``event(kind, **fields)``: one line in the flight's event log, stamped by the mission."""
Waiting = Callable[[str, float, Callable[[], str]], contextlib.AbstractAsyncContextManager[Any]]
"""``waiting(what, timeout_s, detail)``: shows a long wait to the operator while it lasts
(``Operator.waiting``: a bar on the terminal)."""


def no_waiting(what: str, timeout_s: float, detail: Callable[[], str]) -> Any:
    return contextlib.nullcontext()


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


async def leave_offboard_after_landing(
    vehicle: VehicleLike, event: EventLog, autopilot: str = "px4"
) -> None:
    """Disarmed on the deck in OFFBOARD, PX4 stays there and refuses the next arming
    (docs/FACTS.md §7): once the disarm shows in telemetry, switch to HOLD. Not on ArduPilot:
    its OFFBOARD is GUIDED, where it arms, and MAVSDK's hold there is BRAKE, where it does not."""
    if autopilot != "px4":
        return
    with contextlib.suppress(WaitTimeout):
        await vehicle.wait_until("disarmed", disarmed, DISARM_CONFIRM_S)
    if disarmed_in_offboard(vehicle.cache):
        await leave_offboard(vehicle, event, "landed: PX4 would stay in OFFBOARD, unable to arm")


def _said(cache: Any) -> str:
    texts = [s.value for s in list(cache.status_texts)[-LAST_TEXTS:]]
    return f"; the autopilot said: {' | '.join(texts)}" if texts else ""


async def arm(vehicle: VehicleLike, clock: Clock) -> None:
    """Arm; an arming the autopilot refused (its mode switch first, or the arm itself) raises
    ``PreflightError`` once a fresh heartbeat shows it disarmed: nothing was armed, so it is a
    refusal (exit 4), not a handover (exit 3). Armed after all, or no fresh heartbeat to tell:
    the error itself is raised, and the mission's safe state takes over."""
    try:
        await vehicle.arm()
    except CommandFailed as e:
        failed_t = clock.now()
        with contextlib.suppress(WaitTimeout):
            await vehicle.wait_until(
                "a heartbeat after the failed arm",
                lambda c: c.armed is not None and c.armed.t_s > failed_t,
                ARM_VERDICT_S,
            )
        c = vehicle.cache
        if c.armed is None or c.armed.t_s <= failed_t or c.armed.value:
            raise
        raise PreflightError(f"arming refused ({e}): nothing was armed{_said(c)}") from e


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
        waiting: Waiting = no_waiting,
    ) -> None:
        self.cfg, self.vehicle, self.camera, self.clock = cfg, vehicle, camera, clock
        self.event, self.camera_timeout_s, self.fix_params = event, camera_timeout_s, fix_params
        self.waiting = waiting

    async def run(self) -> None:
        await self._wait_ready_to_arm()
        await self._check_one_vehicle()
        await self._select_arming_mode()
        await self._audit_failsafes()
        if self.cfg.controller.kind == ControllerKind.LANDING_TARGET:
            await self._audit_precland()
        await self._wait_for_a_frame()
        cache = self.vehicle.cache
        if cache.armed is not None and cache.armed.value:
            raise PreflightError("the vehicle is already armed: refusing to take over a flight")

    async def _wait_ready_to_arm(self) -> None:
        """Wait for the health flags; a vehicle left disarmed in OFFBOARD (PX4 after a landing in
        offboard, docs/FACTS.md §7) is first switched to HOLD, or it could never arm."""
        v, timeout = self.vehicle, self.cfg.vehicle.health_timeout_s
        autopilot = self.cfg.vehicle.autopilot.value
        deadline = self.clock.now() + timeout
        left_offboard = autopilot != "px4"  # ArduPilot's OFFBOARD is GUIDED: it arms there

        def problems(texts: bool = True) -> str:
            return "; ".join(preflight.health_problems(v.cache, texts=texts, autopilot=autopilot))

        if preflight.healthy(v.cache):
            return
        async with self.waiting("vehicle health", timeout, lambda: problems(texts=False)):
            while not preflight.healthy(v.cache):
                if not left_offboard and disarmed_in_offboard(v.cache):
                    left_offboard = True
                    await leave_offboard(v, self.event, "disarmed in OFFBOARD before arming")
                if self.clock.now() >= deadline:
                    raise PreflightError(
                        f"vehicle health: not ready to arm within {timeout:g} s: {problems()}"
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

    async def _select_arming_mode(self) -> None:
        """The mode the vehicle will arm in, selected now so that ``check`` fails a vehicle
        that could not arm (ArduPilot: GUIDED; a copter left in BRAKE after a landing reports
        armable and then refuses, docs/FACTS.md §7). Refused: exit 4, naming why."""
        mode = self.vehicle.cache.flight_mode
        try:
            await self.vehicle.prepare_to_arm()
        except FlightappError as e:
            raise PreflightError(
                f"cannot arm: {e}; nothing was armed{_said(self.vehicle.cache)}"
            ) from e
        now = self.vehicle.cache.flight_mode
        if mode is not None and now is not None and now.value != mode.value:
            self.event("arming_mode", frm=mode.value, to=now.value)

    async def _audit_failsafes(self) -> None:
        """Read and judge the autopilot's failsafe parameters; refuse what would leave the
        vehicle hovering for ever or coming down blind over water if the app died; with
        ``fix_params`` first set the recommended values (ArduPilot: ``MAV_GCS_SYSID`` to the
        app's own system id, so that its GCS failsafe hears the app, docs/FACTS.md §7)."""
        v, autopilot = self.vehicle, self.cfg.vehicle.autopilot.value
        app_id = self.cfg.vehicle.system_id
        params = await v.read_failsafe_params()
        self.event("failsafe_params", **params)
        fixes = preflight.recommended_fixes(autopilot, params, app_id) if self.fix_params else {}
        if fixes:
            self.event("failsafe_fix", **fixes)
            for name, value in fixes.items():
                log.warning("setting %s = %s (was %s)", name, value, params.get(name))
                await v.set_param_int(name, value)
            params = await v.read_failsafe_params()
            self.event("failsafe_params", **params)
        audit = preflight.failsafe_audit(autopilot, params, app_id)
        for warning in audit.warnings:
            self.event("warning", text=warning)
        if autopilot == "ardupilot":
            for note in preflight.ardupilot_notes(params):
                log.info("%s", note)
                self.event("note", text=note)
        if not audit.ok:
            raise PreflightError("unsafe failsafe parameters: " + "; ".join(audit.refusals))

    async def _audit_precland(self) -> None:
        """``controller.kind: landing_target`` needs the autopilot's precision landing: ArduPilot
        PLND_ENABLED 1 and PLND_TYPE 1 (else LAND ignores the target), PX4 its PLD_* group."""
        autopilot = self.cfg.vehicle.autopilot.value
        params = await self.vehicle.read_precland_params()
        self.event("precland_params", **params)
        refusals, warnings = precland_audit(autopilot, params)
        for warning in warnings:
            self.event("warning", text=warning)
        if refusals:
            raise PreflightError("; ".join(refusals))

    async def _wait_for_a_frame(self) -> None:
        timeout = self.camera_timeout_s * CAMERA_WAIT_FACTOR
        deadline = self.clock.now() + timeout
        if self.camera.latest() is not None:
            return
        async with self.waiting("a camera frame", timeout, lambda: self.cfg.camera.source):
            while self.camera.latest() is None:
                if self.clock.now() > deadline:
                    raise PreflightError(
                        f"the camera delivered no frame ({self.cfg.camera.source})"
                    )
                await self.clock.sleep(0.05)
