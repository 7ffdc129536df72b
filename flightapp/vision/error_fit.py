"""Fit the detector error model's correlation in time (version 2) to per-frame traces.

The traces are one row per camera frame, in time order within each episode (numpy arrays of
equal length, ``benchmarks/measure_error_model.py`` records them in pixels-mode flights):

- ``episode``, ``t_s``: the episode and the frame's capture time;
- ``dx``, ``dy``: the true offset of the deck centre from the image centre (px);
- ``vis``: the visible fraction of the hull (0: out of view), ``height_m`` above the deck;
- ``det``: a detection came back (1/0); ``ddx``, ``ddy``: its offset (NaN without one);
- ``hit``: the detection lies on the hull (the benchmark's hit; not hit = missed or outlier).

First the modes (``fit_modes``): a hit further than ``COARSE_M`` from the deck centre at deck
level is *coarse* (the hybrid's water-model region, about a metre off), else fine; per height
bin the coarse offset is the median of the coarse hits' distances (m), and the noise tables
(``sigma_px`` per height and visible-fraction bin, ``radial_bias`` per height bin) are refitted
on the fine hits the way the benchmark fits them (1.4826 x MAD, sparse cells pulled towards the
bin's value with ``POOL_K`` pseudo-counts).

Then, over pairs of consecutive frames of one episode, one frame period apart, with the boat in
view in both, per height bin of the later frame, each estimate pulled towards independence by a
few pseudo-counts (``PRIOR_K``, ``RHO_K``; the pooled estimate is reported, not used):

- dropouts ("miss" = no detection on the hull): ``P(miss | hit before)``, ``P(miss | miss
  before)``, counted;
- the mode over hit-hit pairs: ``P(coarse | fine before)``, ``P(coarse | coarse before)``;
- noise: the fine hit's error less the bias, over the table's sigma (``z``, per axis); the
  lag-one correlation ``rho`` is the least-squares slope of ``z`` on the previous frame's ``z``
  over fine-fine pairs (AR(1)); sigma per axis (1.4826 x MAD) is reported;
- outliers (a detection off the hull): the rate per detection and ``P(outlier | outlier
  before)`` given a detection.

``independence`` is the test the independent model fails: the lag-one autocorrelation of the
misses (``s - m``, the table's miss probability taken out, so that the tables' own dependence on
the view is not counted as persistence), of the mode and of ``z`` per axis, each with
``2 / sqrt(pairs)``, the 95 % band of an independent sequence.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np

from flightapp.defaults import CAMERA_HEIGHT_PX, CAMERA_WIDTH_PX
from flightapp.vision.error_model import DetectorErrorModel

Traces = dict[str, np.ndarray]
PRIOR_K = 5.0
"""Pseudo-counts pulling a bin's conditional rate (after a miss, after an outlier) towards the
bin's own rate, i.e. towards independence: a bin with a handful of misses claims no bursts its
data do not show (pooling over bins would carry the deck-overflow bursts of the last metre up
to 10 m)."""
RHO_K = 30.0
"""Pseudo-pairs pulling a bin's AR(1) coefficient towards 0 (independent) the same way."""
COARSE_M = 0.5
"""A hit this far (m, at deck level) from the deck centre is coarse. Measured in flight (hybrid
detector, 2-10 m): fine hits are within 0.17 m (p90), coarse ones 0.9-1.3 m (quartiles)."""
POOL_K = 5.0
"""Pseudo-count pulling a sparse sigma cell towards its height bin's value (as the benchmark)."""
MIN_COARSE = 10
"""Fewer coarse hits than this in a height bin: its offset is the median over all bins."""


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
    """``model`` (its detection and outlier tables) with the modes, the noise tables and the
    version-2 terms fitted to ``traces``, and the report."""
    w, h = CAMERA_WIDTH_PX, CAMERA_HEIGHT_PX  # the traces' frames (width scales the sigma)
    model, offset_m, coarse = fit_modes(model, traces, w)
    dx, dy, vis, hgt = (traces[k] for k in ("dx", "dy", "vis", "height_m"))
    hit, det = traces["hit"] > 0, traces["det"] > 0
    pair = consecutive(traces, frame_period_s)
    hb = np.array([model.height_bin(x) for x in hgt], dtype=int)
    p_hit = np.array([model.detection_prob(*r, w, h) for r in zip(dx, dy, vis, hgt, strict=True)])
    f = _Frames(
        miss=~hit,
        excess=(~hit).astype(float) - (1.0 - p_hit),
        hit=hit,
        fine=hit & ~coarse,
        coarse=coarse,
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

    coarse_rate = [bd["coarse_rate"] for bd in bins]
    table_miss = [1.0 - model.detect_prob["centre"][b][-1] for b in range(len(bins))]
    miss_rate = [
        bd["miss_rate"] if bd["pairs"] else m for bd, m in zip(bins, table_miss, strict=True)
    ]
    keep = [bd["fine_pairs"] / (bd["fine_pairs"] + RHO_K) for bd in bins]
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
        coarse_offset_m=offset_m,
        coarse_after_fine=shrunk("coarse_after_fine", "fine_before", coarse_rate),
        coarse_after_coarse=shrunk("coarse_after_coarse", "coarse_before", coarse_rate),
    )
    both = pair & hit & np.roll(hit, 1)
    fine2 = pair & f.fine & np.roll(f.fine, 1)
    report = {
        "frames": len(dx),
        "pairs": int(pair.sum()),
        "bands": [pooled, *bins],
        "independence": {
            "misses": lag1(f.excess, pair),
            "coarse": lag1(coarse.astype(float), both),
            "z_x": lag1(f.z[:, 0], fine2),
            "z_y": lag1(f.z[:, 1], fine2),
        },
    }
    return fitted, report


@dataclasses.dataclass
class _Frames:
    miss: np.ndarray
    excess: np.ndarray
    """Miss (1/0) less the table's miss probability."""
    hit: np.ndarray
    fine: np.ndarray
    coarse: np.ndarray
    det: np.ndarray
    outlier: np.ndarray
    err: np.ndarray
    """Fine hits: the error less the table's bias (px, per axis); 0 elsewhere."""
    z: np.ndarray
    """``err`` over the table's sigma."""


def _errors(model: DetectorErrorModel, tr: Traces, hb: np.ndarray, w: int, f: _Frames) -> None:
    for i in np.flatnonzero(f.fine):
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
    ff = f.fine[prev] & f.fine[cur]
    zp, zc = f.z[prev[ff]], f.z[cur[ff]]
    cp, cc = f.coarse[prev[hh]], f.coarse[cur[hh]]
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
        "coarse_rate": round(mean(cc), 4),
        "fine_before": int((~cp).sum()),
        "coarse_before": int(cp.sum()),
        "coarse_after_fine": mean(cc[~cp]),
        "coarse_after_coarse": mean(cc[cp]),
        "fine_pairs": int(ff.sum()),
        "rho_x": float(np.clip(slope(zp[:, 0], zc[:, 0]), 0.0, 0.999)),
        "rho_y": float(np.clip(slope(zp[:, 1], zc[:, 1]), 0.0, 0.999)),
        "sigma_px": [round(_mad(f.err[cur[ff], a]), 2) for a in (0, 1)],
        "z_sigma": [round(_mad(zc[:, a]), 3) for a in (0, 1)],
        "detections": int(od.sum()),
        "outlier_rate": round(mean(f.outlier[cur][od]), 4),
        "outlier_before": int(op.sum()),
        "outlier_after_outlier": mean(f.outlier[cur][op]),
    }


def fit_modes(
    model: DetectorErrorModel, traces: Traces, w: int = CAMERA_WIDTH_PX
) -> tuple[DetectorErrorModel, tuple[float, ...], np.ndarray]:
    """The model with its noise tables fitted on the fine hits, ``coarse_offset_m`` per height
    bin (see the module docstring), and which frames are coarse hits."""
    dx, dy, vis, hgt = (traces[k] for k in ("dx", "dy", "vis", "height_m"))
    hit = traces["hit"] > 0
    focal_px = w / 2 / math.tan(math.radians(model.hfov_deg) / 2)
    true = np.stack([dx, dy], axis=1)
    err = np.where(hit[:, None], np.stack([traces["ddx"], traces["ddy"]], axis=1) - true, 0.0)
    err_m = np.hypot(err[:, 0], err[:, 1]) * np.maximum(hgt, 0.1) / focal_px
    coarse = hit & (err_m > COARSE_M)
    fine = hit & ~coarse
    hb = np.array([model.height_bin(x) for x in hgt], dtype=int)
    vb = np.array([model.visible_bin(x) for x in vis], dtype=int)
    nh, nv = len(model.height_edges_m) - 1, len(model.visible_edges) - 1
    all_coarse = float(np.median(err_m[coarse])) if coarse.any() else 0.0
    offset, bias, sigma = [], [], []
    s_all = _mad(err[fine].ravel()) if fine.sum() >= 5 else 2.0
    for b in range(nh):
        c = coarse & (hb == b)
        offset.append(round(float(np.median(err_m[c])) if c.sum() >= MIN_COARSE else all_coarse, 3))
        sel = fine & (hb == b)
        t, e = true[sel], err[sel]
        den = float((t * t).sum())
        k = float(np.clip((e * t).sum() / den, -0.2, 0.2)) if sel.sum() >= 10 and den > 0 else 0.0
        bias.append(round(k, 4))
        res = err - k * true
        s_b = _mad(res[sel].ravel()) if sel.sum() >= 5 else s_all
        s_b = (sel.sum() * s_b + POOL_K * s_all) / (sel.sum() + POOL_K)
        row = []
        for v in range(nv):
            cell = sel & (vb == v)
            s = _mad(res[cell].ravel()) if cell.sum() >= 5 else s_b
            row.append(round(float((cell.sum() * s + POOL_K * s_b) / (cell.sum() + POOL_K)), 3))
        sigma.append(tuple(row))
    fitted = dataclasses.replace(model, radial_bias=tuple(bias), sigma_px=tuple(sigma))
    return fitted, tuple(offset), coarse
