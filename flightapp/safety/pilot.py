"""Pilot override: a flight mode we did not ask for means someone else has the vehicle (the pilot
on the RC or a ground station, or the autopilot's own failsafe). We stop commanding at once and
never command again in this flight.

The mission says which mode(s) it expects each tick. When that changes, the vehicle still shows
the old mode for up to a heartbeat period (1 Hz), so the previous expectation is accepted for
``mode_change_grace_s``; any third mode is an override at once::

    WATCHING ──armed, mode ∉ expected (∪ previous expected within the grace)──► OVERRIDDEN
    OVERRIDDEN: RELEASE, latched (terminal)

Checked only while armed: before arming, modes change as part of arming (MAVSDK switches some
modes itself) and nothing is commanded.
"""

from __future__ import annotations

from enum import StrEnum

from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import Rule, SafetyAction, Verdict


class PilotState(StrEnum):
    WATCHING = "watching"
    OVERRIDDEN = "overridden"


class PilotOverride:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = PilotState.WATCHING
        self._expected: frozenset[str] = frozenset()
        self._previous: frozenset[str] = frozenset()
        self._changed_t = 0.0
        self._why = ""

    def update(self, now: float, observed: str, expected: frozenset[str], check: bool) -> None:
        """``expected``: upper-case mode names; ``check``: armed and past the ground phase."""
        if expected != self._expected:
            self._previous, self._expected, self._changed_t = self._expected, expected, now
        if self.state == PilotState.OVERRIDDEN or not check:
            return
        mode = observed.strip().upper()
        if mode in self._expected:
            self._previous = frozenset()  # the change we asked for has shown: grace over
            return
        in_grace = now - self._changed_t <= self.config.mode_change_grace_s
        if in_grace and mode in self._previous:
            return
        wanted = "/".join(sorted(self._expected)) or "nothing"
        self.state = PilotState.OVERRIDDEN
        self._why = f"flight mode {mode or '?'} is not ours (expected {wanted})"

    def verdict(self) -> Verdict | None:
        if self.state != PilotState.OVERRIDDEN:
            return None
        return Verdict(
            Rule.PILOT,
            SafetyAction.RELEASE,
            f"pilot override: {self._why}; no more commands in this flight",
        )
