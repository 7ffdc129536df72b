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
setpoint with a stop (MAVSDK resends the last setpoint forever). This file has the phases up to
offboard and the safe state on a signal or an error; the loop's ticks are ``mission_loop``. The
checks before arming are in ``mission_preflight``, the camera and detector in ``frame_intake``,
the search and the controllers' proposals in ``steering``, the handovers, the safe state and the
stall watchdog in ``handover``, the per-tick record in ``ticklog``, what the operator is told
(STATUSTEXT, the terminal line) in ``operator``; the phases and outcomes are ``mission_types``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from flightapp.config import AppConfig, ControllerKind
from flightapp.errors import FlightappError, PreflightError
from flightapp.flightlog import FlightLog
from flightapp.frame_intake import Offload
from flightapp.handover import Handover
from flightapp.mission_io import (
    CameraLike,
    Clock,
    DetectorLike,
    VehicleLike,
    snapshot_of,
)
from flightapp.mission_loop import ControlLoop
from flightapp.mission_precland import PrecisionLanding
from flightapp.mission_preflight import Preflight, arm
from flightapp.mission_types import MissionResult, Outcome, Phase
from flightapp.operator_link import Operator
from flightapp.policy.interface import Controller
from flightapp.policy.track import TargetTracker
from flightapp.safety.supervisor import Supervisor
from flightapp.telemetry import TelemetryCache

if TYPE_CHECKING:
    from flightapp.video_stream import VideoStream

__all__ = ["Mission", "MissionResult", "Outcome", "Phase"]

log = logging.getLogger("flightapp.mission")


class Mission:
    def __init__(
        self,
        cfg: AppConfig,
        vehicle: VehicleLike,
        camera: CameraLike,
        detector: DetectorLike,
        controller: Controller | TargetTracker,
        supervisor: Supervisor,
        flog: FlightLog,
        clock: Clock,
        offload: Offload | None = None,
        operator: Operator | None = None,
        video: VideoStream | None = None,
    ) -> None:
        """``offload`` runs the detector off the event loop (a worker thread by default; tests
        on a virtual clock run it inline so that time cannot pass while it works);
        ``operator`` hears the events and ticks (STATUSTEXT, the terminal line); ``video`` is
        handed each tick's view (the operator's annotated video; it never waits)."""
        self.cfg, self.vehicle, self.camera = cfg, vehicle, camera
        self.detector, self.controller, self.supervisor = detector, controller, supervisor
        self.flog, self.clock = flog, clock
        self.safety = supervisor.config
        self.operator = operator
        self.video = video
        self.phase = Phase.PREFLIGHT
        self.result = MissionResult(Outcome.ERROR, "not run")
        self.t0 = clock.now()
        self.home_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
        """The local position where the vehicle armed: positions and heights are from here."""
        self.handover = Handover(vehicle, supervisor, self.event, self._link_lost)
        self.safe_state_started = False
        """The shutdown's safe state has begun (a further stop signal must not interrupt it)."""
        self.fix_params = False
        """``flightapp check --fix``: set the recommended failsafe parameters before judging."""
        self.precland: PrecisionLanding | None = None
        """``controller.kind: landing_target``: the autopilot's precision landing, fed by us."""
        if cfg.controller.kind == ControllerKind.LANDING_TARGET:
            self.precland = PrecisionLanding(vehicle, self.event)
        self._loop = ControlLoop(self, offload or asyncio.to_thread)

    # -- phases -------------------------------------------------------------------------------
    def event(self, kind: str, **fields: Any) -> None:
        self.flog.event(self.clock.now() - self.t0, kind, **fields)
        if self.operator is not None:
            self.operator.event(kind, fields)

    def enter(self, phase: Phase, reason: str) -> None:
        self.event("phase", frm=self.phase.value, to=phase.value, reason=reason)
        self.phase = phase
        self.result.phases.append(phase.value)

    async def run(self) -> MissionResult:
        try:
            await self._preflight()
            await self._arm_and_take_off()
            await self.vehicle.start_offboard()
            self.enter(Phase.ACQUIRE, "offboard confirmed")
            async with self.handover.setpoint_watchdog(self.clock):
                await self._loop.run()
        except PreflightError as e:
            self.finish(Outcome.REFUSED, str(e))
        except asyncio.CancelledError:
            await self._shielded_safe_state("stopped by signal")
            self.finish(Outcome.ABORTED, "stopped by signal")
            raise
        except Exception as e:  # whatever broke, the vehicle is left safe
            what = str(e) if isinstance(e, FlightappError) else f"{type(e).__name__}: {e}"
            if isinstance(e, FlightappError):
                log.error("mission error: %s", what)
            else:
                log.exception("unexpected error in the mission")
            await self._shielded_safe_state(what)
            self.finish(Outcome.ERROR if self.phase == Phase.PREFLIGHT else Outcome.ABORTED, what)
        return self.result

    async def preflight_only(self) -> None:
        """``flightapp check``: every check up to arming; raises ``PreflightError``."""
        try:
            await self._preflight()
        except PreflightError as e:
            if self.operator is not None:
                self.operator.event("result", {"outcome": Outcome.REFUSED.value, "reason": str(e)})
            raise
        self.event("check", result="passed")

    async def _preflight(self) -> None:
        await Preflight(
            self.cfg,
            self.vehicle,
            self.camera,
            self.clock,
            self.event,
            self.safety.camera_timeout_s,
            self.fix_params,
            self.waiting,
        ).run()

    def waiting(
        self, what: str, timeout_s: float, detail: Callable[[], str]
    ) -> contextlib.AbstractAsyncContextManager[Any]:
        """A long wait shown to the operator while it lasts (``Operator.waiting``)."""
        if self.operator is None:
            return contextlib.nullcontext()
        return self.operator.waiting(what, timeout_s, detail)

    def finish(self, outcome: Outcome, reason: str) -> None:
        self.result.outcome, self.result.reason = outcome, reason
        self.result.attempts = self.supervisor.attempt
        self.result.duration_s = self.clock.now() - self.t0
        self.result.telemetry_conflicts = self.vehicle.cache.conflict_total
        self.flog.event(self.result.duration_s, "result", outcome=outcome.value, reason=reason)
        if self.operator is not None:
            self.operator.event("result", {"outcome": outcome.value, "reason": reason})

    async def _arm_and_take_off(self) -> None:
        self.enter(Phase.ARM, "preflight passed")
        await arm(self.vehicle, self.clock)  # refused: PreflightError (nothing was armed)
        pos = self.vehicle.cache.position
        if pos is not None:
            self.home_ned = (pos.value.north_m, pos.value.east_m, pos.value.down_m)
        self.enter(Phase.TAKEOFF, "armed")
        alt = self.cfg.mission.takeoff_alt_m
        await self.vehicle.takeoff(alt)
        # Height above home from the local position (EKF down), not the relative altitude:
        # PX4's is off by up to 1.7 m for minutes after start (docs/FACTS.md §7).
        home_down = self.home_ned[2]
        what, timeout_s = f"take-off to {alt:g} m", 60.0

        def at_height(c: TelemetryCache) -> bool:
            return bool(c.position and home_down - c.position.value.down_m >= alt - 0.5)

        def height() -> str:
            pos = self.vehicle.cache.position
            return "" if pos is None else f"at {home_down - pos.value.down_m:.1f} m"

        async with self.waiting(what, timeout_s, height):
            if self._loop.watches_takeoff:  # the estimator already follows the boat in the climb
                await self._loop.watch_takeoff(what, at_height, timeout_s)
            else:
                await self.vehicle.wait_until(what, at_height, timeout_s)

    def _link_lost(self) -> bool:
        """The supervisor's link-loss rule on the telemetry as it is now."""
        return self.supervisor.link_lost(
            snapshot_of(self.vehicle.cache, self.clock.now(), self.home_ned)
        )

    async def _shielded_safe_state(self, reason: str) -> None:
        """Ctrl-C / SIGTERM / an error: the supervisor's safe state (``Handover``); nothing to
        do before take-off or once disarmed."""
        self.safe_state_started = True
        if self.phase in (Phase.PREFLIGHT, Phase.ARM, Phase.DISARMED):
            return
        await self.handover.shielded_safe_state(reason)
