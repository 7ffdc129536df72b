"""Fit the detector error model's correlation in time (version 2) to per-frame traces.

The traces are one row per camera frame, in time order within each episode (numpy arrays of
equal length, ``benchmarks/measure_error_model.py`` records them in pixels-mode flights):

- ``episode``, ``t_s``: the episode and the frame's capture time;
- ``dx``, ``dy``: the true offset of the deck centre from the image centre (px);
- ``vis``: the visible fraction of the hull (0: out of view), ``height_m`` above the deck;
- ``det``: a detection came back (1/0); ``ddx``, ``ddy``: its offset (NaN without one);
- ``hit``: the detection lies on the hull (the benchmark's hit; not hit = missed or outlier).

Pairs are consecutive frames of one episode, one frame period apart, with the boat in view in
both. Per height bin of the later frame, each estimate pulled towards independence by a few
pseudo-counts (``PRIOR_K``, ``RHO_K``; the pooled estimate is reported, not used):

- dropouts ("miss" = no detection on the hull): ``P(miss | hit before)``, ``P(miss | miss
  before)``, counted;
- noise: the hit's error less the table's bias, over the table's sigma (``z``, per axis); the
  lag-one correlation ``rho`` is the least-squares slope of ``z`` on the previous frame's ``z``
  over hit-hit pairs (AR(1)); sigma per axis (1.4826 x MAD) is reported;
- outliers (a detection off the hull): the rate per detection and ``P(outlier | outlier
  before)`` given a detection.

``independence`` is the test the independent model fails: the lag-one autocorrelation of the
misses (``s - m``, the table's miss probability taken out, so that the tables' own dependence on
the view is not counted as persistence) and of ``z`` per axis, each with ``2 / sqrt(pairs)``, the
95 % band of an independent sequence.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np

from flightapp.vision.error_model import DetectorErrorModel

Traces = dict[str, np.ndarray]
PRIOR_K = 5.0
"""Pseudo-counts pulling a bin's conditional rate (after a miss, after an outlier) towards the
bin's own rate, i.e. towards independence: a bin with a handful of misses claims no bursts its
data do not show (pooling over bins would carry the deck-overflow bursts of the last metre up
to 10 m)."""
RHO_K = 30.0
"""Pseudo-pairs pulling a bin's AR(1) coefficient towards 0 (independent) the same way."""


def consecutive(traces: Traces, frame_period_s: float) -> np.ndarray:
    """``pair[i]`` (i >= 1): frame i follows frame i - 1 of the same episode by one frame period
    and the boat is in view in both; ``pair[0]`` is False."""
    ep, t, vis = traces["episode"], traces["t_s"], traces["vis"]
    pair = np.zeros(len(t), dtype=bool)
    gap = np.diff(t) / frame_period_s
    pair[1:] = (ep[1:] == ep[:-1]) & (np.abs(gap - 1.0) < 0.25) & (vis[1:] > 0) & (vis[:-1] > 0)
    return pair


def slope(prev: np.ndarray, now: np.ndarray) -> float:
    """Least-squares slope through the origin of ``now`` on ``prev`` (AR(1) coefficient)."""
    den = float(np.dot(prev, prev))
    return float(np.dot(prev, now)) / den if den > 0 else 0.0


def lag1(x: np.ndarray, pair: np.ndarray) -> dict[str, float]:
    """Lag-one autocorrelation of ``x`` over the pairs, with the 95 % band under independence."""
    prev, now = x[np.flatnonzero(pair) - 1], x[pair]
    n = len(now)
    if n < 3 or np.std(prev) == 0 or np.std(now) == 0:
        return {"r": 0.0, "band": math.inf, "pairs": n}
    r = float(np.corrcoef(prev, now)[0, 1])
    return {"r": round(r, 3), "band": round(2 / math.sqrt(n), 3), "pairs": n}


def fit_correlation(
    model: DetectorErrorModel, traces: Traces, frame_period_s: float = 0.05
) -> tuple[DetectorErrorModel, dict[str, Any]]:
    """``model`` (its tables) with the version-2 terms fitted to ``traces``, and the report."""
    w, h = 640, 480  # the traces' frames (the model's width scales the sigma)
    dx, dy, vis, hgt = (traces[k] for k in ("dx", "dy", "vis", "height_m"))
    hit, det = traces["hit"] > 0, traces["det"] > 0
    pair = consecutive(traces, frame_period_s)
    hb = np.array([model.height_bin(x) for x in hgt], dtype=int)
    p_hit = np.array([model.detection_prob(*r, w, h) for r in zip(dx, dy, vis, hgt, strict=True)])
    f = _Frames(
        miss=~hit,
        excess=(~hit).astype(float) - (1.0 - p_hit),
        hit=hit,
        det=det,
        outlier=det & ~hit & (vis > 0),
        err=np.zeros((len(dx), 2)),
        z=np.zeros((len(dx), 2)),
    )
    _errors(model, traces, hb, w, f)
    cur = np.flatnonzero(pair)
    pooled = _band(cur, f, "all")
    bins = [
        _band(cur[hb[cur] == b], f, f"{lo:g}-{hi:g} m")
        for b, (lo, hi) in enumerate(itertools.pairwise(model.height_edges_m))
    ]

    def shrunk(key: str, events: str, prior: list[float]) -> tuple[float, ...]:
        """Per bin: the conditional rate with ``PRIOR_K`` pseudo-counts at ``prior``."""
        return tuple(
            round((bd[key] * bd[events] + PRIOR_K * p) / (bd[events] + PRIOR_K), 4)
            for bd, p in zip(bins, prior, strict=True)
        )

    table_miss = [1.0 - model.detect_prob["centre"][b][-1] for b in range(len(bins))]
    miss_rate = [
        bd["miss_rate"] if bd["pairs"] else m for bd, m in zip(bins, table_miss, strict=True)
    ]
    keep = [bd["hit_pairs"] / (bd["hit_pairs"] + RHO_K) for bd in bins]
    rho = tuple(
        (round(bd["rho_x"] * k, 4), round(bd["rho_y"] * k, 4))
        for bd, k in zip(bins, keep, strict=True)
    )
    fitted = dataclasses.replace(
        model,
        version=2,
        frame_period_s=frame_period_s,
        miss_after_hit=shrunk("miss_after_hit", "hit_before", miss_rate),
        miss_after_miss=shrunk("miss_after_miss", "miss_before", miss_rate),
        error_rho=rho,
        outlier_after_outlier=shrunk(
            "outlier_after_outlier", "outlier_before", list(model.outlier_prob)
        ),
    )
    both = pair & hit & np.roll(hit, 1)
    report = {
        "frames": len(dx),
        "pairs": int(pair.sum()),
        "bands": [pooled, *bins],
        "independence": {
            "misses": lag1(f.excess, pair),
            "z_x": lag1(f.z[:, 0], both),
            "z_y": lag1(f.z[:, 1], both),
        },
    }
    return fitted, report


@dataclasses.dataclass
class _Frames:
    miss: np.ndarray
    excess: np.ndarray
    """Miss (1/0) less the table's miss probability."""
    hit: np.ndarray
    det: np.ndarray
    outlier: np.ndarray
    err: np.ndarray
    """Hits: the error less the table's bias (px, per axis); 0 elsewhere."""
    z: np.ndarray
    """``err`` over the table's sigma."""


def _errors(model: DetectorErrorModel, tr: Traces, hb: np.ndarray, w: int, f: _Frames) -> None:
    for i in np.flatnonzero(f.hit):
        true = np.array([tr["dx"][i], tr["dy"][i]])
        e = np.array([tr["ddx"][i], tr["ddy"][i]]) - (1.0 + model.radial_bias[hb[i]]) * true
        s = model.sigma_px[hb[i]][model.visible_bin(tr["vis"][i])] * w / model.image_w_px
        f.err[i], f.z[i] = e, e / max(s, 1e-6)


def _mad(x: np.ndarray) -> float:
    return 1.4826 * float(np.median(np.abs(x - np.median(x)))) if len(x) else math.nan


def _band(cur: np.ndarray, f: _Frames, label: str) -> dict[str, Any]:
    """The counts and estimates over the pairs ending at the frames ``cur``."""
    prev = cur - 1
    mp, mc = f.miss[prev], f.miss[cur]
    hh = f.hit[prev] & f.hit[cur]
    zp, zc = f.z[prev[hh]], f.z[cur[hh]]
    od = f.det[cur]
    op = f.outlier[prev] & od

    def mean(x: np.ndarray) -> float:
        return float(x.mean()) if len(x) else 0.0

    return {
        "band": label,
        "pairs": len(cur),
        "miss_rate": round(mean(mc), 4),
        "hit_before": int((~mp).sum()),
        "miss_before": int(mp.sum()),
        "miss_after_hit": mean(mc[~mp]),
        "miss_after_miss": mean(mc[mp]),
        "lam_adjusted": round(slope(f.excess[prev], f.excess[cur]), 4),
        "hit_pairs": int(hh.sum()),
        "rho_x": float(np.clip(slope(zp[:, 0], zc[:, 0]), 0.0, 0.999)),
        "rho_y": float(np.clip(slope(zp[:, 1], zc[:, 1]), 0.0, 0.999)),
        "sigma_px": [round(_mad(f.err[cur[hh], a]), 2) for a in (0, 1)],
        "z_sigma": [round(_mad(zc[:, a]), 3) for a in (0, 1)],
        "detections": int(od.sum()),
        "outlier_rate": round(mean(f.outlier[cur][od]), 4),
        "outlier_before": int(op.sum()),
        "outlier_after_outlier": mean(f.outlier[cur][op]),
    }
