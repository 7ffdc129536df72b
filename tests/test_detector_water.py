"""The appearance-agnostic detector (``WaterModelDetector``) on randomised renders, and the
``detector.kind`` key that selects it.

The scenes come from ``benchmarks/detector_dataset.py`` with seeds 700000 and up: neither the
tuning seeds (600000-630000, 1000) nor the report seeds (500000). Rendering is deterministic, so
each count below is what these scenes give; the thresholds sit a little under the counts
measured when the test was written (given with each test), so that a small numeric change
(another OpenCV build) passes and a real regression fails. docs/DETECTOR.md, "An
appearance-agnostic detector", has the full measurement.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import replace
from pathlib import Path
from types import ModuleType
from typing import Any

import cv2
import numpy as np
import pytest
from benchmods import boat_free_scenes

from flightapp.config import load_config
from flightapp.errors import ConfigError
from flightapp.vision.detection import Detection
from flightapp.vision.detector import BoatDetector, ClassicDetector, DetectorParams, make_detector
from flightapp.vision.detector_params import DetectorParamsError
from flightapp.vision.water_detector import HybridDetector, WaterModelDetector
from sitl_stub.render_appearance import Family


def _dataset() -> ModuleType:
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "detector_dataset.py"
    spec = importlib.util.spec_from_file_location("detector_dataset", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("detector_dataset", module)
    spec.loader.exec_module(module)
    return module


ds = _dataset()
SEED = 700_000
N = 10


def detect(scene: Any) -> tuple[Any, Detection | None]:
    sample = ds.render_scene(scene)
    detector = WaterModelDetector()
    det = None
    for frame in sample.frames:
        det = detector.detect(frame)
    return sample, det


def on_boat(sample: Any, det: Detection | None) -> bool:
    """The benchmark's hit: the detection's centre on the hull outline (within 3 px)."""
    if det is None:
        return False
    outline = np.asarray(sample.truth.outline_px, np.float32).reshape(-1, 1, 2)
    u, v = det.image_w_px / 2 + det.dx_px, det.image_h_px / 2 + det.dy_px
    return bool(cv2.pointPolygonTest(outline, (float(u), float(v)), True) >= -3.0)


def family_scenes(family: Family) -> list[Any]:
    i = list(Family).index(family)
    rng = np.random.default_rng(SEED + 1000 * i)
    return [ds.randomised_scene(rng, SEED + 1000 * i + k, family) for k in range(N)]


# Measured on these scenes: workboat 9, rib 9, skiff 5, pontoon 10, fishing 10, catamaran 10 of
# 10 (57 of 60). On the report seeds the skiff is the weakest family too (docs/DETECTOR.md).
FLOOR = {"workboat": 8, "rib": 8, "skiff": 4, "pontoon": 8, "fishing": 8, "catamaran": 8}


@pytest.mark.parametrize("family", list(Family), ids=lambda f: f.value)
def test_finds_the_boat_of_every_family_on_randomised_scenes(family: Family) -> None:
    hits = sum(on_boat(*detect(s)) for s in family_scenes(family))
    assert hits >= FLOOR[family.value], f"{family.value}: {hits} of {N}"


def test_refuses_boat_free_water_of_any_look() -> None:
    """Randomised water (colour, brightness, exposure, sea state 0-5, glitter, whitecaps), no
    distractors: measured 1 false detection in 10; at most 2 allowed."""
    found = sum(detect(scene)[1] is not None for scene in boat_free_scenes(ds, SEED + 8000, N))
    assert found <= 2


def test_a_shore_is_not_taken_for_the_boat() -> None:
    """Boat-free scenes with a shore (sand, surf, land) in view: no detection may be on the
    shore (measured: none of the 6 with the shore in view had any detection)."""
    rng = np.random.default_rng(SEED + 9000)
    in_view = on_shore = 0
    for k in range(N):
        scene = ds.randomised_scene(rng, SEED + 9500 + k, None, boat=False)
        look = replace(scene.appearance, shoreline=True, dock=False, buoys=0, second_boat=None)
        scene = replace(scene, appearance=look)
        shore = ds.distractor_mask(scene)
        if shore.mean() < 0.02:
            continue
        in_view += 1
        _, det = detect(scene)
        if det is not None:
            u = min(shore.shape[1] - 1, max(0, round(det.image_w_px / 2 + det.dx_px)))
            v = min(shore.shape[0] - 1, max(0, round(det.image_h_px / 2 + det.dy_px)))
            on_shore += bool(shore[v, u])
    assert in_view >= 4  # the test means something
    assert on_shore == 0


def test_finds_the_boat_beside_a_shore_and_a_dock() -> None:
    """The same boats with a shore and a dock with moored boats drawn in: measured 7 of 10 on
    the target; at least 5."""
    rng = np.random.default_rng(SEED + 9000)
    hits = 0
    for k in range(N):
        scene = ds.randomised_scene(rng, SEED + 9000 + k, None)
        scene = replace(scene, appearance=replace(scene.appearance, shoreline=True, dock=True))
        hits += on_boat(*detect(scene))
    assert hits >= 5


@pytest.mark.parametrize(("exposure", "floor"), [(0.5, 6), (2.0, 5)])
def test_exposure_half_and_double(exposure: float, floor: int) -> None:
    """Randomised boats at a fixed exposure of x0.5 (dark) and x2 (a white hull clips): measured
    8 and 6 of 10."""
    rng = np.random.default_rng(SEED + 7000)
    hits = 0
    for k in range(N):
        scene = ds.randomised_scene(rng, SEED + 7000 + k, None)
        look = replace(scene.appearance, exposure=exposure, auto_exposure=None)
        hits += on_boat(*detect(replace(scene, appearance=look, exposure_jump=1.0)))
    assert hits >= floor


def test_grey_bad_and_flat_frames() -> None:
    det = WaterModelDetector()
    assert det.detect(np.full((480, 640, 3), 90, np.uint8)) is None
    assert det.last_trace.reason == "nothing departs from the water"
    grey = np.full((480, 640), 60, np.uint8)
    cv2.rectangle(grey, (300, 200), (380, 230), 200, -1)
    found = det.detect(grey)
    assert found is not None and math.hypot(found.dx_px - 20, found.dy_px - (-25)) < 3
    for bad in (np.zeros((480, 640), np.float32), np.zeros((8, 8, 3), np.uint8), [[0]]):
        with pytest.raises(ValueError):
            det.detect(bad)  # type: ignore[arg-type]


# -- the config key --------------------------------------------------------------------------------
def test_kind_selects_the_detector() -> None:
    assert DetectorParams().kind == "hybrid"  # the flight default since 2026-12-15
    assert isinstance(make_detector(DetectorParams()), HybridDetector)
    assert isinstance(make_detector(DetectorParams(kind="classic")), ClassicDetector)
    assert isinstance(make_detector(DetectorParams(kind="water_model")), WaterModelDetector)
    assert isinstance(make_detector(DetectorParams(kind="hybrid")), HybridDetector)
    assert isinstance(BoatDetector(DetectorParams(kind="water_model")).impl, WaterModelDetector)


@pytest.mark.parametrize("value", ["Water_Model", "water-model", "", 1, True, None, ["classic"]])
def test_a_bad_kind_is_refused(value: object) -> None:
    with pytest.raises(DetectorParamsError, match="kind"):
        DetectorParams(kind=value)  # type: ignore[arg-type]


def test_the_config_key_reaches_the_app_detector() -> None:
    cfg = load_config(None, {"detector.kind": "water_model"})
    assert isinstance(BoatDetector(cfg.detector_params()).impl, WaterModelDetector)
    with pytest.raises(ConfigError, match=r"detector\.kind"):
        load_config(None, {"detector.kind": "paint"})
