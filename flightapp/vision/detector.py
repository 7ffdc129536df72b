"""The boat detector: the paper's pipeline, with the reflections as the water model.

Per frame (stages in ``stages.py``, ``flow.py``, ``deck.py``; what differs from the paper, why,
and the numbers are in docs/DETECTOR.md):

1. grey, downscaled to ``work_width_px`` (offsets are reported in full-frame pixels);
2. Gaussian blur;
3. what changed since the previous frame: the flickering sun reflections. The paper tracks
   corner points with Lucas–Kanade (optional here, ``flow_max_points``); by default the dense
   frame difference after undoing exposure steps, which finds the same glints in less time;
4. the mask over the grey image: the paper keeps a region around the centroid of the changed
   points. On our water the glint patch is where the sun reflects, not where the boat is, so the
   reflections model the *water* instead: the mask keeps what is brighter than the water (a
   ratio over Otsu's dark class), flat (painted surfaces) and did not flicker;
5. the paper's morphology: specks removed (opening), then dilation followed by erosion;
6. contours, largest first; the first that looks like a hull is the boat: solid and flat, and
   with the deck's paint on it (or, in grey, not clipped like glare, rectangular, with a
   darker deck);
7. its centre: the deck's (by paint, else by grey), else the contour's rectangle; offsets from
   the image centre.

The first frame has no previous one: step 3 is skipped and the detection's confidence lowered.
Bad frames raise ``BadFrame`` (a ``ValueError`` naming what is wrong); frames without contrast
(black, saturated, fog) give ``None``; ``last_trace.reason`` says why there is no detection.

That is ``ClassicDetector``. ``BoatDetector`` (what the app builds from the config's
``detector`` section) runs the detector that ``DetectorParams.kind`` names: ``classic`` (this
one), ``water_model`` (``water_detector.WaterModelDetector``, which needs no paint colour) or
``hybrid`` (``water_detector.HybridDetector``: this one where it finds the paint, else the water
model); ``make_detector`` returns the chosen one itself.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, cast

import cv2
import numpy as np

from flightapp.vision import deck as deck_mod
from flightapp.vision import flow as flow_mod
from flightapp.vision import stages
from flightapp.vision.detection import Detection
from flightapp.vision.detector_params import DetectorParams
from flightapp.vision.flow import GlintFlow
from flightapp.vision.stages import U8, BadFrame, Candidate

__all__ = [
    "STAGES",
    "BadFrame",
    "BoatDetector",
    "ClassicDetector",
    "DetectorParams",
    "DetectorTrace",
    "make_detector",
]

STAGES = ("grey", "blur", "flow", "mask", "morphology", "contours", "centre")
"""The timed stages, in order (``DetectorTrace.times_s``)."""


@dataclass
class DetectorTrace:
    """What one ``detect`` call saw: for the overlay, the replay CSV and the benchmark."""

    grey: U8 | None = None
    scale: float = 1.0
    """Full-frame pixels per working pixel."""
    flow: GlintFlow = field(default_factory=GlintFlow.empty)
    flicker: U8 | None = None
    """Pixels that changed since the previous frame (the reflections)."""
    glint_centroid: tuple[float, float] | None = None
    """Centroid of the changed points (working pixels), as the paper computes it."""
    water: stages.WaterLevel | None = None
    bright: U8 | None = None
    mask: U8 | None = None
    """Bright, flat and steady: the mask over the grey image."""
    cleaned: U8 | None = None
    candidates: list[Candidate] = field(default_factory=list)
    chosen: Candidate | None = None
    paint: deck_mod.ColourDeck | None = None
    deck: deck_mod.DeckEstimate | None = None
    centre_work_px: tuple[float, float] | None = None
    reason: str = ""
    """Why there is no detection (empty when there is one)."""
    times_s: dict[str, float] = field(default_factory=dict)


class ClassicDetector:
    """Keeps the previous grey frame for the change stage. Not thread-safe."""

    def __init__(self, params: DetectorParams | None = None) -> None:
        self.params = params or DetectorParams()
        self._prev: U8 | None = None
        self.last_trace = DetectorTrace()

    def reset(self) -> None:
        """Forget the previous frame (after a gap in the stream or a new camera)."""
        self._prev = None

    def detect(self, image: np.ndarray) -> Detection | None:
        """The boat in ``image`` (H×W×3 BGR uint8; H×W grey works without the paint test), or
        None. Raises ``BadFrame`` for a frame of the wrong type or shape."""
        p = self.params
        tr = DetectorTrace()
        self.last_trace = tr
        clock = time.perf_counter
        t = [clock()]
        g = stages.to_grey(image, p.work_width_px)
        t.append(clock())
        grey = stages.blur(g.grey, p.blur_sigma_px)
        tr.grey, tr.scale = grey, g.scale
        t.append(clock())
        prev, self._prev = self._prev, grey
        if prev is not None and prev.shape != grey.shape:
            prev = None
        if prev is not None:
            self._changes(tr, prev, grey)
        t.append(clock())
        tr.water = stages.water_level(grey, p.min_contrast, p.min_ratio)
        tr.bright = stages.bright_mask(grey, tr.water.threshold)
        grad = stages.gradient(grey)
        mask = cast(U8, cv2.bitwise_and(tr.bright, stages.flat_mask(grad, p.max_gradient)))
        if tr.flicker is not None:
            mask = cast(U8, cv2.bitwise_and(mask, cv2.bitwise_not(tr.flicker)))
        tr.mask = mask
        t.append(clock())
        tr.cleaned = stages.dilate_erode(stages.open_mask(mask, p.open_px), p.close_px)
        t.append(clock())
        min_area = p.min_area_full_px / (g.scale * g.scale)
        tr.candidates = stages.candidates(tr.cleaned, mask, grey, grad, min_area, p.max_candidates)
        t.append(clock())
        tr.chosen = self._choose(tr, image)
        det = self._detection(tr, g, first=prev is None) if tr.chosen is not None else None
        t.append(clock())
        tr.times_s = dict(zip(STAGES, np.diff(t).tolist(), strict=True))
        return det

    def _changes(self, tr: DetectorTrace, prev: U8, grey: U8) -> None:
        p = self.params
        if p.flow_max_points > 0:
            tr.flow = flow_mod.glint_flow(
                prev,
                grey,
                max_points=p.flow_max_points,
                quality=p.flow_quality,
                min_distance_px=p.flow_min_distance_px,
                flow_px=p.flow_px,
                win_px=p.flow_win_px,
            )
        gain = flow_mod.gain_ratio(prev, grey)
        flicker = flow_mod.change_mask(prev, grey, p.change_threshold, gain)
        tr.glint_centroid = flow_mod.mask_centroid(flicker)
        if p.change_dilate_px > 1:
            flicker = cast(U8, cv2.dilate(flicker, np.ones((p.change_dilate_px,) * 2, np.uint8)))
        tr.flicker = flicker

    def _choose(self, tr: DetectorTrace, image: np.ndarray) -> Candidate | None:
        """The largest candidate that looks like a hull: solid and flat, with the deck's paint
        on it; or, without the paint (a grey camera, the deck hidden or out of the frame), not
        clipped like sun glints, roughly rectangular and with a darker deck on it."""
        p = self.params
        water = tr.water
        if water is None or water.spread < p.min_contrast:
            tr.reason = "no contrast in the frame"
            return None
        if not tr.candidates:
            tr.reason = "nothing brighter than the water"
            return None
        glints = tr.flow.glint_pts
        for c in tr.candidates:
            if c.solidity < p.min_solidity or c.texture > p.max_texture:
                continue
            if (
                len(glints)
                and stages.points_inside(c.contour, glints) > p.max_glint_density * c.area_px
            ):
                continue
            paint = self._colour_deck(image, tr, c)
            if paint is not None:  # the deck's paint: no glint or foam has it
                tr.paint = paint
                return c
            if p.grey_only_at_border and self._has_colour(image) and not c.touches_border:
                continue  # a boat in full view shows its deck's paint
            if c.saturated > p.max_saturated or c.rectangularity < p.min_rectangularity:
                continue
            tr.deck = self._grey_deck(tr, c)
            if p.require_deck and not self._deck_like(tr.deck):
                tr.deck = None
                continue
            return c
        tr.reason = "no candidate looks like a hull"
        return None

    def _deck_like(self, d: deck_mod.DeckEstimate | None) -> bool:
        lo, hi = self.params.deck_aspect
        return d is not None and lo * d.width_px <= d.length_px <= hi * d.width_px

    def _has_colour(self, image: np.ndarray) -> bool:
        return self.params.deck_hue_deg is not None and image.ndim == 3 and image.shape[2] == 3

    def _colour_deck(
        self, image: np.ndarray, tr: DetectorTrace, c: Candidate
    ) -> deck_mod.ColourDeck | None:
        p = self.params
        if p.deck_hue_deg is None or not self._has_colour(image):
            return None
        return deck_mod.colour_deck(
            image,
            c,
            tr.scale,
            hue_deg=p.deck_hue_deg,
            min_saturation=p.deck_min_saturation,
            grow_frac=p.deck_grow_frac,
            close_frac=p.deck_close_frac,
            min_area_frac=p.deck_min_area_frac,
        )

    def _grey_deck(self, tr: DetectorTrace, c: Candidate) -> deck_mod.DeckEstimate | None:
        p = self.params
        if tr.grey is None or tr.mask is None or tr.bright is None:
            return None
        return deck_mod.deck_centre(
            tr.grey,
            tr.mask,
            tr.bright,
            c,
            grow_frac=p.deck_grow_frac,
            band_frac=p.deck_band_frac,
            gap_frac=p.deck_gap_frac,
            min_deck_frac=p.deck_min_frac,
        )

    def _detection(self, tr: DetectorTrace, g: stages.GreyFrame, *, first: bool) -> Detection:
        c = tr.chosen
        assert c is not None
        s = g.scale
        if tr.paint is not None:
            # Full-frame pixel i has its centre at i + 0.5 in the camera model's coordinates.
            full_u, full_v = tr.paint.centre[0] + 0.5, tr.paint.centre[1] + 0.5
            tr.centre_work_px = (full_u / s - 0.5, full_v / s - 0.5)
            confidence = 1.0
        else:
            u, v = tr.deck.centre if tr.deck is not None else stages.rect_centre(c.contour)
            tr.centre_work_px = (u, v)
            # Working pixel i covers full-frame [i*s, (i+1)*s): its centre is at (i + 0.5) * s.
            full_u, full_v = (u + 0.5) * s, (v + 0.5) * s
            confidence = 0.7 if tr.deck is not None else 0.4
        if c.touches_border:
            confidence *= 0.7
        if first:
            confidence *= 0.8
        outline = np.round((c.contour.reshape(-1, 2) + 0.5) * s - 0.5).astype(np.int32)
        return Detection(
            dx_px=full_u - g.full_w_px / 2,
            dy_px=full_v - g.full_h_px / 2,
            area_px=c.area_px * s * s,
            confidence=confidence,
            image_w_px=g.full_w_px,
            image_h_px=g.full_h_px,
            outline_px=outline,
        )


class DetectorLike(Protocol):
    """What the app needs of a detector: ``detect``, ``reset`` and ``last_trace``."""

    last_trace: DetectorTrace

    def reset(self) -> None: ...

    def detect(self, image: np.ndarray) -> Detection | None: ...


def make_detector(params: DetectorParams | None = None) -> ClassicDetector | DetectorLike:
    """The detector that ``params.kind`` names (``classic``, ``water_model``, ``hybrid``,
    ``learned``: the packaged network, ``learned_detector.py``, or ``hybrid_learned``: the
    paint where it is on the network's boat, else the network)."""
    params = params or DetectorParams()
    if params.kind in ("learned", "hybrid_learned"):
        from flightapp.vision.learned_detector import LearnedDetector
        from flightapp.vision.water_detector import HybridDetector

        net = LearnedDetector.load()
        if params.kind == "learned":
            return net
        return HybridDetector(params, fallback=net, fallback_name="learned")
    if params.kind == "water_model":
        from flightapp.vision.water_detector import WaterModelDetector

        return WaterModelDetector()
    if params.kind == "hybrid":
        from flightapp.vision.water_detector import HybridDetector

        return HybridDetector(params)
    return ClassicDetector(params)


class BoatDetector:
    """The app's detector: the one ``params.kind`` names, behind one interface (``detect``,
    ``reset``, ``last_trace``, ``params``; ``impl`` is the detector itself)."""

    def __init__(self, params: DetectorParams | None = None) -> None:
        self.params = params or DetectorParams()
        self.impl = make_detector(self.params)

    @property
    def last_trace(self) -> DetectorTrace:
        return self.impl.last_trace

    def reset(self) -> None:
        """Forget the previous frame (after a gap in the stream or a new camera)."""
        self.impl.reset()

    def detect(self, image: np.ndarray) -> Detection | None:
        """The boat in ``image`` (H×W×3 BGR uint8), or None; ``BadFrame`` for a frame of the
        wrong type or shape."""
        return self.impl.detect(image)
