"""The mission runner: an asyncio state machine from connection to a disarmed vehicle on the deck.

::

    PREFLIGHT ──all checks pass──► ARM ──► TAKEOFF ──at height──► OFFBOARD
        │ any check fails                                            │
        ▼                                                            ▼
    REFUSED (nothing armed)          ┌──────────── control loop (≥ 20 Hz) ─────────────┐
                                     │ ACQUIRE: no boat yet → expanding-square search   │
                                     │ TRACK: frame → detector → controller → descend   │
                                     │ every tick: safety supervisor → vehicle          │
                                     └───────┬──────────────────┬───────────────────────┘
                                     touchdown│                  │ supervisor: HOLD / RETURN / LAND
                                              ▼                  │ / RELEASE (pilot) / timeout
                                     TOUCHDOWN ─► DISARMED       ▼
                                                              ABORTED (safe) ─► wait disarmed

Only I/O is async: the vehicle, the camera and the detector's worker thread. The supervisor's
decision is applied every tick and cannot be bypassed; a separate watchdog replaces a stale
setpoint with a stop (MAVSDK resends the last setpoint forever).
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import logging
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from flightapp import preflight
from flightapp.config import AppConfig
from flightapp.errors import FlightappError, PreflightError, WaitTimeout
from flightapp.flightlog import FlightLog
from flightapp.mission_io import (
    CameraLike,
    Clock,
    DetectorLike,
    TickInputs,
    VehicleLike,
    propose,
    snapshot_of,
)
from flightapp.policy.interface import Controller
from flightapp.safety.supervisor import HANDOVER_MODES, Supervisor
from flightapp.safety.types import Phase as SafetyPhase
from flightapp.safety.types import SafetyAction, SafetyDecision, VelocitySetpoint
from flightapp.search import ExpandingSquare

log = logging.getLogger("flightapp.mission")

SAFE_STATE_TIMEOUT_S = 10.0
"""Ctrl-C/SIGTERM: how long the shielded hand-over to the autopilot may take."""
HANDOVER_CONFIRM_S = 5.0
"""Shutdown: how long to wait for the handover's mode to show in telemetry (within
``SAFE_STATE_TIMEOUT_S``)."""
DISARM_CONFIRM_S = 3.0
"""After our disarm, how long telemetry may take to show it."""
ABORT_WAIT_S = 300.0
"""After an abort, how long to watch the autopilot's return/land before giving up watching."""


Offload = Callable[..., Awaitable[Any]]


class Phase(enum.StrEnum):
    PREFLIGHT = "preflight"
    ARM = "arm"
    TAKEOFF = "takeoff"
    ACQUIRE = "acquire"
    TRACK = "track"
    TOUCHDOWN = "touchdown"
    DISARMED = "disarmed"
    ABORTED = "aborted"


SAFETY_PHASE = {
    Phase.PREFLIGHT: SafetyPhase.GROUND,
    Phase.ARM: SafetyPhase.GROUND,
    Phase.TAKEOFF: SafetyPhase.TAKEOFF,
    Phase.ACQUIRE: SafetyPhase.ACQUIRE,
    Phase.TRACK: SafetyPhase.DESCEND,
    Phase.TOUCHDOWN: SafetyPhase.TOUCHDOWN,
    Phase.DISARMED: SafetyPhase.GROUND,
    Phase.ABORTED: SafetyPhase.GROUND,
}
"""The supervisor's view of where the mission is (which of its rules apply)."""


class Outcome(enum.StrEnum):
    LANDED = "landed"
    ABORTED = "aborted_safe"
    REFUSED = "refused"
    """Preflight failed: nothing was armed."""
    ERROR = "error"


@dataclass
class MissionResult:
    outcome: Outcome
    reason: str
    attempts: int = 0
    duration_s: float = 0.0
    phases: list[str] = field(default_factory=list)


class Mission:
    def __init__(
        self,
        cfg: AppConfig,
        vehicle: VehicleLike,
        camera: CameraLike,
        detector: DetectorLike,
        controller: Controller,
        supervisor: Supervisor,
        flog: FlightLog,
        clock: Clock,
        offload: Offload | None = None,
    ) -> None:
        """``offload`` runs the detector off the event loop (a worker thread by default; tests
        on a virtual clock run it inline so that time cannot pass while it works)."""
        self.cfg, self.vehicle, self.camera = cfg, vehicle, camera
        self.detector, self.controller, self.supervisor = detector, controller, supervisor
        self.flog, self.clock = flog, clock
        self.safety = supervisor.config
        self._offload: Offload = offload or asyncio.to_thread
        self.phase = Phase.PREFLIGHT
        self.result = MissionResult(Outcome.ERROR, "not run")
        self._t0 = clock.now()
        self._home_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
        """The local position where the vehicle armed: positions and heights are from here."""
        self._last_frame_seq = -1
        self._detection: Any = None
        self._detection_t: float | None = None
        self._detection_seq: int | None = None
        self._loop_t = math.nan
        """When this control-loop iteration began (tick intervals: the control rate)."""
        self._tick_record: dict[str, Any] | None = None
        self._sent_t: float | None = None
        """When this tick's setpoint send returned (None: nothing sent)."""
        self._search: ExpandingSquare | None = None
        self._handed_over: SafetyAction | None = None
        self._handover_reason = ""
        self._handover_t = math.inf
        self._expected_mode = "OFFBOARD"
        self.fix_params = False
        """``flightapp check --fix``: set the recommended failsafe parameters before judging."""

    # -- phases -------------------------------------------------------------------------------
    def _enter(self, phase: Phase, reason: str) -> None:
        self.flog.event(
            self.clock.now() - self._t0,
            "phase",
            frm=self.phase.value,
            to=phase.value,
            reason=reason,
        )
        self.phase = phase
        self.result.phases.append(phase.value)

    async def run(self) -> MissionResult:
        try:
            await self._preflight()
            await self._arm_and_take_off()
            await self.vehicle.start_offboard()
            self._enter(Phase.ACQUIRE, "offboard confirmed")
            async with self._setpoint_watchdog():
                await self._control_loop()
        except PreflightError as e:
            self._finish(Outcome.REFUSED, str(e))
        except asyncio.CancelledError:
            await self._shielded_safe_state("stopped by signal")
            self._finish(Outcome.ABORTED, "stopped by signal")
            raise
        except Exception as e:  # whatever broke, the vehicle is left safe
            what = str(e) if isinstance(e, FlightappError) else f"{type(e).__name__}: {e}"
            if isinstance(e, FlightappError):
                log.error("mission error: %s", what)
            else:
                log.exception("unexpected error in the mission")
            await self._shielded_safe_state(what)
            self._finish(Outcome.ERROR if self.phase == Phase.PREFLIGHT else Outcome.ABORTED, what)
        return self.result

    async def preflight_only(self) -> None:
        """``flightapp check``: every check up to arming; raises ``PreflightError``."""
        await self._preflight()
        self.flog.event(self.clock.now() - self._t0, "check", result="passed")

    def _finish(self, outcome: Outcome, reason: str) -> None:
        self.result.outcome, self.result.reason = outcome, reason
        self.result.attempts = self.supervisor.attempt
        self.result.duration_s = self.clock.now() - self._t0
        self.flog.event(self.result.duration_s, "result", outcome=outcome.value, reason=reason)

    async def _preflight(self) -> None:
        await self._wait_ready_to_arm()
        await self._check_one_vehicle()
        await self._audit_failsafes()
        c = self.cfg
        deadline = self.clock.now() + self.safety.camera_timeout_s * 3
        while self.camera.latest() is None:
            if self.clock.now() > deadline:
                raise PreflightError(f"the camera delivered no frame ({c.camera.source})")
            await self.clock.sleep(0.05)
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
            if not left_offboard and _disarmed_in_offboard(v.cache):
                left_offboard = True
                await self._leave_offboard("disarmed in OFFBOARD before arming")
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

    async def _leave_offboard(self, why: str) -> None:
        """Switch a disarmed vehicle out of OFFBOARD to HOLD (logged; a refusal is logged too)."""
        self.flog.event(self.clock.now() - self._t0, "leave_offboard", reason=why)
        try:
            await self.vehicle.hold()
        except FlightappError as e:
            self.flog.event(self.clock.now() - self._t0, "warning", text=f"HOLD refused: {e}")

    async def _leave_offboard_after_landing(self) -> None:
        """Disarmed on the deck in OFFBOARD, PX4 stays there and refuses the next arming
        (docs/FACTS.md §7): once the disarm shows in telemetry, switch to HOLD."""
        with contextlib.suppress(WaitTimeout):
            await self.vehicle.wait_until("disarmed", _disarmed, DISARM_CONFIRM_S)
        if _disarmed_in_offboard(self.vehicle.cache):
            await self._leave_offboard("landed: PX4 would stay in OFFBOARD, unable to arm")

    async def _audit_failsafes(self) -> None:
        """Read and judge the autopilot's failsafe parameters; refuse what would come down
        blind over water; with ``fix_params`` first set the recommended values."""
        v, autopilot = self.vehicle, self.cfg.vehicle.autopilot.value
        params = await v.read_failsafe_params()
        self.flog.event(self.clock.now() - self._t0, "failsafe_params", **params)
        fixes = preflight.recommended_fixes(autopilot, params) if self.fix_params else {}
        if fixes:
            self.flog.event(self.clock.now() - self._t0, "failsafe_fix", **fixes)
            for name, value in fixes.items():
                log.warning("setting %s = %s (was %s)", name, value, params.get(name))
                await v.set_param_int(name, value)
            params = await v.read_failsafe_params()
            self.flog.event(self.clock.now() - self._t0, "failsafe_params", **params)
        audit = preflight.failsafe_audit(autopilot, params)
        for warning in audit.warnings:
            self.flog.event(self.clock.now() - self._t0, "warning", text=warning)
        if not audit.ok:
            raise PreflightError("unsafe failsafe parameters: " + "; ".join(audit.refusals))

    async def _arm_and_take_off(self) -> None:
        self._enter(Phase.ARM, "preflight passed")
        await self.vehicle.arm()
        pos = self.vehicle.cache.position
        if pos is not None:
            self._home_ned = (pos.value.north_m, pos.value.east_m, pos.value.down_m)
        self._enter(Phase.TAKEOFF, "armed")
        alt = self.cfg.mission.takeoff_alt_m
        await self.vehicle.takeoff(alt)
        # Height above home from the local position (EKF down), not the relative altitude:
        # PX4's is off by up to 1.7 m for minutes after start (docs/FACTS.md §7).
        home_down = self._home_ned[2]
        await self.vehicle.wait_until(
            f"take-off to {alt:g} m",
            lambda c: bool(c.position and home_down - c.position.value.down_m >= alt - 0.5),
            60.0,
        )

    # -- the control loop -----------------------------------------------------------------------
    async def _control_loop(self) -> None:
        """Tick until the supervisor says the flight is over (DISARM, RELEASE) or, after a
        handover to the autopilot, until the vehicle is disarmed. After a handover the
        supervisor is still consulted every tick: it may escalate HOLD → RETURN → LAND."""
        period = 1.0 / self.cfg.mission.control_rate_hz
        self.supervisor.start_flight_timer(self.cfg.mission.flight_timeout_s)
        next_t = self.clock.now()
        while True:
            now = self._loop_t = self.clock.now()
            try:
                decision = await self._tick(now)
            except (FlightappError, asyncio.CancelledError):
                raise
            except Exception as e:  # a broken part is an input to the supervisor
                log.exception("fault in a control tick")
                decision = self.supervisor.on_fault(f"{type(e).__name__}: {e}")
                self.flog.event(now - self._t0, "fault", error=f"{type(e).__name__}: {e}")
            self._sent_t = None
            try:
                done = await self._apply(decision, now)
            finally:
                self._write_tick()  # after the send, so the record has the time it went out
            if done:
                return
            if self._handed_over is not None and _disarmed(self.vehicle.cache):
                self._finish(Outcome.ABORTED, self._handover_reason)
                return
            if now - self._handover_t > ABORT_WAIT_S:
                self._finish(
                    Outcome.ERROR,
                    f"{self._handover_reason}; the vehicle did not land within {ABORT_WAIT_S:g} s",
                )
                return
            next_t += period
            await self.clock.sleep(max(0.0, next_t - self.clock.now()))

    async def _tick(self, now: float) -> SafetyDecision:
        cfg = self.cfg
        await self._update_detection(now)
        # The detector took time and telemetry kept arriving: stamp the snapshot after it, or
        # fresh telemetry would look as if it came from the future.
        now = self.clock.now()
        cache = self.vehicle.cache
        snap = snapshot_of(cache, now, self._home_ned)
        det_age = None if self._detection_t is None else now - self._detection_t
        fresh = det_age is not None and det_age <= self.safety.max_frame_age_s
        if fresh and self.phase == Phase.ACQUIRE:
            self._enter(Phase.TRACK, "boat in view")
        inputs = TickInputs(self._detection if fresh else None, snap, cfg, self.safety)
        proposal = None
        if self._handed_over is None:
            proposal = propose(inputs, self.controller, self._search_velocity(snap))
        frame = self.camera.latest()
        frame_age = None if frame is None else now - frame.capture_monotonic_s
        decision = self.supervisor.decide(
            snap,
            proposal,
            det_age,
            frame_age,
            self._expected_mode,
            SAFETY_PHASE[self.phase],
            self._detection if fresh else None,
        )
        if snap.landed and self.phase == Phase.TRACK:
            self._enter(Phase.TOUCHDOWN, "the autopilot reports landed")
        self._log_tick(now, snap, proposal, decision)
        return decision

    async def _update_detection(self, now: float) -> None:
        frame = self.camera.latest()
        if frame is None or frame.seq == self._last_frame_seq:
            return
        self._last_frame_seq = frame.seq
        # The detector is plain synchronous code; a worker thread keeps the loop responsive.
        det = await self._offload(self.detector.detect, frame.image)
        if det is not None:
            self._detection, self._detection_t = det, frame.capture_monotonic_s
            self._detection_seq = frame.seq

    def _search_velocity(self, snap: Any) -> tuple[float, float] | None:
        if self.phase != Phase.ACQUIRE:
            return None
        if self._search is None:
            m = self.cfg.mission
            self._search = ExpandingSquare(
                (snap.position_ned_m[0], snap.position_ned_m[1]),
                leg_m=m.search_leg_m,
                speed_m_s=m.search_speed_m_s,
            )
        return self._search.velocity_ne((snap.position_ned_m[0], snap.position_ned_m[1]))

    async def _apply(self, d: SafetyDecision, now: float) -> bool:
        """Carry out the supervisor's decision; True when the mission is over."""
        a = d.action
        if a.commands_offboard:
            assert d.setpoint is not None
            await self._send(d.setpoint, now)
            return False
        if a == SafetyAction.RELEASE:
            if self._handed_over is None:  # anything MAVSDK still resends is then a stop
                await self._send(VelocitySetpoint.zero(), now)
            self._enter(Phase.ABORTED, d.reason)
            self._finish(Outcome.ABORTED, d.reason)
            return True
        if a == SafetyAction.DISARM:
            if not _disarmed(self.vehicle.cache):
                await self.vehicle.disarm()
            await self._leave_offboard_after_landing()
            landed_here = self._handed_over is None
            reason = d.reason if landed_here else self._handover_reason
            conflicts = self.vehicle.cache.conflict_total
            if landed_here and conflicts:  # a landing we cannot vouch for is not claimed
                landed_here = False
                reason = f"{d.reason}, but {conflicts} telemetry conflicts this flight"
            self._enter(Phase.DISARMED, d.reason)
            self._finish(Outcome.LANDED if landed_here else Outcome.ABORTED, reason)
            return True
        if a != self._handed_over:  # a first handover, or an escalation (HOLD → RETURN → LAND)
            if self._handed_over is None:
                self._enter(Phase.ABORTED, d.reason)
                self._handover_t = now
            self.flog.event(now - self._t0, "handover", action=a.value, reason=d.reason)
            self._handed_over, self._handover_reason = a, d.reason
            self._expected_mode = HANDOVER_MODES[a]
            await self._hand_over(a)
        return False

    async def _send(self, sp: VelocitySetpoint, now: float) -> None:
        await self.vehicle.send_velocity(sp)
        self._sent_t = self.clock.now()

    async def _hand_over(self, action: SafetyAction) -> None:
        """Give the vehicle to the autopilot. A zero setpoint goes first (MAVSDK would keep
        resending the last one); a refused RETURN or LAND falls back to HOLD, but not while the
        link is lost: then the command was not refused but undelivered, and a HOLD sent into
        the same link would arrive, if ever, after the autopilot's own link-loss failsafe has
        acted, and override its RETURN with a hover (seen against the stub: RTL → HOLD, then
        the app exited)."""
        v = self.vehicle
        with contextlib.suppress(FlightappError, ValueError):
            await v.send_velocity(VelocitySetpoint.zero())
        try:
            if action == SafetyAction.LAND:
                await v.land()
            elif action == SafetyAction.RETURN:
                await v.return_to_launch()
            else:
                await v.stop_offboard()  # HOLD
        except FlightappError as e:
            if action == SafetyAction.HOLD:
                raise
            self.flog.event(
                self.clock.now() - self._t0, "handover_refused", action=action.value, error=str(e)
            )
            if self._link_lost():
                self.flog.event(
                    self.clock.now() - self._t0,
                    "handover_fallback_skipped",
                    action=action.value,
                    reason="link lost: the autopilot's own failsafe has the vehicle",
                )
                return
            await v.stop_offboard()

    def _link_lost(self) -> bool:
        """The supervisor's link-loss rule on the telemetry as it is now."""
        return self.supervisor.link_lost(
            snapshot_of(self.vehicle.cache, self.clock.now(), self._home_ned)
        )

    async def _shielded_safe_state(self, reason: str) -> None:
        """Ctrl-C / SIGTERM / an error: the supervisor's safe state, carried out under a shield
        and a timeout so the cancellation that brought us here cannot cut it short."""
        if self.phase in (Phase.PREFLIGHT, Phase.ARM, Phase.DISARMED):
            return
        decision = self.supervisor.on_shutdown()
        self.flog.event(
            self.clock.now() - self._t0, "safe_state", action=decision.action.value, reason=reason
        )
        task = asyncio.ensure_future(self._carry_out_shutdown(decision))
        with contextlib.suppress(Exception, asyncio.CancelledError):
            await asyncio.wait_for(asyncio.shield(task), SAFE_STATE_TIMEOUT_S)

    async def _carry_out_shutdown(self, d: SafetyDecision) -> None:
        if d.action == SafetyAction.RELEASE:
            return  # the pilot has it: a mode change now would take it back from them
        if d.action == SafetyAction.DISARM:
            if not _disarmed(self.vehicle.cache):
                await self.vehicle.disarm()
            return
        if d.action.hands_over and d.action != self._handed_over:
            await self._hand_over(d.action)
            # Confirmed in telemetry, not only sent: the process must not end (and take MAVSDK
            # with it) while the command is still on its way.
            wanted = HANDOVER_MODES[d.action]
            with contextlib.suppress(WaitTimeout):
                await self.vehicle.wait_until(
                    f"{wanted} after the shutdown handover",
                    lambda c: bool(c.flight_mode and c.flight_mode.value == wanted),
                    HANDOVER_CONFIRM_S,
                )
            mode = self.vehicle.cache.flight_mode
            self.flog.event(
                self.clock.now() - self._t0,
                "safe_state_confirmed"
                if mode and mode.value == wanted
                else "safe_state_unconfirmed",
                action=d.action.value,
                mode=mode.value if mode else None,
            )

    @contextlib.asynccontextmanager
    async def _setpoint_watchdog(self) -> Any:
        """The supervisor's stall check, polled on its own timer: MAVSDK resends the last
        setpoint forever, so a stalled loop must be replaced by a stop at once."""
        period = self.supervisor.config.setpoint_timeout_s / 3

        async def watch() -> None:
            while True:
                await self.clock.sleep(period)
                d = self.supervisor.setpoint_watchdog()
                if d is not None and d.setpoint is not None and self._handed_over is None:
                    log.warning("control loop stalled: %s", d.reason)
                    self.flog.event(self.clock.now() - self._t0, "watchdog", reason=d.reason)
                    await self.vehicle.send_velocity(d.setpoint)

        task = asyncio.create_task(watch(), name="setpoint-watchdog")
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    def _log_tick(
        self, now: float, snap: Any, proposal: VelocitySetpoint | None, d: SafetyDecision
    ) -> None:
        """Build this tick's record; ``_write_tick`` adds the send time and writes it.

        Times for latency: ``loop_t`` (the iteration began), ``t`` (after the detector),
        ``det_capture_t`` (capture of the frame the detection came from, ``det_seq``) and
        ``sent_t`` (the setpoint send returned), all seconds on the mission's clock from its
        start; frame-to-setpoint latency is ``sent_t - det_capture_t`` on the first tick that
        uses a new ``det_seq``."""
        det = self._detection
        t0 = self._t0
        self._tick_record = {
            "t": round(now - t0, 3),
            "loop_t": round(self._loop_t - t0, 5),
            "phase": self.phase.value,
            "ned": list(snap.position_ned_m),
            "height_m": snap.height_m,
            "mode": snap.flight_mode,
            "det": None if det is None else [det.dx_px, det.dy_px, det.confidence],
            "det_age_s": None if self._detection_t is None else now - self._detection_t,
            "det_seq": self._detection_seq,
            "det_capture_t": (
                None if self._detection_t is None else round(self._detection_t - t0, 5)
            ),
            "proposal": _sp_list(proposal),
            "action": d.action.value,
            "rule": d.rule,
            "reason": d.reason,
            "setpoint": _sp_list(d.setpoint),
        }

    def _write_tick(self) -> None:
        record, self._tick_record = self._tick_record, None
        if record is None:
            return
        record["sent_t"] = None if self._sent_t is None else round(self._sent_t - self._t0, 5)
        self.flog.tick(record)


def _sp_list(sp: VelocitySetpoint | None) -> list[float | None] | None:
    if sp is None:
        return None
    return [round(sp.north_m_s, 3), round(sp.east_m_s, 3), round(sp.down_m_s, 3), sp.yaw_deg]


def _disarmed_in_offboard(c: Any) -> bool:
    return _disarmed(c) and bool(c.flight_mode and c.flight_mode.value == "OFFBOARD")


def _disarmed(c: Any) -> bool:
    return bool(c.armed is not None and not c.armed.value)
