"""The detector's error model for the training environment: it reproduces what was measured, is
deterministic for a seed, and refuses a broken file by name; its correlation in time (version 2)
is fitted back from traces drawn with known parameters, old files stay independent, and fast
mode flies on it."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flightapp.policy.env import EnvConfig, LandingEnv, Placement
from flightapp.policy.evaluation import TrackAgent, run_attempt
from flightapp.vision.error_fit import fit_correlation
from flightapp.vision.error_model import DEFAULT_PATH, DetectorErrorModel
from flightapp.vision.error_trace import episode_errors

W, H = 640, 480


@pytest.fixture(scope="module")
def model() -> DetectorErrorModel:
    return DetectorErrorModel.load()


def simulate_all(
    m: DetectorErrorModel, truth: list[list[float]], seed: int
) -> list[tuple[float, float] | None]:
    rng = np.random.default_rng(seed)
    return [m.simulate(dx, dy, vis, h, W, H, rng) for dx, dy, vis, h in truth]


def test_the_shipped_model_loads_and_says_how_it_was_made(model: DetectorErrorModel) -> None:
    assert DEFAULT_PATH.is_file()
    assert "measure_error_model.py" in model.source and "hybrid" in model.source
    assert model.version == 2
    assert 0 < model.latency_s < 0.05
    assert len(model.validation["truth"]) >= 200


def test_the_model_reproduces_the_measured_detection_rate_and_error(
    model: DetectorErrorModel,
) -> None:
    """Simulated over the benchmark's own held-out frames, the model detects as often and as
    precisely as the detector did (tolerances: ~3 binomial sigmas; the error's median within
    a pixel or 40 %: the model's noise is Gaussian, the detector's is not quite)."""
    val = model.validation
    truth = val["truth"]
    rates, medians = [], []
    for seed in range(5):
        out = simulate_all(model, truth, seed)
        seen = [(t, o) for t, o in zip(truth, out, strict=True) if o is not None]
        rates.append(len(seen) / len(truth))
        medians.append(float(np.median([np.hypot(o[0] - t[0], o[1] - t[1]) for t, o in seen])))
    sigma = np.sqrt(val["detect_rate"] * (1 - val["detect_rate"]) / len(truth))
    assert abs(np.mean(rates) - val["detect_rate"]) < 3 * sigma + 0.01
    measured = val["median_err_px"]
    assert abs(np.mean(medians) - measured) < max(1.0, 0.4 * measured)


def test_out_of_view_only_false_positives_come_back(model: DetectorErrorModel) -> None:
    rng = np.random.default_rng(3)
    out = [model.simulate(0.0, 0.0, 0.0, 8.0, W, H, rng) for _ in range(20_000)]
    fp = sum(o is not None for o in out) / len(out)
    assert fp == pytest.approx(model.false_positive_rate, abs=0.005)
    assert all(abs(o[0]) <= W / 2 and abs(o[1]) <= H / 2 for o in out if o is not None)


def test_the_same_seed_gives_the_same_detections(model: DetectorErrorModel) -> None:
    truth = model.validation["truth"][:200]
    assert simulate_all(model, truth, 11) == simulate_all(model, truth, 11)
    assert simulate_all(model, truth, 11) != simulate_all(model, truth, 12)


def test_noise_grows_with_the_table_and_scales_with_the_image_width() -> None:
    m = uniform_model(detect=1.0, sigma_px=4.0)  # no coarse mode: the table's noise alone
    rng = np.random.default_rng(0)
    out = np.array([m.simulate(10.0, -5.0, 1.0, 8.0, W, H, rng) for _ in range(4000)])
    assert out.mean(axis=0) == pytest.approx((10.0, -5.0), abs=0.3)
    assert out.std(axis=0) == pytest.approx((4.0, 4.0), rel=0.08)
    half = np.array([m.simulate(5.0, -2.5, 1.0, 8.0, W // 2, H // 2, rng) for _ in range(4000)])
    assert half.std(axis=0) == pytest.approx((2.0, 2.0), rel=0.08)


def test_regions_follow_the_image_borders(model: DetectorErrorModel) -> None:
    assert model.region(0, 0, W, H) == "centre"
    assert model.region(300, 0, W, H) == "edge" and model.region(0, -230, W, H) == "edge"
    assert model.region(300, 230, W, H) == "corner"
    assert model.region(330, 0, W, H) == "outside"


def test_a_broken_model_file_is_refused_by_name(tmp_path: Path) -> None:
    bad = tmp_path / "model.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=str(bad)):
        DetectorErrorModel.load(bad)
    data = json.loads(DEFAULT_PATH.read_text())
    data["sigma_px"] = data["sigma_px"][:-1]
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="sigma_px"):
        DetectorErrorModel.load(bad)


def test_a_saved_model_loads_back_equal(tmp_path: Path, model: DetectorErrorModel) -> None:
    path = tmp_path / "m.json"
    model.save(path)
    assert DetectorErrorModel.load(path) == model


# -- correlation in time (version 2) ---------------------------------------------------------------
FRAME_S = 0.05


def uniform_model(detect: float = 0.8, sigma_px: float = 4.0, outliers: float = 0.0) -> Any:
    """The shipped model's bins with the same detection probability, noise and outlier rate in
    every cell, no bias, version 1 (independent)."""
    base = DetectorErrorModel.load()
    nh, nv = len(base.height_edges_m) - 1, len(base.visible_edges) - 1
    return replace(
        base,
        detect_prob={r: ((detect,) * nv,) * nh for r in base.detect_prob},
        sigma_px=((sigma_px,) * nv,) * nh,
        radial_bias=(0.0,) * nh,
        outlier_prob=(outliers,) * nh,
        version=1,
        miss_after_hit=(),
        miss_after_miss=(),
        error_rho=(),
        outlier_after_outlier=(),
        coarse_after_fine=(),
        coarse_after_coarse=(),
        coarse_offset_m=(),
    )


def correlated(
    m: DetectorErrorModel,
    mh: float,
    mm: float,
    rho: tuple[float, float],
    coarse: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> Any:
    """``m`` with the same version-2 terms in every height bin; ``coarse`` is (P(coarse | fine),
    P(coarse | coarse), offset m)."""
    nh = len(m.height_edges_m) - 1
    return replace(
        m,
        version=2,
        frame_period_s=FRAME_S,
        miss_after_hit=(mh,) * nh,
        miss_after_miss=(mm,) * nh,
        error_rho=(rho,) * nh,
        outlier_after_outlier=m.outlier_prob,
        coarse_after_fine=(coarse[0],) * nh,
        coarse_after_coarse=(coarse[1],) * nh,
        coarse_offset_m=(coarse[2],) * nh,
    )


def synthetic_traces(
    mh: float,
    mm: float,
    rho: tuple[float, float],
    sigma_px: float,
    seed: int,
    coarse: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> dict[str, np.ndarray]:
    """40 episodes of 500 frames drawn directly (not through ErrorTrace): misses from the
    two-state chain, the coarse mode from its own (``coarse``: P(coarse | fine), P(coarse |
    coarse), offset m, one direction an episode), errors AR(1) per axis, the boat fully in view
    at 8 m (f = 320 px: 1 m is 40 px)."""
    rng = np.random.default_rng(seed)
    rows: dict[str, list[float]] = {k: [] for k in FIELDS}
    for ep in range(40):
        missed, z = False, rng.standard_normal(2)
        mode, angle = False, rng.uniform(0, 2 * math.pi)
        for k in range(500):
            missed = rng.random() < (mm if missed else mh)
            z = np.array(rho) * z + np.sqrt(1 - np.array(rho) ** 2) * rng.standard_normal(2)
            dx, dy = 30.0 * math.sin(k / 50), 20.0 * math.cos(k / 70)
            row = dict(episode=ep, t_s=k * FRAME_S, dx=dx, dy=dy, vis=1.0, height_m=8.0)
            det = (math.nan, math.nan)
            if not missed:
                mode = rng.random() < (coarse[1] if mode else coarse[0])
                r = coarse[2] * 320 / 8.0 if mode else 0.0
                det = dx + r * math.cos(angle) + sigma_px * z[0]
                det = (det, dy + r * math.sin(angle) + sigma_px * z[1])
            row |= dict(det=not missed, hit=not missed, ddx=det[0], ddy=det[1])
            for key in FIELDS:
                rows[key].append(float(row[key]))
    return {k: np.array(v) for k, v in rows.items()}


VERSION_2_KEYS = (
    "version",
    "frame_period_s",
    "miss_after_hit",
    "miss_after_miss",
    "error_rho",
    "outlier_after_outlier",
    "coarse_after_fine",
    "coarse_after_coarse",
    "coarse_offset_m",
    "hfov_deg",
)
FIELDS = ("episode", "t_s", "dx", "dy", "vis", "height_m", "det", "hit", "ddx", "ddy")


def traces_from(
    m: DetectorErrorModel, seed: int, frame_s: float = FRAME_S, episodes: int = 40
) -> dict[str, np.ndarray]:
    """Episodes simulated frame by frame through ``episode_errors`` (the environment's path)."""
    rng = np.random.default_rng(seed)
    rows: dict[str, list[float]] = {k: [] for k in FIELDS}
    for ep in range(episodes):
        errors = episode_errors(m)
        for k in range(int(25.0 / frame_s)):
            dx, dy = 30.0 * math.sin(k * frame_s), 20.0 * math.cos(k * frame_s / 1.4)
            seen = errors.simulate(dx, dy, 1.0, 8.0, W, H, rng, t_s=k * frame_s)
            det = seen if seen is not None else (math.nan, math.nan)
            row = dict(episode=ep, t_s=k * frame_s, dx=dx, dy=dy, vis=1.0, height_m=8.0)
            row |= dict(det=seen is not None, hit=seen is not None, ddx=det[0], ddy=det[1])
            for key in FIELDS:
                rows[key].append(float(row[key]))
    return {k: np.array(v) for k, v in rows.items()}


def test_the_fit_recovers_the_chains_and_the_ar1_of_synthetic_traces() -> None:
    """Misses P(miss | hit) 0.08, P(miss | miss) 0.68 (20 % missed, in bursts of ~3 frames),
    the coarse mode 0.1 / 0.8 (a third of the hits, 1 m off), fine errors AR(1) with rho
    0.9 / 0.6 at 4 px: the fit finds them, and the independence test rejects independence."""
    traces = synthetic_traces(0.08, 0.68, (0.9, 0.6), 4.0, seed=1, coarse=(0.1, 0.8, 1.0))
    fitted, report = fit_correlation(uniform_model(), traces, FRAME_S)
    hb = fitted.height_bin(8.0)
    assert fitted.version == 2
    assert fitted.miss_after_hit[hb] == pytest.approx(0.08, abs=0.01)
    assert fitted.miss_after_miss[hb] == pytest.approx(0.68, abs=0.025)
    assert fitted.coarse_after_fine[hb] == pytest.approx(0.1, abs=0.012)
    assert fitted.coarse_after_coarse[hb] == pytest.approx(0.8, abs=0.025)
    assert fitted.coarse_offset_m[hb] == pytest.approx(1.0, abs=0.03)
    assert fitted.error_rho[hb] == pytest.approx((0.9, 0.6), abs=0.02)
    assert fitted.sigma_px[hb][-1] == pytest.approx(4.0, rel=0.08)
    assert fitted.radial_bias[hb] == pytest.approx(0.0, abs=0.02)
    band = report["bands"][1 + hb]
    assert band["sigma_px"] == pytest.approx([4.0, 4.0], rel=0.08)
    ind = report["independence"]
    assert all(ind[k]["r"] > 5 * ind[k]["band"] for k in ("misses", "coarse", "z_x", "z_y"))


def test_independent_traces_fit_as_independent() -> None:
    traces = synthetic_traces(0.2, 0.2, (0.0, 0.0), 4.0, seed=2)
    fitted, report = fit_correlation(uniform_model(), traces, FRAME_S)
    hb = fitted.height_bin(8.0)
    assert fitted.miss_after_miss[hb] == pytest.approx(fitted.miss_after_hit[hb], abs=0.025)
    assert fitted.error_rho[hb] == pytest.approx((0.0, 0.0), abs=0.02)
    ind = report["independence"]
    assert all(abs(ind[k]["r"]) < 1.5 * ind[k]["band"] for k in ("misses", "z_x", "z_y"))


def test_an_episode_simulated_with_known_terms_fits_back_to_them() -> None:
    """The environment's path (``episode_errors``) draws what the model says: fitted back at the
    camera's frame period, and at two frames a step (the 0.1 s control period), where the
    correlation over the gap is rho squared and the chain's memory lam squared."""
    m = correlated(uniform_model(sigma_px=5.0), 0.08, 0.68, (0.9, 0.6), (0.1, 0.8, 1.0))
    hb = m.height_bin(8.0)
    fitted, _ = fit_correlation(uniform_model(sigma_px=5.0), traces_from(m, seed=3), FRAME_S)
    assert fitted.miss_after_hit[hb] == pytest.approx(0.08, abs=0.012)
    assert fitted.miss_after_miss[hb] == pytest.approx(0.68, abs=0.03)
    assert fitted.coarse_after_fine[hb] == pytest.approx(0.1, abs=0.015)
    assert fitted.coarse_after_coarse[hb] == pytest.approx(0.8, abs=0.03)
    assert fitted.coarse_offset_m[hb] == pytest.approx(1.0, abs=0.03)
    assert fitted.error_rho[hb] == pytest.approx((0.9, 0.6), abs=0.03)
    slow = traces_from(m, seed=4, frame_s=2 * FRAME_S)
    fitted2, _ = fit_correlation(uniform_model(sigma_px=5.0), slow, 2 * FRAME_S)
    lam2 = fitted2.miss_after_miss[hb] - fitted2.miss_after_hit[hb]
    assert lam2 == pytest.approx(0.6**2, abs=0.05)
    lam_c2 = fitted2.coarse_after_coarse[hb] - fitted2.coarse_after_fine[hb]
    assert lam_c2 == pytest.approx(0.7**2, abs=0.06)
    assert fitted2.error_rho[hb] == pytest.approx((0.81, 0.36), abs=0.04)


def test_the_shipped_models_misses_come_in_bursts_with_its_p_miss_after_miss() -> None:
    """In the height bin with the longest bursts, with the tables set to that bin's chain's
    own miss rate, simulated misses follow misses as often as the measured P(miss | miss) says,
    far more often than they follow detections."""
    shipped = DetectorErrorModel.load()
    assert shipped.version == 2
    lam = [mm - mh for mh, mm in zip(shipped.miss_after_hit, shipped.miss_after_miss, strict=True)]
    b = int(np.argmax(lam))
    mh, mm = shipped.miss_after_hit[b], shipped.miss_after_miss[b]
    rate = mh / (1 - mm + mh)  # the chain's stationary miss rate
    height = sum(shipped.height_edges_m[b : b + 2]) / 2
    nh, nv = len(shipped.height_edges_m) - 1, len(shipped.visible_edges) - 1
    m = replace(shipped, detect_prob={r: ((1 - rate,) * nv,) * nh for r in shipped.detect_prob})
    rng = np.random.default_rng(5)
    missed = []
    for _ in range(20):
        errors = episode_errors(m)
        missed += [
            errors.simulate(5.0, 5.0, 1.0, height, W, H, rng, t_s=k * FRAME_S) is None
            for k in range(2000)
        ]
    s = np.array(missed)
    after_miss, after_hit = s[1:][s[:-1]], s[1:][~s[:-1]]
    assert after_miss.mean() == pytest.approx(mm, abs=0.03)
    assert after_hit.mean() == pytest.approx(mh, abs=0.03)
    assert after_miss.mean() > after_hit.mean() + 0.3


def test_the_shipped_models_coarse_offsets_persist_as_measured() -> None:
    """At 8 m, detections come in the coarse mode (about a metre off the deck centre, in one
    direction through the episode) at the fitted share and persistence."""
    shipped = DetectorErrorModel.load()
    nh, nv = len(shipped.height_edges_m) - 1, len(shipped.visible_edges) - 1
    m = replace(shipped, detect_prob={r: ((1.0,) * nv,) * nh for r in shipped.detect_prob})
    hb = m.height_bin(8.0)
    threshold_px = 0.5 * 320 / 8.0  # half a metre at deck level, seen from 8 m
    rng = np.random.default_rng(6)
    coarse, straight = [], []
    for _ in range(20):
        errors, offsets = episode_errors(m), []
        for k in range(1000):
            seen = errors.simulate(10.0, -5.0, 1.0, 8.0, W, H, rng, t_s=k * FRAME_S)
            assert seen is not None
            e = complex(seen[0] - 10.0, seen[1] + 5.0)
            coarse.append(abs(e) > threshold_px)
            offsets += [e / abs(e)] if coarse[-1] else []
        straight.append(abs(np.mean(offsets)) > 0.9)  # one direction in the episode
    assert all(straight)
    c = np.array(coarse)
    assert c.mean() == pytest.approx(m.coarse_rate(hb), abs=0.05)
    assert c[1:][c[:-1]].mean() == pytest.approx(m.coarse_after_coarse[hb], abs=0.05)
    assert c[1:][~c[:-1]].mean() == pytest.approx(m.coarse_after_fine[hb], abs=0.05)


def test_an_old_file_loads_as_independent_and_simulates_as_before(tmp_path: Path) -> None:
    """A file written before version 2 (no version, no correlation terms): independent frames,
    exactly the draws of the per-frame ``simulate``."""
    data = json.loads(DEFAULT_PATH.read_text())
    for key in VERSION_2_KEYS:
        data.pop(key, None)
    old = tmp_path / "v1.json"
    old.write_text(json.dumps(data))
    m = DetectorErrorModel.load(old)
    assert m.version == 1 and m.error_rho == ()
    truth = m.validation["truth"][:300]
    errors, rng = episode_errors(m), np.random.default_rng(8)
    trace = [errors.simulate(*t, W, H, rng, t_s=0.05 * i) for i, t in enumerate(truth)]
    assert trace == simulate_all(m, truth, 8)


def test_a_version_2_file_without_its_terms_is_refused_by_name(tmp_path: Path) -> None:
    data = json.loads(DEFAULT_PATH.read_text())
    nh = len(data["height_edges_m"]) - 1
    data |= {"version": 2, "miss_after_hit": [0.01] * nh, "miss_after_miss": [0.5] * nh}
    data |= {"outlier_after_outlier": [0.1] * nh, "error_rho": [[0.5, 0.5]] * (nh - 1)}
    data |= {"coarse_after_fine": [0.1] * nh, "coarse_after_coarse": [0.7] * nh}
    data |= {"coarse_offset_m": [1.0] * nh}
    bad = tmp_path / "v2.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="error_rho"):
        DetectorErrorModel.load(bad)
    data["version"] = 3
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="version"):
        DetectorErrorModel.load(bad)


def test_fast_mode_flies_the_tracking_controller_on_the_shipped_model() -> None:
    """Fast mode on the correlated model: an episode runs to its end, the same for a seed."""
    cfg = EnvConfig(mode="fast", control_period_s=0.1, max_speed_m_s=1.5, max_steps=400)

    def fly(seed: int) -> tuple[str, float, int]:
        env, agent = LandingEnv(cfg), TrackAgent(cfg)
        p = Placement((2.0, -1.5), 0.5, 1.0, world_seed=seed)
        r = run_attempt(env, agent, p, seed=seed)
        return r["outcome"], r["t_s"], len(env._detections)

    assert fly(3) == fly(3)
    assert fly(3)[0] in ("deck", "lost", "timeout") or fly(3)[0].startswith("touchdown")
