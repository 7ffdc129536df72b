"""``flightapp replay``: a recording in, an annotated video and a CSV of detections out."""

from __future__ import annotations

import argparse
import csv
import importlib.util
import sys
from pathlib import Path

import cv2
import pytest

from flightapp.vision.replay import CSV_COLUMNS, add_replay_parser, run_replay


def _render_clip(path: Path, n: int = 8) -> None:
    src = Path(__file__).resolve().parents[1] / "benchmarks" / "detector_dataset.py"
    spec = importlib.util.spec_from_file_location("detector_dataset", src)
    assert spec is not None and spec.loader is not None
    ds = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("detector_dataset", ds)
    spec.loader.exec_module(ds)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 30.0, (640, 480))
    assert writer.isOpened()
    for k in range(n // 2):
        sample = ds.render_scene(ds.Scene(seed=600 + k, height_m=8.0 + k, u_frac=0.4 + 0.05 * k))
        for frame in sample.frames:
            writer.write(frame)
    writer.release()


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="flightapp")
    add_replay_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "flight.mp4"
    _render_clip(path)
    return path


def test_replay_writes_an_annotated_video_and_a_csv(clip: Path, tmp_path: Path) -> None:
    out, table = tmp_path / "annotated.mp4", tmp_path / "detections.csv"
    args = parse(["replay", str(clip), "--out", str(out), "--csv", str(table)])
    assert run_replay(args) == 0
    cap = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(image)
    cap.release()
    assert len(frames) == 8 and frames[0].shape == (480, 640, 3)
    with table.open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == 8
    assert sum(r["detected"] == "1" for r in rows) >= 6
    assert all(r["reason"] for r in rows if r["detected"] == "0")


def test_replay_can_write_the_three_panel_view(clip: Path, tmp_path: Path) -> None:
    out = tmp_path / "panels.mp4"
    assert run_replay(parse(["replay", str(clip), "--out", str(out), "--panels"])) == 0
    cap = cv2.VideoCapture(str(out))
    ok, image = cap.read()
    cap.release()
    assert ok and image.shape == (480, 3 * 640, 3)


def test_replay_names_a_missing_video(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = parse(["replay", str(tmp_path / "nope.mp4"), "--out", str(tmp_path / "o.mp4")])
    assert run_replay(args) == 2
    assert "nope.mp4" in capsys.readouterr().err


def test_replay_refuses_an_unknown_detector_parameter(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = parse(["replay", str(clip), "--out", str(tmp_path / "o.mp4"), "--set", "zoom=2"])
    assert run_replay(args) == 2
    assert "zoom" in capsys.readouterr().err
    args = parse(
        ["replay", str(clip), "--out", str(tmp_path / "o.mp4"), "--set", "work_width_px=0"]
    )
    assert run_replay(args) == 2
    assert "work_width_px" in capsys.readouterr().err
