"""The detector's stages: small pure functions with typed results (see docs/DETECTOR.md).

In the paper's order: grey (and downscale) → Gaussian blur → Lucas–Kanade flow against the
previous frame to find the moving light reflections → their centroid → a mask over the grey image
→ Canny → dilation then erosion → the largest contour → its centre. ``BoatDetector`` composes
them; the paper-faithful variant in ``benchmarks/reference_detectors.py`` composes them the
paper's way. Images here are single-channel uint8 at the working resolution unless said.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]


class BadFrame(ValueError):
    """The frame is not an image the detector can use (the message says why)."""


@dataclass(frozen=True)
class GreyFrame:
    grey: U8
    """Grey image at the working resolution."""
    scale: float
    """Full-frame pixels per working pixel."""
    full_w_px: int
    full_h_px: int


def checked_frame(image: object) -> U8:
    """A frame every detector accepts: uint8, H×W grey (H×W×1 is taken as grey), H×W×3 BGR or
    H×W×4 BGRA, at least 16×16. Raises ``BadFrame`` naming what is wrong."""
    if not isinstance(image, np.ndarray):
        raise BadFrame(f"expected a numpy image, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise BadFrame(f"expected uint8 pixels, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (3, 4))):
        raise BadFrame(f"expected an H×W×3 BGR or H×W grey image, got shape {image.shape}")
    h, w = image.shape[:2]
    if h < 16 or w < 16:
        raise BadFrame(f"image too small: {w}×{h}")
    return cast(U8, image)


def to_grey(image: NDArray[np.generic], work_width_px: int) -> GreyFrame:
    """Check a frame (``checked_frame``) and make it grey at ``work_width_px`` wide (never
    upscaled). Raises ``BadFrame`` for the wrong type, shape or an empty frame."""
    pixels = checked_frame(image)
    h, w = pixels.shape[:2]
    if pixels.ndim == 3:
        code = cv2.COLOR_BGR2GRAY if pixels.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        grey = cast(U8, cv2.cvtColor(pixels, code))
    else:
        grey = pixels
    work_w = min(work_width_px, w)
    if work_w < w:
        work_h = max(1, round(h * work_w / w))
        grey = cast(U8, cv2.resize(grey, (work_w, work_h), interpolation=cv2.INTER_AREA))
    return GreyFrame(np.ascontiguousarray(grey), w / work_w, w, h)


def blur(grey: U8, sigma_px: float) -> U8:
    """The paper's Gaussian blur (its equation 1)."""
    if sigma_px <= 0:
        return grey
    return cast(U8, cv2.GaussianBlur(grey, (0, 0), sigma_px))


@dataclass(frozen=True)
class WaterLevel:
    level: float
    """Mean grey of the dark class (the water's diffuse light)."""
    threshold: float
    """Grey level above which a pixel is brighter than the water (Otsu, with a floor)."""
    spread: float
    """Otsu's between-class separation: the two classes' mean difference, grey levels."""


def otsu_split(values: U8) -> tuple[float, float, float]:
    """Otsu's two-class split of grey values: (threshold, dark mean, bright mean). The threshold
    is the midpoint of the two class means (OpenCV's Otsu returns the lowest level of the best
    plateau, which puts a flat surface's noise on both sides)."""
    hist = np.bincount(values.reshape(-1), minlength=256).astype(np.float64)
    levels = np.arange(256, dtype=np.float64)
    w0 = np.cumsum(hist)
    m0 = np.cumsum(hist * levels)
    w1 = w0[-1] - w0
    mu0 = m0 / np.maximum(w0, 1)
    mu1 = (m0[-1] - m0) / np.maximum(w1, 1)
    between = w0 * w1 * (mu0 - mu1) ** 2
    t = int(np.argmax(between))
    if between[t] <= 0:  # one grey level only: no split
        mean = float(m0[-1] / max(w0[-1], 1))
        return mean, mean, mean
    return (float(mu0[t]) + float(mu1[t])) / 2, float(mu0[t]), float(mu1[t])


def water_level(grey: U8, min_contrast: float, min_ratio: float) -> WaterLevel:
    """The water's grey level and the threshold above it. Otsu's method splits the histogram
    into dark (water) and bright (boat, glints, foam); the water level is the dark class's mean
    and the threshold is ``min_ratio`` × that level but at least ``min_contrast`` above it (a
    ratio, because lighting scales water and boat alike)."""
    _, level, bright = otsu_split(grey)
    thr = max(level * min_ratio, level + min_contrast)
    return WaterLevel(level, thr, bright - level)


def flat_mask(grad: U8, max_gradient: float) -> U8:
    """Pixels whose 3×3 neighbourhood spans at most ``max_gradient`` grey levels: the boat's
    painted surfaces are flat, glitter and foam are not."""
    return cast(U8, cv2.threshold(grad, max_gradient, 255, cv2.THRESH_BINARY_INV)[1])


def bright_mask(grey: U8, threshold: float) -> U8:
    return cast(U8, cv2.threshold(grey, threshold, 255, cv2.THRESH_BINARY)[1])


def roi_mask(shape: tuple[int, ...], centre: tuple[float, float], radius_px: float) -> U8:
    """A disc around a centre: the paper's mask built from the centroid of the changed points."""
    m = np.zeros(shape[:2], np.uint8)
    c = (round(centre[0]), round(centre[1]))
    cv2.circle(m, c, max(1, round(radius_px)), 255, -1)
    return m


def apply_mask(grey: U8, mask: U8) -> U8:
    return cast(U8, cv2.bitwise_and(grey, grey, mask=mask))


def edges(grey: U8, low: float, high: float) -> U8:
    """Canny edges."""
    return cast(U8, cv2.Canny(grey, low, high))


def _kernel(size_px: int) -> U8:
    return cast(U8, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size_px, size_px)))


def dilate_erode(mask: U8, size_px: int, iterations: int = 1) -> U8:
    """The paper's morphology: dilation followed by erosion (a closing) joins broken edges and
    fills small gaps."""
    if size_px <= 1 or iterations <= 0:
        return mask
    k = _kernel(size_px)
    return cast(U8, cv2.erode(cv2.dilate(mask, k, iterations=iterations), k, iterations=iterations))


def open_mask(mask: U8, size_px: int) -> U8:
    """Erosion then dilation: removes bright specks smaller than the kernel (single glints)."""
    if size_px <= 1:
        return mask
    return cast(U8, cv2.morphologyEx(mask, cv2.MORPH_OPEN, _kernel(size_px)))


@dataclass(frozen=True)
class Candidate:
    contour: NDArray[np.int32]
    """(N, 1, 2) in working pixels."""
    area_px: float
    """Enclosed area, working pixels."""
    solidity: float
    """Area over the area of its convex hull (a hull seen from above is convex: near 1)."""
    touches_border: bool
    rectangularity: float
    """Area over the minimum-area rectangle's (the hull: 0.9; glitter and foam: less)."""
    fill: float
    """Share of the enclosed area that the mask itself covers (holes are flicker or dark)."""
    texture: float
    """Mean 3×3 grey-level spread inside (away from the outline) over the mean grey: painted
    surfaces are flat (the deck edges and the H add a little), glitter and foam are not."""
    saturated: float
    """Share of the enclosed area at ``SATURATED`` grey or above: sun glints clip, the boat's
    painted surfaces (but the white H) do not."""


SATURATED = 245


def gradient(grey: U8) -> U8:
    """Morphological gradient: the grey-level spread of each 3×3 neighbourhood."""
    k = np.ones((3, 3), np.uint8)
    return cast(U8, cv2.subtract(cv2.dilate(grey, k), cv2.erode(grey, k)))


def candidates(
    mask: U8, raw: U8, grey: U8, grad: U8, min_area_px: float, max_count: int = 8
) -> list[Candidate]:
    """Outer contours of the cleaned ``mask`` with at least ``min_area_px``, the ``max_count``
    largest, largest first; ``raw`` (the mask before cleaning) gives each one's ``fill``,
    ``grey`` and its ``grad`` the ``texture``."""
    found, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    h, w = mask.shape[:2]
    sized = [(float(cv2.contourArea(c)), c) for c in found]
    sized = sorted((a for a in sized if a[0] >= min_area_px), key=lambda a: -a[0])[:max_count]
    out = []
    for area, c in sized:
        hull_area = float(cv2.contourArea(cv2.convexHull(c)))
        x, y, cw, ch = cv2.boundingRect(c)
        border = x <= 0 or y <= 0 or x + cw >= w or y + ch >= h
        (_, _), (rw, rh), _ = cv2.minAreaRect(c)
        inside = np.zeros((ch, cw), np.uint8)
        cv2.drawContours(inside, [c], 0, 255, -1, offset=(-x, -y))
        covered = cv2.countNonZero(cv2.bitwise_and(inside, raw[y : y + ch, x : x + cw]))
        core = cv2.erode(  # away from the outline (outside the patch counts as outside)
            inside, np.ones((5, 5), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0
        )
        if cv2.countNonZero(core) == 0:
            core = inside
        patch = grey[y : y + ch, x : x + cw]
        spread = cv2.mean(grad[y : y + ch, x : x + cw], mask=core)[0]
        level = cv2.mean(patch, mask=core)[0]
        clipped = cv2.countNonZero(cv2.bitwise_and(inside, cv2.inRange(patch, SATURATED, 255)))
        out.append(
            Candidate(
                np.asarray(c, np.int32),
                area,
                area / max(hull_area, 1e-9),
                border,
                area / max(rw * rh, 1e-9),
                covered / max(cv2.countNonZero(inside), 1),
                spread / max(level, 1.0),
                clipped / max(cv2.countNonZero(inside), 1),
            )
        )
    return out


def points_inside(contour: NDArray[np.int32], points: F32) -> int:
    """How many points lie inside (or on) a contour."""
    x, y, w, h = cv2.boundingRect(contour)
    n = 0
    for px, py in points:
        if x <= px <= x + w and y <= py <= y + h:
            n += cv2.pointPolygonTest(contour, (float(px), float(py)), False) >= 0
    return n


def moments_centre(contour: NDArray[np.int32]) -> tuple[float, float]:
    """The paper's centre: the contour's centroid from its moments."""
    m = cv2.moments(contour)
    if m["m00"] <= 0:
        x, y, w, h = cv2.boundingRect(contour)
        return x + w / 2, y + h / 2
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


def rect_centre(contour: NDArray[np.int32]) -> tuple[float, float]:
    """Centre of the minimum-area rectangle around the contour: for the hull (symmetric about
    the deck centre lengthwise, unlike its area, which the pointed bow shifts aft) it is the
    deck centre."""
    (cx, cy), _, _ = cv2.minAreaRect(contour)
    return float(cx), float(cy)
