"""``flightapp replay VIDEO --out annotated.mp4 [--csv detections.csv]``: run the detector over a
recording and write the annotated video (the debug overlay of ``overlay.py``) and a CSV with one
row per frame.

Wire it into the CLI with ``add_replay_parser(subparsers)`` and call ``run_replay(args)`` for the
``replay`` command; it returns the exit code (0, or 2 for a bad input, output or option) and
never exits the process itself.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np

from flightapp.vision.detection import Detection
from flightapp.vision.detector import BoatDetector, DetectorParams
from flightapp.vision.overlay import annotate, panels
from flightapp.vision.stages import BadFrame

EXIT_OK = 0
EXIT_USAGE = 2
CSV_COLUMNS = (
    "frame",
    "time_s",
    "detected",
    "dx_px",
    "dy_px",
    "area_px",
    "confidence",
    "reason",
    "detect_ms",
)


class ReplayError(ValueError):
    """A bad input video, output path or detector option; the message names it."""


def add_replay_parser(subparsers: Any) -> None:
    """Add the ``replay`` sub-command to an ``argparse`` sub-parser collection."""
    p = subparsers.add_parser(
        "replay",
        help="run the boat detector over a recording; write an annotated video and a CSV",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("video", type=Path, help="the recording (any format OpenCV reads)")
    p.add_argument("--out", type=Path, required=True, help="annotated video to write (.mp4)")
    p.add_argument("--csv", type=Path, help="CSV of detections, one row per frame")
    p.add_argument(
        "--panels",
        action="store_true",
        help="three panels (mask and glints, cleaned mask, result), like the paper's Fig. 2",
    )
    p.add_argument(
        "--set",
        dest="detector_set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a detector parameter (a DetectorParams field), e.g. --set work_width_px=640",
    )


def detector_params(pairs: list[str]) -> DetectorParams:
    """``DetectorParams`` with ``KEY=VALUE`` overrides (values as JSON, else strings)."""
    known = {f.name for f in fields(DetectorParams)}
    overrides: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or key not in known:
            raise ReplayError(f"--set {pair!r}: expected KEY=VALUE with KEY one of {sorted(known)}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        overrides[key] = tuple(value) if isinstance(value, list) else value
    try:
        return DetectorParams(**overrides)
    except (TypeError, ValueError) as e:
        raise ReplayError(f"--set: {e}") from e


def replay(
    video: Path,
    out: Path,
    csv_path: Path | None = None,
    *,
    params: DetectorParams | None = None,
    use_panels: bool = False,
) -> int:
    """Detect on every frame of ``video``; write the annotated ``out`` and the CSV. Returns the
    number of frames. Raises ``ReplayError`` naming a file that cannot be read or written."""
    if not video.is_file():
        raise ReplayError(f"{video}: no such file")
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise ReplayError(f"{video}: OpenCV cannot read it as a video")
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
    writer: cv2.VideoWriter | None = None
    out.parent.mkdir(parents=True, exist_ok=True)
    table: TextIO | None = None
    detector = BoatDetector(params)
    n = 0
    try:
        rows = None
        if csv_path is not None:
            csv_path.parent.mkdir(parents=True, exist_ok=True)
            table = csv_path.open("w", newline="")
            rows = csv.writer(table)
            rows.writerow(CSV_COLUMNS)
        while True:
            ok, raw = cap.read()
            if not ok:
                break
            frame = np.asarray(raw, np.uint8)
            t = time.perf_counter()
            try:
                det = detector.detect(frame)
            except BadFrame as e:
                det, detector.last_trace.reason = None, f"bad frame: {e}"
            ms = (time.perf_counter() - t) * 1e3
            picture = (
                panels(frame, detector.last_trace, det)
                if use_panels
                else annotate(frame, detector.last_trace, det)
            )
            if writer is None:
                writer = _open_writer(out, fps, picture.shape[1], picture.shape[0])
            writer.write(picture)
            if rows is not None:
                rows.writerow(_csv_row(n, n / fps, det, detector.last_trace.reason, ms))
            n += 1
    finally:
        cap.release()
        if writer is not None:
            writer.release()
        if table is not None:
            table.close()
    if n == 0:
        raise ReplayError(f"{video}: no frame could be read")
    return n


def _open_writer(out: Path, fps: float, w: int, h: int) -> cv2.VideoWriter:
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter.fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise ReplayError(f"{out}: cannot write a video there")
    return writer


def _csv_row(
    i: int, t_s: float, det: Detection | None, reason: str, ms: float
) -> list[str | int | float]:
    if det is None:
        return [i, round(t_s, 4), 0, "", "", "", "", reason, round(ms, 3)]
    return [
        i,
        round(t_s, 4),
        1,
        round(det.dx_px, 2),
        round(det.dy_px, 2),
        round(det.area_px, 1),
        round(det.confidence, 3),
        "",
        round(ms, 3),
    ]


def run_replay(args: argparse.Namespace) -> int:
    """The ``replay`` command: returns the exit code; errors go to stderr."""
    try:
        params = detector_params(list(getattr(args, "detector_set", []) or []))
        n = replay(args.video, args.out, args.csv, params=params, use_panels=args.panels)
    except ReplayError as e:
        print(f"flightapp replay: {e}", file=sys.stderr)
        return EXIT_USAGE
    print(f"{n} frames: {args.out}" + (f", {args.csv}" if args.csv else ""))
    return EXIT_OK
