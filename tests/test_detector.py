"""The classic boat detector (``ClassicDetector``) on rendered frames (accuracy against the
renderer's ground truth) and on the frames that go wrong in flight: the first one, exposure
steps, a boat half out of the frame, open water, and frames that are not images at all; and the
app's default detector (``BoatDetector()``, the hybrid) on the same in-view frames. The
appearance-agnostic detector's own tests are in test_detector_water.py."""

from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import replace
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from flightapp.vision.detector import BadFrame, BoatDetector, ClassicDetector, DetectorParams
from flightapp.vision.overlay import annotate, panels
from flightapp.vision.water_detector import HybridDetector
from sitl_stub.camera_model import camera_pose
from sitl_stub.render import Renderer, RenderParams, frame_inputs, ground_truth
from sitl_stub.scenario import build_world, load_scenario
from sitl_stub.world import World


def _dataset() -> ModuleType:
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "detector_dataset.py"
    spec = importlib.util.spec_from_file_location("detector_dataset", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("detector_dataset", module)
    spec.loader.exec_module(module)
    return module


ds = _dataset()
Scene = ds.Scene


def run(
    scene: object, params: DetectorParams | None = None
) -> tuple[object, object, ClassicDetector]:
    sample = ds.render_scene(scene)
    detector = ClassicDetector(params)
    det = None
    for frame in sample.frames:
        det = detector.detect(frame)
    return sample, det, detector


def error_px(sample: object, det: object) -> float:
    t = sample.truth  # type: ignore[attr-defined]
    return math.hypot(det.dx_px - t.dx_px, det.dy_px - t.dy_px)  # type: ignore[attr-defined]


# Fully in view, 4-15 m: heights, positions, headings, seas, sun, tilt, motion, noise, JPEG.
IN_VIEW = [
    Scene(seed=501, height_m=5.0, heading_deg=0),
    Scene(seed=502, height_m=6.0, u_frac=0.3, v_frac=0.35, heading_deg=120, sea_state=3),
    Scene(seed=503, height_m=8.0, u_frac=0.7, v_frac=0.6, heading_deg=-60, wind_m_s=9.0),
    Scene(seed=504, height_m=10.0, u_frac=0.2, v_frac=0.25, heading_deg=45, sun_elevation_deg=80),
    Scene(seed=505, height_m=10.0, u_frac=0.8, v_frac=0.75, heading_deg=200, noise_sigma=6.0),
    Scene(seed=506, height_m=12.0, u_frac=0.5, v_frac=0.3, heading_deg=90, jpeg_quality=40),
    Scene(seed=507, height_m=12.0, u_frac=0.15, v_frac=0.5, roll_deg=12, pitch_deg=-10),
    Scene(seed=508, height_m=15.0, u_frac=0.85, v_frac=0.2, heading_deg=10, sea_state=4),
    Scene(seed=509, height_m=15.0, u_frac=0.4, v_frac=0.8, boat_speed_m_s=4.0, heading_deg=150),
    Scene(seed=510, height_m=7.0, u_frac=0.6, v_frac=0.45, boat_speed_m_s=2.5, wind_m_s=11.0),
    Scene(seed=511, height_m=9.0, u_frac=0.45, v_frac=0.55, sun_azimuth_deg=300, sea_state=2),
    Scene(seed=512, height_m=13.0, u_frac=0.3, v_frac=0.7, cloud_cover=0.4, heading_deg=-120),
    Scene(seed=513, height_m=11.0, u_frac=0.65, v_frac=0.35, blur_px=1.0, heading_deg=75),
    Scene(seed=514, height_m=6.5, u_frac=0.5, v_frac=0.5, sun_elevation_deg=40, heading_deg=30),
]
WATER = [
    Scene(seed=521, height_m=6.0, boat=False, sea_state=3, wind_m_s=10.0),
    Scene(seed=522, height_m=12.0, boat=False, sun_elevation_deg=75, wind_m_s=6.0),
    Scene(seed=523, height_m=18.0, boat=False, cloud_cover=0.5),
    Scene(seed=524, height_m=3.0, boat=False, sun_elevation_deg=85, jpeg_quality=40),
]


def test_the_boat_is_found_at_its_deck_centre_in_rendered_frames() -> None:
    errors = []
    for scene in IN_VIEW:
        sample, det, _ = run(scene)
        assert sample.truth.visible_fraction > 0.999, scene
        errors.append(error_px(sample, det) if det is not None else math.inf)
    found = [e for e in errors if e < 10]
    assert len(found) >= len(IN_VIEW) - 1, f"centre errors {np.round(errors, 1)}"
    assert np.median(errors) <= 2.5, f"centre errors {np.round(errors, 1)}"


def test_the_default_detector_is_the_hybrid_and_centres_the_deck_like_the_classic() -> None:
    """The app's default: the classic detector's paint centre where the water model agrees."""
    detector = BoatDetector()
    assert isinstance(detector.impl, HybridDetector)
    errors = []
    for scene in IN_VIEW:
        sample = ds.render_scene(scene)
        detector.reset()
        det = None
        for frame in sample.frames:
            det = detector.detect(frame)
        errors.append(error_px(sample, det) if det is not None else math.inf)
    assert sum(e < 10 for e in errors) >= len(IN_VIEW) - 1, np.round(errors, 1)
    assert np.median(errors) <= 2.5, np.round(errors, 1)
    for scene in WATER:
        sample = ds.render_scene(scene)
        detector.reset()
        assert all(detector.detect(f) is None for f in sample.frames[-1:]), scene


def _stub_frame(
    world: World,
    renderer: Renderer,
    pos: tuple[float, float, float],
    tilt_deg: tuple[float, float],
    yaw_deg: float,
    t_s: float,
) -> tuple[Any, Any]:
    base = frame_inputs(world)
    roll, pitch, yaw = (math.radians(a) for a in (*tilt_deg, yaw_deg))
    inputs = replace(base, t_s=t_s, camera_pose=camera_pose(np.array(pos), roll, pitch, yaw))
    truth = ground_truth(world.params.camera, world.params.boat, inputs)
    return renderer.render(inputs), truth


@pytest.mark.parametrize(
    ("north", "east", "down", "yaw"),
    [(1.0, 0.8, -7.5, 0), (0.5, 0.5, -6.0, 60), (1.5, 1.2, -7.3, 45), (4.5, 3.0, -7.0, 90)],
)
def test_the_painted_deck_is_centred_when_only_part_of_the_hull_stands_out(
    north: float, east: float, down: float, yaw: float
) -> None:
    """The in-process stub's boat from a camera moving beside it (the flights' approach): the
    change between two frames leaves only the aft deck as the candidate, and its box grown by
    15 % cut the painted deck; its centroid fell 33-59 px toward the stern (0.8 m at 7 m, the
    estimate wandered 1 m on a still deck). The paint is now searched beyond a cutting window.
    Not fixed: from (2, 1.6, -7) heading 30° the grown box holds no paint at all, and the grey
    deck's centre is 33 px off."""
    world = build_world(load_scenario(None, {"boat.north_m": 3.0, "boat.east_m": 2.0}))
    renderer = Renderer(world.params.camera, world.params.boat, RenderParams(), 3)
    before, _ = _stub_frame(world, renderer, (north - 0.07, east - 0.06, down), (-2, 3), yaw, 10.0)
    image, truth = _stub_frame(world, renderer, (north, east, down), (1, -1), yaw, 10.067)
    detector = ClassicDetector()
    detector.detect(before)
    det = detector.detect(image)
    assert det is not None and detector.last_trace.paint is not None
    assert math.hypot(det.dx_px - truth.dx_px, det.dy_px - truth.dy_px) <= 5.0


def test_open_water_gives_no_boat() -> None:
    for scene in WATER:
        _, det, detector = run(scene)
        assert det is None, (scene, det)
        assert detector.last_trace.reason


def test_without_colour_the_grey_deck_still_centres_the_boat() -> None:
    errors = []
    for scene in IN_VIEW[:8]:
        sample, det, _ = run(scene, DetectorParams(deck_hue_deg=None))
        errors.append(error_px(sample, det) if det is not None else math.inf)
    assert sum(e < 10 for e in errors) >= 6 and np.median(errors) <= 5, np.round(errors, 1)


def test_the_first_frame_is_a_fallback_with_less_confidence() -> None:
    sample = ds.render_scene(IN_VIEW[2])
    detector = ClassicDetector()
    first = detector.detect(sample.frames[0])
    second = detector.detect(sample.frames[1])
    assert first is not None and second is not None
    assert first.confidence < second.confidence
    detector.reset()
    assert detector.detect(sample.frames[1]).confidence == first.confidence  # type: ignore[union-attr]


def test_an_exposure_step_does_not_lose_the_boat() -> None:
    for jump in (0.75, 1.3):
        sample, det, _ = run(Scene(seed=531, height_m=9.0, u_frac=0.4, exposure_jump=jump))
        assert det is not None and error_px(sample, det) < 5


def test_a_boat_half_out_of_the_frame_is_reported_on_its_visible_part() -> None:
    sample, det, detector = run(
        Scene(seed=541, height_m=8.0, u_frac=0.98, v_frac=0.5, heading_deg=0)
    )
    assert 0.2 < sample.truth.visible_fraction < 0.9
    assert det is not None and det.dx_px > 150, "on the right, where the boat is"
    assert detector.last_trace.chosen is not None and detector.last_trace.chosen.touches_border
    assert det.confidence < 1.0


def test_a_grey_camera_image_works_without_the_paint_test() -> None:
    sample = ds.render_scene(IN_VIEW[0])
    grey = [f.mean(axis=2).astype(np.uint8) for f in sample.frames]
    detector = ClassicDetector()
    det = None
    for frame in grey:
        det = detector.detect(frame)
    assert det is not None and error_px(sample, det) < 10


@pytest.mark.parametrize(
    "frame",
    [
        np.zeros((480, 640, 3), np.float64),
        np.zeros((480, 640, 5), np.uint8),
        np.zeros((0, 640, 3), np.uint8),
        "not an image",
    ],
)
def test_a_frame_that_is_not_an_image_raises_a_clear_error(frame: object) -> None:
    with pytest.raises(BadFrame) as e:
        ClassicDetector().detect(frame)  # type: ignore[arg-type]
    with pytest.raises(BadFrame):
        BoatDetector().detect(frame)  # type: ignore[arg-type]
    assert isinstance(e.value, ValueError) and str(e.value)


@pytest.mark.parametrize("level", [0, 255, 128])
def test_a_flat_frame_black_white_or_grey_gives_no_boat(level: int) -> None:
    assert BoatDetector().detect(np.full((480, 640, 3), level, np.uint8)) is None
    detector = ClassicDetector()
    frame = np.full((480, 640, 3), level, np.uint8)
    assert detector.detect(frame) is None and detector.detect(frame) is None
    assert "contrast" in detector.last_trace.reason


def test_bad_parameters_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="work_width_px"):
        DetectorParams(work_width_px=0)
    with pytest.raises(ValueError, match="min_solidity"):
        DetectorParams(min_solidity=1.5)
    with pytest.raises(ValueError, match="deck_hue_deg"):
        DetectorParams(deck_hue_deg=(50.0, 20.0))


def test_the_overlay_draws_on_frames_of_the_input_size() -> None:
    sample, det, detector = run(IN_VIEW[1])
    frame = sample.frames[-1]
    a = annotate(frame, detector.last_trace, det, truth_px=sample.truth.centre_px)
    assert a.shape == frame.shape and not np.array_equal(a, frame)
    p = panels(frame, detector.last_trace, det)
    assert p.shape == (frame.shape[0], 3 * frame.shape[1], 3)
