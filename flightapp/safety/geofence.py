"""Geofence: a horizontal radius around home and an altitude band, judged on where the vehicle
will have stopped, not on where it is (PX4's GF_ACTION acts only after the breach).

Prediction, for the horizontal plane and for the vertical separately::

    predicted = position + v·latency + v̂·|v|²/(2·decel)        (reaction, then braking)

Two layers:

- ``clamp``: a proposed setpoint may not move toward a bound faster than the vehicle could stop
  ``fence_margin_m`` inside it: the largest safe approach speed for a distance d is
  v = a·(−L + √(L² + 2d/a)) (from d = v·L + v²/2a). Motion along or away from a bound is free.
- ``check``: if the *measured* motion already ends beyond the radius or the ceiling (wind, a stale
  setpoint, a stalled loop), the verdict is ``fence_action`` (RETURN by default) before the breach.

The floor is soft: it is enforced by ``clamp`` only, and lifted while the boat is below us (the
final descent goes under it, onto the deck). It is not a RETURN trigger, because the lost-target
climb starts from below it legitimately.

States (recomputed every tick; the supervisor latches the handover)::

    CLEAR ──a proposal would end inside the margin──► CLAMPING ──proposal fits again──► CLEAR
      │                                                  │
      └──── measured motion ends beyond radius/ceiling ──┴──► BREACH ──► fence_action
"""

from __future__ import annotations

import math
from dataclasses import replace
from enum import StrEnum

from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import Rule, VelocitySetpoint, Verdict

Vec3 = tuple[float, float, float]

AT_HOME_M = 1e-3
"""Closer to home than this there is no outward direction: the fence is a full radius away."""


class FenceState(StrEnum):
    CLEAR = "clear"
    CLAMPING = "clamping"
    BREACH = "breach"


def stopping_distance_m(speed_m_s: float, decel_m_s2: float) -> float:
    """v²/2a: how far a vehicle at ``speed_m_s`` travels while braking at ``decel_m_s2``."""
    return speed_m_s * speed_m_s / (2.0 * decel_m_s2)


def max_approach_speed_m_s(distance_m: float, decel_m_s2: float, latency_s: float) -> float:
    """The fastest approach that still stops within ``distance_m`` after ``latency_s``."""
    if distance_m <= 0.0:
        return 0.0
    a, lat = decel_m_s2, latency_s
    return a * (-lat + math.sqrt(lat * lat + 2.0 * distance_m / a))


def predict_ned_m(position: Vec3, velocity: Vec3, latency_s: float, decel_m_s2: float) -> Vec3:
    """Where the vehicle ends if it reacts after ``latency_s`` and then brakes at ``decel_m_s2``."""
    n, e, d = position
    vn, ve, vd = velocity
    speed_h = math.hypot(vn, ve)
    reach_h = latency_s + (speed_h / (2.0 * decel_m_s2))  # seconds of motion at speed_h
    reach_v = latency_s + (abs(vd) / (2.0 * decel_m_s2))
    return (n + vn * reach_h, e + ve * reach_h, d + vd * reach_v)


class Geofence:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = FenceState.CLEAR
        self.predicted_ned_m: Vec3 | None = None

    def check(self, position: Vec3 | None, velocity: Vec3 | None) -> Verdict | None:
        """The hard layer, on the measured state. None position: unknown (the estimator rule
        handles it)."""
        if position is None or velocity is None:
            self.state, self.predicted_ned_m = FenceState.CLEAR, None
            return None
        c = self.config
        pred = predict_ned_m(position, velocity, c.latency_s, c.decel_m_s2)
        self.predicted_ned_m = pred
        r_now, r_pred = math.hypot(position[0], position[1]), math.hypot(pred[0], pred[1])
        alt_now, alt_pred = -position[2], -pred[2]
        why = None
        if r_now > c.fence_radius_m:
            why = f"{r_now:.1f} m from home, outside the {c.fence_radius_m:g} m fence"
        elif r_pred > c.fence_radius_m:
            why = (
                f"would stop {r_pred:.1f} m from home (now {r_now:.1f} m), "
                f"beyond the {c.fence_radius_m:g} m fence"
            )
        elif alt_now > c.fence_max_alt_m:
            why = f"{alt_now:.1f} m above home, over the {c.fence_max_alt_m:g} m ceiling"
        elif alt_pred > c.fence_max_alt_m:
            why = (
                f"would stop {alt_pred:.1f} m above home, over the {c.fence_max_alt_m:g} m ceiling"
            )
        if why is None:
            self.state = FenceState.CLEAR
            return None
        self.state = FenceState.BREACH
        return Verdict(Rule.GEOFENCE, c.fence_action, f"geofence: {why}")

    def clamp(
        self, setpoint: VelocitySetpoint, position: Vec3 | None, floor_active: bool
    ) -> tuple[VelocitySetpoint, str | None]:
        """The soft layer: ``setpoint`` with any too-fast approach to a bound removed, and a note
        saying what was cut (None if nothing). Call after ``check`` in the same tick."""
        if position is None:
            return setpoint, None
        c = self.config
        notes: list[str] = []
        vn, ve, vd = setpoint.north_m_s, setpoint.east_m_s, setpoint.down_m_s
        r = math.hypot(position[0], position[1])
        if r > AT_HOME_M:
            un, ue = position[0] / r, position[1] / r
            outward = vn * un + ve * ue
            allowed = max_approach_speed_m_s(
                c.fence_radius_m - c.fence_margin_m - r, c.decel_m_s2, c.latency_s
            )
            if outward > allowed:
                vn, ve = vn - (outward - allowed) * un, ve - (outward - allowed) * ue
                notes.append(f"outward speed {outward:.2f} → {allowed:.2f} m/s at {r:.1f} m")
        alt = -position[2]
        up_allowed = max_approach_speed_m_s(
            c.fence_max_alt_m - c.fence_margin_m - alt, c.decel_m_s2, c.latency_s
        )
        if -vd > up_allowed:
            notes.append(f"climb {-vd:.2f} → {up_allowed:.2f} m/s at {alt:.1f} m")
            vd = -up_allowed
        if floor_active:
            down_allowed = max_approach_speed_m_s(
                alt - (c.fence_min_alt_m + c.fence_margin_m), c.decel_m_s2, c.latency_s
            )
            if vd > down_allowed:
                notes.append(f"descent {vd:.2f} → {down_allowed:.2f} m/s at {alt:.1f} m (floor)")
                vd = down_allowed
        if not notes:
            return setpoint, None
        if self.state == FenceState.CLEAR:
            self.state = FenceState.CLAMPING
        clamped = replace(setpoint, north_m_s=vn, east_m_s=ve, down_m_s=vd)
        return clamped, "geofence clamp: " + "; ".join(notes)
