"""One tick's inputs, cleaned: NaN/inf and impossible values become "unknown", judged on the safe
side (a NaN age is infinitely old, a NaN position is no position). The supervisor never raises
on bad telemetry."""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightapp.safety.types import VehicleSnapshot, VelocitySetpoint, finite_or_none
from flightapp.vision.detection import Detection

Vec3 = tuple[float, float, float]

CLOCK_SKEW_TOLERANCE_S = 0.05
"""Capture stamps and our clock are both CLOCK_MONOTONIC on this computer: a few ms of negative
age is thread skew; more means the stamp comes from another clock and cannot be trusted."""


@dataclass(frozen=True)
class TickInputs:
    now: float
    position: Vec3 | None
    velocity: Vec3 | None
    altitude_m: float | None
    height_m: float | None
    heading_deg: float | None
    battery_frac: float | None
    battery_v: float | None
    telemetry_age_s: float
    heartbeat_age_s: float
    frame_age_s: float | None
    fresh: bool
    """A detection no older than ``max_frame_age_s``."""
    offset_frac: float | None
    """The boat's offset from the image centre over the shorter half-axis; None if unknown."""
    proposed: VelocitySetpoint | None

    @property
    def pose_finite(self) -> bool:
        return self.position is not None and self.velocity is not None


def clean_inputs(
    now: float,
    snapshot: VehicleSnapshot,
    proposed: VelocitySetpoint | None,
    detection_age_s: float | None,
    frame_age_s: float | None,
    detection: Detection | None,
    max_frame_age_s: float,
) -> TickInputs:
    position = _vec3(snapshot.position_ned_m)
    snapshot_age_s = (
        max(0.0, now - t) if (t := finite_or_none(snapshot.t_s)) is not None else math.inf
    )
    det_age = _event_age(detection_age_s)
    return TickInputs(
        now=now,
        position=position,
        velocity=_vec3(snapshot.velocity_ned_m_s),
        altitude_m=None if position is None else -position[2],
        height_m=finite_or_none(snapshot.height_m),
        heading_deg=finite_or_none(snapshot.heading_deg),
        battery_frac=finite_or_none(snapshot.battery_frac),
        battery_v=finite_or_none(snapshot.battery_v),
        telemetry_age_s=_staleness(snapshot.telemetry_age_s) + snapshot_age_s,
        heartbeat_age_s=_staleness(snapshot.heartbeat_age_s) + snapshot_age_s,
        frame_age_s=_event_age(frame_age_s),
        fresh=det_age is not None and det_age <= max_frame_age_s,
        offset_frac=None if detection is None else _offset_frac(detection),
        proposed=proposed,
    )


def _vec3(values: tuple[float, float, float]) -> Vec3 | None:
    try:
        a, b, c = (finite_or_none(v) for v in values)
    except (TypeError, ValueError):
        return None
    if a is None or b is None or c is None:
        return None
    return (a, b, c)


def _staleness(age_s: float) -> float:
    """An age for a "how stale is it" check: unknown or untrustworthy counts as infinitely old."""
    age = finite_or_none(age_s)
    if age is None or age < -CLOCK_SKEW_TOLERANCE_S:
        return math.inf
    return max(0.0, age)


def _event_age(age_s: float | None) -> float | None:
    """An age for "when did it last happen": unknown or untrustworthy counts as never."""
    age = finite_or_none(age_s)
    if age is None or age < -CLOCK_SKEW_TOLERANCE_S:
        return None
    return max(0.0, age)


def _offset_frac(detection: Detection) -> float | None:
    half = min(detection.image_w_px, detection.image_h_px) / 2.0
    d = finite_or_none(detection.distance_px)
    if d is None or half <= 0:
        return None
    return d / half
