"""The deck centre inside a detected hull: the paper's last step, made precise.

The paper takes the centre of the largest contour. Our boat's reference point (where the
vehicle should land, and what the ground truth gives) is the centre of the landing deck, which is
the centre of the hull; the hull's contour centre is off it because the pointed bow moves the
area aft, the cabin often cuts the bow off the contour, and the hull's sides show at an angle.
Two refinements, tried in this order by ``BoatDetector``:

- ``colour_deck``: the deck by its paint (hue and saturation hold in shadow and glare);
- ``deck_centre``: grey only (a mono camera, or the paint not found): across the hull the middle
  of its bright top, along it the middle of the darker deck.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from flightapp.vision.stages import U8, Candidate, dilate_erode, moments_centre, otsu_split


@dataclass(frozen=True)
class DeckEstimate:
    """Where the deck centre is, from the hull's bright top and the darker deck on it."""

    centre: tuple[float, float]
    """Working pixels."""
    axis: tuple[float, float]
    """Unit vector along the hull."""
    length_px: float
    """The deck's extent along the hull."""
    width_px: float
    """The hull top's extent across the hull."""


def longest_run(flags: NDArray[np.bool_], max_gap: float) -> tuple[int, int] | None:
    """First and last index of the longest run of True, bridging runs of False no longer than
    ``max_gap``; None when there is no True."""
    idx = np.flatnonzero(flags)
    if len(idx) == 0:
        return None
    breaks = np.flatnonzero(np.diff(idx) > max_gap + 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(idx) - 1]])
    k = int(np.argmax(idx[ends] - idx[starts]))
    return int(idx[starts[k]]), int(idx[ends[k]])


def _principal_axis(xs: NDArray[np.float64], ys: NDArray[np.float64]) -> tuple[float, float]:
    cov = np.cov(np.stack([xs, ys]))
    vals, vecs = np.linalg.eigh(cov)
    ax = vecs[:, int(np.argmax(vals))]
    return float(ax[0]), float(ax[1])


def deck_centre(
    grey: U8,
    flat_bright: U8,
    bright: U8,
    hull: Candidate,
    *,
    grow_frac: float,
    band_frac: float,
    gap_frac: float,
    min_deck_frac: float,
    deck_ratio: tuple[float, float] = (0.55, 0.92),
) -> DeckEstimate | None:
    """The deck centre inside a hull found by the contour stage.

    The boat's reference point is the centre of the hull, which is the centre of the landing
    deck. Seen from above the hull top is the brightest surface and the deck on it is darker
    (amber: about 0.76 of the top's grey; the H on it is bright), so with Otsu's split inside the
    hull:

    - across the hull, the centre is the middle of the *bright top* inside the contour (the
      hull's sides, seen at an angle, are as dark as the deck);
    - along the hull, it is the middle of the *darker deck* (its H closed over) on the hull's
      axis: the cabin and the bow often fall outside the contour, so the hull's own length is
      no guide, and the transom or the bow's sides, also dark, are separate pieces.

    The grey levels are measured on ``flat_bright`` (the mask stage's output: the blurred rim of
    the hull, where its grey falls through the deck's, is not flat), the deck is looked for in
    ``bright`` (every pixel brighter than the water: the H's edges count). ``grow_frac`` grows the
    search beyond the contour (by that share of its size) so parts of the deck that the
    morphology cut off are found. Along the axis the deck may have gaps up to ``gap_frac`` of the
    hull's width (the H's cross-bar); a slice is deck when ``min_deck_frac`` of it is dark.
    ``deck_ratio`` bounds the deck's grey over the top's: darker is the cabin, lighter is not a
    separate surface.
    """
    x, y, w, h = cv2.boundingRect(hull.contour)
    grow = max(2, round(grow_frac * max(w, h)))
    x0, y0 = max(0, x - grow), max(0, y - grow)
    x1, y1 = min(grey.shape[1], x + w + grow), min(grey.shape[0], y + h + grow)
    inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.drawContours(inside, [hull.contour], 0, 255, -1, offset=(-x0, -y0))
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * grow + 1, 2 * grow + 1))  # separable: fast
    grown = cv2.dilate(inside, k)
    region = cv2.bitwise_and(grown, bright[y0:y1, x0:x1])
    roi = grey[y0:y1, x0:x1]
    vals = roi[cv2.bitwise_and(inside, flat_bright[y0:y1, x0:x1]) > 0]
    if vals.size < 32:
        return None
    t, deck_level, top_level = otsu_split(vals)
    if not deck_ratio[0] <= deck_level / max(top_level, 1.0) <= deck_ratio[1]:
        return None  # no surface inside the hull is as much darker than its top as a deck
    ys, xs = np.nonzero(inside)
    ax, ay = _principal_axis(xs.astype(np.float64), ys.astype(np.float64))
    top = roi[ys, xs] > t
    if top.sum() < 16:
        return None
    across_top = -xs[top] * ay + ys[top] * ax
    lo, hi = np.percentile(across_top, [2.0, 98.0])
    mid_across, width = (lo + hi) / 2, hi - lo
    dark = cv2.bitwise_and(cv2.inRange(roi, deck_ratio[0] * top_level, t), region)
    # The profile of the deck along the hull's axis, in a band on the axis: the share of each
    # 1-px slice that is deck-dark. The deck is the longest run of mostly-dark slices, allowing
    # gaps as wide as the H's cross-bar; specks of glitter and thin strips never fill a slice.
    ry, rx = np.nonzero(region)
    band = np.abs(-rx * ay + ry * ax - mid_across) <= band_frac * width
    if band.sum() < 16:
        return None
    by, bx = ry[band], rx[band]
    along = bx * ax + by * ay
    start = float(along.min())
    bins = (along - start).astype(np.intp)
    total = np.bincount(bins)
    deck_bins = np.bincount(bins, weights=dark[by, bx] > 0, minlength=len(total))
    run = longest_run(deck_bins >= min_deck_frac * np.maximum(total, 1), gap_frac * width)
    if run is None:
        return None
    a0, a1 = start + run[0], start + run[1] + 1
    mid_along = (a0 + a1) / 2
    cx = mid_along * ax - mid_across * ay + x0
    cy = mid_along * ay + mid_across * ax + y0
    return DeckEstimate((float(cx), float(cy)), (ax, ay), float(a1 - a0), float(width))


MAX_DECK_ROI_PX = 40_000
"""Largest full-resolution search region for the paint before it is searched coarser."""


@dataclass(frozen=True)
class ColourDeck:
    """The landing deck found by its paint colour, in full-frame pixels."""

    contour: NDArray[np.int32]
    """(N, 1, 2) outline of the deck (its marking closed over)."""
    centre: tuple[float, float]
    area_px: float


def colour_deck(
    image: U8,
    hull: Candidate,
    scale: float,
    *,
    hue_deg: tuple[float, float],
    min_saturation: float,
    grow_frac: float,
    close_frac: float,
    min_area_frac: float,
) -> ColourDeck | None:
    """The deck inside (or just beyond) a hull, by its paint: pixels of the full-resolution BGR
    frame whose hue lies in ``hue_deg`` and saturation above ``min_saturation`` (0..1). Light and
    exposure scale all channels alike, so hue and saturation hold in shadow and glare; water,
    glints, the grey hull and the blue cabin are far from amber. The marking on the deck is
    closed over (kernel ``close_frac`` of the hull's width); the largest piece with at least
    ``min_area_frac`` of the hull's area is the deck, and its centroid the deck centre.

    The search window is the hull's box grown by ``grow_frac``. Where the candidate is only part
    of the boat (the grey aft deck brighter than the water, the painted deck not), the paint runs
    out of the window and its centroid is pulled toward the candidate (measured in-process: 37 px
    median, 0.8 m at 7 m, toward the stern); a piece cut by the window's edge (not the image's)
    is searched again in a window grown by the piece's own size, at most
    ``PAINT_REGROW_PASSES`` times, unless it covers most of the window (``MAX_WINDOW_SHARE``:
    the water's own colour); the piece around the cut one's centre is taken if it is at most
    ``MAX_REGROWN_HULLS`` candidates large."""
    x, y, w, h = cv2.boundingRect(hull.contour)
    grow = grow_frac * max(w, h)
    box = (
        max(0, int((x - grow) * scale)),
        max(0, int((y - grow) * scale)),
        min(image.shape[1], int(np.ceil((x + w + grow) * scale))),
        min(image.shape[0], int(np.ceil((y + h + grow) * scale))),
    )
    (_, _), (rw, rh), _ = cv2.minAreaRect(hull.contour)
    close_px = close_frac * min(rw, rh) * scale
    found = _paint_in(image, box, hue_deg, min_saturation, close_px)
    hull_px = hull.area_px * scale * scale
    for _ in range(PAINT_REGROW_PASSES):
        if found is None or not _cut_by_window(found[0], box, image.shape):
            break
        window_px = (box[2] - box[0]) * (box[3] - box[1])
        if found[2] > MAX_WINDOW_SHARE * window_px:  # the water's own colour, not a deck
            break
        bx, by, bw, bh = cv2.boundingRect(found[0])
        g = float(max(bw, bh))  # the cut piece may be a third of the deck: look that far on
        wider = (
            max(0, min(box[0], int(bx - g))),
            max(0, min(box[1], int(by - g))),
            min(image.shape[1], max(box[2], int(np.ceil(bx + bw + g)))),
            min(image.shape[0], max(box[3], int(np.ceil(by + bh + g)))),
        )
        if wider == box:
            break
        # The same paint, continued: the piece around the cut one's centre (another amber
        # thing in the wider window, a buoy or a second boat's deck, is not taken).
        again = _paint_in(image, wider, hue_deg, min_saturation, close_px, seed=found[1])
        if again is None or again[2] > MAX_REGROWN_HULLS * hull_px:
            break
        box, found = wider, again
    if found is None:
        return None
    outline, centre, area = found
    if area < min_area_frac * hull_px:
        return None
    return ColourDeck(outline, centre, area)


PAINT_REGROW_PASSES = 2
"""How often a deck cut by the search window is searched again in a wider one."""
MAX_WINDOW_SHARE = 0.5
"""Paint over more of the window than this is the background's colour: not searched on."""
MAX_REGROWN_HULLS = 6.0
"""A deck found in a wider window may be this many times the candidate's area (the candidate
may be a part of the hull, the deck about a third of a whole one); more is the water's own
colour (a brown sea in the amber window), and the first answer stands."""
WINDOW_EDGE_PX = 3
"""Paint this close to the window's side is cut by it (the coarse search's outline sits up to
a step's half inside)."""


def _cut_by_window(
    outline: NDArray[np.int32], box: tuple[int, int, int, int], shape: tuple[int, ...]
) -> bool:
    """Does the paint reach a side of the window (within ``WINDOW_EDGE_PX``, a coarse step)
    that is not the image's border?"""
    x0, y0, x1, y1 = box
    bx, by, bw, bh = cv2.boundingRect(outline)
    h, w = shape[:2]
    e = WINDOW_EDGE_PX
    return (
        (bx <= x0 + e and x0 > 0)
        or (by <= y0 + e and y0 > 0)
        or (bx + bw >= x1 - e and x1 < w)
        or (by + bh >= y1 - e and y1 < h)
    )


def _paint_in(
    image: U8,
    box: tuple[int, int, int, int],
    hue_deg: tuple[float, float],
    min_saturation: float,
    close_px: float,
    seed: tuple[float, float] | None = None,
) -> tuple[NDArray[np.int32], tuple[float, float], float] | None:
    """The largest closed piece of paint in a window of the full frame (with ``seed``, a
    full-frame point: the piece containing it): its outline and centroid (full-frame pixels)
    and area, or None."""
    x0, y0, x1, y1 = box
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    roi = image[y0:y1, x0:x1]
    # A big hull (a low camera) is searched at a coarser step: its deck is big too.
    step = max(1, int(np.sqrt((x1 - x0) * (y1 - y0) / MAX_DECK_ROI_PX)))
    if step > 1:
        roi = cast(
            U8, cv2.resize(roi, None, fx=1 / step, fy=1 / step, interpolation=cv2.INTER_AREA)
        )
    hsv = cv2.cvtColor(roi, cv2.COLOR_BGR2HSV)
    lo = (hue_deg[0] / 2, min_saturation * 255, 16)
    hi = (hue_deg[1] / 2, 255, 255)
    paint = cast(U8, cv2.inRange(hsv, lo, hi))
    paint = dilate_erode(paint, max(3, round(close_px / step) | 1))
    found, _ = cv2.findContours(paint, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not found:
        return None
    if seed is None:
        best = np.asarray(max(found, key=cv2.contourArea), np.int32)
    else:
        at = ((seed[0] - x0 + 0.5) / step - 0.5, (seed[1] - y0 + 0.5) / step - 0.5)
        around = [c for c in found if cv2.pointPolygonTest(c, at, False) >= 0]
        if not around:
            return None
        best = np.asarray(max(around, key=cv2.contourArea), np.int32)
    area = float(cv2.contourArea(best)) * step * step
    cx, cy = moments_centre(best)
    # Coarse pixel j covers full pixels [j*step, (j+1)*step): its centre index is (j+0.5)*step-0.5.
    cx, cy = (cx + 0.5) * step - 0.5, (cy + 0.5) * step - 0.5
    outline = (np.round((best + 0.5) * step - 0.5) + np.array([x0, y0])).astype(np.int32)
    return outline, (cx + x0, cy + y0), area
