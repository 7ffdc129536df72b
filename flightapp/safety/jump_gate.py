"""The final descent's jump gate: a detection that puts the deck further from the last one than
it could have moved is not flown.

In the final descent (the supervisor's FINAL, below ``final_descent_height_m`` over the deck)
the deck fills the view, detections get rare, and the last command is what the vehicle flies
down the last metre (the supervisor's blind final descent). One false answer there is flown to
the touchdown: in-process, the learned detector at 1.03 m put the deck 0.8 m to the side of
where it had been 50 ms before (confidence 0.47, its threshold 0.45), the P-controller turned
that into its full 0.25 m/s and the vehicle touched down 0.60 m from the deck centre
(``benchmarks/mission_inprocess.py --controller p --tests 10 --seed 4257 --set
detector.kind=learned``, flight 3; docs/SAFETY.md, "The final descent's jump gate").

The gate works in metres on the deck's plane (pixels × height / focal length, the camera's tilt
taken out with the estimator's geometry, ``relative_ne``): in FINAL a detection is admitted
only within ``max_jump_m`` of the last admitted one, however long ago, compared two ways, either
within the limit admitting: as an offset from the vehicle (a deck the vehicle follows keeps
it), and as a place in the local frame, the vehicle's own motion taken out (a gust that pushes
the vehicle off a deck it cannot see keeps that: fault campaign of 2026-12-24, seed 2415,
flight 35, two true detections 0.31 and 0.33 m off after a 6.7 m/s gust in a 0.9 s gap were
rejected by the offset comparison alone).

Above FINAL every detection is admitted and becomes the reference, so nothing changes up high,
where the supervisor's cone, the steady-approach rule and the next frames correct a false
answer. A rejected detection is as if the frame had shown no boat: the controller gets nothing
and the supervisor carries the last steady command down, which is what the final descent does
without a detection anyway.

There is no re-anchoring in FINAL (false answers near the deck come in runs that agree with
each other: the case above, six in 0.6 s within 0.3 m of each other). The price: a true
detection that jumped further than the limit in both comparisons shuts out the rest of the
final descent's detections (not seen). A limit that grew with the time since the last admitted
answer (0.2 m/s) was tried and let a persistent false answer in below 0.7 m, where its pixels
make few metres: 0.24 m off instead of 0.10 m in
``tests/test_mission.py::test_a_false_jump_in_the_final_descent_is_not_flown``.

The gate applies to what the pixel controllers (``p``, ``actor``) and the supervisor see; the
tracker (``track``, ``landing_target``) feeds every detection to its estimator, whose own
Mahalanobis gate judges it (docs/ESTIMATION.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightapp.estimation.measurement import relative_ne
from flightapp.vision.detection import Detection

MIN_HEIGHT_M = 0.2
"""Heights below this count as this (a rangefinder near its minimum range)."""


@dataclass(frozen=True)
class GateVerdict:
    admitted: bool
    jump_m: float | None
    """How far the deck moved from the reference (m); None when there was nothing to compare."""


@dataclass(frozen=True)
class GatePose:
    """The vehicle at the tick: local position (m) and attitude (deg)."""

    north_m: float
    east_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float

    def is_finite(self) -> bool:
        v = (self.north_m, self.east_m, self.roll_deg, self.pitch_deg, self.yaw_deg)
        return all(map(math.isfinite, v))


@dataclass(frozen=True)
class _Ref:
    level: tuple[float, float]
    """The offset as a level camera sees it (image right, down) m: compared when one of the
    two has no pose."""
    rel: tuple[float, float]
    """The deck from the camera: (north, east) m with a pose, else (image right, down) m."""
    place: tuple[float, float] | None
    """The deck in the local frame (north, east) m; None without a pose."""


class JumpGate:
    def __init__(self, max_jump_m: float, hfov_deg: float) -> None:
        if not (math.isfinite(max_jump_m) and max_jump_m > 0):
            raise ValueError(f"JumpGate max_jump_m: {max_jump_m!r} must be finite and > 0")
        self.max_jump_m = max_jump_m
        self._tan_half = math.tan(math.radians(hfov_deg) / 2)
        self._ref: _Ref | None = None
        self._seq: int | None = None
        self._verdict = GateVerdict(True, None)

    def offset_m(self, det: Detection, height_m: float) -> tuple[float, float]:
        """The deck centre's offset from the point below a level camera, in metres (image
        right, image down)."""
        scale = self._tan_half * max(height_m, MIN_HEIGHT_M) / (det.image_w_px / 2)
        return det.dx_px * scale, det.dy_px * scale

    @property
    def judged_seq(self) -> int | None:
        """The frame sequence of the last detection judged (None before any)."""
        return self._seq

    def judge(
        self,
        det: Detection,
        seq: int,
        height_m: float | None,
        final: bool,
        pose: GatePose | None = None,
    ) -> GateVerdict:
        """Each detection is judged once (by frame sequence); later ticks get the same answer.
        ``pose``: the vehicle at the frame's capture, if known (its tilt is taken out of the
        offset; ``flightapp/detection_gate.py`` finds it)."""
        if seq == self._seq:
            return self._verdict
        self._seq = seq
        self._verdict = self._judge(det, height_m, final, pose)
        return self._verdict

    def _judge(
        self,
        det: Detection,
        height_m: float | None,
        final: bool,
        pose: GatePose | None,
    ) -> GateVerdict:
        if height_m is None or not math.isfinite(height_m):
            return GateVerdict(True, None)  # no scale: nothing to compare in metres
        here = self._reference(det, height_m, pose)
        if here is None:  # a ray above the horizon: no deck below; not flown in FINAL
            return GateVerdict(not final, None)
        ref, jump = self._ref, None
        if ref is not None:
            if here.place is not None and ref.place is not None:
                jump = min(_dist(here.rel, ref.rel), _dist(here.place, ref.place))
            else:  # the pose came or went: the level camera model on both
                jump = _dist(here.level, ref.level)
        if final and jump is not None and not jump <= self.max_jump_m:
            return GateVerdict(False, jump)
        self._ref = here
        return GateVerdict(True, jump)

    def _reference(self, det: Detection, height_m: float, pose: GatePose | None) -> _Ref | None:
        h = max(height_m, MIN_HEIGHT_M)
        level = self.offset_m(det, h)
        if pose is None or not pose.is_finite():
            return _Ref(level, level, None)
        focal = (det.image_w_px / 2) / self._tan_half
        r = math.radians
        try:
            rel = relative_ne(
                det.dx_px, det.dy_px, focal, r(pose.roll_deg), r(pose.pitch_deg), r(pose.yaw_deg), h
            )
        except ValueError:
            return None
        return _Ref(level, rel, (pose.north_m + rel[0], pose.east_m + rel[1]))


def _dist(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])
