"""The detector's error model for the training environment: it reproduces what the benchmark
measured, is deterministic for a seed, and refuses a broken file by name."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flightapp.vision.error_model import DEFAULT_PATH, DetectorErrorModel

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
    assert "bench_detector.py" in model.source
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
    base = DetectorErrorModel.load()
    nh, nv = len(base.height_edges_m) - 1, len(base.visible_edges) - 1
    m = replace(
        base,
        detect_prob={r: ((1.0,) * nv,) * nh for r in base.detect_prob},
        sigma_px=((4.0,) * nv,) * nh,
        radial_bias=(0.0,) * nh,
        outlier_prob=(0.0,) * nh,
    )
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
