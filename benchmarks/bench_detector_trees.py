"""The detectors of two source trees, timed side by side on the same frames, and whether they
answer alike. For speed work on the detector::

    git worktree add --detach /tmp/base HEAD        # the tree to compare with
    .venv/bin/python benchmarks/bench_detector_trees.py --base /tmp/base [--new .]
        [--detectors water,hybrid,classic] [--rounds 5] [--seed 510000]
        [--n-per-family 20] [--n-free 60]

The frames are rendered once, by this tree's renderer (``bench_detector.scenes_from``, the
randomised scenes: ``--n-per-family`` of each boat family and ``--n-free`` boat-free ones, each
two frames 1/30 s apart). Each round runs every detector of each tree in a fresh process, the
two trees' processes in turn (the order swapped every round), on one thread: reset, the first
frame, then the second timed. Printed per detector: each tree's median time per frame (the
median over rounds of each round's median), the ratio new / base with its range over rounds,
and how many frames the two trees answered differently (centre, area or confidence); a speed
change that is meant to change nothing must show 0.
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
KINDS = ("classic", "water", "hybrid")


def worker(tree: Path, frames_file: Path, kind: str, out_file: Path) -> None:
    """One tree's detector over every scene: the times and the answers, pickled."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    sys.path.insert(0, str(tree))
    import time

    import cv2

    cv2.setNumThreads(1)
    import flightapp

    where = Path(flightapp.__file__).resolve()
    if not where.is_relative_to(tree.resolve()):
        raise SystemExit(f"flightapp was imported from {where}, not from {tree}")
    from flightapp.vision.detector import ClassicDetector
    from flightapp.vision.water_detector import HybridDetector, WaterModelDetector

    make = {"classic": ClassicDetector, "water": WaterModelDetector, "hybrid": HybridDetector}[kind]
    scenes = pickle.loads(frames_file.read_bytes())
    times, answers = [], []
    for frames in scenes:
        det = make()
        for f in frames[:-1]:
            det.detect(f)
        t = time.perf_counter()
        d = det.detect(frames[-1])
        times.append(time.perf_counter() - t)
        answers.append(None if d is None else (d.dx_px, d.dy_px, d.area_px, d.confidence))
    out_file.write_bytes(pickle.dumps((times, answers)))


def render(seed: int, n_per_family: int, n_free: int) -> list[list[np.ndarray]]:
    sys.path.insert(0, str(HERE))
    from bench_detector import scenes_from
    from detector_dataset import render_scene

    return [render_scene(s).frames for s in scenes_from(seed, n_per_family, n_free)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", type=Path, required=True, help="the tree to compare with")
    ap.add_argument("--new", type=Path, default=HERE.parent, help="default: this tree")
    ap.add_argument("--detectors", default="water,hybrid")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=510000)
    ap.add_argument("--n-per-family", type=int, default=20)
    ap.add_argument("--n-free", type=int, default=60)
    ap.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        tree, frames_file, kind, out_file = args.worker
        worker(Path(tree), Path(frames_file), kind, Path(out_file))
        return 0
    kinds = args.detectors.split(",")
    if bad := [k for k in kinds if k not in KINDS]:
        ap.error(f"--detectors: unknown {', '.join(bad)} (known: {', '.join(KINDS)})")
    for tree in (args.base, args.new):
        if not (tree / "flightapp" / "vision" / "detector.py").is_file():
            ap.error(f"{tree}: not a flightapp source tree (no flightapp/vision/detector.py)")
    scenes = render(args.seed, args.n_per_family, args.n_free)
    print(f"{len(scenes)} scenes (seed {args.seed}), {args.rounds} rounds", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        frames_file = Path(tmp) / "frames.pkl"
        frames_file.write_bytes(pickle.dumps(scenes))
        medians: dict[tuple[str, str], list[float]] = {}
        answers: dict[tuple[str, str], list[object]] = {}
        for r in range(args.rounds):
            order = ("base", "new") if r % 2 == 0 else ("new", "base")
            for kind in kinds:
                for name in order:
                    tree = args.base if name == "base" else args.new
                    out = Path(tmp) / f"{name}-{kind}.pkl"
                    cmd = [sys.executable, __file__, "--base", str(args.base), "--worker"]
                    subprocess.run([*cmd, str(tree), str(frames_file), kind, str(out)], check=True)
                    times, ans = pickle.loads(out.read_bytes())
                    medians.setdefault((name, kind), []).append(1000.0 * float(np.median(times)))
                    answers[name, kind] = ans
            print(f"  round {r + 1} of {args.rounds}", file=sys.stderr)
    print(
        "| detector | base ms/frame | new ms/frame | new / base (range over rounds) "
        "| frames answered differently |"
    )
    print("|---|---:|---:|---:|---:|")
    for kind in kinds:
        b, n = np.array(medians["base", kind]), np.array(medians["new", kind])
        ratio = n / b
        pairs = zip(answers["base", kind], answers["new", kind], strict=True)
        differ = sum(x != y for x, y in pairs)
        print(
            f"| {kind} | {np.median(b):.2f} | {np.median(n):.2f} | {np.median(ratio):.2f} "
            f"({ratio.min():.2f}–{ratio.max():.2f}) | {differ} of {len(scenes)} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
