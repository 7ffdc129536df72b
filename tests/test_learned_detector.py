"""The learned detector (``flightapp/vision/learned_detector.py``): the packaged network on
rendered scenes it was not trained on, its model checks, and the training script's labels.

Scenes come from ``benchmarks/detector_dataset.py`` with seeds 700000 and up (the network was
trained on seeds 3000000-3011999 and 3100000-3102999 and selected on 3900000-3900999 and
3960000-3960299, ``benchmarks/boatnet_data.py``).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from benchmods import bench_module, boat_free_scenes

from flightapp import cli
from flightapp.config import load_config
from flightapp.errors import ModelError
from flightapp.vision.detection import Detection
from flightapp.vision.detector import BoatDetector, DetectorParams, make_detector
from flightapp.vision.learned_detector import (
    INPUT_HW,
    PACKAGED_MODEL,
    STRIDE_PX,
    LearnedDetector,
    decode,
)
from flightapp.vision.stages import BadFrame
from flightapp.vision.water_detector import HybridDetector
from sitl_stub.render_appearance import Family

ds = bench_module("detector_dataset")
SEED = 710_000
N = 10


@pytest.fixture(scope="module")
def net() -> LearnedDetector:
    return LearnedDetector.load()


def centre_error(sample: Any, det: Detection | None) -> float:
    if det is None:
        return float("inf")
    u, v = det.image_w_px / 2 + det.dx_px, det.image_h_px / 2 + det.dy_px
    cu, cv_ = sample.truth.centre_px
    return float(np.hypot(u - cu, v - cv_))


def on_boat(sample: Any, det: Detection | None) -> bool:
    """The benchmarks' hit: the detection's centre on the hull outline (within 3 px)."""
    if det is None:
        return False
    outline = np.asarray(sample.truth.outline_px, np.float32).reshape(-1, 1, 2)
    u, v = det.image_w_px / 2 + det.dx_px, det.image_h_px / 2 + det.dy_px
    return bool(cv2.pointPolygonTest(outline, (float(u), float(v)), True) >= -3.0)


# -- on scenes it was not trained on ---------------------------------------------------------------
# Measured on these scenes with the packaged model (run 2): workboat 9, rib 10, skiff 7, pontoon 9,
# fishing 9, catamaran 9 of 10 (53 of 60); one fewer each is allowed.
FLOOR = {"workboat": 8, "rib": 9, "skiff": 6, "pontoon": 8, "fishing": 8, "catamaran": 8}


@pytest.mark.parametrize("family", list(Family), ids=lambda f: f.value)
def test_finds_the_boat_of_every_family_on_randomised_scenes(
    net: LearnedDetector, family: Family
) -> None:
    i = list(Family).index(family)
    rng = np.random.default_rng(SEED + 1000 * i)
    hits = 0
    for k in range(N):
        sample = ds.render_scene(ds.randomised_scene(rng, SEED + 1000 * i + k, family))
        hits += on_boat(sample, net.detect(sample.frames[-1]))
    assert hits >= FLOOR[family.value], f"{family.value}: {hits} of {N}"


def test_the_original_look_is_found_close_to_the_deck_centre(net: LearnedDetector) -> None:
    """The flight tests' boat and water: every fully visible boat found, centred within a few
    pixels (the report seeds of the scored benchmark)."""
    scenes = [s for s in ds.sample_scenes(ds.REPORT_SEED + 7000, 30, 0)]
    errors = []
    for scene in scenes:
        truth = ds.scene_truth(scene)
        if truth.visible_fraction < 0.999 or not truth.in_view:
            continue
        sample = ds.render_scene(scene)
        errors.append(centre_error(sample, net.detect(sample.frames[-1])))
    assert len(errors) >= 10
    errors_a = np.asarray(errors)
    assert np.isfinite(errors_a).mean() >= 0.9, errors
    assert np.median(errors_a) <= 6.0, errors


def test_refuses_boat_free_water_of_any_look(net: LearnedDetector) -> None:
    """The water-model test's kind of scene on seeds of its own: measured 0 false detections in
    10; at most 1 allowed."""
    found = sum(
        net.detect(ds.render_scene(scene).frames[-1]) is not None
        for scene in boat_free_scenes(ds, SEED + 8000, N)
    )
    assert found <= 1


# -- the interface ---------------------------------------------------------------------------------
def test_decode_places_the_hottest_cell_and_its_offset() -> None:
    rows, cols = INPUT_HW[0] // 4, INPUT_HW[1] // 4
    heat = np.full((rows, cols), -5.0, np.float32)
    heat[7, 11] = 2.0
    offset = np.full((2, rows, cols), 0.5, np.float32)
    offset[:, 7, 11] = (0.25, 0.75)
    out = decode(heat, offset, 640, 480)
    assert out.cell == (7, 11)
    assert out.u_px == pytest.approx((11 + 0.25) * STRIDE_PX)
    assert out.v_px == pytest.approx((7 + 0.75) * STRIDE_PX)
    assert out.prob == pytest.approx(1 / (1 + np.exp(-2.0)))
    # another frame size scales the same cell
    assert decode(heat, offset, 1280, 960).u_px == pytest.approx(2 * out.u_px)


def test_bad_frames_raise_bad_frame(net: LearnedDetector) -> None:
    for bad in (
        None,
        np.zeros((480, 640, 3), np.float32),
        np.zeros((8, 8, 3), np.uint8),
        np.zeros((480, 640, 2), np.uint8),
        np.zeros((0, 0), np.uint8),
        np.zeros((1, 1, 4), np.uint8),
    ):
        with pytest.raises(BadFrame):
            net.detect(bad)  # type: ignore[arg-type]
    # grey and BGRA are converted, a flat frame has no boat
    assert net.detect(np.full((480, 640), 60, np.uint8)) is None
    assert net.detect(np.full((480, 640, 4), 60, np.uint8)) is None


def test_the_kind_and_the_config_key_select_it() -> None:
    assert isinstance(make_detector(DetectorParams(kind="learned")), LearnedDetector)
    paired = make_detector(DetectorParams(kind="hybrid_learned"))
    assert isinstance(paired, HybridDetector) and isinstance(paired.water, LearnedDetector)
    default = make_detector(DetectorParams())
    assert isinstance(default, HybridDetector) and not isinstance(default.water, LearnedDetector)
    cfg = load_config(None, {"detector.kind": "learned"})
    assert isinstance(BoatDetector(cfg.detector_params()).impl, LearnedDetector)


def test_the_packaged_metadata_describes_the_packaged_model() -> None:
    meta = json.loads(PACKAGED_MODEL.with_suffix(".json").read_text())
    assert meta["format"] == "flightapp-boatnet/1"
    assert meta["input_hw"] == list(INPUT_HW)
    assert 0.0 < meta["min_confidence"] < 1.0
    assert "never on photographs" in meta["what"]
    assert min(lo for lo, _ in meta["training"]["train_seeds"]) >= 3_000_000


@pytest.mark.parametrize(
    "damage", ["bytes", "json", "format", "missing", "input", "threshold", "graph"]
)
def test_a_damaged_model_is_refused_with_the_file_named(tmp_path: Path, damage: str) -> None:
    model = tmp_path / "boatnet.onnx"
    meta_path = tmp_path / "boatnet.json"
    shutil.copy(PACKAGED_MODEL, model)
    meta = json.loads(PACKAGED_MODEL.with_suffix(".json").read_text())
    if damage == "bytes":
        model.write_bytes(model.read_bytes()[:-10] + b"0123456789")
    if damage == "format":
        meta["format"] = "flightapp-actor/1"
    if damage == "input":
        meta["input_hw"] = [240, 320]
    if damage == "threshold":
        meta["min_confidence"] = "high"
    if damage == "graph":  # a valid ONNX file with its own sha256, but another network
        shutil.copy(Path(__file__).resolve().parents[1] / "models" / "actor.onnx", model)
        meta["sha256"] = hashlib.sha256(model.read_bytes()).hexdigest()
    meta_path.write_text("{not json" if damage == "json" else json.dumps(meta))
    if damage == "missing":
        meta_path.unlink()
    with pytest.raises(ModelError, match=r"boatnet\.(onnx|json)"):
        LearnedDetector.load(model)


def test_a_missing_packaged_model_stops_the_app_before_flight(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``land`` exits 2 naming the key and the file, before it opens any link to a vehicle."""
    import flightapp.vision.learned_detector as ld

    monkeypatch.setattr(ld, "PACKAGED_MODEL", tmp_path / "boatnet.onnx")
    with pytest.raises(ModelError, match="not found"):
        BoatDetector(DetectorParams(kind="learned"))
    url = "udpin://127.0.0.1:9"  # never reached: the detector is built first
    config = Path(__file__).resolve().parents[1] / "configs" / "boat.yaml"
    sets = ["detector.kind=learned", f"vehicle.url={url}", f"log.dir={tmp_path / 'log'}"]
    argv = ["land", "--config", str(config)] + [x for kv in sets for x in ("--set", kv)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "detector.kind" in err and "boatnet.onnx" in err and "not found" in err


# -- the training data and labels ------------------------------------------------------------------
def test_training_labels_put_the_deck_centre_on_the_hull_mask_after_any_flip() -> None:
    pytest.importorskip("torch")
    data = bench_module("boatnet_data")
    train = bench_module("train_boatnet")
    items = [data.render_one(s) for s in range(3_950_000, 3_950_024)]
    images = np.stack([i[0] for i in items])
    labels = np.stack([i[1] for i in items])
    masks = np.stack([i[2] for i in items])
    assert images.shape[1:3] == INPUT_HW
    for draw in range(3):
        x, lab, m = train.augment(images, labels, masks, np.random.default_rng(draw))
        assert x.shape == (len(images), 3, *INPUT_HW) and x.dtype == np.float32
        heat, _off, index = train.targets(lab)
        for k in range(len(lab)):
            if not np.isfinite(lab[k, 0]):
                assert index[k] == -1 and heat[k].max() == 0
                continue
            r, c = divmod(int(index[k]), m.shape[2])
            near = m[k, max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
            assert near.any(), f"frame {k}: the centre's cell is off the hull mask"
            u, v = lab[k, :2] / STRIDE_PX
            assert (int(u), int(v)) == (c, r)  # the peak is the cell that holds the centre


def test_the_heat_map_target_stays_narrow_for_a_hull_that_fills_the_view() -> None:
    """A hull 1,000 px across, close below the camera: uncapped, its Gaussian (12 % of the size)
    would be 7.5 cells wide and a cell 6.5 cells (104 px) from the centre would still be a 0.7
    target; capped, it is nearly 0 there."""
    train = bench_module("train_boatnet")
    labels = np.array([[320.0, 240.0, 1000.0]], np.float32)
    r, c = 240 // STRIDE_PX, 320 // STRIDE_PX
    capped, _, _ = train.targets(labels)
    wide, _, _ = train.targets(labels, sigma_max_cells=float("inf"))
    assert capped[0, 0, r, c] == wide[0, 0, r, c] == 1.0
    assert wide[0, 0, r, c + 6] > 0.6
    assert capped[0, 0, r, c + 6] < 0.05
    small = np.array([[320.0, 240.0, 40.0]], np.float32)  # a far boat: the cap changes nothing
    assert np.array_equal(train.targets(small)[0], train.targets(small, float("inf"))[0])


@pytest.mark.parametrize("cap", ["0.1", "nan", "-1"])
def test_a_cap_below_the_minimum_width_is_refused_before_any_data_is_read(
    cap: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    train = bench_module("train_boatnet")
    argv = ["--train", str(tmp_path / "none.npz"), "--val", str(tmp_path / "none.npz")]
    with pytest.raises(SystemExit) as e:
        train.main([*argv, "--out", str(tmp_path / "o"), "--sigma-max-cells", cap])
    assert e.value.code == 2 and "--sigma-max-cells" in capsys.readouterr().err


def test_validation_counts_answers_on_frames_the_deck_fills() -> None:
    """Frame 1: the hull covers the whole grid; frame 3: part of a hull in view, its centre
    outside the image (no centre either, but not a filled frame); frame 2: open water."""
    train = bench_module("train_boatnet")
    grid = (480 // STRIDE_PX, 640 // STRIDE_PX)
    masks = np.zeros((4, *grid), np.uint8)
    masks[0, 5:10, 5:10] = 1
    masks[1] = 1
    masks[3, :, :4] = 1
    labels = np.array([[100, 100, 50], [np.nan] * 3, [np.nan] * 3, [np.nan] * 3], np.float32)
    free, fills = train.boat_free(masks), train.deck_fills(masks)
    assert free.tolist() == [False, False, True, False]
    assert fills.tolist() == [False, True, False, False]
    centres = np.array([[101.0, 100.0], [300.0, 200.0], [0.0, 0.0], [10.0, 240.0]])
    s = train.score(np.array([0.9, 0.8, 0.1, 0.2]), centres, labels, free, fills)
    assert s["recall"] == 1.0 and s["false_positive"] == 0.0 and s["fills_fire"] == 1.0
    s = train.score(np.array([0.9, 0.2, 0.1, 0.9]), centres, labels, free, fills)
    assert s["fills_fire"] == 0.0  # the answer on the cut-off hull is not counted


def test_the_training_script_writes_a_model_the_detector_loads(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    data = bench_module("boatnet_data")
    train = bench_module("train_boatnet")
    frames, out = tmp_path / "d.npz", tmp_path / "run"
    assert data.main(f"--out {frames} --frames 40 --seed 3950100 --workers 1".split()) == 0
    args = f"--train {frames} --val {frames} --out {out} --epochs 1 --batch 16 --threads 1"
    assert train.main(args.split()) == 0
    meta = json.loads((out / "boatnet.json").read_text())
    assert meta["training"]["steps"] == 40 // 16 and meta["training"]["train_frames"] == 40
    assert (out / "history.csv").read_text().count("\n") == 2
    assert any((out / "tensorboard").iterdir())
    det = LearnedDetector.load(out / "boatnet.onnx")
    assert det.min_confidence == pytest.approx(meta["min_confidence"])
    det.detect(np.zeros((480, 640, 3), np.uint8))  # runs; an untrained net may say anything


def test_a_deck_that_fills_the_frame_is_labelled_without_a_centre(tmp_path: Path) -> None:
    """The last metre: the hull covers every cell, so there is no centre to find (the other
    detectors say nothing there and the mission holds its last command)."""
    train = bench_module("train_boatnet")
    data = bench_module("boatnet_data")
    grid = (480 // STRIDE_PX, 640 // STRIDE_PX)
    masks = np.zeros((3, *grid), np.uint8)
    masks[0] = 1  # fills the frame
    masks[1, 5:20, 5:30] = 1  # a hull in view
    labels = np.array([[320, 240, 900], [300, 200, 300], [np.nan, np.nan, 0]], np.float32)
    path = tmp_path / "f.npz"
    np.savez(
        path,
        images=np.zeros((3, *INPUT_HW, 3), np.uint8),
        labels=labels,
        masks=masks,
        seeds=np.array([1, 2, 3]),
    )
    loaded = train.load([path, path])
    assert len(loaded["labels"]) == 6 and loaded["ranges"].tolist() == [[1, 3], [1, 3]]
    assert np.isnan(loaded["labels"][0, 0]) and loaded["labels"][1, 0] == 300
    # close scenes are the last metres of a landing, near the image centre
    for seed in range(3_960_500, 3_960_510):
        s = data.close_scene(seed)
        assert 0.5 <= s.height_m <= 3.0 * 15 / 7 and 0.3 <= s.u_frac <= 0.7
