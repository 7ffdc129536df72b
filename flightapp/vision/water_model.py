"""A robust per-frame model of the water, and the pixels that depart from it (no paint colour).

The appearance-agnostic detector (``water_detector.py``; docs/DETECTOR.md, "An
appearance-agnostic detector") does not look for a boat: it models the water and keeps what is
not water. Per frame, at the working resolution, in YCrCb (a linear luma/chroma space: an
exposure change scales all three alike and the thresholds follow):

1. **Cells**: a grid of ``cells_x`` x ``cells_y`` cells; each cell's median and MAD per channel
   (every second pixel). The water's own spread is the median of the cells' MADs.
2. **Background cells**: a cell is background when it is uniform (its MAD at most
   ``cell_mad_max`` times the water's) and either (a) like at least ``min_bg_frac`` of the
   uniform cells (the water; or a second large background such as a beach, a black mask, a cloud
   shadow), or (b) on a smooth surface over the frame (a robust quadratic fit of the cell medians:
   the brightness gradient towards the sun or a vignette). A boat is neither: it covers few cells
   and makes them non-uniform or unlike their surroundings.
3. **The model**: the other cells take the inverse-distance mean of the background cells; the
   medians and ``k`` x the spreads are interpolated over the frame (bilinear), so the model
   follows illumination gradients.
4. **Departures**: a pixel is brighter, darker or of another chroma than the model by more than
   ``k`` (luma) or ``k_chroma`` (Cr, Cb) spreads. Two kinds of departure are water, not objects:
   - *shadows*: darker, with the water's own chromaticity (chroma over luma within
     ``shadow_tau``): the boat's shadow on the water, and cloud shadows;
   - *glints*: small bright peaks (a white top-hat over ``glint_top`` with a ``glint_px`` kernel)
     where they are dense (more than ``glint_field`` of a ``glint_win_px`` window): sun glitter.
     Isolated peaks, such as the thin white rim of a small boat, are kept.
5. **Cleaning**: an opening (``open_px``: specks) then a closing (``close_px``: joins a hull cut
   by its own details).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from flightapp.vision.stages import U8

F32 = NDArray[np.float32]
K3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class WaterParams:
    """The water model's settings (tuned on the randomised renders' tuning seeds, 600000+,
    and half of the real development photographs; see docs/DETECTOR.md)."""

    work_width_px: int = 320
    """Width the frame is processed at (never upscaled); offsets stay in full-frame pixels."""
    cells_x: int = 16
    cells_y: int = 12
    """The grid of the water model: 20 x 20 px cells at 320 x 240."""
    k: float = 5.0
    """Luma departure, in the water's robust spreads (1.4826 MAD)."""
    k_chroma: float = 5.0
    """Chroma (Cr, Cb) departure, in spreads."""
    floor: tuple[float, float, float] = (3.0, 2.0, 2.0)
    """Least spread per channel (Y, Cr, Cb): a flat render or a clipped sky has MAD 0."""
    cell_mad_max: float = 2.0
    """A cell is uniform when its MAD is at most this many times the water's."""
    k_cell: float = 3.0
    """Cells are alike (and on the smooth fit) within this many spreads."""
    min_bg_frac: float = 0.2
    """A background colour covers at least this share of the cells."""
    sd_min_frac: float = 0.7
    """A cell's spread is at least this share of the water's (calm cells next to waves)."""
    shadow_tau: float = 0.06
    """Shadow: chroma/luma within this of the water's."""
    glint_top: float = 25.0
    """Glint: white top-hat above this many grey levels..."""
    glint_px: int = 5
    """...with this kernel (glints are narrower)..."""
    glint_field: float = 0.12
    """...where at least this share of a window is such peaks..."""
    glint_win_px: int = 31
    """...of this size (working pixels)."""
    open_px: int = 3
    close_px: int = 5


@dataclass
class WaterModel:
    """The model of one frame, at the working resolution."""

    background: U8
    """H x W x 3 YCrCb: the water's colour at each pixel."""
    threshold: U8
    """H x W x 3: the departure thresholds (k spreads) at each pixel."""
    spread: NDArray[np.float64]
    """The water's robust spread per channel (Y, Cr, Cb)."""
    cells_ok: NDArray[np.bool_]
    """cells_y x cells_x: the cells taken as background."""


@dataclass
class Departures:
    """Masks (0/255) of one frame at the working resolution."""

    bright: U8
    dark: U8
    chroma: U8
    shadow: U8
    glint: U8
    glint_field: U8
    raw: U8
    """Departures, without shadows and glints."""
    cleaned: U8
    """``raw`` opened then closed: what the candidates are cut from."""


_ELLIPSES: dict[int, U8] = {}


def ellipse(size_px: int) -> U8:
    if size_px not in _ELLIPSES:
        _ELLIPSES[size_px] = cast(
            U8, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size_px, size_px))
        )
    return _ELLIPSES[size_px]


def cell_stats(img: U8, cy: int, cx: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-cell median and 1.4826 x MAD of each channel (every second pixel), (cy*cx, 3)."""
    h, w = img.shape[:2]
    ch, cw = max(1, h // cy), max(1, w // cx)
    blk = img[: ch * cy : 2, : cw * cx : 2]
    hh, ww = blk.shape[0] // cy, blk.shape[1] // cx
    blk = blk[: hh * cy, : ww * cx].reshape(cy, hh, cx, ww, 3).transpose(0, 2, 4, 1, 3)
    vals = np.ascontiguousarray(blk).reshape(cy * cx, 3, hh * ww)
    mid = (hh * ww) // 2
    # numpy sorts 8-bit integers by radix with kind="stable": twice as fast as a partition here
    med = np.sort(vals, axis=2, kind="stable")[:, :, mid]
    dev = np.abs(vals.astype(np.int16) - med[:, :, None]).astype(np.uint8)
    mad = np.sort(dev, axis=2, kind="stable")[:, :, mid]
    return med.astype(np.float64), 1.4826 * mad.astype(np.float64)


_IDW: dict[tuple[int, int], NDArray[np.float64]] = {}


def _idw(cy: int, cx: int) -> NDArray[np.float64]:
    """Inverse-distance weights between the cells of a grid (cached)."""
    if (cy, cx) not in _IDW:
        yy, xx = np.divmod(np.arange(cy * cx), cx)
        d2 = (yy[:, None] - yy[None, :]) ** 2 + (xx[:, None] - xx[None, :]) ** 2
        _IDW[cy, cx] = 1.0 / np.maximum(d2, 0.5) ** 1.5
    return _IDW[cy, cx]


def _alike_counts(
    med: NDArray[np.float64], uni: NDArray[np.bool_], tol: NDArray[np.float64]
) -> NDArray[np.int64]:
    """For each cell, how many uniform cells have a median within ``tol`` in every channel."""
    m = med[uni].astype(np.float32)
    near = np.ones((len(med), len(m)), bool)
    for c in range(3):
        near &= np.abs(med[:, c, None].astype(np.float32) - m[None, :, c]) <= tol[c]
    return cast(NDArray[np.int64], near.sum(axis=1))


def _smooth_fit(
    med: NDArray[np.float64],
    uni: NDArray[np.bool_],
    cy: int,
    cx: int,
    spread: NDArray[np.float64],
    k: float,
) -> NDArray[np.bool_]:
    """Cells on a robust quadratic surface over the frame (three reweighted fits)."""
    yy, xx = np.divmod(np.arange(cy * cx), cx)
    u, v = (xx + 0.5) / cx - 0.5, (yy + 0.5) / cy - 0.5
    a = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], 1)
    wts = uni.astype(np.float64) + 1e-3
    near = np.zeros(len(med), bool)
    for _ in range(3):
        coef = np.linalg.lstsq(a * wts[:, None], med * wts[:, None], rcond=None)[0]
        near = (np.abs(med - a @ coef) / spread).max(axis=1) <= k
        wts = near * uni + 1e-3
    return near & uni


def water_model(img: U8, p: WaterParams) -> WaterModel:
    """The water model of a YCrCb frame at the working resolution (see the module docstring)."""
    h, w = img.shape[:2]
    cy, cx = p.cells_y, p.cells_x
    med, mad = cell_stats(img, cy, cx)
    floor = np.asarray(p.floor, np.float64)
    spread = np.maximum(np.median(mad, axis=0), floor)
    uni = np.all(mad <= p.cell_mad_max * spread, axis=1)
    group = _alike_counts(med, uni, p.k_cell * spread) >= p.min_bg_frac * len(med)
    ok = uni & (group | _smooth_fit(med, uni, cy, cx, spread, p.k_cell))
    if not ok.any():
        ok = uni if uni.any() else np.ones_like(ok)
    sd = np.maximum(np.maximum(mad, floor), p.sd_min_frac * spread)
    bg = med.copy()
    if not ok.all():
        wt = _idw(cy, cx)[~ok][:, ok]
        wt /= wt.sum(axis=1, keepdims=True)
        bg[~ok] = wt @ med[ok]
        sd[~ok] = wt @ sd[ok]
    kvec = np.array([p.k, p.k_chroma, p.k_chroma])
    grid_bg = np.clip(np.round(bg), 0, 255).astype(np.uint8).reshape(cy, cx, 3)
    grid_thr = np.clip(np.round(sd * kvec), 1, 255).astype(np.uint8).reshape(cy, cx, 3)
    size = (w, h)
    return WaterModel(
        cast(U8, cv2.resize(grid_bg, size, interpolation=cv2.INTER_LINEAR)),
        cast(U8, cv2.resize(grid_thr, size, interpolation=cv2.INTER_LINEAR)),
        spread,
        ok.reshape(cy, cx),
    )


def _shadow(img: U8, model: WaterModel, dark: U8, tau: float) -> U8:
    """Dark pixels with the water's chromaticity (checked on the dark pixels only)."""
    out = np.zeros_like(dark)
    found = cv2.findNonZero(dark)  # raster order, as np.nonzero, and ten times faster
    if found is None or tau <= 0:
        return out
    xs, ys = cast(NDArray[np.int32], found).reshape(-1, 2).T
    px = img[ys, xs].astype(np.float32)
    bg = model.background[ys, xs].astype(np.float32)
    y, by = px[:, 0] + 1.0, bg[:, 0] + 1.0
    same = np.all(np.abs((px[:, 1:] - 128) / y[:, None] - (bg[:, 1:] - 128) / by[:, None]) < tau, 1)
    keep = same & (y > 0.25 * by)
    out[ys[keep], xs[keep]] = 255
    return out


def _above(img: object, level: float) -> U8:
    """0/255: pixels above ``level``."""
    return cast(U8, cv2.threshold(cast(U8, img), level, 255, cv2.THRESH_BINARY)[1])


def departures(img: U8, model: WaterModel, p: WaterParams) -> Departures:
    """What is not water in a YCrCb frame (see the module docstring)."""
    y, by, ty = img[:, :, 0], model.background[:, :, 0], model.threshold[:, :, 0]
    bright = cast(U8, cv2.compare(cv2.subtract(y, by), ty, cv2.CMP_GT))
    dark = cast(U8, cv2.compare(cv2.subtract(by, y), ty, cv2.CMP_GT))
    chroma = cast(
        U8,
        cv2.bitwise_or(
            cv2.compare(
                cv2.absdiff(img[:, :, 1], model.background[:, :, 1]),
                model.threshold[:, :, 1],
                cv2.CMP_GT,
            ),
            cv2.compare(
                cv2.absdiff(img[:, :, 2], model.background[:, :, 2]),
                model.threshold[:, :, 2],
                cv2.CMP_GT,
            ),
        ),
    )
    shadow = _shadow(img, model, dark, p.shadow_tau)
    if shadow.any():
        not_shadow = cv2.bitwise_not(shadow)
        dark = cast(U8, cv2.bitwise_and(dark, not_shadow))
        chroma = cast(U8, cv2.bitwise_and(chroma, not_shadow))
    mask = cv2.bitwise_or(cv2.bitwise_or(bright, dark), chroma)
    top = cv2.morphologyEx(y, cv2.MORPH_TOPHAT, ellipse(p.glint_px))
    peaks = cv2.bitwise_and(_above(top, p.glint_top), bright)
    density = cv2.blur(peaks, (p.glint_win_px,) * 2)  # 255 x the share of peaks
    field = _above(density, 255.0 * p.glint_field)
    glint = cast(U8, cv2.bitwise_and(cv2.dilate(peaks, K3), field))
    raw = cast(U8, cv2.bitwise_and(mask, cv2.bitwise_not(glint)))
    cleaned = raw
    if p.open_px > 1:
        cleaned = cast(U8, cv2.morphologyEx(cleaned, cv2.MORPH_OPEN, ellipse(p.open_px)))
    if p.close_px > 1:
        cleaned = cast(U8, cv2.morphologyEx(cleaned, cv2.MORPH_CLOSE, ellipse(p.close_px)))
    return Departures(bright, dark, chroma, shadow, glint, field, raw, cleaned)
