"""The control loop's side of the final descent's jump gate (``flightapp/safety/jump_gate.py``):
each fresh detection is judged with the vehicle's pose at its frame's capture, and a rejection
is logged once per frame.

The pose comes from a history of the telemetry (``flightapp/estimation/pose_buffer.py``), as
the estimator's does, not from the tick's snapshot: the frame was captured tens of milliseconds
before the tick that judges it (median 18–51 ms, docs/BENCHMARKS.md, "capture → the tick that
uses it begins"), and in a gust the attitude changes by degrees in that time, about 2 cm of
the deck's place per degree at 1 m. Where the history cannot say (a telemetry gap, no attitude
yet), the gate has no pose and uses its level camera model.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from flightapp.estimation.pose_buffer import PoseBuffer, PoseSample
from flightapp.safety.jump_gate import GatePose, JumpGate
from flightapp.telemetry import TelemetryCache
from flightapp.vision.detection import Detection

POSE_EXTRAPOLATION_S = 0.1
"""How far past the newest telemetry sample a capture may be and still get a pose: two 20 Hz
position periods, so one late or lost position packet does not drop the gate to its level
model (the estimator's history answers 0.05 s)."""


class DetectionGate:
    def __init__(self, max_jump_m: float, hfov_deg: float, event: Callable[..., None]) -> None:
        """``event(kind, **fields)``: the mission's event log."""
        self._jump = JumpGate(max_jump_m, hfov_deg)
        self._poses = PoseBuffer(max_extrapolation_s=POSE_EXTRAPOLATION_S)
        self._event = event

    def observe(self, cache: TelemetryCache) -> None:
        """The newest pose into the history; every tick, before ``admitted``."""
        if cache.position is None or cache.attitude is None:
            return
        pos, att = cache.position, cache.attitude.value
        self._poses.add(PoseSample.from_telemetry(pos.t_s, pos.value, att))

    def pose_at(self, t_s: float | None) -> GatePose | None:
        """The vehicle's pose at ``t_s`` for the gate, or None where the history cannot say."""
        p = None if t_s is None else self._poses.at(t_s)
        if p is None:
            return None
        return GatePose(p.north_m, p.east_m, p.roll_deg, p.pitch_deg, p.yaw_deg)

    def admitted(
        self,
        det: Detection,
        seq: int,
        captured_t: float | None,
        height_m: float | None,
        over_deck: bool,
    ) -> bool:
        """Is frame ``seq``'s detection flown (``JumpGate.judge``)? ``captured_t``: its capture
        time on the telemetry's clock; ``over_deck``: the supervisor's final descent."""
        first = seq != self._jump.judged_seq
        pose = self.pose_at(captured_t)
        verdict = self._jump.judge(det, seq, height_m, over_deck, pose)
        if not verdict.admitted and first:
            jump = verdict.jump_m
            fields: dict[str, Any] = {
                "seq": seq,
                "jump_m": None if jump is None else round(jump, 2),
                "why": "the deck would have moved further than safety.final_jump_max_m",
            }
            self._event("detection_rejected", **fields)
        return verdict.admitted
