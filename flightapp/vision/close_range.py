"""Following the deck below the detector's range: from the last detection, by its features.

Below about 1.2 m above the deck the hull overflows the frame and every detector stops
answering (the "no centre" rule: the centre of what is visible is not the deck's; docs/
DETECTOR.md), so the final descent is flown on the last command. But the deck is still in view,
and it is a plane: from one frame to the next its image moves by a similarity (a shift, a
rotation about the optical axis and a zoom as the vehicle descends), to within the camera's
small tilt changes. ``DeckFollower`` takes corner features inside the last detection's region,
tracks them with pyramidal Lucas–Kanade (forward and backward: a point that does not come back
to within ``FB_MAX_PX`` is dropped), fits the similarity with RANSAC
(``cv2.estimateAffinePartial2D``) and carries the deck centre through it. It carries the
starting detection's error too: it adds none of its own while its fits hold (measured:
``benchmarks/bench_close_range.py``, docs/DETECTOR.md "Close range").

``FollowingDetector`` wraps any detector. It starts the follower on a detection of the whole
boat (its outline clear of the frame's border) that covers at least ``min_area_share`` of the
frame: close, and not a distant boat over open water, whose waves a fit would follow as
readily. Features are taken inside that outline only (the water moves unlike the boat), and the
outline is carried with the centre. Then, frame by frame:

- a detection of the whole boat (while the carried outline is in view too) that agrees with
  the follower (within ``agree_share`` of the region's radius) passes through and pulls the
  followed centre ``pull`` of the way to it; one that disagrees restarts the follower on it;
- a detection of a boat cut by the frame is the centre of the part in view (docs/DETECTOR.md),
  so the follower's centre is the answer instead;
- no detection: the follower's centre, for at most ``max_follow_s`` since a detection last
  agreed, while the fit holds (``min_inliers`` corners with ``min_inlier_share`` of those
  tracked, or else an ECC alignment of the images with a correlation of 0.9), the zoom per frame
  stays within ``MAX_ZOOM_STEP`` and the centre within a frame's width or height of the frame (it
  may be out of view).

A ``reset`` forgets everything. Measured, not flown: no config key selects it yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np

from flightapp.vision.detection import Detection
from flightapp.vision.detector import DetectorLike, DetectorTrace
from flightapp.vision.stages import F32, U8

WORK_SCALE = 0.5
"""Features are tracked at half resolution (320×240 for the 640×480 camera)."""
MAX_CORNERS = 150
FB_MAX_PX = 1.0
"""Forward–backward error above which a tracked point is dropped (working pixels)."""
RANSAC_PX = 1.5
MAX_ZOOM_STEP = 1.25
"""A frame-to-frame zoom beyond ×1.25 (or below 1/1.25) is no descent at 30 fps: a bad fit."""
RESEED_BELOW = 40
"""Fewer tracked points than this: new corners are taken inside the followed region."""


@dataclass(frozen=True)
class FollowParams:
    min_area_share: float = 0.25
    """Follow only from a detection whose region covers this share of the frame."""
    max_follow_s: float = 4.0
    """Follow at most this long after the last detection (the final 1.5 m at 0.3 m/s: 4 s)."""
    min_inliers: int = 12
    min_inlier_share: float = 0.5
    agree_share: float = 0.1
    """A detection within this share of the followed region's radius of the follower's centre
    agrees (0.1: about 0.1 m on the deck for a 7 m hull); farther, the follower's centre is the
    answer: close to the deck the detector reports the centre of what it sees of the hull."""
    pull: float = 0.3
    """How far an agreeing detection moves the followed centre towards itself."""
    min_correlation: float = 0.9
    """ECC's correlation below which its alignment is not taken."""


class DeckFollower:
    """The deck centre carried from frame to frame by its features (module docstring)."""

    def __init__(self, params: FollowParams | None = None) -> None:
        self.params = params or FollowParams()
        self._prev: U8 | None = None
        self._pts: F32 = np.zeros((0, 1, 2), np.float32)
        self._centre = np.zeros(2)
        self._radius = 0.0
        self._outline: np.ndarray | None = None
        """The followed region (working pixels, N × 2), carried with the centre; None: a disc."""
        self.inliers = 0
        """Points in the last fit."""
        self.zoom = 1.0
        """The image's scale now against the frame the follower (re)started on."""

    @property
    def active(self) -> bool:
        return self._prev is not None

    def stop(self) -> None:
        self._prev = None
        self._pts = np.zeros((0, 1, 2), np.float32)

    def start(
        self,
        image: U8,
        centre_px: tuple[float, float],
        radius_px: float,
        outline_px: np.ndarray | None = None,
    ) -> None:
        """Follow from this frame, the deck centre at ``centre_px`` (full-frame pixels), its
        features taken inside ``outline_px`` (the boat's outline) or else a disc of
        ``radius_px`` around it: not on the water, which moves unlike the boat."""
        grey = _grey(image)
        self._centre = np.array(centre_px, np.float64) * WORK_SCALE
        self._radius = max(8.0, radius_px * WORK_SCALE)
        self._outline = None
        if outline_px is not None and len(outline_px) >= 3:
            self._outline = np.asarray(outline_px, np.float64).reshape(-1, 2) * WORK_SCALE
        self._prev = grey
        self._pts = self._corners(grey)
        self.zoom = 1.0

    @property
    def radius_px(self) -> float:
        """The followed region's radius now (full-frame pixels)."""
        return self._radius / WORK_SCALE

    def region_in_view(self, w_px: int, h_px: int) -> bool:
        """The followed boat's outline inside a ``w_px`` × ``h_px`` frame: were the detector to
        see all of it. Without an outline, not known: False."""
        if self._outline is None:
            return False
        o = self._outline / WORK_SCALE
        return bool(o.min() >= 0.0 and o[:, 0].max() < w_px and o[:, 1].max() < h_px)

    def pull(self, centre_px: tuple[float, float], gain: float) -> None:
        """Move the followed centre ``gain`` of the way to ``centre_px`` (a detection that
        agreed): the detector's noise is averaged out, its slow drifts are taken in."""
        target = np.array(centre_px, np.float64) * WORK_SCALE
        self._centre = self._centre + gain * (target - self._centre)

    def follow(self, image: U8) -> tuple[float, float] | None:
        """The deck centre in this frame (full-frame pixels), or None (lost: ``stop`` called)."""
        if self._prev is None:
            return None
        grey = _grey(image)
        prev, pts = self._prev, self._pts
        self._prev = grey
        if len(pts) < 6:
            pts = self._corners(prev)
            if len(pts) < 6:
                self.stop()
                return None
        win = (21, 21)
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, grey, pts, None, winSize=win, maxLevel=3)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(grey, prev, nxt, None, winSize=win, maxLevel=3)
        fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
        ok = (st.ravel() == 1) & (st2.ravel() == 1) & (fb < FB_MAX_PX)
        a, b = pts[ok].reshape(-1, 2), nxt[ok].reshape(-1, 2)
        p = self.params
        m, kept = None, np.zeros((0, 1, 2), np.float32)
        if len(a) >= p.min_inliers:
            m, inl = cv2.estimateAffinePartial2D(
                a, b, method=cv2.RANSAC, ransacReprojThreshold=RANSAC_PX
            )
            n_in = 0 if inl is None else int(inl.sum())
            if m is None or n_in < p.min_inliers or n_in < p.min_inlier_share * len(a):
                m = None
            else:
                assert inl is not None
                self.inliers = n_in
                kept = b[inl.ravel().astype(bool)].reshape(-1, 1, 2).astype(np.float32)
        if m is None:  # too few corners (a flat deck's paint): align the images themselves
            m = _ecc(prev, grey, p.min_correlation)
            self.inliers = 0
        zoom = math.sqrt(abs(float(np.linalg.det(m[:, :2])))) if m is not None else math.nan
        if m is None or not (1 / MAX_ZOOM_STEP <= zoom <= MAX_ZOOM_STEP):
            self.stop()
            return None
        self._centre = m[:, :2] @ self._centre + m[:, 2]
        if self._outline is not None:
            self._outline = self._outline @ m[:, :2].T + m[:, 2]
        self._radius *= zoom
        self.zoom *= zoom
        if len(kept) < RESEED_BELOW:
            fresh = self._corners(grey)
            kept = np.concatenate([kept, fresh]) if len(fresh) else kept
        self._pts = kept
        h, w = grey.shape
        cx, cy = self._centre
        if not (-w <= cx < 2 * w and -h <= cy < 2 * h):  # the centre may be out of view, but
            self.stop()  # not a frame away: there the features are the hull's far end
            return None
        return float(cx / WORK_SCALE), float(cy / WORK_SCALE)

    def _corners(self, grey: U8) -> F32:
        mask = np.zeros_like(grey)
        if self._outline is not None:
            cv2.fillPoly(mask, [np.round(self._outline).astype(np.int32)], 255)
        else:
            cx, cy = (round(float(v)) for v in self._centre)
            cv2.circle(mask, (cx, cy), round(self._radius), 255, -1)
        pts = cv2.goodFeaturesToTrack(grey, MAX_CORNERS, 0.01, 5, mask=mask, blockSize=5)
        return np.zeros((0, 1, 2), np.float32) if pts is None else pts.astype(np.float32)


class FollowingDetector:
    """A detector whose silences close to the deck are filled by ``DeckFollower``, and whose
    close-range answers are checked against it (module docstring)."""

    def __init__(
        self, inner: DetectorLike, params: FollowParams | None = None, fps: float = 30.0
    ) -> None:
        self.inner = inner
        self.params = params or FollowParams()
        self.follower = DeckFollower(self.params)
        self._max_frames = max(1, round(self.params.max_follow_s * fps))
        self._since = 0
        """Frames since the last detection that agreed with the follower (or started it)."""
        self._last: Detection | None = None
        self.followed = 0
        """Answers that came from the follower (for logs and benchmarks)."""
        self.vetoed = 0
        """Detections replaced by the follower's centre (they disagreed with it)."""

    @property
    def last_trace(self) -> DetectorTrace:
        return self.inner.last_trace

    def reset(self) -> None:
        self.inner.reset()
        self.follower.stop()
        self._last, self._since = None, 0

    def detect(self, image: np.ndarray) -> Detection | None:
        det = self.inner.detect(image)  # the inner detector has checked the frame
        img = cast(U8, image)
        fol = self.follower
        pred = fol.follow(img) if fol.active else None
        self._since += 1
        if self._since > self._max_frames:
            fol.stop()
            pred = None
        if det is not None:
            centre = (det.image_w_px / 2 + det.dx_px, det.image_h_px / 2 + det.dy_px)
            whole = _whole_in_view(det)
            if pred is not None:
                # the follower's own view of the boat decides: once it overflows the frame, no
                # detection can have seen all of it (a part seen whole, say the cabin, is no boat)
                whole = whole and fol.region_in_view(det.image_w_px, det.image_h_px)
                off = math.hypot(centre[0] - pred[0], centre[1] - pred[1])
                agrees = off <= self.params.agree_share * fol.radius_px
                if agrees:
                    self._since = 0
                if whole and agrees:
                    fol.pull(centre, self.params.pull)
                    self._last = det
                    return det
                if not whole:
                    if not agrees:
                        self.vetoed += 1
                    why = f"the boat cut by the frame, its detection {off:.0f} px off"
                    return self._followed(pred, why)
            share = det.area_px / float(det.image_w_px * det.image_h_px)
            if whole and share >= self.params.min_area_share:
                fol.start(img, centre, math.sqrt(det.area_px / math.pi), det.outline_px)
                self._since, self._last = 0, det
            else:
                fol.stop()
            return det
        if pred is None:
            if self._last is not None and not fol.active:
                self.inner.last_trace.reason += "; the deck's features lost"
                self._last = None
            return None
        return self._followed(pred, "no detection")

    def _followed(self, centre: tuple[float, float], why: str) -> Detection:
        last = self._last
        assert last is not None  # the follower runs only from a detection
        self.followed += 1
        w, h = last.image_w_px, last.image_h_px
        fol = self.follower
        tr = self.inner.last_trace
        tr.reason = (
            f"{tr.reason + '; ' if tr.reason else ''}{why}: followed the deck's features "
            f"({fol.inliers} points, {self._since} frames since a detection agreed)"
        )
        return Detection(
            dx_px=centre[0] - w / 2,
            dy_px=centre[1] - h / 2,
            area_px=last.area_px * fol.zoom**2,
            confidence=last.confidence,
            image_w_px=w,
            image_h_px=h,
        )


def _ecc(prev: U8, grey: U8, min_correlation: float) -> np.ndarray | None:
    """The affine motion from ``prev`` to ``grey`` by ECC image alignment (every pixel's
    gradient, not corners: two edges of a marking in different directions are enough), at half
    the working resolution; None if it does not converge to ``min_correlation``."""
    small = [
        cv2.resize(g, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA) for g in (prev, grey)
    ]
    start = np.eye(2, 3, dtype=np.float32)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-4)
    mask = np.full(small[0].shape, 255, np.uint8)
    try:
        cc, warp = cv2.findTransformECC(
            small[0], small[1], start, cv2.MOTION_AFFINE, criteria, mask, 5
        )
    except cv2.error:  # no texture at all, or it diverged
        return None
    if not cc >= min_correlation:
        return None
    m = np.asarray(warp, np.float64)
    m[:, 2] *= 2.0  # back to working pixels
    return m


def _whole_in_view(det: Detection, margin_px: float = 2.0) -> bool:
    """The detection's outline clear of the frame's border: the detector saw the whole boat,
    and its centre is the boat's, not that of the part in view. No outline: not known, so not."""
    o = det.outline_px
    if o is None or len(o) == 0:
        return False
    pts = np.asarray(o, np.float64).reshape(-1, 2)
    w, h = det.image_w_px, det.image_h_px
    x, y = pts[:, 0], pts[:, 1]
    lo, hi_x, hi_y = margin_px, w - 1 - margin_px, h - 1 - margin_px
    return bool(x.min() > lo and y.min() > lo and x.max() < hi_x and y.max() < hi_y)


def _grey(image: U8) -> U8:
    """Grey at the working scale, from grey, BGR or BGRA (as the detectors take them)."""
    if image.ndim == 2:
        return cast(
            U8, cv2.resize(image, None, fx=WORK_SCALE, fy=WORK_SCALE, interpolation=cv2.INTER_AREA)
        )
    code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
    g = cv2.cvtColor(image, code)
    return cast(U8, cv2.resize(g, None, fx=WORK_SCALE, fy=WORK_SCALE, interpolation=cv2.INTER_AREA))
