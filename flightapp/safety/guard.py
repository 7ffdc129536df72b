"""The proposal itself: present, finite and within the speed limits; and the watchdog for a control
loop that stops proposing (MAVSDK resends the last setpoint forever, docs/FACTS.md §4).

NaN guard (a model that emits NaN/inf once is glitching; often, it is broken)::

    OK ──NaN/inf proposal──► TRIPPED (STOP this tick, counted) ──finite proposal──► OK
    OK / TRIPPED ──nan_max_in_window bad proposals within nan_window_s──► FAILED (HOLD) terminal
    FAILED for give_up_hold_s ──► RETURN (the autopilot's RTL needs no policy; a HOLD would hover
    until the pilot or the battery: fault campaign, 3 of 4 ``nan_model`` flights, 2026-12-24)

A missing proposal in an offboard phase is a STOP too (rule ``setpoint``, ranked just above
CONTINUE): sending nothing would let MAVSDK resend the previous one.

Setpoint watchdog (polled by the mission from a timer that does not depend on the control loop)::

    IDLE ──a decision streams a setpoint──► STREAMING
    STREAMING ──no decision for setpoint_timeout_s──► STALLED (STOP at once, at every poll)
    STALLED ──the next decision──► STREAMING (or IDLE if it streams nothing)
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from enum import StrEnum

from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import Rule, SafetyAction, VelocitySetpoint, Verdict


class GuardState(StrEnum):
    OK = "ok"
    TRIPPED = "tripped"
    FAILED = "failed"


class SetpointGuard:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = GuardState.OK
        self.missing = False
        self.total_bad = 0
        self._bad_times: deque[float] = deque()
        self._failed_t = math.inf

    @property
    def failed(self) -> bool:
        """Broken for good: judged after the handover too (its HOLD escalates)."""
        return self.state == GuardState.FAILED

    @property
    def bad_in_window(self) -> int:
        return len(self._bad_times)

    def update(self, now: float, proposed: VelocitySetpoint | None, expected: bool) -> None:
        """``expected``: an offboard phase in which we command (a proposal must be there)."""
        c = self.config
        while self._bad_times and now - self._bad_times[0] > c.nan_window_s:
            self._bad_times.popleft()
        self.missing = expected and proposed is None
        if self.state == GuardState.FAILED:
            return
        if not expected or proposed is None:
            self.state = GuardState.OK  # nothing to judge this tick
            return
        if proposed.is_finite():
            self.state = GuardState.OK
            return
        self.total_bad += 1
        self._bad_times.append(now)
        if len(self._bad_times) >= c.nan_max_in_window:
            self.state, self._failed_t = GuardState.FAILED, now
        else:
            self.state = GuardState.TRIPPED

    def verdict(self, now: float) -> Verdict | None:
        c = self.config
        held_s = now - self._failed_t
        if self.state == GuardState.FAILED and held_s >= c.give_up_hold_s:
            return Verdict(
                Rule.NAN_GUARD,
                SafetyAction.RETURN,
                f"the policy is broken ({self.total_bad} NaN/inf proposals) and the vehicle has "
                f"held {held_s:.1f} s: returning (the autopilot's RTL needs no policy)",
            )
        if self.state == GuardState.FAILED:
            return Verdict(
                Rule.NAN_GUARD,
                SafetyAction.HOLD,
                f"{c.nan_max_in_window} NaN/inf proposals within {c.nan_window_s:g} s "
                f"({self.total_bad} in all): the policy is broken; holding",
            )
        if self.state == GuardState.TRIPPED:
            return Verdict(
                Rule.NAN_GUARD,
                SafetyAction.STOP,
                f"NaN/inf in the proposed setpoint ({self.bad_in_window} within "
                f"{c.nan_window_s:g} s, HOLD at {c.nan_max_in_window}); stopping this tick",
            )
        return None

    def missing_verdict(self) -> Verdict | None:
        """STOP if nothing was proposed: ranked just above CONTINUE, so a rule that flies its own
        setpoint (the lost-target climb) does not need a proposal."""
        if not self.missing:
            return None
        return Verdict(
            Rule.SETPOINT,
            SafetyAction.STOP,
            "no setpoint proposed this tick: stopping (MAVSDK would resend the last one)",
        )

    def limit(self, setpoint: VelocitySetpoint) -> tuple[VelocitySetpoint, str | None]:
        """``setpoint`` within the configured speed caps, and a note if it was cut."""
        c = self.config
        notes: list[str] = []
        vn, ve, vd = setpoint.north_m_s, setpoint.east_m_s, setpoint.down_m_s
        speed = math.hypot(vn, ve)
        if speed > c.max_horizontal_speed_m_s:
            k = c.max_horizontal_speed_m_s / speed
            vn, ve = vn * k, ve * k
            notes.append(f"horizontal {speed:.2f} → {c.max_horizontal_speed_m_s:g} m/s")
        if vd > c.max_descent_speed_m_s:
            notes.append(f"descent {vd:.2f} → {c.max_descent_speed_m_s:g} m/s")
            vd = c.max_descent_speed_m_s
        if -vd > c.max_climb_speed_m_s:
            notes.append(f"climb {-vd:.2f} → {c.max_climb_speed_m_s:g} m/s")
            vd = -c.max_climb_speed_m_s
        if not notes:
            return setpoint, None
        return replace(setpoint, north_m_s=vn, east_m_s=ve, down_m_s=vd), "limits: " + "; ".join(
            notes
        )


class WatchdogState(StrEnum):
    IDLE = "idle"
    STREAMING = "streaming"
    STALLED = "stalled"


class SetpointWatchdog:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = WatchdogState.IDLE
        self.trips = 0
        """Stalls seen in this flight (for the summary)."""
        self._fed_t = 0.0
        self._yaw_deg: float | None = None

    def feed(self, now: float, sent: VelocitySetpoint | None) -> None:
        """Each decision: what it streams (None: nothing; the watchdog goes idle)."""
        self._fed_t = now
        if sent is None:
            self.state = WatchdogState.IDLE
        else:
            self.state, self._yaw_deg = WatchdogState.STREAMING, sent.yaw_deg

    def check(self, now: float) -> tuple[Verdict, VelocitySetpoint] | None:
        """A STOP (and its zero setpoint) if the loop is silent while streaming, else None."""
        if self.state == WatchdogState.IDLE:
            return None
        silent_s = now - self._fed_t
        if silent_s <= self.config.setpoint_timeout_s:
            return None
        if self.state == WatchdogState.STREAMING:
            self.state = WatchdogState.STALLED
            self.trips += 1
        verdict = Verdict(
            Rule.WATCHDOG,
            SafetyAction.STOP,
            f"control loop silent for {silent_s:.2f} s (> {self.config.setpoint_timeout_s:g} s): "
            "zero velocity now, MAVSDK would resend the last setpoint forever",
        )
        return verdict, VelocitySetpoint.zero(self._yaw_deg)
