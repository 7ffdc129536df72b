"""The detector's false positives on sun glitter, whitecaps and wakes, before and after the
foam and glint-patch refusals (``WaterDetectorParams.min_interior_sd``, ``glint_patch``), side
by side on the same frames (``glitter_dataset.glitter_scenes``).

    .venv/bin/python benchmarks/bench_glitter.py --seed 700000 --free 200 --boats 200
    .venv/bin/python benchmarks/bench_glitter.py --seed 300000 --dump FILE.json   # tuning only

Each scene is rendered once as two frames 1/30 s apart; every detector is reset, fed the first
frame and scored on the second (as ``bench_detector.py`` does). A false positive is any
detection on a boat-free frame; a hit a detection whose centre is on the hull (within 3 px).
Time: the scored call, on one thread, every detector on the same frame in turn. ``--dump``
writes every water-model candidate's measurements and whether it is on the
hull, for tuning; use it on tuning seeds (below 500000) only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from detector_dataset import render_scene
from detector_scoring import HIT_TOLERANCE_PX, score
from glitter_dataset import glitter_scenes

from flightapp.vision.learned_detector import LearnedDetector
from flightapp.vision.water_detector import (
    BEFORE_REFUSALS,
    HybridDetector,
    WaterDetectorParams,
    WaterModelDetector,
)

BEFORE = BEFORE_REFUSALS
AFTER = WaterDetectorParams()
VARIANTS = {
    "hybrid, before": lambda: HybridDetector(water=BEFORE),
    "hybrid, after": lambda: HybridDetector(water=AFTER),
    "water model, before": lambda: WaterModelDetector(BEFORE),
    "water model, after": lambda: WaterModelDetector(AFTER),
    "learned": LearnedDetector.shared,
    "hybrid with the network": lambda: HybridDetector(
        fallback=LearnedDetector.shared(), fallback_name="learned"
    ),
}


def wilson(k: int, n: int, z: float = 1.96) -> str:
    if n == 0:
        return "-"
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return f"{k}/{n}, {100 * p:.1f} % [{100 * max(0, c - h):.1f}-{100 * min(1, c + h):.1f}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=700_000)
    ap.add_argument("--free", type=int, default=200)
    ap.add_argument("--boats", type=int, default=200)
    ap.add_argument("--dump", type=Path)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    if a.dump is not None and a.seed >= 500_000:
        ap.error("--dump is for tuning seeds (below 500000)")
    cv2.setNumThreads(1)
    scenes = glitter_scenes(a.seed, a.free, a.boats)
    rows: list[dict[str, Any]] = []
    dump: list[dict[str, Any]] = []
    for i, s in enumerate(scenes):
        sample = render_scene(s)
        t = sample.truth
        row: dict[str, Any] = {
            "seed": s.seed,
            "boat": t.visible_fraction > 0,
            "wake": s.boat and t.visible_fraction == 0,
            "look": "default" if s.appearance is None else "randomised",
            "family": None if s.appearance is None else s.appearance.target.family.value,
            "sea_state": s.sea_state,
            "height_m": t.height_above_deck_m,
        }
        for name, make in VARIANTS.items():
            det = make()
            for f in sample.frames[:-1]:
                det.detect(f)
            t0 = time.perf_counter()
            d = det.detect(sample.frames[-1])
            res = score(d, sample, time.perf_counter() - t0, {})
            row[name] = {
                "detected": res.detected,
                "hit": res.hit,
                "err_px": res.err_px,
                "ms": 1000 * res.time_s,
            }
            if a.dump is not None and name == "water model, before":
                assert isinstance(det, WaterModelDetector)
                outline = np.asarray(t.outline_px, np.float32).reshape(-1, 1, 2)
                scale = 640 / 320
                for r in det.last_regions:
                    u, v = (r.centre[0] + 0.5) * scale, (r.centre[1] + 0.5) * scale
                    on = bool(
                        t.visible_fraction > 0
                        and cv2.pointPolygonTest(outline, (u, v), True) >= -HIT_TOLERANCE_PX
                    )
                    dump.append(
                        {"scene": i, "boat": row["boat"], "on_hull": on, "score": r.score}
                        | r.features
                    )
        rows.append(row)
        if (i + 1) % 50 == 0:
            print(f"  {i + 1} of {len(scenes)} scenes", file=sys.stderr)
    if a.dump is not None:
        a.dump.write_text(json.dumps(dump))
    if a.out is not None:
        a.out.write_text(json.dumps(rows, indent=1))
    print(report(rows))
    return 0


def _count(g: list[dict[str, Any]], name: str, key: str) -> int:
    return sum(bool(r[name][key]) for r in g)


def report(rows: list[dict[str, Any]]) -> str:
    free = [r for r in rows if not r["boat"]]
    boats = [r for r in rows if r["boat"]]
    groups = {
        "boat-free, all": free,
        "boat-free, open water": [r for r in free if not r["wake"]],
        "boat-free, wake just out of view": [r for r in free if r["wake"]],
        "boat-free, default look": [r for r in free if r["look"] == "default"],
        "boat-free, randomised look": [r for r in free if r["look"] == "randomised"],
    }
    lines = ["| detector | " + " | ".join(groups) + " |", "|---" * (len(groups) + 1) + "|"]
    for name in VARIANTS:
        cells = [wilson(_count(g, name, "detected"), len(g)) for g in groups.values()]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    fams = ["default", *sorted({str(r["family"]) for r in boats if r["family"] is not None})]
    by = [[r for r in boats if (r["family"] or "default") == f] for f in fams]
    head = " | ".join(fams)
    lines += [
        "",
        f"| detector | recall, all | {head} | centre error median / p95 px | ms median |",
        "|---" * (len(fams) + 4) + "|",
    ]
    for name in VARIANTS:
        errs = np.array([r[name]["err_px"] for r in boats if r[name]["detected"]], float)
        errs = errs[np.isfinite(errs)]
        e = f"{np.median(errs):.1f} / {np.percentile(errs, 95):.1f}" if len(errs) else "-"
        ms = float(np.median([r[name]["ms"] for r in rows]))
        fam = " | ".join(f"{_count(g, name, 'hit')}/{len(g)}" for g in by)
        rec = wilson(_count(boats, name, "hit"), len(boats))
        lines.append(f"| {name} | {rec} | {fam} | {e} | {ms:.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
