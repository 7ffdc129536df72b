"""The mission's side of ``controller.kind: landing_target`` (``flightapp.landing_target``).

Every control tick the mission asks ``stream`` to send the estimator's deck as LANDING_TARGET,
and asks ``before_send`` what to do with the supervisor's offboard decision: engage the
autopilot's precision landing (the setpoint is then not sent), leave it flying (CONTINUE: not
sent), or take the vehicle back into offboard because the supervisor wants something else (STOP,
CLIMB_SEARCH: sent), because its descent gate stays closed (the boat off-centre or unseen while
the autopilot flies on), or because the deck turns out to move. A moving deck is never handed
over: ``track`` lands it (``landing_target.MAX_DECK_SPEED_M_S``). A handover (HOLD, RETURN, LAND)
changes the mode by itself: ``handed_over``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

from flightapp.errors import CommandFailed
from flightapp.landing_target import MAX_DECK_SPEED_M_S, DeckMotion, Engagement, deck_fix
from flightapp.mission_io import VehicleLike
from flightapp.policy.track import TargetTracker
from flightapp.safety.types import SafetyDecision

log = logging.getLogger("flightapp.mission")


@dataclass(frozen=True)
class DescentGate:
    """What the hand-over needs from the tick besides the supervisor's decision."""

    tracking: bool
    """The target estimator tracks the deck."""
    descent_allowed: bool
    """The supervisor's descent gate: the boat centred, the detection fresh (or the final
    descent)."""
    deck_ne_m: tuple[float, float] | None
    """The deck's estimated position now; None without an estimate or with a lost one (used
    only while ``tracking``)."""


class PrecisionLanding:
    def __init__(self, vehicle: VehicleLike, event: Callable[..., None]) -> None:
        self.vehicle, self._event = vehicle, event
        self.engagement = Engagement()
        self.sent = 0
        """LANDING_TARGET messages sent this flight."""
        self._send_failed = False
        self._declined = False
        self.motion = DeckMotion()

    @property
    def engaged(self) -> bool:
        return self.engagement.engaged

    async def stream(self, tracker: TargetTracker, height_m: float | None, now: float) -> None:
        """One LANDING_TARGET from the estimate predicted to ``now``, if there is one to trust.
        A failed send is logged once and the flight goes on (the autopilot then loses the
        target and the supervisor still watches the camera)."""
        pos, att = self.vehicle.cache.position, self.vehicle.cache.attitude
        if pos is None or att is None:
            return
        p = pos.value
        fix = deck_fix(
            tracker.estimate(now), (p.north_m, p.east_m, p.down_m), att.value.yaw_deg, height_m
        )
        if fix is None:
            return
        try:
            await self.vehicle.send_landing_target(fix)
            self.sent += 1
        except CommandFailed as e:
            if not self._send_failed:
                self._send_failed = True
                log.warning("landing target not sent: %s", e)
                self._event("warning", text=f"landing target not sent: {e}")

    async def before_send(
        self, d: SafetyDecision, gate: DescentGate, descending: bool, now: float
    ) -> tuple[bool, str | None]:
        """(skip this setpoint, the flight mode to expect from now on or None)."""
        e = self.engagement
        e.observe(gate.tracking, now, gate.descent_allowed)
        self.motion.observe(now, gate.deck_ne_m if gate.tracking else None)
        speed = self.motion.speed_m_s()
        why = e.take_back_reason(d, now, speed)
        if why is not None:
            e.engaged, e.switched_t = False, now
            self._event("precland", state="taken back", reason=why)
            await self.vehicle.start_offboard()  # fails: the mission's safe state (an error)
            return False, "OFFBOARD"
        if e.engaged:
            return True, None  # CONTINUE: the autopilot flies the descent
        if not e.should_engage(d, descending, now, speed):
            if speed is not None and e.should_engage(d, descending, now, 0.0):
                self._decline(speed)
            return False, None
        e.engagements, e.switched_t = e.engagements + 1, now
        try:
            await self.vehicle.start_precision_land()
        except CommandFailed as err:  # refused or not confirmed: the descent stays ours
            self._event("warning", text=f"precision landing not started: {err}")
            await self.vehicle.start_offboard()  # wherever the mode got to, ours again
            return False, "OFFBOARD"
        e.engaged = True
        self._event("precland", state="engaged", reason=d.reason, number=e.engagements)
        return True, self.vehicle.precision_land_mode

    def _decline(self, speed_m_s: float) -> None:
        """Everything else would hand the descent over, but the deck moves: ``track`` flies it
        (logged once per flight)."""
        if not self._declined:
            self._declined = True
            self._event(
                "precland",
                state="declined",
                reason=f"deck moving at {speed_m_s:.2f} m/s (> {MAX_DECK_SPEED_M_S:g}): the "
                "autopilot's precision landing is for a still deck; the descent stays ours",
            )

    def handed_over(self) -> None:
        """The supervisor handed the vehicle to HOLD, RETURN or LAND: no longer ours to fly."""
        self.engagement.engaged = False
