"""The deck found below the detector's range: the detector alone against the detector with the
deck follower (``flightapp/vision/close_range.py``), on the same rendered descents.

    .venv/bin/python benchmarks/bench_close_range.py --descents 40 --seed 900000 --out FILE.json

Each descent is a vehicle above the deck (0–0.3 m off its centre) going down from 4 m to
0.45 m above it (scored from 2.5 m) at 0.3–0.7 m/s, 30 frames a second, drifting 0–0.15 m/s
relative to the boat, over a boat that is still or under way (0–1 m/s, the vehicle flying with
it), sea state 0–3 (the deck heaves and rolls), in the original look or a randomised one
(``--looks``). The vehicle's velocity loop tilts it, and the body-fixed camera with it. Every
frame goes through both detectors, each fresh for the descent; an answer is scored by its
distance from the true deck centre *on the deck's plane* (pixels × height / focal length), so
the same metres count alike at 2 m and at 0.5 m. The table's rows are bands of true height
above the deck; "found" is the share of frames with an answer within ``--within`` (0.15 m) of
the centre, "answered" any answer.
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
from tqdm import tqdm  # type: ignore[import-untyped]

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flightapp.vision.close_range import FollowingDetector
from flightapp.vision.detector import make_detector
from flightapp.vision.detector_params import DetectorParams
from sitl_stub.boat import BoatMotion, BoatParams, initial_boat
from sitl_stub.camera_model import CameraParams
from sitl_stub.render import Renderer, RenderParams, frame_inputs, ground_truth
from sitl_stub.render_appearance import sample_appearance
from sitl_stub.render_styled import appearance_boat_params
from sitl_stub.vehicle import initial_vehicle
from sitl_stub.wind import WindParams
from sitl_stub.world import Contact, PadParams, World, WorldParams

FPS = 30.0
START_M, SCORED_M, END_M = 4.0, 2.5, 0.45
"""Descents start at 4 m (the follower starts there, as in flight, from a whole hull in view);
frames are scored from 2.5 m down to 0.45 m."""
BANDS = ((1.5, 2.5), (1.2, 1.5), (0.9, 1.2), (0.7, 0.9), (0.45, 0.7))
CAMERA = CameraParams(640, 480, 90.0)
FOCAL_PX = CAMERA.width_px / 2 / math.tan(math.radians(CAMERA.hfov_deg / 2))


def descent(seed: int, look: str, kind: str) -> list[dict[str, Any]]:
    """One descent's frames: true height, and each detector's error on the deck plane (m)."""
    rng = np.random.default_rng([seed, 0xC105E])
    speed = float(rng.choice([0.0, 0.0, 0.5, 1.0]))
    boat = BoatParams(
        motion=BoatMotion.STRAIGHT if speed > 0 else BoatMotion.STATIC,
        speed_m_s=speed,
        sea_state=int(rng.integers(0, 4)),
    )
    appearance = sample_appearance(seed) if look == "randomised" else None
    if appearance is not None:
        boat = appearance_boat_params(appearance, boat)
    heading = float(rng.uniform(0, 2 * math.pi))
    params = WorldParams(
        boat=boat,
        wind=WindParams(0.0, 0.0, 0.0),
        camera=CAMERA,
        pad=PadParams(north_m=1e4, east_m=1e4),
        seed=seed,
    )
    off = rng.uniform(-0.3, 0.3, 2)
    start_down = -(boat.deck_height_m + START_M + 0.3)
    vehicle = initial_vehicle((off[0], off[1], start_down), float(rng.uniform(0, 2 * math.pi)))
    world = World(params, vehicle, initial_boat(boat, 0.0, 0.0, heading))
    rp = RenderParams() if appearance is None else RenderParams(appearance=appearance)
    renderer = Renderer(CAMERA, boat, rp, seed)
    dp = DetectorParams(kind=kind)
    alone, following = make_detector(dp), FollowingDetector(make_detector(dp), fps=FPS)
    rate = float(rng.uniform(0.3, 0.7))
    drift = rng.uniform(-0.15, 0.15, 2)
    boat_v = speed * np.array([math.cos(heading), math.sin(heading)])
    cmd = np.array([boat_v[0] + drift[0], boat_v[1] + drift[1], rate])
    frames: list[dict[str, Any]] = []
    dt = 1.0 / FPS
    while world.contact == Contact.AIR:
        inputs = frame_inputs(world)
        truth = ground_truth(CAMERA, boat, inputs)
        h = truth.height_above_deck_m
        if h < END_M:
            break
        if h <= START_M:
            image = renderer.render(inputs)
            row: dict[str, Any] = {"h": round(h, 3)}
            for name, det in (("alone", alone), ("following", following)):
                t = time.perf_counter()
                d = det.detect(image)
                row[f"{name}_ms"] = (time.perf_counter() - t) * 1e3
                err = None
                if d is not None:
                    err = math.hypot(d.dx_px - truth.dx_px, d.dy_px - truth.dy_px) * h / FOCAL_PX
                row[name] = None if err is None else round(err, 4)
            if h <= SCORED_M:
                frames.append(row)
        world.step(dt, cmd, None, True)
    return frames


def summarise(rows: list[dict[str, Any]], within_m: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for lo, hi in BANDS:
        band = [r for r in rows if lo <= r["h"] < hi]
        key = f"{lo:g}-{hi:g} m"
        out[key] = {"frames": len(band)}
        for name in ("alone", "following"):
            errs = [r[name] for r in band if r[name] is not None]
            found = sum(e <= within_m for e in errs)
            out[key][name] = {
                "answered": len(errs) / len(band) if band else None,
                "found": found / len(band) if band else None,
                "wrong": (len(errs) - found) / len(band) if band else None,
                "err_median_m": float(np.median(errs)) if errs else None,
                "err_p95_m": float(np.percentile(errs, 95)) if errs else None,
            }
    return out


def table(summary: dict[str, dict[str, Any]]) -> str:
    lines = [
        "| look | height above the deck | frames | detector alone: found / answered | "
        "with the follower: found / answered | error median / p95, alone | "
        "error median / p95, with the follower |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]

    def pct(v: float | None) -> str:
        return "–" if v is None else f"{100 * v:.1f} %"

    def err(d: dict[str, Any]) -> str:
        if d["err_median_m"] is None:
            return "–"
        return f"{d['err_median_m']:.3f} / {d['err_p95_m']:.3f} m"

    for look, bands in summary.items():
        for band, s in bands.items():
            a, f = s["alone"], s["following"]
            lines.append(
                f"| {look} | {band} | {s['frames']} | {pct(a['found'])} / {pct(a['answered'])} | "
                f"{pct(f['found'])} / {pct(f['answered'])} | {err(a)} | {err(f)} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--descents", type=int, default=40, help="per look")
    ap.add_argument("--seed", type=int, default=900000)
    ap.add_argument("--looks", default="original,randomised")
    ap.add_argument("--detector", default="hybrid", help="DetectorParams.kind")
    ap.add_argument("--within", type=float, default=0.15, help="m on the deck plane")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    looks = [x.strip() for x in args.looks.split(",") if x.strip()]
    if not looks or any(x not in ("original", "randomised") for x in looks):
        ap.error(f"--looks: original and/or randomised, got {args.looks!r}")
    if args.descents < 1:
        ap.error("--descents must be >= 1")
    cv2.setNumThreads(1)
    jobs = [(look, args.seed + i) for look in looks for i in range(args.descents)]
    rows: dict[str, list[dict[str, Any]]] = {look: [] for look in looks}
    t0 = time.monotonic()
    for look, seed in tqdm(jobs, unit="descent", disable=args.no_progress, file=sys.stderr):
        for r in descent(seed, look, args.detector):
            rows[look].append({**r, "seed": seed})
    summary = {look: summarise(rows[look], args.within) for look in looks}
    print(table(summary))
    for look in looks:  # the two detectors' per-frame times side by side, frame by frame
        ms = [r["following_ms"] - r["alone_ms"] for r in rows[look]]
        print(
            f"{look}: the follower's time per frame (the difference), median {np.median(ms):.2f} ms"
        )
    if args.out is not None:
        result = {
            "command": "benchmarks/bench_close_range.py " + " ".join(sys.argv[1:]),
            "wall_s": round(time.monotonic() - t0, 1),
            "settings": vars(args) | {"out": str(args.out)},
            "summary": summary,
            "frames": rows,
        }
        args.out.write_text(json.dumps(result, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
