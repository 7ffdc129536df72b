"""Candidate regions cut from the water model's departures, and what is measured on each.

``candidates`` takes the ``max_regions`` largest connected regions of the cleaned departure mask
(at least ``min_area_px`` working pixels) and adds two kinds of alternative: a ragged region
(solidity under ``split_solidity``) opened with a kernel of a third of its width, which cuts a
hull from the glitter or whitecap merged with it (its two largest parts; the four largest
regions, a kernel of at most 15 px), and two of the four largest regions close to each other
joined (a gap of at most a quarter of the smaller one's size, at most 6 px), which puts back a
hull cut in two by a deck of the water's colour. Every candidate carries the measurements that
``water_detector.SCORE_WEIGHTS`` weighs (``FEATURES``: what each one is).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from flightapp.vision.stages import U8
from flightapp.vision.water_model import K3, Departures, ellipse

FEATURES: dict[str, str] = {
    "log_area": "log of the region's area (+ half its perimeter) over the frame's",
    "solidity": "area over its convex hull's",
    "log_aspect": "log of the minimum-area rectangle's length over its width",
    "rectangularity": "area over the minimum-area rectangle's",
    "clipped": "share of its pixels at luma 250 or more (sun glints clip)",
    "bright": "share brighter than the water",
    "dark": "share darker than the water (shadows excluded)",
    "chroma": "share of another chroma than the water",
    "edge": "mean 3x3 luma gradient on its outline, in water spreads",
    "crisp": "outline gradient over (1 + inside gradient)",
    "texture": "mean 3x3 luma gradient inside, in water spreads",
    "interior_sd": "standard deviation of the luma inside (eroded 1 px), in water spreads",
    "contrast": "mean |luma - water| inside, in water spreads",
    "border": "length along the image border over the image's perimeter",
    "shore": "border x (1 + log_aspect): a band along the border",
    "glint_field": "share inside the dense-glint field",
    "fill": "share of its pixels that depart before cleaning",
    "borders": "how many image sides it touches (0-4)",
    "span": "its box's largest extent over the image's",
    "dominance": "log_area minus the largest other candidate's, clipped to +-3",
    "peers": "how many other candidates are at least half as large",
}


@dataclass(eq=False)
class Region:
    """One candidate, in working pixels."""

    contour: NDArray[np.int32]
    """(N, 1, 2)."""
    area_px: float
    centre: tuple[float, float]
    """The minimum-area rectangle's centre."""
    size: tuple[float, float]
    """Its length and width."""
    touches_border: bool
    features: dict[str, float]
    kind: str = "region"
    """``region``, ``split`` (cut from a ragged region) or ``joined`` (two regions)."""
    score: float = float("nan")


@dataclass(frozen=True)
class Planes:
    """What the measurements read, at the working resolution."""

    luma: U8
    gradient: U8
    """3 x 3 morphological gradient of the luma."""
    luma_dev: U8
    """|luma - the water's luma|."""
    clipped: U8
    """Luma at 250 or more (0/255)."""
    spread: float
    """The water's luma spread."""
    dep: Departures
    inside: U8 = field(init=False, repr=False)
    """H x W x 4: ``clipped``, ``dep.bright``, ``dep.dark``, ``dep.chroma``; and..."""
    inside2: U8 = field(init=False, repr=False)
    """...``dep.glint_field``, ``dep.raw``, ``luma_dev``, 0: one masked mean reads four planes."""
    core: U8 = field(init=False, repr=False)
    """H x W x 2: ``gradient``, ``luma`` (read on a region's eroded inside)."""

    def __post_init__(self) -> None:
        d = self.dep
        stacked = (
            ("inside", (self.clipped, d.bright, d.dark, d.chroma)),
            ("inside2", (d.glint_field, d.raw, self.luma_dev, np.zeros_like(self.luma))),
            ("core", (self.gradient, self.luma)),
        )
        for name, planes in stacked:
            object.__setattr__(self, name, cv2.merge(planes))

    @classmethod
    def of(cls, luma: U8, water_luma: U8, spread: float, dep: Departures) -> Planes:
        """The planes of a frame's luma, given the water model's luma and spread."""
        return cls(
            luma,
            cast(U8, cv2.morphologyEx(luma, cv2.MORPH_GRADIENT, K3)),
            cast(U8, cv2.absdiff(luma, water_luma)),
            cast(U8, cv2.threshold(luma, 249, 255, cv2.THRESH_BINARY)[1]),
            spread,
            dep,
        )


def measure(c: NDArray[np.int32], pl: Planes, kind: str = "region") -> Region:
    """The measurements of one contour (see ``FEATURES``)."""
    h, w = pl.luma.shape[:2]
    area = float(cv2.contourArea(c))
    hull_area = float(cv2.contourArea(cv2.convexHull(c)))
    bx, by, bw, bh = cv2.boundingRect(c)
    filled = np.zeros((bh, bw), np.uint8)
    cv2.drawContours(filled, [c], 0, 255, -1, offset=(-bx, -by))
    sl = (slice(by, by + bh), slice(bx, bx + bw))
    (rx, ry), (rw, rh), _ = cv2.minAreaRect(c)
    long_, short = max(rw, rh), min(rw, rh)
    aspect = long_ / max(short, 1.0)
    sides = int(bx <= 0) + int(by <= 0) + int(bx + bw >= w) + int(by + bh >= h)
    along = 0.0
    if sides:  # a point on the border makes its bounding box touch it
        pts = c.reshape(-1, 2)
        on = (pts[:, 0] <= 0) | (pts[:, 1] <= 0) | (pts[:, 0] >= w - 1) | (pts[:, 1] >= h - 1)
        if on.any():
            seg = np.roll(pts, -1, 0) - pts
            along = float(np.hypot(seg[:, 0], seg[:, 1])[on & np.roll(on, -1)].sum())
    perimeter = float(cv2.arcLength(c, True))
    core = cv2.erode(filled, K3, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    if cv2.countNonZero(core) < 4:
        core = filled
    ring = cv2.bitwise_and(cv2.dilate(filled, K3), cv2.bitwise_not(core))
    sd = max(pl.spread, 1.0)
    g_edge = cv2.mean(pl.gradient[sl], mask=ring)[0] if cv2.countNonZero(ring) else 0.0
    mean_in, sd_in = cv2.meanStdDev(pl.core[sl], mask=core)
    g_in, luma_sd = float(mean_in[0, 0]), float(sd_in[1, 0])
    clipped, bright, dark, chroma = cv2.mean(pl.inside[sl], mask=filled)
    glint_field, raw, luma_dev, _ = cv2.mean(pl.inside2[sl], mask=filled)
    border = along / (2.0 * (w + h))
    log_aspect = float(np.log(aspect))
    f = {
        "log_area": float(np.log((area + 0.5 * perimeter) / (w * h))),
        "solidity": area / max(hull_area, 1e-6),
        "log_aspect": log_aspect,
        "rectangularity": area / max(rw * rh, 1e-6),
        "clipped": clipped / 255.0,
        "bright": bright / 255.0,
        "dark": dark / 255.0,
        "chroma": chroma / 255.0,
        "edge": g_edge / sd,
        "crisp": g_edge / (g_in + 1.0),
        "texture": g_in / sd,
        "interior_sd": luma_sd / sd,
        "contrast": luma_dev / sd,
        "border": border,
        "shore": border * (log_aspect + 1.0),
        "glint_field": glint_field / 255.0,
        "fill": raw / 255.0,
        "borders": float(sides),
        "span": float(max(bw / w, bh / h)),
    }
    return Region(c, area, (float(rx), float(ry)), (long_, short), sides > 0, f, kind)


def _outer(mask: U8, offset: tuple[int, int]) -> list[NDArray[np.int32]]:
    found, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=offset)
    return [np.asarray(c, np.int32) for c in sorted(found, key=cv2.contourArea, reverse=True)]


def _joined(lbl: NDArray[np.int32], a: int, b: int, st: NDArray[np.int32], gap: int) -> U8:
    x0, y0 = min(st[a, 0], st[b, 0]), min(st[a, 1], st[b, 1])
    x1 = max(st[a, 0] + st[a, 2], st[b, 0] + st[b, 2])
    y1 = max(st[a, 1] + st[a, 3], st[b, 1] + st[b, 3])
    win = lbl[y0:y1, x0:x1]
    roi = ((win == a) | (win == b)).astype(np.uint8)
    k = 2 * gap + 3
    roi = cv2.copyMakeBorder(roi, k, k, k, k, cv2.BORDER_CONSTANT, value=0)
    return cast(U8, cv2.morphologyEx(roi, cv2.MORPH_CLOSE, ellipse(k))[k:-k, k:-k])


def candidates(
    pl: Planes,
    min_area_px: float,
    max_regions: int = 12,
    split_solidity: float = 0.85,
    join_gap: float = 0.25,
) -> list[Region]:
    """The candidates of one frame (see the module docstring), with ``dominance`` and
    ``peers`` filled in."""
    # Grana's algorithm labels as the default one does (raster order) in a third of the time
    _, lbl_, st_, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        pl.dep.cleaned, 8, cv2.CV_32S, cv2.CCL_GRANA
    )
    lbl = cast(NDArray[np.int32], lbl_)
    st = cast(NDArray[np.int32], st_)
    areas = st[1:, cv2.CC_STAT_AREA]
    ranked = np.argsort(-areas)
    order = [int(i) + 1 for i in ranked[areas[ranked] >= min_area_px][:max_regions]]
    out: list[Region] = []
    for rank, i in enumerate(order):
        x, y, w, h = (int(v) for v in st[i, :4])
        roi = (lbl[y : y + h, x : x + w] == i).astype(np.uint8)
        found = _outer(roi, (x, y))
        if not found:
            continue
        r = measure(found[0], pl)
        out.append(r)
        if rank < 4 and r.features["solidity"] < split_solidity:
            k = min(15, max(3, round(0.35 * r.size[1]) | 1))
            opened = cast(U8, cv2.morphologyEx(roi, cv2.MORPH_OPEN, ellipse(k)))
            for c in _outer(opened, (x, y))[:2]:
                if cv2.contourArea(c) >= min_area_px:
                    out.append(measure(c, pl, "split"))
    base = order[:4]
    for ai, a in enumerate(base):
        for b in base[ai + 1 :]:
            gx = max(st[a, 0], st[b, 0]) - min(st[a, 0] + st[a, 2], st[b, 0] + st[b, 2])
            gy = max(st[a, 1], st[b, 1]) - min(st[a, 1] + st[a, 3], st[b, 1] + st[b, 3])
            gap = int(max(gx, gy, 0))
            small = min(max(st[a, 2], st[a, 3]), max(st[b, 2], st[b, 3]))
            if gap > max(2.0, join_gap * small) or gap > 6:
                continue
            roi = _joined(lbl, a, b, st, gap)
            found = _outer(roi, (int(min(st[a, 0], st[b, 0])), int(min(st[a, 1], st[b, 1]))))
            if found and cv2.contourArea(found[0]) >= 0.9 * (st[a, 4] + st[b, 4]):
                out.append(measure(found[0], pl, "joined"))
    sizes = [r.features["log_area"] for r in out]
    for r in out:
        mine = r.features["log_area"]
        others = [a for a in sizes if a != mine]
        top = max(others, default=-12.0)
        r.features["dominance"] = min(max(mine - top, -3.0), 3.0)
        r.features["peers"] = float(sum(a >= mine - 0.7 for a in others))
    return out
