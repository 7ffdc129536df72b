"""Train the learned boat detector (``flightapp/vision/learned_detector.py``) on rendered frames
and export it to ONNX with its metadata (needs the train extra: torch, onnx, tensorboard).

    .venv/bin/python benchmarks/boatnet_data.py --out DATA/train.npz --frames 12000
    .venv/bin/python benchmarks/boatnet_data.py --out DATA/val.npz --frames 1000 --seed 3900000
    .venv/bin/python benchmarks/train_boatnet.py --train DATA/train.npz --val DATA/val.npz \
        --out out/boatnet [--minutes 25] [--epochs 40] [--seed 0] [--ship]

The network (``BoatNet``): three stride-2 stages of 3×3 convolutions (16, 32, 48 channels; the
last with dilations 2 and 4 for context), one skip back up to the 30 × 40 grid, and three 1×1
heads: the deck centre's heat map, its offset in the cell, and the hull mask. Losses: the
CenterNet focal loss on the heat map (a Gaussian around the deck centre, as wide as 12 % of the
hull's size, at most 2.5 grid cells), L1 on the offset at the centre's cell, binary cross-entropy
on the mask.
Augmentation per sample: flips (labels flipped with them), brightness, contrast, a colour gain
per channel, grey, noise. AdamW with a cosine schedule; each epoch is scored on the validation
frames and the best epoch (recall at most 2 % false positives, then centre error) is kept.

Written to ``--out``: ``boatnet.onnx`` and ``boatnet.json`` (the metadata ``LearnedDetector.load``
checks: sha256, input size, grid, the confidence threshold chosen on the validation frames, and
how it was trained), ``history.csv`` (one row an epoch) and ``tensorboard/``. ``--ship`` also
copies the model into ``flightapp/vision/data/``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import platform
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flightapp.vision.learned_detector import (
    FORMAT,
    INPUT_HW,
    PACKAGED_MODEL,
    STRIDE_PX,
)

FULL_W, FULL_H = 640, 480
GRID_H, GRID_W = FULL_H // STRIDE_PX, FULL_W // STRIDE_PX
HIT_PX = 16.0
"""A validation detection within this many full-frame pixels of the deck centre is a hit."""
MAX_FP = 0.02
"""The threshold is the lowest at which at most this share of boat-free frames fire."""
THRESHOLDS = tuple(round(0.3 + 0.05 * k, 2) for k in range(14))
"""The thresholds tried, 0.3 to 0.95."""
SIGMA_FRACTION = 0.12
"""The heat map's Gaussian is this share of the hull's size (in grid cells) wide ..."""
SIGMA_MIN_CELLS = 0.6
SIGMA_MAX_CELLS = 2.5
"""... within these. Uncapped (packaged run 2), a hull close below the camera gave a Gaussian up
to 13 cells wide on the 30 x 40 grid: the target stayed at 0.6-0.9 over most of the frame, so a
confident answer 100-200 px off the deck centre cost the network little (docs/DETECTOR.md, "A
learned detector"). ``--sigma-max-cells inf`` trains as run 2 did."""


def build_net(width: int = 16) -> Any:
    import torch
    from torch import nn

    def block(i: int, o: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
        return nn.Sequential(
            nn.Conv2d(i, o, 3, stride, padding=dilation, dilation=dilation, bias=False),
            nn.BatchNorm2d(o),
            nn.ReLU(inplace=True),
        )

    c1, c2, c3 = width, 2 * width, 3 * width

    class BoatNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.e1 = nn.Sequential(block(3, c1, 2), block(c1, c1))
            self.e2 = nn.Sequential(block(c1, c2, 2), block(c2, c2))
            self.e3 = nn.Sequential(block(c2, c3, 2), block(c3, c3, 1, 2), block(c3, c3, 1, 4))
            self.up = nn.Upsample(scale_factor=2, mode="nearest")
            self.d2 = nn.Sequential(block(c3 + c2, c2), block(c2, c2))
            self.heat = nn.Conv2d(c2, 1, 1)
            self.offset = nn.Conv2d(c2, 2, 1)
            self.mask = nn.Conv2d(c2, 1, 1)
            nn.init.constant_(self.heat.bias, -4.0)  # start with "no boat" everywhere

        def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
            e2 = self.e2(self.e1(x))
            d = self.d2(torch.cat([self.up(self.e3(e2)), e2], 1))
            return self.heat(d), torch.sigmoid(self.offset(d)), self.mask(d)

    return BoatNet()


def targets(
    labels: np.ndarray, sigma_max_cells: float = SIGMA_MAX_CELLS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heat map (N × 1 × rows × cols), offset (N × 2), centre cell index (N; −1: none). The
    Gaussian's sigma is ``SIGMA_FRACTION`` of the hull's size in cells, at least
    ``SIGMA_MIN_CELLS`` and at most ``sigma_max_cells``."""
    n = len(labels)
    heat = np.zeros((n, 1, GRID_H, GRID_W), np.float32)
    offset = np.zeros((n, 2), np.float32)
    index = np.full(n, -1, np.int64)
    rows, cols = np.mgrid[0:GRID_H, 0:GRID_W]
    for i, (u, v, size) in enumerate(labels):
        if not np.isfinite(u):
            continue
        gx, gy = u / STRIDE_PX, v / STRIDE_PX
        c, r = min(int(gx), GRID_W - 1), min(int(gy), GRID_H - 1)
        sigma = min(max(SIGMA_MIN_CELLS, SIGMA_FRACTION * size / STRIDE_PX), sigma_max_cells)
        g = np.exp(-((cols + 0.5 - gx) ** 2 + (rows + 0.5 - gy) ** 2) / (2 * sigma * sigma))
        g[r, c] = 1.0
        heat[i, 0] = g
        offset[i] = (gx - c, gy - r)
        index[i] = r * GRID_W + c
    return heat, offset, index


def augment(
    images: np.ndarray, labels: np.ndarray, masks: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flipped, re-lit and noisier copies (images N × H × W × 3 uint8 → N × 3 × H × W float)."""
    x = images.astype(np.float32) / 255.0
    lab, m = labels.copy(), masks.copy()
    n = len(x)
    flip_h, flip_v = rng.random(n) < 0.5, rng.random(n) < 0.5
    x[flip_h], m[flip_h] = x[flip_h, :, ::-1], m[flip_h, :, ::-1]
    x[flip_v], m[flip_v] = x[flip_v, ::-1], m[flip_v, ::-1]
    lab[flip_h, 0] = FULL_W - lab[flip_h, 0]
    lab[flip_v, 1] = FULL_H - lab[flip_v, 1]
    gain = rng.uniform(0.6, 1.5, (n, 1, 1, 1)) * rng.uniform(0.85, 1.15, (n, 1, 1, 3))
    mean = x.mean(axis=(1, 2, 3), keepdims=True)
    contrast = rng.uniform(0.7, 1.3, (n, 1, 1, 1))
    x = ((x - mean) * contrast + mean) * gain
    grey = rng.random(n) < 0.1
    x[grey] = x[grey].mean(axis=3, keepdims=True)
    x += rng.normal(0, 1, (n, 1, 1, 1)).clip(0, None) * 0.02 * rng.standard_normal(x.shape)
    x = np.clip(x, 0.0, 1.0).astype(np.float32).transpose(0, 3, 1, 2)
    return np.ascontiguousarray(x), lab, np.ascontiguousarray(m)


def losses(out: Any, heat_t: Any, off_t: Any, index: Any, mask_t: Any) -> dict[str, Any]:
    import torch
    import torch.nn.functional as F

    heat, off, mask = out
    p = torch.sigmoid(heat).clamp(1e-4, 1 - 1e-4)
    pos = heat_t >= 1.0
    pos_loss = -((1 - p) ** 2 * torch.log(p))[pos].sum()
    neg_loss = -(((1 - heat_t) ** 4) * p**2 * torch.log(1 - p))[~pos].sum()
    n_pos = max(int(pos.sum()), 1)
    focal = (pos_loss + neg_loss) / n_pos
    has = index >= 0
    if bool(has.any()):
        flat = off.flatten(2)  # N × 2 × cells
        picked = flat[has, :, index[has]]
        l1 = F.l1_loss(picked, off_t[has])
    else:
        l1 = heat.sum() * 0.0
    bce = F.binary_cross_entropy_with_logits(mask[:, 0], mask_t.float())
    return {"focal": focal, "offset": l1, "mask": bce, "total": focal + l1 + 0.5 * bce}


def predict(net: Any, images: np.ndarray, batch: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Peak probability (N) and centre in full-frame pixels (N × 2) for uint8 images."""
    import torch

    from flightapp.vision.learned_detector import decode

    probs, centres = [], []
    net.eval()
    with torch.no_grad():
        for k in range(0, len(images), batch):
            x = (
                torch.from_numpy(
                    np.ascontiguousarray(images[k : k + batch].transpose(0, 3, 1, 2))
                ).float()
                / 255.0
            )
            heat, off, _ = net(x)
            for h, o in zip(heat.numpy(), off.numpy(), strict=True):
                d = decode(h[0], o, FULL_W, FULL_H)
                probs.append(d.prob)
                centres.append((d.u_px, d.v_px))
    return np.asarray(probs), np.asarray(centres)


def score(
    probs: np.ndarray,
    centres: np.ndarray,
    labels: np.ndarray,
    free: np.ndarray,
    fills: np.ndarray | None = None,
) -> dict[str, float]:
    """The threshold (the lowest of ``THRESHOLDS`` at which at most ``MAX_FP`` of the boat-free
    frames fire), and at it the recall (hits within ``HIT_PX``) and centre error on the frames
    with the deck centre in view, and ``fills_fire``: the share of the frames the hull fills
    (``fills``, from ``deck_fills``; labelled without a centre by ``load``) on which the network
    still answers. Those answers are the ones that steered the blind final metre; they are
    reported, not traded for recall."""
    boat = np.isfinite(labels[:, 0])
    if fills is None:
        fills = np.zeros(len(labels), bool)
    thr = THRESHOLDS[-1]
    for t in THRESHOLDS:
        if not free.any() or (probs[free] >= t).mean() <= MAX_FP:
            thr = t
            break
    err = np.hypot(*(centres[boat] - labels[boat, :2]).T)
    fired = probs[boat] >= thr
    hit = fired & (err <= HIT_PX)
    return {
        "threshold": thr,
        "recall": float(hit.mean()) if boat.any() else math.nan,
        "false_positive": float((probs[free] >= thr).mean()) if free.any() else math.nan,
        "fills_fire": float((probs[fills] >= thr).mean()) if fills.any() else math.nan,
        "error_median_px": float(np.median(err[fired])) if fired.any() else math.nan,
        "error_p95_px": float(np.quantile(err[fired], 0.95)) if fired.any() else math.nan,
    }


def load(paths: list[Path]) -> dict[str, np.ndarray]:
    """The frames of every ``boatnet_data.py`` file, concatenated. A hull that covers every cell
    of the grid (the deck fills the frame: the last metre) has no centre to find, so its label
    says none: the detector is to say nothing there, as the others do."""
    parts = [np.load(p) for p in paths]
    data = {
        k: np.concatenate([d[k] for d in parts]) for k in ("images", "labels", "masks", "seeds")
    }
    data["ranges"] = np.asarray([[d["seeds"].min(), d["seeds"].max()] for d in parts])
    data["labels"] = data["labels"].copy()
    data["labels"][deck_fills(data["masks"])] = np.nan
    return data


def deck_fills(masks: np.ndarray) -> np.ndarray:
    """Frames where the target hull covers every cell of the grid (``load``'s "no centre" rule;
    a hull whose centre is only outside the image is not one of them)."""
    return masks.reshape(len(masks), -1).min(axis=1) > 0


def boat_free(masks: np.ndarray) -> np.ndarray:
    """Frames where no part of the target hull is in the image."""
    return masks.reshape(len(masks), -1).max(axis=1) == 0


def export(net: Any, path: Path) -> None:
    import torch

    net.eval()
    example = torch.zeros(1, 3, *INPUT_HW)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            net,
            (example,),
            str(path),
            dynamo=False,
            input_names=["image"],
            output_names=["heat", "offset", "mask"],
            opset_version=17,
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--train", type=Path, nargs="+", required=True)
    ap.add_argument("--val", type=Path, nargs="+", required=True)
    ap.add_argument("--init", type=Path, help="start from these weights (a best.pt)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--minutes", type=float, default=25.0, help="stop after this wall time")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--width", type=int, default=16)
    ap.add_argument(
        "--sigma-max-cells",
        type=float,
        default=SIGMA_MAX_CELLS,
        help="cap on the heat map's Gaussian, in grid cells (inf: uncapped, as run 2)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--ship", action="store_true", help="copy the model into the package")
    args = ap.parse_args(argv)
    cap = args.sigma_max_cells
    if math.isnan(cap) or cap < SIGMA_MIN_CELLS:
        ap.error(f"--sigma-max-cells: {cap} must be at least {SIGMA_MIN_CELLS} (or inf)")

    import torch
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    train, val = load(args.train), load(args.val)
    images, labels, masks = train["images"], train["labels"], train["masks"]
    v_images, v_labels, v_free = val["images"], val["labels"], boat_free(val["masks"])
    v_fills = deck_fills(val["masks"])
    net = build_net(args.width)
    if args.init is not None:
        net.load_state_dict(torch.load(args.init))
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-4)
    steps_per_epoch = len(images) // args.batch
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=args.lr, total_steps=args.epochs * steps_per_epoch, pct_start=0.1
    )
    args.out.mkdir(parents=True, exist_ok=True)
    writer = SummaryWriter(str(args.out / "tensorboard"))
    history: list[dict[str, float]] = []
    best: tuple[float, float] | None = None
    t0 = time.perf_counter()
    step = 0
    bar = tqdm(total=args.epochs * steps_per_epoch, desc="train", unit="batch")
    for epoch in range(args.epochs):
        net.train()
        order = rng.permutation(len(images))
        sums: dict[str, float] = {}
        for k in range(steps_per_epoch):
            idx = np.sort(order[k * args.batch : (k + 1) * args.batch])
            x, lab, m = augment(images[idx], labels[idx], masks[idx], rng)
            heat_t, off_t, index = targets(lab, args.sigma_max_cells)
            out = net(torch.from_numpy(x))
            loss = losses(
                out,
                torch.from_numpy(heat_t),
                torch.from_numpy(off_t),
                torch.from_numpy(index),
                torch.from_numpy(m),
            )
            opt.zero_grad()
            loss["total"].backward()
            opt.step()
            sched.step()
            step += 1
            for key, value in loss.items():
                sums[key] = sums.get(key, 0.0) + float(value.detach())
            bar.update()
        probs, centres = predict(net, v_images)
        s = score(probs, centres, v_labels, v_free, v_fills)
        row = {
            "epoch": epoch + 1,
            "steps": step,
            "wall_s": time.perf_counter() - t0,
            **{f"loss_{k}": v / steps_per_epoch for k, v in sums.items()},
            **s,
        }
        history.append(row)
        for key, value in row.items():
            writer.add_scalar(key, value, step)
        bar.write(
            f"epoch {epoch + 1}: loss {row['loss_total']:.3f}, val recall {s['recall']:.3f} "
            f"at FP {s['false_positive']:.3f} (thr {s['threshold']:.2f}), "
            f"fires on {s['fills_fire']:.3f} of deck-filled frames, "
            f"error {s['error_median_px']:.1f}/{s['error_p95_px']:.1f} px"
        )
        key = (s["recall"], -s["error_median_px"])
        if best is None or key > best:
            best = key
            torch.save(net.state_dict(), args.out / "best.pt")
            best_row = row
        if time.perf_counter() - t0 > args.minutes * 60:
            bar.write(f"stopping at the {args.minutes:g} min budget")
            break
    bar.close()
    writer.close()
    with open(args.out / "history.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(history[0]))
        w.writeheader()
        w.writerows(history)
    net.load_state_dict(torch.load(args.out / "best.pt"))
    onnx_path = args.out / "boatnet.onnx"
    export(net, onnx_path)
    meta = {
        "format": FORMAT,
        "model_file": onnx_path.name,
        "sha256": hashlib.sha256(onnx_path.read_bytes()).hexdigest(),
        "input_hw": list(INPUT_HW),
        "stride_px": STRIDE_PX,
        "grid_hw": [GRID_H, GRID_W],
        "min_confidence": round(float(best_row["threshold"]), 4),
        "what": (
            "BoatNet: a CenterNet-style heat map of the deck centre, trained only on the stub's "
            "renders (original and randomised looks, distractors, boat-free frames); never on "
            "photographs"
        ),
        "training": {
            "train_frames": len(images),
            "train_seeds": train["ranges"].tolist(),
            "val_frames": len(v_images),
            "val_seeds": val["ranges"].tolist(),
            "epochs_run": len(history),
            "best_epoch": int(best_row["epoch"]),
            "steps": step,
            "batch": args.batch,
            "lr": args.lr,
            "width": args.width,
            "sigma_max_cells": None if math.isinf(args.sigma_max_cells) else args.sigma_max_cells,
            "seed": args.seed,
            "init": None
            if args.init is None
            else {
                "file": args.init.name,
                "sha256": hashlib.sha256(args.init.read_bytes()).hexdigest(),
            },
            "train_s": round(time.perf_counter() - t0, 1),
            "machine": f"{platform.processor() or platform.machine()}, torch {torch.__version__}",
            "validation": {
                k: None if math.isnan(best_row[k]) else round(float(best_row[k]), 4)
                for k in (
                    "recall",
                    "false_positive",
                    "fills_fire",
                    "error_median_px",
                    "error_p95_px",
                )
            },
        },
    }
    (args.out / "boatnet.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(json.dumps(meta["training"], indent=1))
    if args.ship:
        for src in (onnx_path, args.out / "boatnet.json"):
            shutil.copy(src, PACKAGED_MODEL.parent / src.name)
        print(f"shipped to {PACKAGED_MODEL.parent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
