"""Labelled frames for the learned detector (``flightapp/vision/learned_detector.py``), rendered
by the stub's renderer with its ground truth, on seeds of their own.

A training scene is ``detector_dataset.random_scene`` (heights, placements from fully in view to
mostly outside, tilts, sun, sea, wind, noise, JPEG, blur, exposure steps) with one of three
looks: the original boat and water (20 %), a randomised appearance (65 %: every family, colour,
water, exposure, whitecaps and distractor that ``sitl_stub.render_appearance`` draws), or no
target boat (15 %: open water or randomised distractors only, the boat 1 km away). Only the
scored (last) frame of each burst is kept, resized to the network's input with ``INTER_AREA``
as the detector does in flight.

Labels: the deck centre in full-frame pixels (NaN when it is not in the image, or there is no
boat), the hull's projected outline rasterised at the network's output grid (the mask), and the
outline's size in pixels (for the heat map's width).

``TRAIN_SEED`` and ``VAL_SEED`` are disjoint from every benchmark's seeds (1,000, 51,000,
90,000, 500,000, 700,000 and up, each a few thousand wide).

    .venv/bin/python benchmarks/boatnet_data.py --out DATA.npz --frames 8000 --seed 3000000
    .venv/bin/python benchmarks/boatnet_data.py --out CLOSE.npz --frames 3000 --seed 3100000 --close
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Iterable
from dataclasses import replace
from functools import partial
from multiprocessing import Pool
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parent))

from detector_dataset import Scene, random_scene, render_scene

from flightapp.vision.learned_detector import INPUT_HW, STRIDE_PX
from sitl_stub.render_appearance import sample_appearance

TRAIN_SEED = 3_000_000
CLOSE_SEED = 3_100_000
"""``--close`` training frames."""
VAL_SEED = 3_900_000
VAL_CLOSE_SEED = 3_960_000
FULL_W, FULL_H = 640, 480


def training_scene(seed: int) -> Scene:
    """The scene for ``seed`` (one generator per seed: any subset renders the same)."""
    rng = np.random.default_rng([seed, 0xB0A7])
    look = rng.random()
    scene = random_scene(rng, seed, boat=look < 0.85)
    if look < 0.2:
        return scene
    if look < 0.85:
        app = sample_appearance(seed)
        # random_scene's heights suit the original 7 m boat; larger families need more room.
        scale = max(1.0, app.target.length_m / 7.0) if app.target.length_m else 1.0
        return replace(
            scene, height_m=scene.height_m * float(rng.uniform(1.0, scale)), appearance=app
        )
    keys = {
        "shoreline": bool(rng.random() < 0.4),
        "dock": bool(rng.random() < 0.3),
        "buoys": int(rng.integers(1, 7)) if rng.random() < 0.5 else 0,
        "second_boat": bool(rng.random() < 0.3),
    }
    app = sample_appearance(seed, family="skiff", **keys)
    anchor = rng.uniform(-0.4, 0.4, 2) * scene.height_m
    app = replace(app, anchor_ne_m=(float(anchor[0]), float(anchor[1])))
    return replace(scene, appearance=app)


def _outline_size_px(outline: NDArray[np.float64]) -> float:
    return float(math.sqrt(max(cv2.contourArea(outline.astype(np.float32)), 1.0)))


def close_scene(seed: int) -> Scene:
    """``training_scene(seed)`` brought down to 0.5-3 m (times the boat's length over 7 m)
    above the deck, the deck centre near the image centre, the camera within 8° of level: the
    last metres of a landing, where the deck fills much or all of the frame."""
    scene = training_scene(seed)
    rng = np.random.default_rng([seed, 0xC105E])
    length = scene.appearance.target.length_m if scene.appearance is not None else 7.0
    scale = max(1.0, (length or 7.0) / 7.0)
    return replace(
        scene,
        height_m=float(np.exp(rng.uniform(np.log(0.5), np.log(3.0)))) * scale,
        u_frac=float(rng.uniform(0.3, 0.7)),
        v_frac=float(rng.uniform(0.3, 0.7)),
        roll_deg=float(rng.uniform(-8, 8)),
        pitch_deg=float(rng.uniform(-8, 8)),
    )


def render_one(
    seed: int, close: bool = False
) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.uint8]]:
    """(network-input image H×W×3 BGR, label [u, v, size] in full-frame px, mask at the grid)
    for ``training_scene(seed)``, or ``close_scene(seed)`` with ``close``."""
    scene = close_scene(seed) if close else training_scene(seed)
    sample = render_scene(scene)
    frame = sample.frames[-1]
    h, w = INPUT_HW
    image = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)
    grid_h, grid_w = FULL_H // STRIDE_PX, FULL_W // STRIDE_PX
    mask = np.zeros((grid_h, grid_w), np.uint8)
    label = np.array([np.nan, np.nan, 0.0], np.float32)
    truth = sample.truth
    if scene.boat and truth.in_front and truth.visible_fraction > 0:
        shift = 4
        pts = np.round(truth.outline_px / STRIDE_PX * (1 << shift) - 0.5 * (1 << shift))
        pts = np.clip(pts, -(1 << 24), 1 << 24).astype(np.int32)
        cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=shift)
        u, v = truth.centre_px
        if truth.in_view and 0 <= u < FULL_W and 0 <= v < FULL_H:
            label[:] = (u, v, _outline_size_px(truth.outline_px))
    return image, label, mask


def _init_worker() -> None:
    cv2.setNumThreads(1)


def build(
    seeds: list[int], workers: int, progress: bool = True, close: bool = False
) -> dict[str, NDArray]:
    """Render every seed (in ``workers`` processes) into arrays ``images``, ``labels``,
    ``masks``, ``seeds`` (``close``: ``close_scene``)."""
    render = partial(render_one, close=close)
    from tqdm import tqdm

    images, labels, masks = [], [], []

    def collect(it: Iterable[tuple[NDArray, NDArray, NDArray]]) -> None:
        for img, lab, m in tqdm(it, total=len(seeds), disable=not progress, desc="render"):
            images.append(img)
            labels.append(lab)
            masks.append(m)

    if workers <= 1:
        collect(map(render, seeds))
    else:
        with Pool(workers, initializer=_init_worker) as pool:
            collect(pool.imap(render, seeds, chunksize=16))
    return {
        "images": np.stack(images),
        "labels": np.stack(labels),
        "masks": np.stack(masks),
        "seeds": np.asarray(seeds, np.int64),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="the .npz to write")
    ap.add_argument("--frames", type=int, default=8000)
    ap.add_argument("--seed", type=int, default=TRAIN_SEED, help="first scene seed")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--close", action="store_true", help="the last metres (close_scene)")
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error("--frames: at least 1")
    t0 = time.perf_counter()
    data = build(list(range(args.seed, args.seed + args.frames)), args.workers, close=args.close)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(args.out, **data)
    n_boat = int(np.isfinite(data["labels"][:, 0]).sum())
    print(
        f"{args.out}: {args.frames} frames ({n_boat} with the deck centre in view), "
        f"{time.perf_counter() - t0:.0f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
