"""The appearance-agnostic boat detector: whatever departs from a robust model of the water and
looks most like a boat (no paint colour, no hull colour, one frame at a time).

Per frame (docs/DETECTOR.md, "An appearance-agnostic detector"):

1. downscale to ``work_width_px`` (area average) and convert to YCrCb;
2. the water model and its departures (``water_model.py``: cell medians and MADs, background
   cells, bright / dark / chroma departures, shadows and dense glints taken out, opening and
   closing);
3. candidates (``water_candidates.py``): the largest regions, ragged ones split, close pieces
   joined, each measured;
4. each candidate's **score** is a linear sum of its measurements (``SCORE_WEIGHTS``, a logistic
   regression fitted on the tuning frames: the score is the log-odds that the region is the
   boat); the best candidate is the boat if its score is at least ``min_score``;
5. its centre is the centre of the region's minimum-area rectangle (a hull is symmetric about
   the middle of its length; the area centroid is pulled aft by a pointed bow), reported as
   offsets from the image centre in full-frame pixels. The confidence is the logistic of the
   score.

No frame differencing (so no ego-motion to undo, and stills work as well as video). Bad frames
raise ``BadFrame`` like ``BoatDetector``; ``last_trace`` is a ``DetectorTrace`` (the overlay and
the replay CSV read it), ``last_regions`` the scored candidates.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import cast

import cv2
import numpy as np

from flightapp.vision.detection import Detection
from flightapp.vision.detector import ClassicDetector, DetectorLike, DetectorParams, DetectorTrace
from flightapp.vision.stages import U8, Candidate, checked_frame
from flightapp.vision.water_candidates import Planes, Region, candidates
from flightapp.vision.water_model import (
    Departures,
    WaterModel,
    WaterParams,
    departures,
    water_model,
)

__all__ = [
    "BEFORE_REFUSALS",
    "SCORE_WEIGHTS",
    "WATER_STAGES",
    "HybridDetector",
    "WaterDetectorParams",
    "WaterModelDetector",
]

WATER_STAGES = ("resize", "model", "departures", "candidates", "score")
"""The timed stages, in order (``DetectorTrace.times_s``)."""

SCORE_WEIGHTS: dict[str, float] = {
    "bias": 0.392,
    "log_area": 1.128,
    "solidity": -0.616,
    "log_aspect": -1.069,
    "round": -6.590,
    "thin": -19.630,
    "rectangularity": 7.168,
    "clipped": -1.835,
    "bright": -1.955,
    "dark": -2.101,
    "chroma": 1.198,
    "edge": 0.121,
    "crisp": -0.203,
    "texture": -0.029,
    "contrast": -0.016,
    "border": 1.286,
    "shore": -8.048,
    "glint_field": 1.718,
    "fill": 1.817,
    "huge": 3.357,
    "glitter": -3.899,
    "dominance": 0.240,
    "peers": -0.311,
    "borders": -1.405,
    "multi_side": 0.504,
    "span": 2.958,
}
"""Weight of each term of the score (``_terms``; ``bias`` is the constant): a logistic regression
(L2 1.0 on standardised terms) fitted on every candidate of the tuning frames, a candidate being
the boat when its centre is on the hull and it covers at least 40 % of it. Tuning frames:
randomised renders from seeds 600000, 610000, 620000 (20 per family and 40-100 boat-free
each), 150 randomised with the boat at the image's edges (630000), 180 of the original look
(seeds 1000), and the real development photographs whose name hashes even (weight 3)."""


@dataclass(frozen=True)
class WaterDetectorParams:
    water: WaterParams = field(default_factory=WaterParams)
    min_area_full_px: float = 40.0
    """Smallest boat, full-frame pixels: a 5 m x 2 m boat about 160 m away through the flight
    camera (f = 320 px). The flight's 2-20 m never needs it this small; the real photographs
    taken from far away do."""
    max_regions: int = 8
    """Regions measured per frame, largest first."""
    min_score: float = 0.0
    """The best candidate is the boat when its log-odds are at least this (0: even odds)."""
    min_interior_sd: float | None = 1.5
    """A candidate whose luma inside varies by less than this many water spreads
    (``interior_sd``), and that is not a clean rectangle (``foam_max_rectangularity``), is not
    the boat: whitecaps and wake foam are flat white blobs, a hull carries its deck, cabin,
    rim and shading. Small white boats on the real photographs' tuning half measured down to
    1.7. None: not tested."""
    foam_max_rectangularity: float = 0.85
    """The flat-interior refusal spares a candidate at least this rectangular (a flat-painted
    hull in a noise-free frame); the whitecaps it is for measured 0.43-0.70."""
    glint_patch: tuple[float, float] | None = (0.6, 0.3)
    """(clipped, glint field): a candidate with at least this share of clipped pixels *and*
    this share inside the dense-glint field is the sun's glint patch (its clipped core with the
    glitter round it), not the boat (the flight frame it is for: 0.66, 0.45). A white boat in
    glitter on the real photographs' tuning half measured 0.53-0.57 clipped. None: not
    tested."""


BEFORE_REFUSALS = WaterDetectorParams(min_interior_sd=None, glint_patch=None)
"""The water model as it was before the foam and glint-patch refusals (2026-12-23), for the
benchmarks' side-by-side rows."""


def _terms(f: dict[str, float]) -> dict[str, float]:
    """The score's terms: the measurements and a few hinges of them."""
    t = dict(f)
    t["round"] = max(0.0, math.log(1.6) - f["log_aspect"])  # buoys, foam: aspect under 1.6
    t["thin"] = max(0.0, f["log_aspect"] - 1.6)  # wakes, surf, piers: aspect over 5
    t["huge"] = max(0.0, f["log_area"] - math.log(0.3))  # over 30 % of the frame
    t["glitter"] = f["glint_field"] * f["bright"]
    t["multi_side"] = max(0.0, f["borders"] - 1.0)
    return t


def score(features: dict[str, float]) -> float:
    t = _terms(features)
    return SCORE_WEIGHTS["bias"] + sum(w * t[k] for k, w in SCORE_WEIGHTS.items() if k != "bias")


def _as_candidate(r: Region) -> Candidate:
    f = r.features
    return Candidate(
        r.contour,
        r.area_px,
        f["solidity"],
        r.touches_border,
        f["rectangularity"],
        f["fill"],
        f["texture"],
        f["clipped"],
    )


class WaterModelDetector:
    """No state between frames (``reset`` is there for the same interface). Not thread-safe."""

    def __init__(self, params: WaterDetectorParams | None = None) -> None:
        self.params = params or WaterDetectorParams()
        self.last_trace = DetectorTrace()
        self.last_regions: list[Region] = []
        self.last_model: WaterModel | None = None
        self.last_departures: Departures | None = None

    def reset(self) -> None:
        """Nothing to forget: each frame is detected on its own."""

    def refused(self, f: dict[str, float]) -> str | None:
        """Why a candidate cannot be the boat whatever its score (foam, the glint patch), or
        None."""
        p = self.params
        if (
            p.min_interior_sd is not None
            and f["interior_sd"] < p.min_interior_sd
            and f["rectangularity"] < p.foam_max_rectangularity
        ):
            return "foam"
        if p.glint_patch is not None:
            clipped, field_ = p.glint_patch
            if f["clipped"] >= clipped and f["glint_field"] >= field_:
                return "glint patch"
        return None

    def detect(self, image: np.ndarray) -> Detection | None:
        """The boat in ``image`` (H×W×3 BGR uint8; grey works, without chroma), or None."""
        p, wp = self.params, self.params.water
        tr = DetectorTrace()
        self.last_trace = tr
        clock = time.perf_counter
        t = [clock()]
        img = checked_frame(image)
        if img.ndim == 2:
            img = cast(U8, cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        elif img.shape[2] == 4:
            img = cast(U8, cv2.cvtColor(img, cv2.COLOR_BGRA2BGR))
        full_h, full_w = img.shape[:2]
        work_w = min(wp.work_width_px, full_w)
        s = full_w / work_w
        if work_w < full_w:
            size = (work_w, max(16, round(full_h / s)))
            img = cast(U8, cv2.resize(img, size, interpolation=cv2.INTER_AREA))
        ycc = cast(U8, cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb))
        tr.scale = s
        t.append(clock())
        model = water_model(ycc, wp)
        self.last_model = model
        t.append(clock())
        dep = departures(ycc, model, wp)
        self.last_departures = dep
        luma = np.ascontiguousarray(ycc[:, :, 0])
        tr.grey, tr.mask, tr.cleaned, tr.bright = luma, dep.raw, dep.cleaned, dep.bright
        t.append(clock())
        planes = Planes.of(luma, model.background[:, :, 0], float(model.spread[0]), dep)
        regions = candidates(planes, p.min_area_full_px / (s * s), p.max_regions)
        t.append(clock())
        for r in regions:
            r.score = score(r.features)
            if self.refused(r.features) is not None:
                r.score = -math.inf
        self.last_regions = regions
        tr.candidates = [_as_candidate(r) for r in regions]
        best = max(regions, key=lambda r: r.score, default=None)
        det = None
        if best is None:
            tr.reason = "nothing departs from the water"
        elif best.score == -math.inf:
            tr.reason = "only foam or the sun's glint patch departs from the water"
        elif best.score < p.min_score:
            tr.reason = f"no candidate looks like a boat (best log-odds {best.score:.1f})"
        else:
            tr.chosen = tr.candidates[regions.index(best)]
            u, v = best.centre
            tr.centre_work_px = (u, v)
            full_u, full_v = (u + 0.5) * s, (v + 0.5) * s
            outline = np.round((best.contour.reshape(-1, 2) + 0.5) * s - 0.5).astype(np.int32)
            det = Detection(
                dx_px=full_u - full_w / 2,
                dy_px=full_v - full_h / 2,
                area_px=best.area_px * s * s,
                confidence=1.0 / (1.0 + math.exp(-best.score)),
                image_w_px=full_w,
                image_h_px=full_h,
                outline_px=outline,
            )
        t.append(clock())
        tr.times_s = dict(zip(WATER_STAGES, np.diff(t).tolist(), strict=True))
        return det


class HybridDetector:
    """Both detectors on every frame. The classic one's answer where it found the deck's paint
    on the boat that the water model found, or found the paint and the water model nothing (the
    paint's centre is the more precise); the water model's answer otherwise. "On the boat": the
    paint's centre inside the water model's region, or within 0.6 of its length of its centre
    (another boat's deck, or an orange buoy, elsewhere in the frame is refused). The classic
    detector's answers without the paint are not used (on randomised scenes they are mostly on
    the water). ``last_trace`` is the trace of the detector whose answer was taken;
    ``last_source`` names it (``paint``, ``water_model``, ``learned`` or ``none``).

    ``fallback``: another paint-free detector in the water model's place (``detector.kind:
    hybrid_learned`` passes the learned one, ``learned_detector.py``)."""

    def __init__(
        self,
        classic: DetectorParams | None = None,
        water: WaterDetectorParams | None = None,
        fallback: DetectorLike | None = None,
        fallback_name: str = "water_model",
    ) -> None:
        self.classic = ClassicDetector(classic)
        self.water: DetectorLike = fallback if fallback is not None else WaterModelDetector(water)
        self.fallback_name = fallback_name if fallback is not None else "water_model"
        self.last_trace = DetectorTrace()
        self.last_source = "none"

    def reset(self) -> None:
        self.classic.reset()
        self.water.reset()

    def detect(self, image: np.ndarray) -> Detection | None:
        old = self.classic.detect(image)
        new = self.water.detect(image)
        paint = old is not None and self.classic.last_trace.paint is not None
        if old is not None and paint and self._agrees(old, new):
            self.last_trace, self.last_source = self.classic.last_trace, "paint"
            return old
        self.last_trace = self.water.last_trace
        self.last_source = self.fallback_name if new is not None else "none"
        return new

    def _agrees(self, paint: Detection, found: Detection | None) -> bool:
        """The paint is on the water model's boat (inside its outline, or within 0.6 of its
        length of its centre), or the water model found nothing."""
        if found is None:
            return True
        if found.outline_px is None:
            return False
        u, v = paint.image_w_px / 2 + paint.dx_px, paint.image_h_px / 2 + paint.dy_px
        outline = found.outline_px.reshape(-1, 1, 2).astype(np.float32)
        if cv2.pointPolygonTest(outline, (u, v), False) >= 0:
            return True
        (_, _), (w, h), _ = cv2.minAreaRect(outline)
        reach = 0.6 * max(w, h)
        return math.hypot(paint.dx_px - found.dx_px, paint.dy_px - found.dy_px) <= reach
