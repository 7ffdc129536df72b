"""Lost target and landing attempts: the paper's "episodes", made safe for a real boat.

A detection is *fresh* if its frame is at most ``max_frame_age_s`` old; older ones are not used.
Each loss of the boat during the descent ends an attempt; the next one starts from a stop and a
climb toward the search altitude (the active-perception step: higher, the view is wider)::

      phase ACQUIRE                      phase DESCEND / TOUCHDOWN
    ┌───────────┐  mission starts     ┌──────────┐ fresh, in the cone, height ≤ final ┌───────┐
    │ SEARCHING │────descending──────►│ TRACKING │───────────────────────────────────►│ FINAL │
    └───────────┘                     └──────────┘◄──── height > final + hysteresis ──└───────┘
      │ acquire_timeout_s               │   ▲   no fresh detection for lost_timeout_s:
      │                                 │   │   the attempt ends (attempt += 1)
      │                                 ▼   │ fresh for reacquire_confirm_s
      │                           ┌───────────┐ lost_stop_s ┌──────────┐
      │                           │ LOST_STOP │────────────►│ CLIMBING │ (toward search alt)
      │                           └───────────┘             └──────────┘
      │   the last attempt lost, or search_wait_s at the search altitude with no boat │
      ▼                                                                               ▼
    ┌─────────┐ HOLD for give_up_hold_s, then RETURN (never land on water)
    │ GIVE_UP │◄──────────────────────────────────────────────────────────────────────┘
    └─────────┘ terminal

FINAL is ArduPilot's PLND_ALT_MIN: below ``final_descent_height_m`` over the deck the deck fills
the view, so losing sight (or the camera) does not abort; the descent goes on. FINAL is also what
"over the deck" means for the rest of the supervisor (where LAND and DISARM are allowed).

In TRACKING the descent is allowed only with a fresh detection inside the descent cone; otherwise
the setpoint's descent is removed (horizontal motion stays with the controller). FINAL begins
only on a steady approach (``Steadiness``: the controller's horizontal command changed by at
most ``final_steady_max_m_s`` in all over the last ``final_steady_window_s``, over a window at
least a quarter of that long), and in FINAL a swinging command pauses the descent the supervisor
flies: a controller swinging across the deck does not fly the last metre.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from enum import StrEnum

from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import Phase, Rule, SafetyAction, Verdict

FINAL_EXIT_HYSTERESIS_M = 0.3
"""FINAL ends only this far above ``final_descent_height_m``: a wave under the rangefinder must
not toggle it."""
SEARCH_ALT_TOLERANCE_M = 0.3
"""Counts as "at the search altitude" this close below it (altitude noise, see docs/FACTS.md §7)."""


MIN_SPAN_FRACTION = 0.25
"""The final descent begins only on a window of commands at least this much of
``final_steady_window_s`` long (at 20 Hz and 1 s: 5 ticks): after a gap, one calm command says
nothing about the next."""


class Steadiness:
    """How much the controller's horizontal command changed over the last ``window_s``: the
    sum of each tick's change (its total variation, m/s). A tracking controller's command
    changes smoothly (a ramp counts once, whatever its length); a controller swinging across the
    deck reverses it tick after tick.

    ``swinging``: that sum was over ``max_m_s`` at some tick of the last ``window_s`` (a swing
    that dwells at each extreme shows only one reversal to a 1 s window at times, which alone
    can stay under the limit: the shipped actor held ±1.5 m/s 0.5 s between reversals and
    ditched so, docs/SAFETY.md). ``steady``: not swinging, over a window at least
    ``MIN_SPAN_FRACTION`` of ``window_s`` long (what starting the final descent needs). A tick
    without a finite command adds nothing; commands older than ``window_s`` drop out."""

    def __init__(self, window_s: float, max_m_s: float) -> None:
        self.window_s, self.max_m_s = window_s, max_m_s
        self._samples: deque[tuple[float, float, float]] = deque()
        self._now = -math.inf
        self._swung_t = -math.inf
        """The last tick at which the window's change was over the limit."""

    def update(self, now: float, north_m_s: float | None, east_m_s: float | None) -> None:
        if (
            north_m_s is not None
            and east_m_s is not None
            and math.isfinite(north_m_s)
            and math.isfinite(east_m_s)
        ):
            self._samples.append((now, float(north_m_s), float(east_m_s)))
        while self._samples and self._samples[0][0] < now - self.window_s:
            self._samples.popleft()
        self._now = now
        if self.variation_m_s > self.max_m_s:
            self._swung_t = now

    @property
    def span_s(self) -> float:
        return self._samples[-1][0] - self._samples[0][0] if self._samples else 0.0

    @property
    def variation_m_s(self) -> float:
        pairs = itertools.pairwise(self._samples)
        return sum(math.hypot(b[1] - a[1], b[2] - a[2]) for a, b in pairs)

    @property
    def swinging(self) -> bool:
        return self._now - self._swung_t < self.window_s

    @property
    def steady(self) -> bool:
        long_enough = self.span_s >= MIN_SPAN_FRACTION * self.window_s - 1e-9
        return long_enough and not self.swinging


class TargetState(StrEnum):
    IDLE = "idle"
    SEARCHING = "searching"
    TRACKING = "tracking"
    LOST_STOP = "lost_stop"
    CLIMBING = "climbing"
    FINAL = "final"
    GIVE_UP = "give_up"


class TargetTracker:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = TargetState.IDLE
        self.attempt = 0
        """The current attempt, 1-based; 0 until the first descent."""
        self._since = 0.0
        self._last_seen: float | None = None
        self._fresh_since: float | None = None
        self._at_altitude_since: float | None = None
        self._descent_allowed = False
        self._why = ""
        self.unsteady = False
        """At the final height the approach is not steady (no FINAL: the descent pauses), or in
        FINAL the command swings (the supervisor pauses the descent of what it flies)."""

    @property
    def over_deck(self) -> bool:
        return self.state == TargetState.FINAL

    @property
    def descent_allowed(self) -> bool:
        """May this tick's setpoint descend? (Searching: yes, under the floor clamp.)"""
        return self._descent_allowed

    @property
    def boat_below(self) -> bool:
        """The boat is under us: the altitude floor is lifted."""
        return self.state == TargetState.FINAL or (
            self.state == TargetState.TRACKING and self._descent_allowed
        )

    def update(
        self,
        now: float,
        phase: Phase,
        fresh: bool,
        in_cone: bool,
        height_m: float | None,
        altitude_m: float | None,
        steady: bool = True,
        swinging: bool = False,
    ) -> None:
        """Advance one tick. ``in_cone``: the boat's offset is inside the descent cone (or not
        known, when the mission passes no detection); ``steady``: the approach is steady, which
        starting the final descent needs; ``swinging``: the command swings (``Steadiness``)."""
        c = self.config
        if fresh:
            self._last_seen = now
            self._fresh_since = now if self._fresh_since is None else self._fresh_since
        else:
            self._fresh_since = None
        confirmed = self._fresh_since is not None and now - self._fresh_since >= (
            c.reacquire_confirm_s
        )
        self._descent_allowed = phase == Phase.ACQUIRE or self.state == TargetState.FINAL
        self.unsteady = False
        if self.state == TargetState.GIVE_UP:
            return
        if not phase.offboard:
            if self.state != TargetState.IDLE:
                self._enter(now, TargetState.IDLE, f"phase {phase.value}: not tracking")
            return
        if phase == Phase.ACQUIRE:
            self._update_searching(now)
            return
        if self.state in (TargetState.IDLE, TargetState.SEARCHING):
            self.attempt = max(self.attempt, 1)
            self._last_seen = now
            self._enter(now, TargetState.TRACKING, f"descent begins (attempt {self.attempt})")
        limit = c.final_descent_height_m + FINAL_EXIT_HYSTERESIS_M
        if self.state == TargetState.FINAL and height_m is not None and height_m > limit:
            self._enter(now, TargetState.TRACKING, f"height {height_m:.2f} m > {limit:.2f} m")
        if self.state in (TargetState.LOST_STOP, TargetState.CLIMBING):
            self._update_reacquire(now, confirmed, altitude_m)
        if self.state == TargetState.TRACKING:
            self._update_tracking(now, fresh, in_cone, height_m, steady)
        elif self.state == TargetState.FINAL:
            # Still "descent allowed": the autopilot's precision landing, reading it, is not
            # taken back for what our controller proposes; the supervisor pauses its own.
            self._descent_allowed = True
            self.unsteady = swinging

    def _update_searching(self, now: float) -> None:
        if self.state != TargetState.SEARCHING:
            self._enter(now, TargetState.SEARCHING, "searching for the boat")
        elif now - self._since > self.config.acquire_timeout_s:
            self._enter(
                now,
                TargetState.GIVE_UP,
                f"boat not found in {self.config.acquire_timeout_s:g} s of search",
            )

    def _update_tracking(
        self, now: float, fresh: bool, in_cone: bool, height_m: float | None, steady: bool
    ) -> None:
        c = self.config
        unseen_s = now - (now if self._last_seen is None else self._last_seen)
        final = height_m is not None and height_m <= c.final_descent_height_m
        if fresh and in_cone and final and steady:
            self._descent_allowed = True
            self._enter(now, TargetState.FINAL, f"over the deck at {height_m:.2f} m")
        elif fresh and in_cone and final:
            self._descent_allowed, self.unsteady = False, True
        elif unseen_s > c.lost_timeout_s:
            self._lose(now, f"boat not seen for {unseen_s:.2f} s (> {c.lost_timeout_s:g} s)")
        else:
            self._descent_allowed = fresh and in_cone

    def _lose(self, now: float, why: str) -> None:
        n = self.config.max_attempts
        if self.attempt >= n:
            self._enter(
                now, TargetState.GIVE_UP, f"{why}: attempt {self.attempt} of {n} was the last"
            )
            return
        self.attempt += 1
        self._enter(now, TargetState.LOST_STOP, f"{why}: attempt {self.attempt} of {n} begins")

    def _update_reacquire(self, now: float, confirmed: bool, altitude_m: float | None) -> None:
        c = self.config
        if confirmed:
            self._last_seen = now
            self._enter(now, TargetState.TRACKING, f"boat re-acquired (attempt {self.attempt})")
            return
        if self.state == TargetState.LOST_STOP:
            if now - self._since >= c.lost_stop_s:
                self._enter(now, TargetState.CLIMBING, "stopped; climbing to widen the view")
            return
        if altitude_m is None or altitude_m < c.search_altitude_m - SEARCH_ALT_TOLERANCE_M:
            self._at_altitude_since = None
            return
        if self._at_altitude_since is None:
            self._at_altitude_since = now
        elif now - self._at_altitude_since >= c.search_wait_s:
            self._enter(
                now,
                TargetState.GIVE_UP,
                f"no boat after {c.search_wait_s:g} s at the search altitude",
            )

    def _enter(self, now: float, state: TargetState, why: str) -> None:
        self.state, self._since, self._why = state, now, why
        self._at_altitude_since = None

    def verdict(self, now: float) -> Verdict | None:
        """STOP / CLIMB_SEARCH / HOLD→RETURN, or None (carry on; see ``descent_allowed``)."""
        s = self.state
        if s == TargetState.LOST_STOP:
            return Verdict(Rule.TARGET, SafetyAction.STOP, f"lost target: {self._why}; stopping")
        if s == TargetState.CLIMBING:
            return Verdict(Rule.TARGET, SafetyAction.CLIMB_SEARCH, f"lost target: {self._why}")
        if s == TargetState.GIVE_UP:
            if now - self._since < self.config.give_up_hold_s:
                return Verdict(Rule.TARGET, SafetyAction.HOLD, f"giving up: {self._why}; holding")
            return Verdict(Rule.TARGET, SafetyAction.RETURN, f"giving up: {self._why}; returning")
        return None

    def describe(self) -> str:
        return f"{self.state.value}, attempt {self.attempt}/{self.config.max_attempts}"
