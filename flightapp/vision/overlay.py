"""Debug pictures of the detector, like the paper's Fig. 2: glint points and their centroid, the
mask, the cleaned mask with the candidate contours, the chosen contour and its centre.

``annotate`` draws on a copy of the frame (for ``flightapp replay``'s video: same size as the
input, with the mask and the cleaned mask as insets); ``panels`` gives the three-panel figure of
docs/DETECTOR.md.
"""

from __future__ import annotations

from typing import cast

import cv2
import numpy as np

from flightapp.vision.detection import Detection
from flightapp.vision.detector import DetectorTrace
from flightapp.vision.stages import U8

GLINT = (0, 0, 255)
TRACKED = (0, 200, 0)
CENTROID = (255, 0, 255)
CANDIDATE = (0, 200, 255)
CHOSEN = (0, 255, 0)
CENTRE = (255, 255, 0)
TRUTH = (255, 0, 0)
DECK = (255, 0, 255)


def _px(x: float, y: float, s: float) -> tuple[int, int]:
    return round((x + 0.5) * s - 0.5), round((y + 0.5) * s - 0.5)


def _to_bgr(img: U8) -> U8:
    return cast(U8, cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)) if img.ndim == 2 else img.copy()


def draw_glints(out: U8, trace: DetectorTrace, scale: float) -> None:
    """The reflections: changed pixels tinted red, Lucas–Kanade points (if the flow ran) as
    dots, their centroid as a magenta cross."""
    if trace.flicker is not None:
        h, w = out.shape[:2]
        changed = cv2.resize(trace.flicker, (w, h), interpolation=cv2.INTER_NEAREST) > 0
        out[changed] = (out[changed] // 2 + np.array(GLINT, np.uint8) // 2).astype(np.uint8)
    f = trace.flow
    for (x, y), ch in zip(f.prev_pts, f.changed, strict=True):
        cv2.circle(out, _px(x, y, scale), 2, GLINT if ch else TRACKED, -1)
    if trace.glint_centroid is not None:
        cv2.drawMarker(
            out, _px(*trace.glint_centroid, scale), CENTROID, cv2.MARKER_TILTED_CROSS, 14, 2
        )


def draw_contours(out: U8, trace: DetectorTrace, scale: float) -> None:
    def full(c: np.ndarray) -> np.ndarray:
        return np.round((c.reshape(-1, 1, 2) + 0.5) * scale - 0.5).astype(np.int32)

    for c in trace.candidates:
        if c is not trace.chosen:
            cv2.polylines(out, [full(c.contour)], True, CANDIDATE, 1)
    if trace.chosen is not None:
        cv2.polylines(out, [full(trace.chosen.contour)], True, CHOSEN, 2)
    if trace.paint is not None:  # already in full-frame pixels
        outline = trace.paint.contour.reshape(-1, 1, 2)
        cv2.polylines(out, [outline.astype(np.int32)], True, DECK, 1)
    d = trace.deck
    if d is not None:
        (cx, cy), (ax, ay) = d.centre, d.axis
        hl, hw = d.length_px / 2, d.width_px / 2
        corners = [
            (cx + sa * hl * ax - sw * hw * ay, cy + sa * hl * ay + sw * hw * ax)
            for sa, sw in ((1, 1), (1, -1), (-1, -1), (-1, 1))
        ]
        cv2.polylines(out, [full(np.array(corners))], True, DECK, 1)


def annotate(
    frame: U8,
    trace: DetectorTrace,
    detection: Detection | None,
    truth_px: tuple[float, float] | None = None,
    label: str = "",
) -> U8:
    """The frame with the reflections (red; Lucas–Kanade points if the flow ran: red changed,
    green tracked), their centroid (magenta), the
    candidate contours (orange), the chosen one (green) and its centre (cyan cross), the true
    centre if known (blue circle), and the mask and cleaned mask as insets at the bottom."""
    out = _to_bgr(frame)
    h, w = out.shape[:2]
    s = trace.scale
    draw_glints(out, trace, s)
    draw_contours(out, trace, s)
    if detection is not None:
        c = (round(w / 2 + detection.dx_px), round(h / 2 + detection.dy_px))
        cv2.drawMarker(out, c, CENTRE, cv2.MARKER_CROSS, 24, 2)
    if truth_px is not None:
        cv2.circle(out, (round(truth_px[0] - 0.5), round(truth_px[1] - 0.5)), 8, TRUTH, 2)
    iw, ih = w // 4, h // 4
    for k, m in enumerate((trace.mask, trace.cleaned)):
        if m is not None:
            inset = cv2.resize(_to_bgr(m), (iw, ih), interpolation=cv2.INTER_NEAREST)
            out[h - ih :, k * iw : (k + 1) * iw] = inset
            cv2.rectangle(out, (k * iw, h - ih), ((k + 1) * iw - 1, h - 1), (128, 128, 128), 1)
    text = label or (
        f"dx {detection.dx_px:+.0f} dy {detection.dy_px:+.0f} conf {detection.confidence:.2f}"
        if detection is not None
        else f"no boat: {trace.reason}"
    )
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def panels(frame: U8, trace: DetectorTrace, detection: Detection | None) -> U8:
    """Three panels side by side, each at the frame's size: (a) the grey image under the mask
    with the glint points and their centroid, (b) the cleaned mask with the candidate contours,
    (c) the frame with the chosen contour and its centre."""
    h, w = frame.shape[:2]
    s = trace.scale
    if trace.grey is None or trace.mask is None or trace.cleaned is None:
        blank = np.zeros_like(_to_bgr(frame))
        return np.hstack([blank, blank, annotate(frame, trace, detection)])
    grey = cv2.resize(trace.grey, (w, h), interpolation=cv2.INTER_LINEAR)
    mask = cv2.resize(trace.mask, (w, h), interpolation=cv2.INTER_NEAREST)
    a = _to_bgr(cast(U8, cv2.addWeighted(grey, 0.35, cv2.bitwise_and(grey, mask), 0.65, 0)))
    draw_glints(a, trace, s)
    b = _to_bgr(cast(U8, cv2.resize(trace.cleaned, (w, h), interpolation=cv2.INTER_NEAREST)))
    b //= 2
    draw_contours(b, trace, s)
    c = _to_bgr(frame)
    draw_contours(c, trace, s)
    if detection is not None:
        centre = (round(w / 2 + detection.dx_px), round(h / 2 + detection.dy_px))
        cv2.drawMarker(c, centre, CENTRE, cv2.MARKER_CROSS, 24, 2)
    for img, tag in ((a, "a) mask, glints"), (b, "b) cleaned, contours"), (c, "c) boat, centre")):
        cv2.putText(
            img, tag, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA
        )
    return cast(U8, np.hstack([a, b, c]))
