"""Reference detectors the benchmark scores beside ``BoatDetector``, built from the same stages.

- ``PaperDetector``: the seed paper's pipeline as written ("Image Detection"): grey → Gaussian
  blur → Lucas–Kanade flow against the previous frame → the changed points → their centroid → a
  mask from it over the grey image → Canny → dilation then erosion → the largest contour → its
  centre (moments). The paper does not say what shape the mask has or whether it keeps or removes
  the region around the reflections, so both readings are here (``mode``): ``keep`` a disc
  around the centroid (the boat sought near the reflections), or ``remove`` it (the glare
  masked out). The disc's radius is twice the RMS spread of the changed points, at least 15 %
  of the image width. Full resolution, as the paper's C++ node ran.
- ``ThresholdDetector``: the plain baseline: grey → blur → Otsu threshold → opening → largest
  contour → its centre. No flow, no model of the water.

Both return ``Detection | None`` like ``BoatDetector.detect`` and need a previous frame only
for the paper's flow (the first frame gives None).
"""

from __future__ import annotations

from typing import Literal, cast

import cv2
import numpy as np

from flightapp.vision import flow, stages
from flightapp.vision.detection import Detection
from flightapp.vision.stages import U8

MIN_AREA_FULL_PX = 600.0


def _detection(contour: np.ndarray, w: int, h: int, confidence: float) -> Detection:
    u, v = stages.moments_centre(contour)
    return Detection(
        dx_px=u + 0.5 - w / 2,
        dy_px=v + 0.5 - h / 2,
        area_px=float(cv2.contourArea(contour)),
        confidence=confidence,
        image_w_px=w,
        image_h_px=h,
        outline_px=contour.reshape(-1, 2).astype(np.int32),
    )


def _largest(mask: U8) -> np.ndarray | None:
    found, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not found:
        return None
    best = max(found, key=cv2.contourArea)
    return best if cv2.contourArea(best) >= MIN_AREA_FULL_PX else None


class PaperDetector:
    """The paper's pipeline (see the module docstring)."""

    def __init__(self, mode: Literal["keep", "remove"] = "keep") -> None:
        self.mode = mode
        self._prev: U8 | None = None
        self.times_s: dict[str, float] = {}

    def detect(self, image: np.ndarray) -> Detection | None:
        g = stages.to_grey(image, 1 << 16)  # full resolution
        grey = cast(U8, cv2.GaussianBlur(g.grey, (5, 5), 0))
        prev, self._prev = self._prev, grey
        if prev is None or prev.shape != grey.shape:
            return None
        f = flow.glint_flow(
            prev, grey, max_points=200, quality=0.01, min_distance_px=5, flow_px=1.0, win_px=15
        )
        pts = f.glint_pts
        c = flow.centroid(pts)
        if c is None:
            return None
        spread = float(np.sqrt(((pts - np.array(c, np.float32)) ** 2).sum(axis=1).mean()))
        radius = max(2.0 * spread, 0.15 * g.full_w_px)
        disc = stages.roi_mask(grey.shape, c, radius)
        mask = disc if self.mode == "keep" else cv2.bitwise_not(disc)
        edges = stages.edges(stages.apply_mask(grey, mask), 50, 150)
        closed = stages.dilate_erode(edges, 5, iterations=2)
        best = _largest(closed)
        return None if best is None else _detection(best, g.full_w_px, g.full_h_px, 1.0)


class ThresholdDetector:
    """Otsu threshold + largest contour (see the module docstring)."""

    def detect(self, image: np.ndarray) -> Detection | None:
        g = stages.to_grey(image, 1 << 16)
        grey = cast(U8, cv2.GaussianBlur(g.grey, (5, 5), 0))
        _, mask = cv2.threshold(grey, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        mask = stages.open_mask(cast(U8, mask), 5)
        best = _largest(mask)
        return None if best is None else _detection(best, g.full_w_px, g.full_h_px, 1.0)
