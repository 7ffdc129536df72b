"""The paper's light-reflection stage: what changed since the previous frame.

Two ways, both against the previous (blurred, grey, working-resolution) frame:

- ``glint_flow``: the paper's sparse Lucas–Kanade tracks of corner points; the points that are
  lost or move unlike their neighbours are the flickering reflections;
- ``change_mask``: the dense version, the pixels whose grey level jumped (after undoing an
  exposure step), which is what ``BoatDetector`` uses by default (see docs/DETECTOR.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from flightapp.vision.stages import F32, U8


@dataclass(frozen=True)
class GlintFlow:
    """Lucas–Kanade tracks of corner points from the previous frame to this one."""

    prev_pts: F32
    """(N, 2) points found in the previous frame."""
    cur_pts: F32
    """(N, 2) where they went (meaningless where not ``tracked``)."""
    tracked: NDArray[np.bool_]
    changed: NDArray[np.bool_]
    """Lost, or moved unlike their neighbours: the flickering, moving reflections."""

    @property
    def glint_pts(self) -> F32:
        """The changed points, at their previous position (lost points have no current one)."""
        return self.prev_pts[self.changed]

    @staticmethod
    def empty() -> GlintFlow:
        z = np.zeros((0, 2), np.float32)
        b = np.zeros(0, bool)
        return GlintFlow(z, z, b, b)


def glint_flow(
    prev: U8,
    cur: U8,
    *,
    max_points: int,
    quality: float,
    min_distance_px: float,
    flow_px: float,
    win_px: int,
    neighbours: int = 5,
) -> GlintFlow:
    """The paper's light-reflection search: corners of the previous frame tracked with pyramidal
    Lucas–Kanade; a point is *changed* when it is lost or its displacement differs from that of
    its ``neighbours`` nearest tracked neighbours (their median) by more than ``flow_px``: the
    camera's motion and a moving boat's move whole neighbourhoods alike, reflections do not."""
    if prev.shape != cur.shape:
        return GlintFlow.empty()
    pts = cv2.goodFeaturesToTrack(
        prev, maxCorners=max_points, qualityLevel=quality, minDistance=min_distance_px
    )
    if pts is None or len(pts) == 0:
        return GlintFlow.empty()
    nxt, status, _ = cv2.calcOpticalFlowPyrLK(
        prev,
        cur,
        pts,
        None,
        winSize=(win_px, win_px),
        maxLevel=2,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03),
    )
    p0 = pts.reshape(-1, 2).astype(np.float32)
    p1 = nxt.reshape(-1, 2).astype(np.float32)
    tracked = status.reshape(-1).astype(bool)
    off = neighbour_offset(p0, p1 - p0, tracked, neighbours)
    changed = ~tracked | (off > flow_px)
    return GlintFlow(p0, p1, tracked, changed)


def neighbour_offset(
    pts: F32, disp: F32, tracked: NDArray[np.bool_], k: int
) -> NDArray[np.float64]:
    """How far each point's displacement is from the median displacement of its ``k`` nearest
    tracked neighbours (inf for lost points or with too few tracked ones)."""
    n = len(pts)
    out = np.full(n, np.inf)
    good = np.flatnonzero(tracked)
    if len(good) < 2:
        return out
    k = min(k, len(good) - 1)
    d2 = ((pts[:, None, :] - pts[None, good, :]) ** 2).sum(axis=-1)
    d2[good, np.arange(len(good))] = np.inf  # not its own neighbour
    nearest = good[np.argpartition(d2, k - 1, axis=1)[:, :k]]
    local = np.median(disp[nearest], axis=1)
    off = np.hypot(*(disp - local).T)
    out[tracked] = off[tracked]
    return out


def centroid(points: F32) -> tuple[float, float] | None:
    """The centroid of the changed points (the paper's next step)."""
    if len(points) == 0:
        return None
    c = points.mean(axis=0)
    return float(c[0]), float(c[1])


def gain_ratio(prev: U8, cur: U8) -> float:
    """Brightness of ``cur`` over ``prev`` (median of a sparse grid): undoes exposure steps
    before frames are compared."""
    a = float(np.median(prev[::4, ::4]))
    b = float(np.median(cur[::4, ::4]))
    return b / a if a > 1.0 else 1.0


def change_mask(prev: U8, cur: U8, threshold: float, gain: float = 1.0) -> U8:
    """Pixels that changed by more than ``threshold`` grey levels since the previous frame,
    after scaling it by ``gain``: where the reflections flicker."""
    ref = prev if abs(gain - 1.0) < 0.02 else cv2.convertScaleAbs(prev, alpha=gain)
    diff = cv2.absdiff(cur, ref)
    return cast(U8, cv2.threshold(diff, threshold, 255, cv2.THRESH_BINARY)[1])


def mask_centroid(mask: U8) -> tuple[float, float] | None:
    """Centroid of the changed pixels of a change mask (the dense form of the paper's centroid
    of the changed points); None when nothing changed."""
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] <= 0:
        return None
    return m["m10"] / m["m00"], m["m01"] / m["m00"]
