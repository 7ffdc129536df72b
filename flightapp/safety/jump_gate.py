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
that was. Above FINAL every detection is admitted and becomes the reference, so nothing
changes up high, where the supervisor's cone, the steady-approach rule and the next frames
correct a false answer. A rejected detection is as if the frame had shown no boat: the
controller gets nothing and the supervisor carries the last steady command down, which is what
the final descent does without a detection anyway; the gate never makes it worse than that.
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
        self._seq: int | None = None
        self._verdict = GateVerdict(True, None)

    def reset(self) -> None:
        self._ref_m, self._seq = None, None

    def offset_m(self, det: Detection, height_m: float) -> tuple[float, float]:
        """The deck centre's offset from the point below the camera, in metres (image right,
        image down)."""
        scale = self._tan_half * max(height_m, MIN_HEIGHT_M) / (det.image_w_px / 2)
        return det.dx_px * scale, det.dy_px * scale

    def judge(self, det: Detection, seq: int, height_m: float | None, final: bool) -> GateVerdict:
        """Each detection is judged once (by frame sequence); later ticks get the same answer."""
        if seq == self._seq:
            return self._verdict
        self._seq = seq
        self._verdict = self._judge(det, height_m, final)
        return self._verdict

    def _judge(self, det: Detection, height_m: float | None, final: bool) -> GateVerdict:
        if height_m is None or not math.isfinite(height_m):
            return GateVerdict(True, None)  # no scale: nothing to compare in metres
        here = self.offset_m(det, height_m)
        ref, jump = self._ref_m, None
        if ref is not None:
            jump = math.hypot(here[0] - ref[0], here[1] - ref[1])
        if final and jump is not None and not jump <= self.max_jump_m:
            return GateVerdict(False, jump)
        self._ref_m = here
        return GateVerdict(True, jump)
