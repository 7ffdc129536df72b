"""Scored benchmark of the boat detector on labelled frames rendered by the stub. Run::

    .venv/bin/python benchmarks/bench_detector.py [--quick] [--split tune|report]
        [--write-error-model [PATH]] [--json PATH]

One core (OpenCV and BLAS threads set to 1). Scenes come from ``detector_dataset`` with the
held-out report seeds by default (``--split tune`` for the tuning seeds); each is rendered as two
frames 1/30 s apart and every detector sees both, the second is scored. Printed, as Markdown:

- the headline table: ours (``ClassicDetector`` defaults: the paper's pipeline with the
  reflections as the water model and the deck's paint), ours without colour (a grey camera),
  ours with the paper's Lucas–Kanade stage on, the paper's pipeline as written (both readings of
  its mask), and the plain threshold baseline, side by side on the same frames: detection rate
  and centre error (median, p95) with the hull fully in view at 2-15 m (the targets), the
  detection rate with the boat partly in view, false positives on boat-free frames, time per
  frame (median, p99);
- per condition (height, image region, visibility, sea state, wind, sun, noise, JPEG, blur,
  tilt, boat motion, exposure steps, clouds): ours and the baseline;
- time per stage of ours, and ``cv2.aruco`` marker detection on frames of the same size.

``--write-error-model`` fits ``flightapp.vision.error_model`` to ours on these frames and writes
it (default: the shipped ``flightapp/vision/data/detector_error_model.json``).

``--detectors KEY,...`` picks the rows (``ALL_VARIANTS``: ours, grey, lk, paper, paper-remove,
threshold, water (``WaterModelDetector``, no paint colour), hybrid (``HybridDetector``), learned
(``LearnedDetector``, the packaged network); default all).

``--randomise`` scores the detectors instead (default ours, water, hybrid) on scenes with the
renderer's domain randomisation (seeds from ``--seed``, default ``RANDOMISED_SEED``, 500000; a
scene that cannot be placed is left out): ``--n-per-family`` scenes of each boat family with
the hull fully in view at 2-20 m, and ``--n-free`` boat-free scenes with distractors in view
(``--original-colours``: the same boats, in the same places, in the original look). Printed: a
side-by-side table (recall per family, centre error of the hits, false positives on the
boat-free frames, time), then per detector: recall per family (Wilson 95 % interval), where
the other detections landed (a distractor or the water), recall by paint, hull colour,
brightness, exposure, sea state and distractors, and the false positives on the boat-free
frames.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core for numpy's BLAS too; set before numpy is imported

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from detector_dataset import (  # noqa: E402
    RANDOMISED_SEED,
    REPORT_SEED,
    TUNE_SEED,
    Scene,
    distractor_mask,
    randomised_scene,
    randomised_scenes,
    render_scene,
    sample_scenes,
)
from detector_scoring import (  # noqa: E402
    Result,
    Row,
    as_json,
    by_condition,
    fit_error_model,
    fp_rate,
    make_row,
    score,
    stat,
)
from reference_detectors import PaperDetector, ThresholdDetector  # noqa: E402

from flightapp.vision.detection import Detection  # noqa: E402
from flightapp.vision.detector import STAGES, ClassicDetector, DetectorParams  # noqa: E402
from flightapp.vision.error_model import DEFAULT_PATH  # noqa: E402
from flightapp.vision.learned_detector import LearnedDetector  # noqa: E402
from flightapp.vision.water_detector import (  # noqa: E402
    BEFORE_REFUSALS,
    WATER_STAGES,
    HybridDetector,
    WaterModelDetector,
)
from sitl_stub.render_appearance import PAINTS, Family, luminance, sample_appearance  # noqa: E402

Detect = Callable[[np.ndarray], Detection | None]
ALL_VARIANTS: dict[str, tuple[str, Callable[[], object]]] = {
    "ours": ("ours", lambda: ClassicDetector()),
    "grey": ("ours, grey only", lambda: ClassicDetector(DetectorParams(deck_hue_deg=None))),
    "lk": ("ours + LK flow", lambda: ClassicDetector(DetectorParams(flow_max_points=120))),
    "paper": ("paper (keep mask)", lambda: PaperDetector("keep")),
    "paper-remove": ("paper (remove mask)", lambda: PaperDetector("remove")),
    "threshold": ("threshold baseline", lambda: ThresholdDetector()),
    "water": ("water model", lambda: WaterModelDetector()),
    "hybrid": ("hybrid (paint, else water model)", lambda: HybridDetector()),
    "learned": ("learned (the packaged network)", LearnedDetector.shared),
    "hybrid-learned": (
        "hybrid with the network (paint, else learned)",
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
"""``--detectors`` keys: (the row's name, a new detector)."""
VARIANTS: dict[str, Callable[[], object]] = {name: make for name, make in ALL_VARIANTS.values()}
"""The rows of this run (``--detectors`` picks them; every one by default)."""
FAMILIES = (
    "height",
    "region",
    "visible",
    "sea state",
    "wind",
    "sun elevation",
    "noise sigma",
    "jpeg",
    "blur",
    "tilt",
    "boat",
    "exposure step",
    "clouds",
)


def run(n_boat: int, n_water: int, seed: int) -> list[Row]:
    rows = []
    scenes = sample_scenes(seed, n_boat, n_water)
    t0 = time.monotonic()
    for i, scene in enumerate(scenes):
        sample = render_scene(scene)
        h, w = sample.frames[-1].shape[:2]
        results = {}
        for name, make in VARIANTS.items():
            det_obj = make()
            detect: Detect = det_obj.detect  # type: ignore[attr-defined]
            for f in sample.frames[:-1]:
                detect(f)
            t = time.perf_counter()
            det = detect(sample.frames[-1])
            dt = time.perf_counter() - t
            trace = getattr(det_obj, "last_trace", None)
            stages = dict(trace.times_s) if trace is not None else {}
            results[name] = score(det, sample, dt, stages)
        rows.append(make_row(sample, results, w, h))
        if (i + 1) % 250 == 0:
            print(f"  {i + 1}/{len(scenes)} scenes, {time.monotonic() - t0:.0f} s", file=sys.stderr)
    return rows


def pct(x: float) -> str:
    return "–" if np.isnan(x) else f"{100 * x:.1f} %"


def px(x: float) -> str:
    return "–" if np.isnan(x) else f"{x:.1f}"


def headline(rows: list[Row]) -> str:
    target = [r for r in rows if r.target]
    partial = [r for r in rows if 0 < r.visible < 0.999]
    out = [
        f"Hull fully in view at 2-15 m: {len(target)} frames; partly in view: {len(partial)}; "
        f"boat-free: {sum(not r.boat_seen for r in rows)}.",
        "",
        "| detector | detection (full, 2-15 m) | centre error median / p95 px | detection "
        "(partly in view) | false positives (boat-free) | ms/frame median / p99 |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name in VARIANTS:
        s, sp = stat(target, name), stat(partial, name)
        _, fp = fp_rate(rows, name)
        times = np.array([r.results[name].time_s for r in rows]) * 1e3
        out.append(
            f"| {name} | {pct(s.rate)} | {px(s.med_err)} / {px(s.p95_err)} | {pct(sp.rate)} | "
            f"{pct(fp)} | {np.median(times):.2f} / {np.percentile(times, 99):.2f} |"
        )
    return "\n".join(out)


def condition_tables(rows: list[Row], names: tuple[str, ...], target: bool) -> str:
    """Per condition, over the targets' frames (hull fully in view, 2-15 m) or over every frame
    with the boat at least partly in view."""
    seen = [r for r in rows if (r.target if target else r.boat_seen)]
    what = "hull fully in view, 2-15 m" if target else "boat at least partly in view"
    families = [f for f in FAMILIES if not (target and f == "visible")]
    out = []
    head = " | ".join(f"{n}: detection, err median / p95" for n in names)
    for fam in families:
        out += [f"\n**{fam}** ({what})", ""]
        out += [f"| {fam} | n | {head} |", "|---|---:|" + "---:|" * len(names)]
        for label, group in by_condition(seen, fam).items():
            cells = []
            for n in names:
                s = stat(group, n)
                cells.append(f"{pct(s.rate)}, {px(s.med_err)} / {px(s.p95_err)}")
            out.append(f"| {label} | {len(group)} | " + " | ".join(cells) + " |")
    if target:
        return "\n".join(out)
    free = [r for r in rows if not r.boat_seen]
    open_water = [r for r in free if not r.scene.boat]
    out_of_view = [r for r in free if r.scene.boat]
    out += ["\n**boat-free frames** (false-positive rate)", ""]
    out += ["| frames | n | " + " | ".join(names) + " |", "|---|---:|" + "---:|" * len(names)]
    for label, group in (("open water", open_water), ("boat just out of view", out_of_view)):
        cells = [pct(float(np.mean([r.results[n].detected for r in group]))) for n in names]
        out.append(f"| {label} | {len(group)} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def stage_table(rows: list[Row], name: str = "ours", names: tuple[str, ...] = STAGES) -> str:
    out = ["| stage | median ms | p99 ms |", "|---|---:|---:|"]
    for stg in names:
        v = np.array([r.results[name].stages_s.get(stg, np.nan) for r in rows]) * 1e3
        out.append(f"| {stg} | {np.nanmedian(v):.3f} | {np.nanpercentile(v, 99):.3f} |")
    tot = np.array([r.results[name].time_s for r in rows]) * 1e3
    out.append(f"| **total** | **{np.median(tot):.2f}** | **{np.percentile(tot, 99):.2f}** |")
    return "\n".join(out)


def aruco_times(n: int, seed: int) -> tuple[float, float, float]:
    """Median and p99 ms of ``ArucoDetector.detectMarkers`` on rendered 640x480 frames with a
    150 px 4x4 marker drawn in, and the share of frames where it was found."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    detector = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
    marker = cv2.aruco.generateImageMarker(dictionary, 7, 150)
    marker = cv2.copyMakeBorder(marker, 20, 20, 20, 20, cv2.BORDER_CONSTANT, value=255)
    rng = np.random.default_rng(seed)
    times, found = [], 0
    for scene in sample_scenes(seed, n, 0):
        frame = render_scene(scene).frames[-1]
        y, x = int(rng.integers(0, 480 - 190)), int(rng.integers(0, 640 - 190))
        frame[y : y + 190, x : x + 190] = cv2.cvtColor(marker, cv2.COLOR_GRAY2BGR)
        t = time.perf_counter()
        _, ids, _ = detector.detectMarkers(frame)
        times.append(time.perf_counter() - t)
        found += ids is not None and 7 in ids.reshape(-1)
    ms = np.array(times) * 1e3
    return float(np.median(ms)), float(np.percentile(ms, 99)), found / n


def wilson(k: int, n: int, z: float = 1.96) -> str:
    if n == 0:
        return "–"
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return f"{100 * max(0.0, c - h):.0f}–{100 * min(1.0, c + h):.0f} %"


@dataclass(frozen=True)
class RRow:
    """One randomised scene: its result and where the detection landed."""

    scene: Scene
    res: Result
    where: str
    """target, distractor, elsewhere (the water) or none."""
    grey: float
    """Mean grey of the scored frame."""
    distractors: float
    """Share of the frame the distractors cover."""


def plain(scene: Scene) -> Scene:
    """The same scene and boat (family, size, gear) in the original colours on the original
    water at exposure 1, without distractors, blur or distortion."""
    a = scene.appearance
    assert a is not None
    family, length = a.target.family.value, a.target.length_m
    look = sample_appearance(scene.seed, randomise=False, family=family, length_m=length)
    look = replace(look, target=replace(look.target, detail_seed=a.target.detail_seed))
    return replace(scene, appearance=look)


def scenes_from(seed: int, n_per_family: int, n_free: int) -> list[Scene]:
    """``randomised_scenes`` (the same scenes), but a scene that cannot be placed is left out
    instead of ending the run (some tuning seeds have no distractor in view)."""
    try:
        return randomised_scenes(seed, n_per_family, n_free)
    except RuntimeError:
        pass
    rng = np.random.default_rng(seed)
    out = []
    specs = [
        (f, seed + i * n_per_family + k) for i, f in enumerate(Family) for k in range(n_per_family)
    ]
    first_free = seed + len(Family) * n_per_family
    specs += [(None, first_free + k) for k in range(n_free)]
    for family, scene_seed in specs:
        try:
            out.append(randomised_scene(rng, scene_seed, family, boat=family is not None))
        except RuntimeError as e:
            print(f"  left out: {e}", file=sys.stderr)
    return out


def run_randomised(
    keys: list[str], n_per_family: int, n_free: int, seed: int, original: bool
) -> dict[str, list[RRow]]:
    """Every detector in ``keys`` on the same scenes (rendered once)."""
    out: dict[str, list[RRow]] = {k: [] for k in keys}
    scenes = scenes_from(seed, n_per_family, n_free)
    if original:
        scenes = [plain(s) for s in scenes if s.boat]
    for i, scene in enumerate(scenes):
        sample = render_scene(scene)
        mask = distractor_mask(scene)
        grey = float(cv2.cvtColor(sample.frames[-1], cv2.COLOR_BGR2GRAY).mean())
        for key in keys:
            det_obj = ALL_VARIANTS[key][1]()
            detect: Detect = det_obj.detect  # type: ignore[attr-defined]
            for f in sample.frames[:-1]:
                detect(f)
            t = time.perf_counter()
            det = detect(sample.frames[-1])
            res = score(det, sample, time.perf_counter() - t, {})
            where = "none"
            if det is not None:
                u, v = int(det.image_w_px / 2 + det.dx_px), int(det.image_h_px / 2 + det.dy_px)
                on = 0 <= v < mask.shape[0] and 0 <= u < mask.shape[1] and bool(mask[v, u])
                where = "target" if res.hit else ("distractor" if on else "elsewhere")
            out[key].append(RRow(scene, res, where, grey, float(mask.mean())))
        if (i + 1) % 100 == 0:
            print(f"  {i + 1} scenes", file=sys.stderr)
    return out


def side_by_side(rows: dict[str, list[RRow]]) -> str:
    """One line per detector: recall per family and over all, centre error of the hits,
    false positives on the boat-free frames (all / only a shore and buoys), time."""
    first = next(iter(rows.values()))
    fams = list(
        dict.fromkeys(r.scene.appearance.target.family.value for r in first if r.scene.boat)
    )
    head = " | ".join(fams)
    out = [
        f"| detector | {head} | all (95 % CI) | err median / p95 px | FP boat-free | "
        "FP shore/buoys only | ms median / p99 |",
        "|---|" + "---:|" * (len(fams) + 5),
    ]
    for key, rr in rows.items():
        boat = [r for r in rr if r.scene.boat]
        free = [r for r in rr if not r.scene.boat]
        cells = []
        for fam in fams:
            g = [r for r in boat if r.scene.appearance.target.family.value == fam]
            cells.append(pct(sum(r.where == "target" for r in g) / max(len(g), 1)))
        hits = sum(r.where == "target" for r in boat)
        errs = [r.res.err_px for r in boat if r.where == "target"]
        plain_free = [
            r
            for r in free
            if r.scene.appearance
            and not (r.scene.appearance.second_boat or r.scene.appearance.dock)
        ]
        fp = sum(r.res.detected for r in free)
        fp2 = sum(r.res.detected for r in plain_free)
        ms = np.array([r.res.time_s for r in rr]) * 1e3
        err = f"{np.median(errs):.1f} / {np.percentile(errs, 95):.1f}" if errs else "–"
        out.append(
            f"| {ALL_VARIANTS[key][0]} | "
            + " | ".join(cells)
            + f" | {pct(hits / max(len(boat), 1))} ({wilson(hits, len(boat))}) | {err} | "
            f"{fp}/{len(free)} ({wilson(fp, len(free))}) | {fp2}/{len(plain_free)} | "
            f"{np.median(ms):.2f} / {np.percentile(ms, 99):.2f} |"
        )
    return "\n".join(out)


def _conditions(r: RRow) -> dict[str, str]:
    a = r.scene.appearance
    assert a is not None
    deck = a.target.deck_bgr
    paint = "unpainted" if deck is None else ("amber" if deck == PAINTS["amber"] else "other paint")
    return {
        "family": a.target.family.value,
        "deck": paint,
        "hull": "white, light grey" if luminance(a.target.hull_bgr) > 150 else "dark, red, blue",
        "frame mean grey": "<80" if r.grey < 80 else ("80-140" if r.grey < 140 else ">=140"),
        "exposure": "auto" if a.auto_exposure is not None else "fixed",
        "fixed exposure": "auto"
        if a.auto_exposure is not None
        else ("x0.5-0.7" if a.exposure < 0.7 else ("x0.7-1.4" if a.exposure <= 1.4 else "x1.4-2")),
        "sea state": "0-3" if r.scene.sea_state <= 3 else "4-5 (whitecaps)",
        "distractors in frame": "yes" if r.distractors > 0.002 else "no",
    }


def _line(label: str, group: list[RRow]) -> str:
    n, hits = len(group), sum(r.where == "target" for r in group)
    errs = [r.res.err_px for r in group if r.where == "target"]
    kinds = [str(sum(r.where == w for r in group)) for w in ("distractor", "elsewhere", "none")]
    med = f"{np.median(errs):.1f}" if errs else "–"
    rate = pct(hits / n) if n else "–"
    return f"| {label} | {n} | {rate} ({wilson(hits, n)}) | {med} | " + " | ".join(kinds) + " |"


def randomised_report(rows: list[RRow]) -> str:
    boat = [r for r in rows if r.scene.boat]
    free = [r for r in rows if not r.scene.boat]
    head = "| {} | n | recall (95 % CI) | err median px | on a distractor | on water | none |"
    rule = "|---|---:|---:|---:|---:|---:|---:|"
    by: dict[str, dict[str, list[RRow]]] = {}
    for r in boat:
        for k, v in _conditions(r).items():
            by.setdefault(k, {}).setdefault(v, []).append(r)
    out = [head.format("family"), rule]
    out += [_line(k, g) for k, g in by["family"].items()] + [_line("**all families**", boat)]
    for key in [k for k in by if k != "family"]:
        out += ["", head.format(key), rule] + [_line(k, g) for k, g in sorted(by[key].items())]
    boats = [
        r
        for r in free
        if r.scene.appearance and (r.scene.appearance.second_boat or r.scene.appearance.dock)
    ]
    fp = [sum(r.res.detected for r in g) for g in (free, boats)]
    if not free:
        return "\n".join(out)
    out += [
        "",
        f"Boat-free frames with distractors: {fp[0]} of {len(free)} with a detection "
        f"({pct(fp[0] / max(len(free), 1))}, {wilson(fp[0], len(free))}); of them, the "
        f"{len(boats)} with another boat (a second boat or moored ones): {fp[1]}; the "
        f"{len(free) - len(boats)} with only a shore and/or buoys: {fp[0] - fp[1]}.",
    ]
    return "\n".join(out)


def machine() -> str:
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    model = next(
        (ln.split(":", 1)[1].strip() for ln in lscpu.splitlines() if "Model name" in ln), "?"
    )
    return (
        f"{os.cpu_count()} cores (`nproc`), {model}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, OpenCV {cv2.__version__}, load average "
        f"{os.getloadavg()[0]:.2f} at the start"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", choices=("report", "tune"), default="report")
    ap.add_argument("--n-boat", type=int, default=1800)
    ap.add_argument("--n-water", type=int, default=400)
    ap.add_argument("--quick", action="store_true", help="a sixth of the frames")
    ap.add_argument("--aruco-frames", type=int, default=200)
    ap.add_argument("--write-error-model", nargs="?", const=DEFAULT_PATH, type=Path)
    ap.add_argument("--json", type=Path, help="write every frame's results here")
    ap.add_argument("--randomise", action="store_true", help="randomised scenes")
    ap.add_argument(
        "--detectors",
        help=f"comma-separated rows, from {', '.join(ALL_VARIANTS)} (default: all; with "
        "--randomise: ours,water,hybrid)",
    )
    ap.add_argument(
        "--seed", type=int, default=RANDOMISED_SEED, help="with --randomise: the first seed"
    )
    ap.add_argument("--n-per-family", type=int, default=50)
    ap.add_argument("--n-free", type=int, default=100)
    ap.add_argument(
        "--original-colours",
        action="store_true",
        help="with --randomise: the same boats in the original colours (a control)",
    )
    args = ap.parse_args(argv)
    default = "ours,water,hybrid" if args.randomise else ",".join(ALL_VARIANTS)
    keys = [k.strip() for k in (args.detectors or default).split(",") if k.strip()]
    if not keys or any(k not in ALL_VARIANTS for k in keys):
        ap.error(f"--detectors: choose from {', '.join(ALL_VARIANTS)}")
    VARIANTS.clear()
    VARIANTS.update({ALL_VARIANTS[k][0]: ALL_VARIANTS[k][1] for k in keys})
    cv2.setNumThreads(1)
    if args.randomise:
        cmd = "benchmarks/bench_detector.py " + " ".join(argv if argv is not None else sys.argv[1:])
        print(f"## Detectors on randomised scenes (seeds from {args.seed})\n")
        print(f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; {machine()}.")
        print(f"Command: `.venv/bin/python {cmd.strip()}`\n")
        t0 = time.monotonic()
        by = run_randomised(keys, args.n_per_family, args.n_free, args.seed, args.original_colours)
        print(side_by_side(by))
        for key, rows_k in by.items():
            print(f"\n### {ALL_VARIANTS[key][0]}\n")
            print(randomised_report(rows_k))
        print(f"\nWall time {time.monotonic() - t0:.0f} s.")
        return 0
    n_boat, n_water = args.n_boat, args.n_water
    if args.quick:
        n_boat, n_water = n_boat // 6, n_water // 6
    seed = REPORT_SEED if args.split == "report" else TUNE_SEED
    cmd = "benchmarks/bench_detector.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"## Detector benchmark ({args.split} seeds from {seed})\n")
    print(f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; {machine()}.")
    print(f"Command: `.venv/bin/python {cmd.strip()}`\n")
    t0 = time.monotonic()
    rows = run(n_boat, n_water, seed)
    print(headline(rows))
    wanted = ("ours", "water model", "hybrid (paint, else water model)", "threshold baseline")
    names = tuple(n for n in wanted if n in VARIANTS)
    print("\n### Per condition: the targets' frames (hull fully in view, 2-15 m)\n")
    print(condition_tables(rows, names, target=True))
    print("\n### Per condition: every frame with the boat at least partly in view\n")
    print(condition_tables(rows, names, target=False))
    if "ours" in VARIANTS:
        print("\n### Time per stage (ours)\n")
        print(stage_table(rows))
    if "water model" in VARIANTS:
        print("\n### Time per stage (water model)\n")
        print(stage_table(rows, "water model", WATER_STAGES))
    a_med, a_p99, a_found = aruco_times(args.aruco_frames, seed + 7)
    print(
        f"\n`cv2.aruco` (DICT_4X4_50, default parameters) on {args.aruco_frames} rendered "
        f"640x480 frames with a 150 px marker: {a_med:.2f} ms median, {a_p99:.2f} ms p99 "
        f"(found in {100 * a_found:.0f} %)."
    )
    print(f"\nWall time {time.monotonic() - t0:.0f} s.")
    if args.json:
        args.json.write_text(json.dumps(as_json(rows)))
    if args.write_error_model and "ours" in VARIANTS:
        stamp = f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d}"
        source = f"{cmd.strip()} ({stamp}, {len(rows)} frames, {args.split} seeds)"
        model = fit_error_model(rows, "ours", source, np.random.default_rng(seed))
        model.save(args.write_error_model)
        print(f"\nError model written to {args.write_error_model}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
