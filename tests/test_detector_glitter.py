"""Sun glitter, whitecaps and foam are not a boat; a boat in the same light still is.

The scene is from ``benchmarks/glitter_dataset.py`` (seed 800028: neither the tuning seeds, below
500000, nor the report seeds from 700000 that docs/DETECTOR.md's glitter table uses): a rough sea
(sea state 5) under a high sun (83 degrees, the glint patch in view), whitecaps, no boat in
view. Before the foam and glint-patch refusals (``BEFORE_REFUSALS``) the default detector
reported a boat on a whitecap there (confidence 0.58; its ``interior_sd`` is 1.42, close to
the 1.5 threshold, so a small change to the renderer or the threshold can flip this test); the
test checks that it did, so that it keeps testing the case. The same scene with the boat
placed in view (its rib, 6, 8 and 10 m up) was found every
time when the test was written (3 of 3); at least 2 must be.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from benchmods import bench_module

from flightapp.vision.detection import Detection
from flightapp.vision.detector import BoatDetector, DetectorParams
from flightapp.vision.water_detector import BEFORE_REFUSALS, HybridDetector, WaterModelDetector

ds = bench_module("detector_dataset")
gd = bench_module("glitter_dataset")
SEED = 800_000
FREE_SEED = 800_028


def scene() -> Any:
    (s,) = [s for s in gd.glitter_scenes(SEED, 30, 0) if s.seed == FREE_SEED]
    return s


def run(detector: Any, sample: Any) -> Detection | None:
    det = None
    for frame in sample.frames:
        det = detector.detect(frame)
    return det


def test_whitecaps_under_a_high_sun_are_not_a_boat() -> None:
    s = scene()
    sample = ds.render_scene(s)
    assert sample.truth.visible_fraction == 0.0
    assert s.sea_state >= 4 and s.sun_elevation_deg > 60
    # the case the refusals are for: the detector as it was found a boat here
    assert run(HybridDetector(water=BEFORE_REFUSALS), sample) is not None
    assert run(WaterModelDetector(BEFORE_REFUSALS), sample) is not None
    assert run(BoatDetector(DetectorParams()), sample) is None
    water = WaterModelDetector()
    assert run(water, sample) is None
    assert water.last_trace.reason.startswith("only foam")


def test_a_boat_in_the_same_light_is_still_found() -> None:
    s = scene()
    found = 0
    for height in (6.0, 8.0, 10.0):
        boat = replace(s, boat=True, u_frac=0.5, v_frac=0.5, height_m=height)
        sample = ds.render_scene(boat)
        assert sample.truth.visible_fraction >= 0.999
        det = run(BoatDetector(DetectorParams()), sample)
        if det is not None:
            res = bench_module("detector_scoring").score(det, sample, 0.0, {})
            found += bool(res.hit)
    assert found >= 2
