"""Giving the vehicle to the autopilot (HOLD, RETURN, LAND), and the safe state on a signal or an
error. The supervisor decides; this carries it out and remembers what was handed over.

- A zero setpoint goes first (MAVSDK would keep resending the last one), but only while the
  vehicle shows OFFBOARD (or nothing yet): in any other mode MAVSDK has stopped its stream, and
  a setpoint would put PX4 back in OFFBOARD out of its own failsafe's mode (a mode fallback,
  docs/FACTS.md §7).
- A refused RETURN or LAND falls back to HOLD, but not while the link is lost: then the command
  was not refused but undelivered, and a HOLD sent into the same link would arrive, if ever,
  after the autopilot's own link-loss failsafe has acted, and override its RETURN with a hover
  (seen against the stub: RTL → HOLD, then the app exited). Nor when the vehicle already shows
  HOLD, RETURN or LAND: the autopilot's own failsafe has it (an uplink fault shows no link loss).
- A handover whose mode the vehicle already shows still sends its command; no answer to it
  is not an error (the vehicle is where the handover wants it).
- A handover lost in a link fault, replaced by a weaker one of the autopilot's own failsafe
  (our LAND, its HOLD), is sent again once the link is back, every ``RESEND_S`` while the
  vehicle still shows the failsafe's mode, OFFBOARD (back on MAVSDK's stream of our zero), or an
  earlier handover of ours (an escalation refused) (``Supervisor.handover_undelivered``), at
  most ``RESEND_MAX`` times for each handover. A HOLD refused while the vehicle shows the
  autopilot's own mode, or without a position estimate, is logged, not an error.
- The shutdown's safe state runs shielded, under a timeout, and waits until the mode shows in
  telemetry: the process must not end (taking MAVSDK with it) while the command is on its way.
- While the app still commands, a stalled control loop is replaced by a stop on a timer of its
  own (``setpoint_watchdog``): MAVSDK resends the last setpoint forever.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import AsyncIterator, Callable

from flightapp.errors import FlightappError, WaitTimeout
from flightapp.mission_io import Clock, VehicleLike
from flightapp.mission_preflight import EventLog, disarmed
from flightapp.safety.supervisor import Supervisor
from flightapp.safety.types import (
    HANDOVER_MODES,
    MODE_ACTIONS,
    SafetyAction,
    SafetyDecision,
    VelocitySetpoint,
)

log = logging.getLogger("flightapp.mission")

SAFE_STATE_TIMEOUT_S = 10.0
"""Ctrl-C/SIGTERM: how long the shielded hand-over to the autopilot may take."""
RESEND_S = 2.0
"""How often an undelivered handover is sent again (a command's ACK takes well under this on a
working link)."""
RESEND_MAX = 5
"""Then the autopilot's own mode stands (a command it keeps refusing is not news)."""
LINK_GONE_S = 30.0
"""After a handover, a link lost this long ends the mission: whatever the vehicle does next (its
own failsafe, a pilot, a disarm) the app cannot see, and a process that waits on for ever looks
like one still in charge (fault campaign 2026-12-25, ``link_cut_permanent`` in the final descent:
the app ran on until the runner's 30 s after the disarm). Three times PX4's ``COM_DL_LOSS_T``
default (10 s), after which its own data-link failsafe has acted."""
HANDOVER_CONFIRM_S = 5.0
"""Shutdown: how long to wait for the handover's mode to show in telemetry (within
``SAFE_STATE_TIMEOUT_S``)."""


class Handover:
    def __init__(
        self,
        vehicle: VehicleLike,
        supervisor: Supervisor,
        event: EventLog,
        link_lost: Callable[[], bool],
    ) -> None:
        self.vehicle, self.supervisor, self.event = vehicle, supervisor, event
        self._link_lost = link_lost
        self.action: SafetyAction | None = None
        """What the vehicle was last handed over with (None: the app still commands it)."""
        self.reason = ""
        self.since_t = math.inf
        """When the first handover happened (mission clock)."""
        self._sent_t = -math.inf
        self._resent = 0
        self._lost_since = math.inf

    async def give(self, action: SafetyAction, reason: str, now: float) -> None:
        """A first handover, or an escalation (HOLD → RETURN → LAND); the same again is a no-op.
        The mode command goes even when the vehicle already shows the handover's mode (the
        autopilot's own failsafe put it there): PX4's offboard-loss mode is a fallback that
        leaves OFFBOARD the intended mode (docs/FACTS.md §7), and the command also ends
        MAVSDK's setpoint stream. If that command finds no answer, the vehicle is where the
        handover wants it and the mission goes on (fault campaign 2026-12-25, ``uplink_cut``:
        the HOLD timed out over the cut uplink and ended the mission, the vehicle hovering)."""
        if action == self.action:
            return
        if self.action is None:
            self.since_t = now
        self.event("handover", action=action.value, reason=reason)
        self.action, self.reason, self._sent_t, self._resent = action, reason, now, 0
        try:
            await self._command(action)
        except FlightappError as e:
            shown = self._shown()
            if shown == HANDOVER_MODES[action]:
                self.event("handover_unanswered", action=action.value, error=str(e))
            elif shown in MODE_ACTIONS or self._position_reported_lost():
                # the autopilot's own failsafe has it, or PX4 cannot run HOLD without a
                # position (docs/FACTS.md §7): the supervisor sends it again later
                self.event("handover_refused", action=action.value, error=str(e))
            else:
                raise

    def link_gone(self, now: float) -> bool:
        """Handed over, and the link lost for ``LINK_GONE_S`` without a break (asked each tick)."""
        if self.action is None or not self._link_lost():
            self._lost_since = math.inf
            return False
        self._lost_since = min(self._lost_since, now)
        return now - self._lost_since >= LINK_GONE_S

    def _position_reported_lost(self) -> bool:
        h = self.vehicle.cache.health
        return h is not None and not h.value.position_ok

    def _shown(self) -> str | None:
        mode = self.vehicle.cache.flight_mode
        return None if mode is None else mode.value

    async def resend(self, mode: str | None, now: float) -> None:
        """The handover again: the vehicle shows ``mode``, a weaker one its own failsafe picked
        while ours was lost in a link fault, or OFFBOARD, back on MAVSDK's stream of our zero
        setpoint. At most every ``RESEND_S``, ``RESEND_MAX`` times; then, in OFFBOARD, the
        stream is stopped (HOLD), so that PX4's own offboard-loss failsafe takes over if even
        that command is lost."""
        if self.action is None or now - self._sent_t < RESEND_S or self._resent > RESEND_MAX:
            return
        self._sent_t, self._resent = now, self._resent + 1
        if self._resent > RESEND_MAX:
            self.event("handover_resend_gave_up", action=self.action.value, mode=mode)
            if mode == "OFFBOARD":  # held only by MAVSDK's stream of our zero: end it
                with contextlib.suppress(FlightappError):
                    await self.vehicle.stop_offboard()
            return
        self.event("handover_resent", action=self.action.value, mode=mode)
        await self._command(self.action)

    async def _command(self, action: SafetyAction) -> None:
        v = self.vehicle
        if self._shown() in (None, "OFFBOARD"):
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
            self.event("handover_refused", action=action.value, error=str(e))
            if self._link_lost():
                self.event(
                    "handover_fallback_skipped",
                    action=action.value,
                    reason="link lost: the autopilot's own failsafe has the vehicle",
                )
                return
            shown = self._shown()
            if shown in MODE_ACTIONS:  # a HOLD now would add nothing, or weaken its RETURN
                self.event(
                    "handover_fallback_skipped",
                    action=action.value,
                    reason=f"the vehicle shows {shown}: the autopilot's own handover has it",
                )
                return
            await v.stop_offboard()

    async def shielded_safe_state(self, reason: str) -> None:
        """Ctrl-C / SIGTERM / an error in the air: the supervisor's safe state, carried out
        under a shield and a timeout so the cancellation that brought us here cannot cut it
        short."""
        decision = self.supervisor.on_shutdown()
        self.event("safe_state", action=decision.action.value, reason=reason)
        task = asyncio.ensure_future(self._carry_out_shutdown(decision))
        with contextlib.suppress(Exception, asyncio.CancelledError):
            async with asyncio.timeout(SAFE_STATE_TIMEOUT_S):
                await asyncio.shield(task)

    async def _carry_out_shutdown(self, d: SafetyDecision) -> None:
        if d.action == SafetyAction.RELEASE:
            return  # the pilot has it: a mode change now would take it back from them
        if d.action == SafetyAction.DISARM:
            if not disarmed(self.vehicle.cache):
                await self.vehicle.disarm()
            return
        if not d.action.hands_over or d.action == self.action:
            return
        await self._command(d.action)
        wanted = HANDOVER_MODES[d.action]
        with contextlib.suppress(WaitTimeout):
            await self.vehicle.wait_until(
                f"{wanted} after the shutdown handover",
                lambda c: bool(c.flight_mode and c.flight_mode.value == wanted),
                HANDOVER_CONFIRM_S,
            )
        mode = self.vehicle.cache.flight_mode
        confirmed = mode is not None and mode.value == wanted
        self.event(
            "safe_state_confirmed" if confirmed else "safe_state_unconfirmed",
            action=d.action.value,
            mode=mode.value if mode else None,
        )

    @contextlib.asynccontextmanager
    async def setpoint_watchdog(self, clock: Clock) -> AsyncIterator[None]:
        """The supervisor's stall check, polled on its own timer while the block runs: a stalled
        loop's last setpoint (resent by MAVSDK) is replaced by a stop at once. Quiet after a
        handover: the autopilot has the vehicle."""
        period = self.supervisor.config.setpoint_timeout_s / 3

        async def watch() -> None:
            while True:
                await clock.sleep(period)
                d = self.supervisor.setpoint_watchdog()
                if d is not None and d.setpoint is not None and self.action is None:
                    log.warning("control loop stalled: %s", d.reason)
                    self.event("watchdog", reason=d.reason)
                    await self.vehicle.send_velocity(d.setpoint)

        task = asyncio.create_task(watch(), name="setpoint-watchdog")
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
