"""Touchdown and arming state: when to disarm, and what a landing or disarm we did not expect
means::

    PREFLIGHT ──armed──► FLYING
    FLYING ──landed, over the deck (FINAL), offboard phase──► TOUCHING
    TOUCHING ──not landed──► FLYING          (a heave flicked the landed state)
    TOUCHING ──landed for touchdown_confirm_s──► ON_DECK (DISARM) terminal
    FLYING ──landed, not over the deck, offboard phase──► OFF_DECK (HOLD: we do not disarm on
             what may be water; the autopilot's land detector decides) ──not landed──► FLYING
    FLYING / TOUCHING / OFF_DECK ──disarmed while landed──► DISARMED (DISARM: nothing left to do;
             e.g. PX4's COM_DISARM_LAND came first, or RTL landed at home) terminal
    FLYING ──disarmed in the air──► DISARMED_BY_OTHER (RELEASE) terminal

In GROUND and TAKEOFF, being landed while armed is normal and is not judged. One supervisor per
flight: once disarmed, it stays disarmed. "Disarmed" must hold for ``DISARM_CONFIRM_S`` first: a
second vehicle with our vehicle's system id (MAVSDK merges the two) makes the armed state
flicker, and its first "disarmed" heartbeat must not end the flight (fault campaign, flight 75:
a RELEASE 0.2 s after the second vehicle appeared, ours left hovering; docs/RELIABILITY.md).
"""

from __future__ import annotations

from enum import StrEnum

from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import Rule, SafetyAction, Verdict

DISARM_CONFIRM_S = 1.5
"""Disarmed this long before it counts: longer than two 1 Hz heartbeats' interleaving, and
``telemetry.FLIP_WINDOW_S``, which flags the flicker as a conflict meanwhile."""


class TouchdownState(StrEnum):
    PREFLIGHT = "preflight"
    FLYING = "flying"
    TOUCHING = "touching"
    ON_DECK = "on_deck"
    DISARMED = "disarmed"
    OFF_DECK = "off_deck"
    DISARMED_BY_OTHER = "disarmed_by_other"


_TERMINAL = (TouchdownState.ON_DECK, TouchdownState.DISARMED, TouchdownState.DISARMED_BY_OTHER)


class TouchdownMonitor:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = TouchdownState.PREFLIGHT
        self._since = 0.0
        self._why = ""
        self._disarmed_since: float | None = None

    def update(
        self, now: float, armed: bool, landed: bool, over_deck: bool, offboard_phase: bool
    ) -> None:
        s = self.state
        if s in _TERMINAL:
            return
        if s == TouchdownState.PREFLIGHT:
            if armed:
                self.state = TouchdownState.FLYING
            return
        if armed:
            self._disarmed_since = None
        else:
            if self._disarmed_since is None:
                self._disarmed_since = now
            if now - self._disarmed_since < DISARM_CONFIRM_S:
                return
            if landed:
                on_deck = s == TouchdownState.TOUCHING or over_deck
                where = "on the deck" if on_deck else "after landing away from the deck"
                self._set(now, TouchdownState.DISARMED, f"disarmed {where}")
            else:
                self._set(
                    now, TouchdownState.DISARMED_BY_OTHER, "disarmed in the air by someone else"
                )
            return
        if not offboard_phase or not landed:
            if s != TouchdownState.FLYING:
                self._set(now, TouchdownState.FLYING, "airborne again")
            return
        if not over_deck:
            if s != TouchdownState.OFF_DECK:
                self._set(now, TouchdownState.OFF_DECK, "landed state reported away from the deck")
            return
        if s != TouchdownState.TOUCHING:
            self._set(now, TouchdownState.TOUCHING, "touching the deck")
        elif now - self._since >= self.config.touchdown_confirm_s:
            self._set(
                now,
                TouchdownState.ON_DECK,
                f"touchdown on the deck confirmed ({self.config.touchdown_confirm_s:g} s landed)",
            )

    def _set(self, now: float, state: TouchdownState, why: str) -> None:
        self.state, self._since, self._why = state, now, why

    def verdict(self) -> Verdict | None:
        if self.state in (TouchdownState.ON_DECK, TouchdownState.DISARMED):
            return Verdict(Rule.TOUCHDOWN, SafetyAction.DISARM, f"{self._why}: disarm")
        if self.state == TouchdownState.DISARMED_BY_OTHER:
            return Verdict(
                Rule.TOUCHDOWN,
                SafetyAction.RELEASE,
                f"{self._why}; no more commands in this flight",
            )
        if self.state == TouchdownState.OFF_DECK:
            return Verdict(
                Rule.TOUCHDOWN,
                SafetyAction.HOLD,
                f"{self._why}: not disarming over what may be water; holding",
            )
        return None
