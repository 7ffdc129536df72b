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

The gate works in metres on the deck's plane (pixels × height / focal length): in FINAL a
detection is admitted only within ``max_jump_m`` of the last admitted one, however long ago
that was, compared two ways: as an offset from the vehicle (a deck the vehicle follows keeps
it), and as a place in the local frame, the vehicle's own motion since then taken out (a gust
that pushes the vehicle off a deck it cannot see keeps that: fault campaign of 2026-12-24,
flight 35 of seed 2415, two true detections 0.31 and 0.33 m off after a 6.7 m/s gust in a
0.9 s gap, rejected before this). Either within the limit admits.

Above FINAL every detection is admitted and becomes the reference, so nothing changes up high,
where the supervisor's cone, the steady-approach rule and the next frames
correct a false answer. A rejected detection is as if the frame had shown no boat: the
controller gets nothing and the supervisor carries the last steady command down, which is what
the final descent does without a detection anyway. So the worst the gate does is turn a true
detection that jumped further than the limit in both frames (a gust over a moving deck, say;
not seen) into none.
There is no re-anchoring in FINAL: false answers near the deck come in runs that agree with
each other (the case above: six in 0.6 s, within 0.3 m of each other).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightapp.vision.detection import Detection

MIN_HEIGHT_M = 0.2
"""Heights below this count as this (a rangefinder near its minimum range)."""


@dataclass(frozen=True)
class GateVerdict:
    admitted: bool
    jump_m: float | None
    """How far the deck moved from the reference (m); None when there was nothing to compare."""


class JumpGate:
    def __init__(self, max_jump_m: float, hfov_deg: float) -> None:
        if not (math.isfinite(max_jump_m) and max_jump_m > 0):
            raise ValueError(f"JumpGate max_jump_m: {max_jump_m!r} must be finite and > 0")
        self.max_jump_m = max_jump_m
        self._tan_half = math.tan(math.radians(hfov_deg) / 2)
        self._ref_m: tuple[float, float] | None = None
        self._ref_place: tuple[float, float] | None = None
        self._seq: int | None = None
        self._verdict = GateVerdict(True, None)

    def reset(self) -> None:
        self._ref_m, self._ref_place, self._seq = None, None, None

    def offset_m(self, det: Detection, height_m: float) -> tuple[float, float]:
        """The deck centre's offset from the point below the camera, in metres (image right,
        image down)."""
        scale = self._tan_half * max(height_m, MIN_HEIGHT_M) / (det.image_w_px / 2)
        return det.dx_px * scale, det.dy_px * scale

    def judge(
        self,
        det: Detection,
        seq: int,
        height_m: float | None,
        final: bool,
        pose: tuple[float, float, float] | None = None,
    ) -> GateVerdict:
        """Each detection is judged once (by frame sequence); later ticks get the same answer.
        ``pose``: the vehicle's (north m, east m, heading deg) at this tick, if known."""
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
        pose: tuple[float, float, float] | None,
    ) -> GateVerdict:
        if height_m is None or not math.isfinite(height_m):
            return GateVerdict(True, None)  # no scale: nothing to compare in metres
        here = self.offset_m(det, height_m)
        place = None if pose is None or not all(map(math.isfinite, pose)) else _place(here, pose)
        ref, ref_place, jump = self._ref_m, self._ref_place, None
        if ref is not None:
            jump = math.hypot(here[0] - ref[0], here[1] - ref[1])
            if place is not None and ref_place is not None:
                jump = min(jump, math.hypot(place[0] - ref_place[0], place[1] - ref_place[1]))
        if final and jump is not None and not jump <= self.max_jump_m:
            return GateVerdict(False, jump)
        self._ref_m, self._ref_place = here, place
        return GateVerdict(True, jump)


def _place(offset_m: tuple[float, float], pose: tuple[float, float, float]) -> tuple[float, float]:
    """The deck centre in the local frame: the vehicle's (north, east) plus the offset turned by
    its heading (image right = body right; image down = behind the vehicle)."""
    north, east, heading_deg = pose
    right, back = offset_m
    c, s = math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg))
    fwd = -back
    return north + c * fwd - s * right, east + s * fwd + c * right
