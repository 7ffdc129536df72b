"""Test doubles for the supervisor: a fake clock, a healthy snapshot, and a harness that ticks a
``Supervisor`` at 20 Hz with an ideal vehicle (it flies exactly the decided setpoint).

Pure and tiny, so the mission's fake-vehicle tests can use them too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from dataclasses import dataclass, field, replace
from typing import Any

from flightapp.safety.config import SafetyConfig
from flightapp.safety.supervisor import Supervisor
from flightapp.safety.types import Phase, SafetyDecision, VehicleSnapshot, VelocitySetpoint
from flightapp.vision.detection import Detection

TICK_S = 0.05
SETTLE_S = 0.3
"""Ticks at one place long enough for the final descent to begin: it needs a quarter of
``final_steady_window_s`` of steady commands (``safety.target.MIN_SPAN_FRACTION``)."""
"""The mission's control tick (20 Hz)."""


class FakeClock:
    """Monotonic seconds that move only when told to."""

    def __init__(self, t0_s: float = 1000.0) -> None:
        self.t_s = t0_s

    def __call__(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> None:
        if not math.isfinite(dt_s) or dt_s < 0:
            raise ValueError(f"a monotonic clock cannot move by {dt_s!r} s")
        self.t_s += dt_s


def healthy_snapshot(t_s: float, **overrides: Any) -> VehicleSnapshot:
    """Armed, in OFFBOARD, hovering 5 m above home (and the water), everything healthy."""
    values: dict[str, Any] = {
        "t_s": t_s,
        "position_ned_m": (0.0, 0.0, -5.0),
        "velocity_ned_m_s": (0.0, 0.0, 0.0),
        "heading_deg": 0.0,
        "height_m": 5.0,
        "armed": True,
        "flight_mode": "OFFBOARD",
        "in_air": True,
        "landed": False,
        "battery_frac": 0.8,
        "battery_v": 16.0,
        "position_ok": True,
        "home_ok": True,
        "link_ok": True,
        "telemetry_age_s": 0.05,
        "heartbeat_age_s": 0.3,
    }
    values.update(overrides)
    return VehicleSnapshot(**values)


def centred_detection(offset_frac: float = 0.0) -> Detection:
    """A 640×480 detection ``offset_frac`` of the shorter half-axis to the right of centre."""
    return Detection(
        dx_px=240.0 * offset_frac, dy_px=0.0, area_px=900.0, confidence=0.9,
        image_w_px=640, image_h_px=480,
    )  # fmt: skip


@dataclass
class Harness:
    """Drive a supervisor tick by tick. Set the fields (or ``vehicle(...)``) to change what the
    mission reports; ``fly=True`` moves the vehicle by the decided setpoint each tick."""

    config: SafetyConfig = field(default_factory=SafetyConfig)
    phase: Phase = Phase.DESCEND
    expected_mode: str | Collection[str] = "OFFBOARD"
    proposed: VelocitySetpoint | None = field(
        default_factory=lambda: VelocitySetpoint(0.0, 0.0, 0.3)
    )
    detection_age_s: float | None = 0.05
    frame_age_s: float | None = 0.03
    detection: Detection | None = None
    fly: bool = False
    deck_alt_m: float = 0.0
    """With ``fly``: the surface under the vehicle is this high above home (height = alt - it)."""
    clock: FakeClock = field(default_factory=FakeClock)
    decisions: list[SafetyDecision] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.supervisor = Supervisor(self.config, self.clock)
        self.snapshot = healthy_snapshot(self.clock())

    def vehicle(self, **fields: Any) -> None:
        """Change what the telemetry says from now on."""
        self.snapshot = replace(self.snapshot, **fields)

    @property
    def last(self) -> SafetyDecision:
        return self.decisions[-1]

    def tick(self, dt_s: float = TICK_S) -> SafetyDecision:
        self.clock.advance(dt_s)
        if self.fly and self.decisions:
            self._move(dt_s, self.last.setpoint)
        self.snapshot = replace(self.snapshot, t_s=self.clock())
        decision = self.supervisor.decide(
            self.snapshot,
            self.proposed,
            self.detection_age_s,
            self.frame_age_s,
            self.expected_mode,
            self.phase,
            detection=self.detection,
        )
        self.decisions.append(decision)
        return decision

    def run(self, seconds: float, dt_s: float = TICK_S) -> SafetyDecision:
        for _ in range(round(seconds / dt_s)):
            self.tick(dt_s)
        return self.last

    def run_until(
        self, done: Callable[[SafetyDecision], bool], timeout_s: float, dt_s: float = TICK_S
    ) -> SafetyDecision:
        """Tick until ``done(decision)``; AssertionError naming the last decision on timeout."""
        for _ in range(round(timeout_s / dt_s)):
            if done(self.tick(dt_s)):
                return self.last
        last = self.decisions[-1] if self.decisions else None
        raise AssertionError(f"not done within {timeout_s} s; last decision: {last}")

    def _move(self, dt_s: float, sp: VelocitySetpoint | None) -> None:
        v = (0.0, 0.0, 0.0) if sp is None else (sp.north_m_s, sp.east_m_s, sp.down_m_s)
        n, e, d = self.snapshot.position_ned_m
        pos = (n + v[0] * dt_s, e + v[1] * dt_s, d + v[2] * dt_s)
        self.vehicle(position_ned_m=pos, velocity_ned_m_s=v, height_m=-pos[2] - self.deck_alt_m)
