"""Score the boat detector on labelled real photographs. Run::

    .venv/bin/python benchmarks/bench_detector_real.py --images DIR --labels DIR|FILE.json
        --out FILE.json [--seed N] [--classes ID_OR_NAME,...] [--detectors KEY,...]

``--labels DIR``: YOLO, one ``STEM.txt`` per image (``class cx cy w h``, normalised);
``--labels FILE.json``: COCO. Images: .jpg/.jpeg/.png under ``--images`` (recursively), matched
to labels by stem. ``--classes``: the labelled classes that are boats (YOLO class ids; COCO
category ids or names); default every class. How labels are read, how frames are cut and how
they are scored: ``real_photos.py``.

Each photograph gives 640x480 frames (the flight camera's size): the whole photograph
letterboxed (``full``), 4:3 crops centred on up to ``--max-boats-per-image`` boats so that the
boat's box fills 5 %, 15 % and 30 % of the frame (``--fills``), and ``--water-per-image`` crops
that overlap no labelled box (``water``). Every detector sees each frame **twice**, the same
pixels both times, and the second call is scored and timed: ``ClassicDetector`` compares each frame
with the previous one to find the flickering reflections, and a still photograph has no previous
frame. Fed once, the detector would skip that stage and lower its confidence (its first-frame
path); fed twice, nothing has changed, so nothing is masked as reflection and the rest of the
pipeline runs as in flight, on a frame without glints. A perturbed second copy would invent
reflections the photograph does not have. The paper's pipeline (``PaperDetector``) finds next
to nothing on two equal frames: no point moves, so it has no reflections to build its mask from
(only a corner the tracker happens to lose counts as changed); the row ``paper-still`` is its
limit with nothing to mask (Canny over the whole frame, the same closing and largest contour).
``water`` is the appearance-agnostic detector (``WaterModelDetector``: no state between
frames, so the second call sees the frame as the first did) and ``hybrid`` the classic detector
where it finds the deck's paint, else the water model (``HybridDetector``). ``learned`` is the
packaged network (``LearnedDetector``), trained on renders only, one frame at a time.

Printed as Markdown and written to ``--out`` (JSON, keys below) per detector: recall (frames
with a labelled boat whose detection centre is inside a boat's box), centre error to the nearest
box centre (median, p95, frame pixels, over the detections on frames with boats) and false
detections (a detection centre in no box, per frame) on full frames and per crop size; false
detections on water crops; time per frame (median, p99) on one thread (``cv2.setNumThreads(1)``,
BLAS threads 1). Every rate with its counts and a Wilson 95 % interval. Results depend only on
the images, the labels and the options (``--seed``); times are the machine's.

JSON: ``schema``, ``created_utc``, ``command``, ``machine``, ``settings`` (``seed``, ``fills``,
``frame``, ``fit``, ``second_frame``, ``classes``, ``max_boats_per_image``, ``min_box_px``,
``water_per_image``), ``dataset`` (``images_dir``, ``labels``, ``label_format``, ``images``,
``images_with_boats``, ``boats``, ``boats_too_small_for_crops``, ``crops_per_fill``,
``water_crops``, ``water_crops_not_placed``), ``detectors`` (per key: ``name``,
``full_frames``, ``crops`` (per fill, "5%" ...), ``water``, ``time_ms``), ``frames`` (one record
per frame: ``kind``, ``image``, ``fill``, ``actual_fill``, ``scale``, ``rect``, ``boxes`` and
per detector ``detected``, ``u``, ``v``, ``hit``, ``err_px``, ``time_ms``). Each group of
``full_frames`` and of ``crops``: ``frames``, ``frames_with_boats``, ``boxes``, ``detections``,
``recall`` and ``false_detections`` (each ``{k, n, rate, ci95}``), ``centre_error_px``
(``{n, median, p95}``); crops also ``actual_fill`` and ``scale`` (median, min, max); ``water``:
``frames``, ``false_detections``. Exit status 0; 2 for a missing or malformed label file, an
unreadable image or a bad option (the message names the file).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core for numpy's BLAS too; set before numpy is imported

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shlex  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Protocol, cast  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from tqdm import tqdm  # type: ignore[import-untyped]  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from real_photos import (  # noqa: E402
    FRAME_H,
    FRAME_W,
    Frame,
    FrameSettings,
    ImageError,
    LabelError,
    Outcome,
    frames_for_image,
    load_labels,
    quantiles,
    rate,
    read_image,
    score_centre,
    summarise,
)
from reference_detectors import MIN_AREA_FULL_PX, PaperDetector, ThresholdDetector  # noqa: E402

from flightapp.vision import stages  # noqa: E402
from flightapp.vision.detection import Detection  # noqa: E402
from flightapp.vision.detector import ClassicDetector, DetectorParams  # noqa: E402
from flightapp.vision.learned_detector import LearnedDetector  # noqa: E402
from flightapp.vision.water_detector import (  # noqa: E402
    BEFORE_REFUSALS,
    HybridDetector,
    WaterModelDetector,
)

SCHEMA = "flightapp.bench_detector_real/1"
_NO_PIXELS = np.zeros((1, 1, 3), np.uint8)


class Detects(Protocol):
    def detect(self, image: np.ndarray) -> Detection | None: ...


class PaperStillDetector:
    """The paper's pipeline with no reflections to mask (a still photograph): grey → Gaussian
    blur → Canny over the whole frame → dilation then erosion → the largest contour → its
    centre; the parameters of ``reference_detectors.PaperDetector``."""

    def detect(self, image: np.ndarray) -> Detection | None:
        g = stages.to_grey(image, 1 << 16)
        grey = cast(stages.U8, cv2.GaussianBlur(g.grey, (5, 5), 0))
        closed = stages.dilate_erode(stages.edges(grey, 50, 150), 5, iterations=2)
        found, _ = cv2.findContours(closed, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if not found:
            return None
        best = max(found, key=cv2.contourArea)
        if cv2.contourArea(best) < MIN_AREA_FULL_PX:
            return None
        u, v = stages.moments_centre(cast(NDArray[np.int32], best))
        return Detection(
            dx_px=u + 0.5 - g.full_w_px / 2,
            dy_px=v + 0.5 - g.full_h_px / 2,
            area_px=float(cv2.contourArea(best)),
            confidence=1.0,
            image_w_px=g.full_w_px,
            image_h_px=g.full_h_px,
        )


DETECTORS: dict[str, tuple[str, Callable[[], Detects]]] = {
    "ours": ("ours (`ClassicDetector` defaults)", lambda: ClassicDetector()),
    "ours-grey": (
        "ours, grey only (`deck_hue_deg=None`)",
        lambda: ClassicDetector(DetectorParams(deck_hue_deg=None)),
    ),
    "paper": ("paper as written (`PaperDetector`, keep mask)", lambda: PaperDetector("keep")),
    "paper-still": ("paper, nothing to mask (Canny on the whole frame)", PaperStillDetector),
    "threshold": ("threshold baseline (Otsu + largest contour)", ThresholdDetector),
    "water": ("water model (`WaterModelDetector`, no paint colour)", WaterModelDetector),
    "hybrid": ("hybrid (`HybridDetector`: paint, else water model)", HybridDetector),
    "learned": ("learned (`LearnedDetector`, the packaged network)", LearnedDetector.shared),
    "hybrid-learned": (
        "hybrid with the network (paint, else `LearnedDetector`)",
        lambda: HybridDetector(fallback=LearnedDetector.shared(), fallback_name="learned"),
    ),
    "water-before": (
        "water model, before the foam/glint refusals",
        lambda: WaterModelDetector(BEFORE_REFUSALS),
    ),
    "hybrid-before": (
        "hybrid, before the foam/glint refusals",
        lambda: HybridDetector(water=BEFORE_REFUSALS),
    ),
}


def run_detector(make: Callable[[], Detects], frame: Frame) -> Outcome:
    """A fresh detector sees the frame twice; the second call is scored and timed."""
    det = make()
    det.detect(frame.pixels)
    t = time.perf_counter()
    d = det.detect(frame.pixels)
    dt = time.perf_counter() - t
    if d is None:
        return score_centre(None, None, frame.boxes, dt)
    return score_centre(d.image_w_px / 2 + d.dx_px, d.image_h_px / 2 + d.dy_px, frame.boxes, dt)


def fill_key(fill: float) -> str:
    return f"{100 * fill:g}%"


def _spread(values: Sequence[float]) -> dict[str, Any]:
    if not values:
        return {"median": None, "min": None, "max": None}
    return {
        "median": round(float(np.median(values)), 4),
        "min": round(float(min(values)), 4),
        "max": round(float(max(values)), 4),
    }


def summarise_detector(
    frames: Sequence[Frame], outcomes: Sequence[Outcome], fills: Sequence[float]
) -> dict[str, Any]:
    def pick(kind: str, fill: float | None = None) -> tuple[list[Frame], list[Outcome]]:
        sel = [
            (f, o)
            for f, o in zip(frames, outcomes, strict=True)
            if f.kind == kind and (fill is None or f.fill == fill)
        ]
        return [f for f, _ in sel], [o for _, o in sel]

    full = summarise(*pick("full"))
    crops = {}
    for fill in fills:
        fs, os_ = pick("crop", fill)
        crops[fill_key(fill)] = {
            **summarise(fs, os_),
            "actual_fill": _spread([f.actual_fill or 0.0 for f in fs]),
            "scale": _spread([f.scale for f in fs]),
        }
    ws, wo = pick("water")
    water = {"frames": len(ws), "false_detections": rate(sum(o.detected for o in wo), len(ws))}
    ms = [o.time_s * 1e3 for o in outcomes]
    return {
        "full_frames": full,
        "crops": crops,
        "water": water,
        "time_ms": quantiles(ms, (("median", 50), ("p99", 99))),
    }


# -- printing -------------------------------------------------------------------------------------
def _pct(r: dict[str, Any]) -> str:
    if r["n"] == 0:
        return "– (0 frames)"
    lo, hi = r["ci95"]
    return f"{r['k']}/{r['n']} = {100 * r['rate']:.1f} % [{100 * lo:.1f}–{100 * hi:.1f}]"


def _err(e: dict[str, Any]) -> str:
    if not e["n"]:
        return "–"
    return f"{e['median']:.1f} / {e['p95']:.1f} (n {e['n']})"


def tables(result: dict[str, Any]) -> str:
    dets = result["detectors"]
    fills = result["settings"]["fills"]
    out = [
        "Rates: k/n = % [Wilson 95 % interval]. Centre error: median / p95 frame px over the "
        "detections on frames with a boat.",
        "",
        "| detector | full frames: recall | centre error px | false detections / frame | "
        "water crops: false detections | ms/frame median / p99 |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for d in dets.values():
        f, t = d["full_frames"], d["time_ms"]
        tm = "–" if t["median"] is None else f"{t['median']:.2f} / {t['p99']:.2f}"
        out.append(
            f"| {d['name']} | {_pct(f['recall'])} | {_err(f['centre_error_px'])} | "
            f"{_pct(f['false_detections'])} | {_pct(d['water']['false_detections'])} | {tm} |"
        )
    out += ["", "Crops centred on one boat (its box fills the share of the frame shown):", ""]
    head = " | ".join(f"{fill_key(x)}: recall | {fill_key(x)}: centre error px" for x in fills)
    out += [f"| detector | {head} |", "|---|" + "---:|" * (2 * len(fills))]
    for d in dets.values():
        cells = []
        for x in fills:
            c = d["crops"][fill_key(x)]
            cells += [_pct(c["recall"]), _err(c["centre_error_px"])]
        out.append(f"| {d['name']} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def machine() -> dict[str, Any]:
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    model = next(
        (ln.split(":", 1)[1].strip() for ln in lscpu.splitlines() if "Model name" in ln), "?"
    )
    return {
        "cores": os.cpu_count(),
        "cpu": model,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


# -- main -----------------------------------------------------------------------------------------
def _fills(s: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in s.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected fractions like 0.05,0.15,0.3: {s!r}") from None
    if not vals or any(not 0 < v < 1 for v in vals):
        raise argparse.ArgumentTypeError(f"each fill must be in (0, 1): {s!r}")
    return vals


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        description="Score the boat detector on labelled real photographs (see the module "
        "docstring of benchmarks/bench_detector_real.py)."
    )
    ap.add_argument("--images", type=Path, required=True, help="directory of .jpg/.jpeg/.png")
    ap.add_argument(
        "--labels", type=Path, required=True, help="YOLO label directory or COCO .json file"
    )
    ap.add_argument("--out", type=Path, required=True, help="JSON results file to write")
    ap.add_argument("--seed", type=int, default=0, help="boats chosen for crops, water crops")
    ap.add_argument(
        "--classes",
        help="comma-separated class ids (YOLO, COCO) or names (COCO) that are boats; "
        "default: every class",
    )
    ap.add_argument("--fills", type=_fills, default=(0.05, 0.15, 0.30), help="crop sizes")
    ap.add_argument("--max-boats-per-image", type=int, default=3)
    ap.add_argument("--min-box-px", type=float, default=8.0)
    ap.add_argument("--water-per-image", type=int, default=2)
    ap.add_argument(
        "--detectors",
        default=",".join(DETECTORS),
        help=f"comma-separated, from {', '.join(DETECTORS)} (default: all)",
    )
    ap.add_argument(
        "--missing-labels",
        choices=("error", "empty"),
        default="error",
        help="an image without a label file: an error (default) or an image without objects",
    )
    ap.add_argument("--limit", type=int, help="only the first N images (sorted by path)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: list[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    ap = parser()
    args = ap.parse_args(args_list)
    keys = [k.strip() for k in args.detectors.split(",") if k.strip()]
    unknown = [k for k in keys if k not in DETECTORS]
    if unknown or not keys:
        ap.error(f"--detectors: unknown {unknown}; choose from {', '.join(DETECTORS)}")
    if args.max_boats_per_image < 0 or args.water_per_image < 0:
        ap.error("--max-boats-per-image and --water-per-image must be >= 0")
    classes = (
        frozenset(c.strip() for c in args.classes.split(",") if c.strip()) if args.classes else None
    )
    st = FrameSettings(
        seed=args.seed,
        fills=args.fills,
        classes=classes,
        max_boats_per_image=args.max_boats_per_image,
        min_box_px=args.min_box_px,
        water_per_image=args.water_per_image,
    )
    cv2.setNumThreads(1)
    try:
        fmt, labelled = load_labels(args.images, args.labels, args.missing_labels)
    except (LabelError, ImageError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.limit is not None:
        labelled = labelled[: args.limit]
    if not labelled:
        print(f"error: {args.images}: no .jpg/.jpeg/.png images", file=sys.stderr)
        return 2
    started = datetime.datetime.now(datetime.UTC)
    cmd = "benchmarks/bench_detector_real.py " + shlex.join(args_list)
    frames_meta: list[dict[str, Any]] = []
    frames: list[Frame] = []  # without their pixels once scored
    outcomes: dict[str, list[Outcome]] = {k: [] for k in keys}
    n_boats = n_small = n_short = with_boats = 0
    t0 = time.monotonic()
    bar = tqdm(labelled, unit="image", disable=args.no_progress, mininterval=1.0, file=sys.stderr)
    for li in bar:
        try:
            img = read_image(li.path)
        except ImageError as e:
            bar.close()
            print(f"error: {e}", file=sys.stderr)
            return 2
        got = frames_for_image(img, li, st)
        n_boats += got.boats
        n_small += got.small_boats
        n_short += got.water_short
        with_boats += got.boats > 0
        for f in got.frames:
            rec: dict[str, Any] = {
                "kind": f.kind,
                "image": f.image,
                "fill": f.fill,
                "actual_fill": None if f.actual_fill is None else round(f.actual_fill, 4),
                "scale": round(f.scale, 4),
                "rect": list(f.rect),
                "boxes": [[round(c, 1) for c in (b.x0, b.y0, b.x1, b.y1)] for b in f.boxes],
                "results": {},
            }
            for k in keys:
                o = run_detector(DETECTORS[k][1], f)
                outcomes[k].append(o)
                rec["results"][k] = {
                    "detected": o.detected,
                    "u": None if o.u is None else round(o.u, 2),
                    "v": None if o.v is None else round(o.v, 2),
                    "hit": o.hit,
                    "err_px": None if o.err_px is None else round(o.err_px, 2),
                    "time_ms": round(o.time_s * 1e3, 4),
                }
            frames_meta.append(rec)
            frames.append(dataclasses.replace(f, pixels=_NO_PIXELS))
        bar.set_postfix(frames=len(frames), refresh=False)
    bar.close()
    crops_per_fill = {
        fill_key(x): sum(f.kind == "crop" and f.fill == x for f in frames) for x in st.fills
    }
    result: dict[str, Any] = {
        "schema": SCHEMA,
        "created_utc": started.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": f".venv/bin/python {cmd}",
        "machine": machine(),
        "wall_time_s": round(time.monotonic() - t0, 1),
        "settings": {
            "seed": st.seed,
            "fills": list(st.fills),
            "frame": [FRAME_W, FRAME_H],
            "fit": "letterbox (uniform scale, centred, padded with the photograph's median colour)",
            "second_frame": "the same pixels again (see the script's docstring)",
            "classes": sorted(classes) if classes is not None else None,
            "max_boats_per_image": st.max_boats_per_image,
            "min_box_px": st.min_box_px,
            "water_per_image": st.water_per_image,
        },
        "dataset": {
            "images_dir": str(args.images),
            "labels": str(args.labels),
            "label_format": fmt,
            "images": len(labelled),
            "images_with_boats": with_boats,
            "boats": n_boats,
            "boats_too_small_for_crops": n_small,
            "crops_per_fill": crops_per_fill,
            "water_crops": sum(f.kind == "water" for f in frames),
            "water_crops_not_placed": n_short,
        },
        "detectors": {
            k: {"name": DETECTORS[k][0], **summarise_detector(frames, outcomes[k], st.fills)}
            for k in keys
        },
        "frames": frames_meta,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, allow_nan=False) + "\n")
    d = result["dataset"]
    print(f"## Detector on real photographs ({started:%Y-%m-%d %H:%M} UTC)\n")
    m = result["machine"]
    print(
        f"{m['cores']} cores, {m['cpu']}, Python {m['python']}, numpy {m['numpy']}, OpenCV "
        f"{m['opencv']}, load average {m['load_average_1min']} at the start."
    )
    print(f"Command: `{result['command']}`\n")
    print(
        f"{d['images']} images ({d['label_format']} labels), {d['images_with_boats']} with boats, "
        f"{d['boats']} boats ({d['boats_too_small_for_crops']} too small for crops); crops "
        f"{', '.join(f'{k}: {v}' for k, v in crops_per_fill.items())}; {d['water_crops']} "
        f"water crops ({d['water_crops_not_placed']} not placed). Full frames letterboxed to "
        f"{FRAME_W}x{FRAME_H}; each frame fed twice, the second scored.\n"
    )
    print(tables(result))
    print(f"\nWall time {result['wall_time_s']:.0f} s. Results: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
