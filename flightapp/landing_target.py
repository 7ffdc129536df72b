"""``controller.kind: landing_target``: the estimator's deck, fed to the autopilot's own precision
landing (pure: no I/O; the vehicle adapter sends, the mission decides when).

Search and acquisition are ``track``'s. Once the target estimator tracks the deck and the safety
supervisor lets the descent go on (CONTINUE), the mission switches the autopilot into its
precision-landing mode (PX4 AUTO.PRECLAND, ArduCopter LAND with ``PLND_ENABLED``) and stops
sending setpoints; every control tick (≥ 20 Hz) it streams a LANDING_TARGET from the estimate::

    TRACK (our setpoints) ──tracking, CONTINUE, still deck──► ENGAGED (the autopilot flies)
       ▲                                              │ any other offboard decision (STOP,
       │                                              │ CLIMB_SEARCH), the descent gate closed
       └──────── offboard again, the decision sent ───┘ for GATE_CLOSED_S, or the deck moving
    ENGAGED ──HOLD / RETURN / LAND (link, fence, timeout, camera, ...)──► the handover, as ever

After ``MAX_ENGAGEMENTS`` hand-backs the descent stays ours (``track``), so a flickering target
cannot make the modes flap. The forms (docs/FACTS.md §10): PX4 accepts only a position in
MAV_FRAME_LOCAL_NED, the deck's own local coordinates; ArduCopter reads BODY_FRD or LOCAL_FRD,
here LOCAL_FRD angles (heading-aligned and level: the estimate is already in NED) with the slant
distance, so it needs no rangefinder of its own.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

from flightapp.safety.types import SafetyAction, SafetyDecision
from flightapp.telemetry import FLIP_WINDOW_S

MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_FRD = 1, 20
MAX_ENGAGEMENTS = 3
"""Hand the descent to the autopilot at most this often per flight."""
TRACKED_FOR_S = 1.0
"""Hand it over only after tracking this long without a break: a first fix flickers (measured:
engaged on the first tracking tick, the next tick proposed nothing)."""
MODE_DWELL_S = FLIP_WINDOW_S + 0.5
"""No mode change of ours within this of the last one: a mode that returns to the one before
within ``FLIP_WINDOW_S`` reads as a second vehicle (measured: OFFBOARD → UNKNOWN → OFFBOARD in
0.35 s was a telemetry conflict, and the supervisor held)."""
MAX_DECK_SPEED_M_S = 0.2
"""Hand the descent over only while the estimated deck speed is at most this; take it back above
``TAKE_BACK_DECK_SPEED_M_S``. PX4's precision landing flies a position setpoint at the target
(no velocity fed forward), moves on to the descent only within ``PLD_HACC_RAD`` (0.2 m) for 2 s,
and after 10 s of approach falls back to a normal landing where it is (precland.cpp,
docs/FACTS.md §10): in-process, 4 of 6 landings on a 0.5 m/s boat came down in the water 6-7 m
astern (docs/EVALUATION.md). A moving deck is ``track``'s to land."""
TAKE_BACK_DECK_SPEED_M_S = 0.4
"""Above this the deck is moving, not a still deck's estimate wandering."""
SPEED_WINDOW_S = 3.0
"""The deck speed is the estimate's displacement over this window, not the filter's velocity:
on a still deck in-process the filter's velocity read 0.22 m/s at the first hand-over and
0.40 m/s six seconds later (the approach's tilt and the close-range fixes move it)."""
SPEED_MIN_SPAN_S = 2.0
"""A window shorter than this (a track just begun) gives no speed: nothing is handed over."""
GATE_CLOSED_S = 0.5
"""The supervisor's descent gate (boat centred, detection fresh) closed this long while the
autopilot flies: take the vehicle back. The autopilot descends whatever our gate says."""
NOT_A_TAKEOVER = frozenset({"setpoint"})
"""Rules whose STOP does not take the vehicle back: "nothing proposed this tick" only says our
own tracker paused, and the autopilot flies on the last targets (it has its own timeouts)."""
PX4_PRECLAND_MODE = (4, 9)
"""PX4 AUTO.PRECLAND: DO_SET_MODE p2 (main mode), p3 (sub mode)."""
PX4_PRECLAND_REPORTED = "UNKNOWN"
"""MAVSDK 4.1.0 has no FlightMode for AUTO.PRECLAND: it reports UNKNOWN (measured against the
stub, whose HEARTBEAT carries PX4's custom mode). The pilot rule therefore accepts UNKNOWN while
engaged; a pilot switching to a mode MAVSDK can name is still seen at once."""
COPTER_LAND = 9
"""ArduCopter's LAND mode number; MAVSDK reports it as LAND."""


@dataclass(frozen=True)
class DeckFix:
    """The deck and the vehicle in the autopilot's local NED frame (m), the heading (deg)."""

    deck_north_m: float
    deck_east_m: float
    deck_down_m: float
    vehicle_ned_m: tuple[float, float, float]
    yaw_deg: float

    def relative_ned_m(self) -> tuple[float, float, float]:
        n, e, d = self.vehicle_ned_m
        return (self.deck_north_m - n, self.deck_east_m - e, self.deck_down_m - d)


def deck_fix(
    estimate: Any, vehicle_ned_m: tuple[float, float, float], yaw_deg: float, height_m: float | None
) -> DeckFix | None:
    """From the target filter's estimate (``north_m``, ``east_m``, ``lost``) and the height above
    the deck; None when there is nothing trustworthy to send."""
    if estimate is None or estimate.lost or height_m is None or not height_m > 0:
        return None
    values = (estimate.north_m, estimate.east_m, *vehicle_ned_m, yaw_deg, height_m)
    if not all(math.isfinite(v) for v in values):
        return None
    return DeckFix(
        estimate.north_m, estimate.east_m, vehicle_ned_m[2] + height_m, vehicle_ned_m, yaw_deg
    )


def _message(frame: int, time_usec: int, **fields: float) -> dict[str, Any]:
    out: dict[str, Any] = {"time_usec": time_usec, "target_num": 0, "frame": frame}
    out |= {"angle_x": 0.0, "angle_y": 0.0, "distance": 0.0, "size_x": 0.0, "size_y": 0.0}
    out |= {"x": 0.0, "y": 0.0, "z": 0.0, "q": [1.0, 0.0, 0.0, 0.0], "type": 0}
    out |= {"position_valid": 0} | fields
    return out


def px4_landing_target(fix: DeckFix, time_usec: int) -> dict[str, Any]:
    """PX4: position_valid 1, MAV_FRAME_LOCAL_NED, x/y/z the deck's local position."""
    return _message(
        MAV_FRAME_LOCAL_NED,
        time_usec,
        x=fix.deck_north_m,
        y=fix.deck_east_m,
        z=fix.deck_down_m,
        position_valid=1,
    )


def ardupilot_landing_target(fix: DeckFix, time_usec: int) -> dict[str, Any]:
    """ArduCopter: MAV_FRAME_LOCAL_FRD angles (the unit vector (−tan angle_y, tan angle_x, 1))
    and the slant distance."""
    n, e, d = fix.relative_ned_m()
    yaw = math.radians(fix.yaw_deg)
    fwd = math.cos(yaw) * n + math.sin(yaw) * e
    right = -math.sin(yaw) * n + math.cos(yaw) * e
    return _message(
        MAV_FRAME_LOCAL_FRD,
        time_usec,
        angle_x=math.atan2(right, d),
        angle_y=math.atan2(-fwd, d),
        distance=math.sqrt(n * n + e * e + d * d),
    )


def landing_target_fields(autopilot: str, fix: DeckFix, time_usec: int) -> dict[str, Any]:
    if autopilot == "ardupilot":
        return ardupilot_landing_target(fix, time_usec)
    return px4_landing_target(fix, time_usec)


class DeckMotion:
    """The deck's speed over ground from the estimate's positions over ``SPEED_WINDOW_S``."""

    def __init__(self) -> None:
        self._track: deque[tuple[float, float, float]] = deque()

    def observe(self, now: float, deck_ne_m: tuple[float, float] | None) -> None:
        """Every tick: the tracked deck's estimated position (None: not tracked, which ends the
        window)."""
        if deck_ne_m is None:
            self._track.clear()
            return
        self._track.append((now, *deck_ne_m))
        while self._track and now - self._track[0][0] > SPEED_WINDOW_S:
            self._track.popleft()

    def speed_m_s(self) -> float | None:
        if len(self._track) < 2:
            return None
        (t0, n0, e0), (t1, n1, e1) = self._track[0], self._track[-1]
        span = t1 - t0
        if span < SPEED_MIN_SPAN_S:
            return None
        return math.hypot(n1 - n0, e1 - e0) / span


@dataclass
class Engagement:
    """Whether the autopilot's precision landing flies now, and how often it has."""

    engaged: bool = False
    engagements: int = 0
    switched_t: float = -math.inf
    """When we last changed the mode (engaged or took back)."""
    tracking_since: float | None = None
    gate_closed_since: float | None = None
    """Since when the supervisor's descent gate is closed (None: open)."""

    def observe(self, tracking: bool, now: float, descent_allowed: bool) -> None:
        """Every tick: is the estimator tracking the deck (and since when)? Is the supervisor's
        descent gate open?"""
        if not tracking:
            self.tracking_since = None
        elif self.tracking_since is None:
            self.tracking_since = now
        if descent_allowed:
            self.gate_closed_since = None
        elif self.gate_closed_since is None:
            self.gate_closed_since = now

    def should_engage(
        self, d: SafetyDecision, descending: bool, now: float, deck_speed_m_s: float | None
    ) -> bool:
        """Hand the descent over: tracking for ``TRACKED_FOR_S``, the supervisor content and its
        descent gate open, in the descent phase, a deck known to be (nearly) still, not too
        soon after our last mode change."""
        since = self.tracking_since
        return (
            not self.engaged
            and since is not None
            and now - since >= TRACKED_FOR_S
            and descending
            and d.action == SafetyAction.CONTINUE
            and self.gate_closed_since is None
            and deck_speed_m_s is not None
            and deck_speed_m_s <= MAX_DECK_SPEED_M_S
            and self.engagements < MAX_ENGAGEMENTS
            and now - self.switched_t >= MODE_DWELL_S
        )

    def take_back_reason(
        self, d: SafetyDecision, now: float, deck_speed_m_s: float | None
    ) -> str | None:
        """Why to take the vehicle back into offboard now, or None: the supervisor wants an
        offboard action other than "go on" (STOP, CLIMB_SEARCH) for a reason of its own; or
        its descent gate has been closed for ``GATE_CLOSED_S`` (the autopilot would descend
        beside the boat); or the deck moves faster than ``TAKE_BACK_DECK_SPEED_M_S``. Never
        within ``MODE_DWELL_S`` of the last mode change (it would read as a flip)."""
        if not self.engaged or now - self.switched_t < MODE_DWELL_S:
            return None
        if (
            d.action.commands_offboard
            and d.action != SafetyAction.CONTINUE
            and d.rule not in NOT_A_TAKEOVER
        ):
            return d.reason
        closed = self.gate_closed_since
        if closed is not None and now - closed >= GATE_CLOSED_S:
            return f"descent gate closed for {now - closed:.1f} s while the autopilot flies"
        if deck_speed_m_s is not None and deck_speed_m_s > TAKE_BACK_DECK_SPEED_M_S:
            return f"deck moving at {deck_speed_m_s:.2f} m/s: the descent is ours"
        return None


PRECLAND_PARAMS: dict[str, dict[str, type]] = {
    "px4": {"PLD_BTOUT": float, "PLD_SRCH_TOUT": float, "PLD_MAX_SRCH": int},
    "ardupilot": {"PLND_ENABLED": int, "PLND_TYPE": int, "PLND_STRICT": int},
}
"""What preflight reads for ``landing_target`` (ArduPilot hides PLND_* but ENABLED while it is 0:
an unreadable PLND_TYPE then reads as None)."""


def precland_audit(
    autopilot: str, params: dict[str, float | int | None]
) -> tuple[list[str], list[str]]:
    """(refusals, warnings) for flying ``controller.kind: landing_target``."""
    refusals: list[str] = []
    warnings: list[str] = []
    if autopilot == "ardupilot":
        enabled, kind = params.get("PLND_ENABLED"), params.get("PLND_TYPE")
        if enabled != 1:
            refusals.append(
                f"controller.kind landing_target needs PLND_ENABLED = 1 (it is {enabled}): "
                "ArduCopter's LAND would ignore the landing target"
            )
        elif kind != 1:
            refusals.append(
                f"controller.kind landing_target needs PLND_TYPE = 1 (MAVLink; it is {kind})"
            )
        if params.get("PLND_STRICT") == 0:
            warnings.append(
                "PLND_STRICT = 0: a lost target lands vertically where the copter is (water)"
            )
        return refusals, warnings
    if params.get("PLD_BTOUT") is None:
        refusals.append(
            "controller.kind landing_target: PX4 has no PLD_BTOUT, so no precision landing"
        )
    elif params.get("PLD_SRCH_TOUT") or params.get("PLD_MAX_SRCH"):
        warnings.append(
            "PX4 precision landing ends a lost-target search in a normal landing where it is "
            "(PLD_SRCH_TOUT, PLD_MAX_SRCH): over water if the app is gone"
        )
    return refusals, warnings
