"""Scoring for ``bench_detector.py``: per-frame results, condition tables, the error model fit.

A detection is a *hit* when its centre lies on the boat: inside the projected hull outline (at
deck height), within ``HIT_TOLERANCE_PX``. A detection elsewhere in a frame with the boat
visible is a miss and an *outlier*; any detection in a frame without the boat in view is a
*false positive*. Centre errors are measured against the true deck centre over every detection
of the condition (hits and outliers alike).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from detector_dataset import Sample, Scene

from flightapp.vision.detection import Detection
from flightapp.vision.error_model import REGIONS, DetectorErrorModel, bin_index, image_region

HIT_TOLERANCE_PX = 3.0
HEIGHT_EDGES_M = (0.0, 2.0, 4.0, 7.0, 10.0, 15.0, 20.0, 30.0)
VISIBLE_EDGES = (0.0, 0.25, 0.5, 0.75, 0.999, 1.001)
POOL_K = 5.0
"""Pseudo-count pulling a sparse table cell towards its pooled parent."""


@dataclass(frozen=True)
class Result:
    detected: bool
    dx_px: float = math.nan
    dy_px: float = math.nan
    hit: bool = False
    err_px: float = math.nan
    time_s: float = math.nan
    stages_s: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Row:
    scene: Scene
    dx_px: float
    dy_px: float
    centre_px: tuple[float, float]
    visible: float
    height_m: float
    in_view: bool
    w_px: int
    h_px: int
    results: dict[str, Result]

    @property
    def boat_seen(self) -> bool:
        return self.visible > 0.0

    @property
    def target(self) -> bool:
        """The targets' condition: the hull fully in view, 2-15 m above the deck."""
        return self.visible >= 0.999 and 2.0 <= self.height_m <= 15.0


def score(
    det: Detection | None, sample: Sample, time_s: float, stages_s: dict[str, float]
) -> Result:
    if det is None:
        return Result(False, time_s=time_s, stages_s=stages_s)
    t = sample.truth
    w, h = det.image_w_px, det.image_h_px
    u, v = w / 2 + det.dx_px, h / 2 + det.dy_px
    hit = False
    if t.visible_fraction > 0 and t.in_front:
        outline = np.asarray(t.outline_px, np.float32).reshape(-1, 1, 2)
        hit = cv2.pointPolygonTest(outline, (float(u), float(v)), True) >= -HIT_TOLERANCE_PX
    err = math.hypot(det.dx_px - t.dx_px, det.dy_px - t.dy_px) if t.in_front else math.nan
    return Result(True, det.dx_px, det.dy_px, bool(hit), err, time_s, stages_s)


def make_row(sample: Sample, results: dict[str, Result], w: int, h: int) -> Row:
    t = sample.truth
    return Row(
        sample.scene,
        t.dx_px,
        t.dy_px,
        (float(t.centre_px[0]), float(t.centre_px[1])),
        t.visible_fraction,
        t.height_above_deck_m,
        t.in_view,
        w,
        h,
        results,
    )


# -- conditions -----------------------------------------------------------------------------------
def _bin(x: float, edges: Iterable[float], unit: str) -> str:
    e = list(edges)
    for a, b in itertools.pairwise(e):
        if a <= x < b:
            return f"{a:g}-{b:g}{unit}"
    return f">={e[-1]:g}{unit}"


def conditions(r: Row) -> dict[str, str]:
    s = r.scene
    tilt = max(abs(s.roll_deg), abs(s.pitch_deg))
    return {
        "height": _bin(r.height_m, (1, 2, 4, 7, 10, 15, 20), " m"),
        "region": image_region(r.dx_px, r.dy_px, r.w_px, r.h_px),
        "visible": "full" if r.visible >= 0.999 else ("half+" if r.visible >= 0.5 else "<half"),
        "sea state": str(s.sea_state),
        "wind": _bin(s.wind_m_s, (0, 4, 8, 12), " m/s"),
        "sun elevation": _bin(s.sun_elevation_deg, (35, 50, 65, 80, 90), "°"),
        "noise sigma": f"{s.noise_sigma:g}",
        "jpeg": "none" if s.jpeg_quality is None else f"q{s.jpeg_quality}",
        "blur": f"{s.blur_px:g} px",
        "tilt": "level" if tilt == 0 else _bin(tilt, (0, 10, 20.01), "°"),
        "boat": "under way" if s.boat_speed_m_s > 0.3 else "static",
        "exposure step": "none" if s.exposure_jump == 1.0 else f"x{s.exposure_jump:g}",
        "clouds": "shadows" if s.cloud_cover > 0 else "clear",
    }


@dataclass(frozen=True)
class Stat:
    n: int
    rate: float
    med_err: float
    p95_err: float


def stat(rows: list[Row], variant: str) -> Stat:
    res = [r.results[variant] for r in rows]
    errs = np.array([x.err_px for x in res if x.detected and not math.isnan(x.err_px)])
    rate = float(np.mean([x.hit for x in res])) if res else math.nan
    med = float(np.median(errs)) if len(errs) else math.nan
    p95 = float(np.percentile(errs, 95)) if len(errs) else math.nan
    return Stat(len(res), rate, med, p95)


def fp_rate(rows: list[Row], variant: str) -> tuple[int, float]:
    free = [r for r in rows if not r.boat_seen]
    return len(free), float(
        np.mean([r.results[variant].detected for r in free])
    ) if free else math.nan


def _order(label: str) -> tuple[float, str]:
    head = label.lstrip("x>=q").split("-")[0].split(" ")[0]
    try:
        return float(head), label
    except ValueError:
        first = label in ("none", "level", "static", "clear", "centre", "full")
        return -1.0 if first else 1e9, label


def by_condition(rows: list[Row], family: str) -> dict[str, list[Row]]:
    out: dict[str, list[Row]] = {}
    for r in rows:
        out.setdefault(conditions(r)[family], []).append(r)
    return dict(sorted(out.items(), key=lambda kv: _order(kv[0])))


# -- the error model -----------------------------------------------------------------------------
def _smooth(k: float, n: float, parent: float) -> float:
    return (k + POOL_K * parent) / (n + POOL_K)


def _mad_sigma(e: np.ndarray) -> float:
    """Robust per-axis standard deviation (1.4826 x median absolute deviation, both axes)."""
    return 1.4826 * float(np.median(np.abs(e - np.median(e, axis=0))))


def fit_error_model(
    rows: list[Row], variant: str, source: str, rng: np.random.Generator
) -> DetectorErrorModel:
    """The model of ``variant`` on these rows (see ``flightapp.vision.error_model``). Sparse
    cells are pulled towards the pooled cell above them (region -> all regions -> all
    heights) with ``POOL_K`` pseudo-counts."""
    nh, nv = len(HEIGHT_EDGES_M) - 1, len(VISIBLE_EDGES) - 1
    seen = [r for r in rows if r.boat_seen]
    cells = [
        (
            image_region(r.dx_px, r.dy_px, r.w_px, r.h_px),
            bin_index(HEIGHT_EDGES_M, r.height_m),
            bin_index(VISIBLE_EDGES, r.visible),
            r,
        )
        for r in seen
    ]

    def rate(pred: Callable[[str, int, int], bool], parent: float) -> float:
        sel = [r.results[variant].hit for g, hb, vb, r in cells if pred(g, hb, vb)]
        return _smooth(float(sum(sel)), float(len(sel)), parent)

    p_all = rate(lambda g, hb, vb: True, 0.5)
    detect = {g: [[0.0] * nv for _ in range(nh)] for g in REGIONS}
    for vb in range(nv):
        p_v = rate(lambda g, h, v, vb=vb: v == vb, p_all)
        for hb in range(nh):
            p_hv = rate(lambda g, h, v, hb=hb, vb=vb: (h, v) == (hb, vb), p_v)
            for reg in REGIONS:
                p = rate(lambda g, h, v, c=(reg, hb, vb): (g, h, v) == c, p_hv)
                detect[reg][hb][vb] = round(p, 4)

    def err(r: Row) -> np.ndarray:
        x = r.results[variant]
        return np.array([x.dx_px - r.dx_px, x.dy_px - r.dy_px])

    hits = [(hb, vb, r) for _, hb, vb, r in cells if r.results[variant].hit]
    s_all = _mad_sigma(np.array([err(r) for *_, r in hits])) if len(hits) >= 5 else 2.0
    bias, sigma, outlier = [], [], []
    for hb in range(nh):
        sel = [(vb, r) for h, vb, r in hits if h == hb]
        t = np.array([[r.dx_px, r.dy_px] for _, r in sel]).reshape(-1, 2)
        e = np.array([err(r) for _, r in sel]).reshape(-1, 2)
        den = float((t * t).sum())
        k = float(np.clip((e * t).sum() / den, -0.2, 0.2)) if len(sel) >= 10 and den > 0 else 0.0
        bias.append(round(k, 4))
        row = []
        for vb in range(nv):
            res = np.array([err(r) - k * np.array([r.dx_px, r.dy_px]) for v, r in sel if v == vb])
            s = _mad_sigma(res) if len(res) >= 5 else s_all
            row.append(round((len(res) * s + POOL_K * s_all) / (len(res) + POOL_K), 3))
        sigma.append(tuple(row))
        dets = [
            r.results[variant] for _, h, _, r in cells if h == hb and r.results[variant].detected
        ]
        outlier.append(round(_smooth(sum(not x.hit for x in dets), len(dets), 0.01), 4))
    n_free, fp = fp_rate(rows, variant)
    latency = float(np.median([r.results[variant].time_s for r in rows]))
    pick = rng.choice(len(seen), size=min(800, len(seen)), replace=False) if seen else []
    val = [seen[i] for i in pick]
    errs = [r.results[variant].err_px for r in val if r.results[variant].detected]
    validation = {
        "truth": [
            [round(r.dx_px, 1), round(r.dy_px, 1), round(r.visible, 3), round(r.height_m, 2)]
            for r in val
        ],
        "detect_rate": round(float(np.mean([r.results[variant].hit for r in val])), 4),
        "median_err_px": round(float(np.median(errs)), 3) if errs else None,
        "false_positive_rate": round(fp, 4),
        "false_positive_frames": n_free,
    }
    return DetectorErrorModel(
        HEIGHT_EDGES_M,
        VISIBLE_EDGES,
        {g: tuple(tuple(row) for row in t) for g, t in detect.items()},
        tuple(sigma),
        tuple(bias),
        tuple(outlier),
        round(fp, 4),
        round(latency, 5),
        source=source,
        validation=validation,
    )


def as_json(rows: list[Row]) -> list[dict[str, Any]]:
    return [
        {
            "seed": r.scene.seed,
            "dx": r.dx_px,
            "dy": r.dy_px,
            "visible": r.visible,
            "h": r.height_m,
            **{
                f"{k}.{f}": getattr(v, f)
                for k, v in r.results.items()
                for f in ("detected", "hit", "err_px", "time_s")
            },
        }
        for r in rows
    ]
