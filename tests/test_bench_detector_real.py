"""The real-photograph benchmark's interface (``benchmarks/bench_detector_real.py`` and
``benchmarks/real_photos.py``) on a tiny labelled set drawn here: bright rectangles ("boats")
on textured grey "water", with YOLO labels and a COCO file. No real photographs."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def _load(name: str) -> ModuleType:
    """Import a benchmark module by path, leaving the environment as it was (the benchmark
    sets its BLAS thread variables at import)."""
    saved = dict(os.environ)
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, module)
    try:
        spec.loader.exec_module(module)
    finally:
        os.environ.clear()
        os.environ.update(saved)
    return module


rp = _load("real_photos")
bench = _load("bench_detector_real")


@pytest.fixture(autouse=True)
def _keep_cv2_threads() -> Iterator[None]:
    n = cv2.getNumThreads()
    yield
    cv2.setNumThreads(n)


@dataclass(frozen=True)
class Photo:
    stem: str
    ext: str
    w: int
    h: int
    boats: tuple[tuple[int, int, int, int], ...]
    """(x0, y0, x1, y1) pixels, class 1 ("boat")."""
    swimmers: tuple[tuple[int, int, int, int], ...] = ()
    """Class 0 ("swimmer"): not a boat, but no water crop may overlap it."""


PHOTOS = (
    Photo("alpha", ".png", 800, 600, ((100, 120, 160, 144), (500, 380, 580, 410))),
    Photo("beta", ".jpg", 1000, 500, ((10, 10, 70, 40),), ((700, 300, 712, 312),)),
    Photo("gamma", ".png", 640, 480, ()),
    Photo("delta", ".jpeg", 400, 300, ((120, 90, 280, 210),)),
)
WATER_GREY = 90


def water(w: int, h: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.normal(WATER_GREY, 14, (h, w)).astype(np.float32)
    grey = cv2.GaussianBlur(noise, (0, 0), 1.5)
    img = np.clip(np.stack([grey * 1.1, grey, grey * 0.9], axis=-1), 0, 255)
    return img.astype(np.uint8)


def yolo_line(cls: int, b: tuple[int, int, int, int], w: int, h: int) -> str:
    x0, y0, x1, y1 = b
    vals = ((x0 + x1) / 2 / w, (y0 + y1) / 2 / h, (x1 - x0) / w, (y1 - y0) / h)
    return f"{cls} " + " ".join(f"{v:.6f}" for v in vals)


@dataclass(frozen=True)
class DataSet:
    images: Path
    labels: Path
    coco: Path


@pytest.fixture
def dataset(tmp_path: Path) -> DataSet:
    images, labels = tmp_path / "images", tmp_path / "labels"
    images.mkdir()
    labels.mkdir()
    coco: dict[str, list[dict[str, object]]] = {
        "images": [],
        "annotations": [],
        "categories": [{"id": 0, "name": "swimmer"}, {"id": 1, "name": "boat"}],
    }
    for i, ph in enumerate(PHOTOS):
        img = water(ph.w, ph.h, i)
        for x0, y0, x1, y1 in ph.boats:
            img[y0:y1, x0:x1] = (235, 235, 235)
        for x0, y0, x1, y1 in ph.swimmers:
            img[y0:y1, x0:x1] = (40, 40, 200)
        assert cv2.imwrite(str(images / f"{ph.stem}{ph.ext}"), img)
        lines = [yolo_line(0, b, ph.w, ph.h) for b in ph.swimmers]
        lines += [yolo_line(1, b, ph.w, ph.h) for b in ph.boats]
        (labels / f"{ph.stem}.txt").write_text("\n".join(lines) + ("\n" if lines else ""))
        coco["images"].append(
            {"id": 10 + i, "file_name": f"sub/{ph.stem}{ph.ext}", "width": ph.w, "height": ph.h}
        )
        for cls, boxes in ((0, ph.swimmers), (1, ph.boats)):
            for x0, y0, x1, y1 in boxes:
                coco["annotations"].append(
                    {
                        "id": len(coco["annotations"]),
                        "image_id": 10 + i,
                        "category_id": cls,
                        "bbox": [x0, y0, x1 - x0, y1 - y0],
                    }
                )
    path = tmp_path / "coco.json"
    path.write_text(json.dumps(coco))
    return DataSet(images, labels, path)


def boxes_px(li: object, w: int, h: int, cls: int = 1) -> list[tuple[float, ...]]:
    return [
        (b.x0 * w, b.y0 * h, b.x1 * w, b.y1 * h)
        for b in li.boxes  # type: ignore[attr-defined]
        if b.cls_id == cls
    ]


# -- labels ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["yolo", "coco"])
def test_labels_parse_in_both_formats(dataset: DataSet, fmt: str) -> None:
    labels = dataset.labels if fmt == "yolo" else dataset.coco
    got_fmt, labelled = rp.load_labels(dataset.images, labels)
    assert got_fmt == fmt
    by_stem = {li.stem: li for li in labelled}
    assert sorted(by_stem) == sorted(p.stem for p in PHOTOS)
    for ph in PHOTOS:
        li = by_stem[ph.stem]
        assert li.path.suffix == ph.ext
        got = boxes_px(li, ph.w, ph.h)
        assert len(got) == len(ph.boats)
        for g, want in zip(sorted(got), sorted(ph.boats), strict=True):
            assert g == pytest.approx(want, abs=0.01)
        assert len(boxes_px(li, ph.w, ph.h, cls=0)) == len(ph.swimmers)
    names = {b.cls_name for li in labelled for b in li.boxes}
    assert names == ({"0", "1"} if fmt == "yolo" else {"swimmer", "boat"})


def test_class_filter_by_id_and_name(dataset: DataSet) -> None:
    _, labelled = rp.load_labels(dataset.images, dataset.coco)
    beta = next(li for li in labelled if li.stem == "beta")
    assert [b.matches(frozenset({"1"})) for b in beta.boxes].count(True) == 1
    assert [b.matches(frozenset({"boat"})) for b in beta.boxes].count(True) == 1
    assert all(b.matches(None) for b in beta.boxes)


def test_yolo_polygon_line_reads_as_its_box(tmp_path: Path) -> None:
    p = tmp_path / "poly.txt"
    p.write_text("3 0.1 0.2 0.3 0.2 0.3 0.4 0.1 0.4\n\n")
    (b,) = rp.parse_yolo(p)
    assert (b.x0, b.y0, b.x1, b.y1, b.cls_id) == pytest.approx((0.1, 0.2, 0.3, 0.4, 3))


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("1 0.5 0.5 0.1\n", "expected 'class cx cy w h'"),
        ("1 0.5 0.5 0.1 zero\n", "is not a number"),
        ("boat 0.5 0.5 0.1 0.1\n", "is not an integer"),
        ("1 320 240 64 48\n", "normalised to 0..1"),
        ("1 0.5 0.5 0 0.1\n", "must be > 0"),
    ],
)
def test_malformed_yolo_names_the_file_and_line(tmp_path: Path, text: str, says: str) -> None:
    p = tmp_path / "bad.txt"
    p.write_text("1 0.5 0.5 0.1 0.1\n" + text)
    with pytest.raises(rp.LabelError) as e:
        rp.parse_yolo(p)
    assert str(e.value).startswith(f"{p}:2:")
    assert says in str(e.value)


@pytest.mark.parametrize(
    ("mutate", "says"),
    [
        (lambda d: d["annotations"][0].update(bbox=[1, 2, 3]), "annotations[0]: 'bbox'"),
        (lambda d: d["annotations"][1].update(image_id=999), "annotations[1]: image_id 999"),
        (lambda d: d["images"][0].pop("width"), "images[0]"),
        (lambda d: d.pop("annotations"), "no 'annotations' list"),
    ],
)
def test_malformed_coco_names_the_file(dataset: DataSet, mutate: object, says: str) -> None:
    doc = json.loads(dataset.coco.read_text())
    mutate(doc)  # type: ignore[operator]
    dataset.coco.write_text(json.dumps(doc))
    with pytest.raises(rp.LabelError) as e:
        rp.load_labels(dataset.images, dataset.coco)
    assert str(e.value).startswith(str(dataset.coco))
    assert says in str(e.value)


def test_coco_not_json_names_the_file(dataset: DataSet) -> None:
    dataset.coco.write_text("{not json")
    with pytest.raises(rp.LabelError, match="not valid JSON") as e:
        rp.load_labels(dataset.images, dataset.coco)
    assert str(dataset.coco) in str(e.value)


def test_missing_label_file_names_it(dataset: DataSet) -> None:
    (dataset.labels / "beta.txt").unlink()
    with pytest.raises(rp.LabelError) as e:
        rp.load_labels(dataset.images, dataset.labels)
    assert str(dataset.labels / "beta.txt") in str(e.value)
    assert "beta.jpg" in str(e.value)
    _, labelled = rp.load_labels(dataset.images, dataset.labels, missing="empty")
    assert next(li for li in labelled if li.stem == "beta").boxes == ()


# -- frames ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("fill", [0.05, 0.15, 0.30])
@pytest.mark.parametrize(
    "box",
    [
        (400.0, 300.0, 460.0, 324.0),  # middle
        (2.0, 3.0, 62.0, 27.0),  # corner: the window is clamped inside the photograph
        (300.0, 200.0, 500.0, 400.0),  # big: at 5 % the window is larger than the photograph
        (100.0, 290.0, 220.0, 298.0),  # 15:1: too long at 15 and 30 %, the window grows
    ],
)
def test_crop_window_makes_the_box_fill_the_share(fill: float, box: tuple[float, ...]) -> None:
    b = rp.PxBox(*box)
    x, y, w, h = rp.crop_rect(b, 800, 600, fill)
    assert w / h == pytest.approx(4 / 3, rel=0.02)
    assert x <= b.x0 + 1 and y <= b.y0 + 1 and b.x1 <= x + w + 1 and b.y1 <= y + h + 1
    share = b.area / (w * h)
    fits_w = math.sqrt(b.area / fill * 4 / 3)
    if b.w <= fits_w and b.h <= fits_w * 3 / 4:
        assert share == pytest.approx(fill, rel=0.05)
    else:  # enlarged just enough to hold the box
        assert share < fill and w == pytest.approx(b.w, abs=1)
    if w <= 800:
        assert x >= 0 and x + w <= 800
    if h <= 600:
        assert y >= 0 and y + h <= 600
    if w > 800:  # padded: the window holds the whole photograph width
        assert x <= 0 and x + w >= 800


def test_frames_of_a_photo(dataset: DataSet) -> None:
    _, labelled = rp.load_labels(dataset.images, dataset.labels)
    li = next(li for li in labelled if li.stem == "alpha")
    img = rp.read_image(li.path)
    st = rp.FrameSettings(seed=3, classes=frozenset({"1"}), water_per_image=4)
    got = rp.frames_for_image(img, li, st)
    kinds = [f.kind for f in got.frames]
    assert kinds.count("full") == 1 and kinds.count("crop") == 2 * 3 and kinds.count("water") == 4
    for f in got.frames:
        assert f.pixels.shape == (480, 640, 3) and f.pixels.dtype == np.uint8
    full = got.frames[0]
    assert len(full.boxes) == 2 and full.scale == pytest.approx(0.8)
    for b in full.boxes:  # the letterboxed boat is where its box says
        patch = full.pixels[round(b.y0) + 2 : round(b.y1) - 2, round(b.x0) + 2 : round(b.x1) - 2]
        assert patch.mean() > 200
    for f in got.frames:
        if f.kind != "crop":
            continue
        assert f.actual_fill == pytest.approx(f.fill, rel=0.05)
        target = rp.map_boxes(
            [li.boxes[f.target].to_px(800, 600)],
            640 / f.rect[2],
            480 / f.rect[3],
            -f.rect[0] * 640 / f.rect[2],
            -f.rect[1] * 480 / f.rect[3],
        )[0]
        cx, cy = target.centre
        assert f.pixels[round(cy), round(cx)].mean() > 200  # the boat is in the crop...
        assert abs(cx - 320) < 4 and abs(cy - 240) < 4  # ...in its middle (not at a border)
    for f in got.frames:
        if f.kind == "water":
            assert f.boxes == ()
            assert f.pixels.mean() < 140  # no boat in it


def test_letterbox_pads_a_wide_photo_with_its_median_colour(dataset: DataSet) -> None:
    img = rp.read_image(dataset.images / "beta.jpg")  # 1000x500 -> 640x320, bars of 80 px
    pad = rp.median_colour(img)
    frame, s, ox, oy = rp.letterbox(img, pad)
    assert (s, ox, oy) == (pytest.approx(0.64), 0.0, 80.0)
    assert (frame[:80] == pad).all() and (frame[400:] == pad).all()
    assert abs(int(pad[1]) - WATER_GREY) < 8


def test_water_crops_are_deterministic_and_avoid_every_box(dataset: DataSet) -> None:
    boxes = [rp.PxBox(700, 300, 712, 312), rp.PxBox(10, 10, 70, 40)]
    a = rp.water_rects(boxes, 1000, 500, 20, rp.image_rng(7, "beta", 1))
    b = rp.water_rects(boxes, 1000, 500, 20, rp.image_rng(7, "beta", 1))
    c = rp.water_rects(boxes, 1000, 500, 20, rp.image_rng(8, "beta", 1))
    assert a == b and a != c and len(a) == 20
    for x, y, w, h in a:
        r = rp.PxBox(x, y, x + w, y + h)
        assert not any(r.overlaps(bx) for bx in boxes)
        assert x >= 0 and x + w <= 1000 and y >= 0 and y + h <= 500
        assert w / h == pytest.approx(4 / 3, rel=0.05)


# -- scoring --------------------------------------------------------------------------------------
def test_a_detection_at_a_known_centre_scores_hit_or_miss() -> None:
    boxes = (rp.PxBox(100, 100, 140, 120), rp.PxBox(400, 300, 420, 340))
    hit = rp.score_centre(105.0, 118.0, boxes, 0.001)
    assert hit.detected and hit.hit and not hit.false_detection
    assert hit.err_px == pytest.approx(math.hypot(15, 8))
    edge = rp.score_centre(140.0, 120.0, boxes, 0.0)  # on the box's edge: inside
    assert edge.hit
    miss = rp.score_centre(300.0, 300.0, boxes, 0.0)
    assert miss.detected and not miss.hit and miss.false_detection
    assert miss.err_px == pytest.approx(math.hypot(110, 20))  # to the nearest box centre
    water = rp.score_centre(10.0, 10.0, (), 0.0)
    assert water.false_detection and water.err_px is None
    none = rp.score_centre(None, None, boxes, 0.0)
    assert not none.detected and not none.hit and not none.false_detection


def test_detector_outcome_uses_the_detection_centre() -> None:
    det = rp.PxBox(300, 220, 340, 260)
    frame = rp.Frame("crop", "x", np.zeros((480, 640, 3), np.uint8), (det,), (0, 0, 640, 480), 1)

    class At:
        def __init__(self, u: float, v: float) -> None:
            self.u, self.v, self.calls = u, v, 0

        def detect(self, image: np.ndarray) -> object:
            self.calls += 1
            return bench.Detection(self.u - 320, self.v - 240, 100.0, 1.0, 640, 480)

    inside, outside = At(310.0, 250.0), At(10.0, 10.0)
    assert bench.run_detector(lambda: inside, frame).hit
    assert inside.calls == 2  # the still is fed twice
    assert not bench.run_detector(lambda: outside, frame).hit


def test_wilson_interval() -> None:
    assert rp.wilson(0, 0) is None
    lo, hi = rp.wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = rp.wilson(5, 10)
    assert (lo, hi) == (pytest.approx(0.2366, abs=1e-4), pytest.approx(0.7634, abs=1e-4))
    r = rp.rate(3, 47)
    assert r["k"] == 3 and r["n"] == 47 and r["rate"] == pytest.approx(3 / 47)
    assert r["ci95"][0] < 3 / 47 < r["ci95"][1]


# -- the command ----------------------------------------------------------------------------------
GROUP_KEYS = {
    "frames",
    "frames_with_boats",
    "boxes",
    "detections",
    "recall",
    "centre_error_px",
    "false_detections",
}


def check_result(doc: dict[str, object], detectors: list[str]) -> None:
    assert doc["schema"] == "flightapp.bench_detector_real/1"
    for key in ("created_utc", "command", "machine", "settings", "dataset", "detectors"):
        assert key in doc
    ds = doc["dataset"]
    assert isinstance(ds, dict)
    assert ds["images"] == 4 and ds["images_with_boats"] == 3 and ds["boats"] == 4
    assert ds["crops_per_fill"] == {"5%": 4, "15%": 4, "30%": 4}
    dets = doc["detectors"]
    assert isinstance(dets, dict) and list(dets) == detectors
    for d in dets.values():
        assert set(d) == {"name", "full_frames", "crops", "water", "time_ms"}
        assert set(d["full_frames"]) >= GROUP_KEYS
        assert d["full_frames"]["frames"] == 4 and d["full_frames"]["frames_with_boats"] == 3
        assert set(d["crops"]) == {"5%", "15%", "30%"}
        for c in d["crops"].values():
            assert GROUP_KEYS | {"actual_fill", "scale"} <= set(c)
            assert c["frames"] == 4
            assert set(c["recall"]) == {"k", "n", "rate", "ci95"}
        assert d["water"]["frames"] == 8 and set(d["water"]["false_detections"]) == {
            "k",
            "n",
            "rate",
            "ci95",
        }
        assert {"n", "median", "p99"} <= set(d["time_ms"])
        assert d["time_ms"]["n"] == 4 + 12 + 8
        assert {"n", "median", "p95"} <= set(d["full_frames"]["centre_error_px"])
    frames = doc["frames"]
    assert isinstance(frames, list) and len(frames) == 24
    assert set(frames[0]["results"]) == set(detectors)


def _without_times(doc: dict[str, object]) -> object:
    frames = doc["frames"]
    assert isinstance(frames, list)
    for f in frames:
        for r in f["results"].values():
            r.pop("time_ms")
    return frames


def test_cli_yolo_writes_the_documented_json(
    dataset: DataSet, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out" / "yolo.json"
    args = ["--images", str(dataset.images), "--labels", str(dataset.labels), "--classes", "1"]
    assert bench.main([*args, "--out", str(out), "--seed", "5"]) == 0
    printed = capsys.readouterr().out
    assert "| detector |" in printed and "5%: recall" in printed
    doc = json.loads(out.read_text())
    check_result(doc, list(bench.DETECTORS))
    assert doc["settings"]["seed"] == 5 and doc["dataset"]["label_format"] == "yolo"
    # the synthetic boats are plain bright rectangles: the threshold baseline finds them
    crops = doc["detectors"]["threshold"]["crops"]["30%"]
    assert crops["recall"]["k"] == 4
    again = tmp_path / "again.json"
    assert bench.main([*args, "--out", str(again), "--seed", "5", "--no-progress"]) == 0
    assert _without_times(doc) == _without_times(json.loads(again.read_text()))


def test_cli_coco_by_name_as_a_process(dataset: DataSet, tmp_path: Path) -> None:
    out = tmp_path / "coco.json.out"
    proc = subprocess.run(
        [
            sys.executable,
            str(BENCH / "bench_detector_real.py"),
            *("--images", str(dataset.images), "--labels", str(dataset.coco)),
            *("--out", str(out), "--classes", "boat", "--detectors", "ours,threshold"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    check_result(doc, ["ours", "threshold"])
    assert doc["dataset"]["label_format"] == "coco"
    assert "100%" in proc.stderr  # the progress bar finished


def test_cli_missing_or_malformed_labels_exit_2_naming_the_file(
    dataset: DataSet, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.json"
    base = ["--images", str(dataset.images), "--out", str(out), "--no-progress"]
    (dataset.labels / "delta.txt").unlink()
    assert bench.main([*base, "--labels", str(dataset.labels)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(dataset.labels / "delta.txt") in err
    (dataset.labels / "delta.txt").write_text("1 0.5 0.5 0.2\n")
    assert bench.main([*base, "--labels", str(dataset.labels)]) == 2
    err = capsys.readouterr().err
    assert f"{dataset.labels / 'delta.txt'}:1:" in err
    assert bench.main([*base, "--labels", str(tmp_path / "nope.json")]) == 2
    assert str(tmp_path / "nope.json") in capsys.readouterr().err
    assert not out.exists()
