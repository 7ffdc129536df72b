"""Measure the detector's errors frame by frame in pixels-mode flights and fit the time-correlated
error model (``flightapp.vision.error_model``) to them.

Usage::

    .venv/bin/python benchmarks/measure_error_model.py --episodes N --seed S --out FILE.json
        [--traces FILE.npz] [--from-traces FILE.npz] [--max-steps N] [--no-progress]

Each episode is a pixels-mode ``LandingEnv`` flown by the tracking controller (``TrackAgent``
through ``step_velocity``, as ``flightapp.policy.evaluation.run_attempt`` flies it) in the
evaluation's environment (0.1 s control period, two camera frames a step at 20 fps), under a
random mix: boat speed 0-3 m/s on a straight course, sea state 1-3, wind 0-6 m/s (gusts 0.8 m/s
sigma), the boat within +-4 m. The placements come from ``numpy.random.default_rng([S, episode])``
(the evaluation draws from ``[seed, test]`` with seed 1000 or 2026; training seeds its
environments with small integers: keep S away from both; the default is 31337).

Every camera frame the real detector sees (the default ``BoatDetector``: the hybrid) is recorded
with the truth at its capture instant: the true offset (``env.truth()``), the detection or none,
whether it lies on the hull (the benchmark's *hit*), the height above the deck, the visible
fraction and the detector's time. The traces go to ``--traces`` (default: ``FILE.traces.npz``
next to ``--out``); ``--from-traces`` refits from them without flying. The report (per height bin,
JSON) goes next to the traces, so ``--out`` can be the shipped file.

The fit (``fit_correlated`` in ``flightapp.vision.error_fit``): the per-frame tables as the
benchmark fits them (``benchmarks/detector_scoring.fit_error_model``) plus, per height band,
dropouts as a two-state Markov chain, offset errors as AR(1) per axis at the camera's frame
period, outliers with their persistence; and the independence test (lag-one autocorrelations of
misses and of errors). The model is written to ``--out``; the report to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import platform
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from flightapp.defaults import CAMERA_HEIGHT_PX as H
from flightapp.defaults import CAMERA_WIDTH_PX as W
from flightapp.policy.env import EnvConfig, LandingEnv, Placement
from flightapp.policy.env_config import Detector, default_detector
from flightapp.policy.evaluation import TrackAgent
from flightapp.vision.detection import Detection

DEFAULT_SEED = 31337
FLIGHT_ENV = EnvConfig(
    mode="pixels",
    control_period_s=0.1,
    max_speed_m_s=1.5,
    extra_latency_s=0.05,
    gust_sigma_m_s=0.8,
    max_steps=2000,
    reward_on_truth=True,
)
"""The evaluation's environment (the shipped actor's, ``evaluate`` with ``scenario_env``): 0.1 s
steps, two frames each; written out so a retrained actor does not change the measurement."""
HEIGHT_EDGES_M = (0.0, 1.0, 1.25, 1.5, 2.0, 3.0, 4.0, 7.0, 10.0, 15.0, 20.0, 30.0)
"""The model's height bins: the benchmark's (0-2-4-7-10-15-20-30 m) with 0-2 m cut at 1, 1.25, 1.5
and 2-4 m at 3: in flight the hybrid detector loses the boat between 1.5 and 1 m (misses: 3 % at
1.5-1.75 m, 42 % at 1.25-1.5 m, 92 % at 1-1.25 m), so a 0-2 m bin puts the bottom's misses, in
long bursts, at 1.5-2 m, above the blind height where a miss loses the boat."""
HIT_TOLERANCE_PX = 3.0
"""As ``benchmarks/detector_scoring.py``: a hit lies inside the hull outline, within this."""
FIELDS = ("episode", "t_s", "dx", "dy", "vis", "in_front", "height_m", "det", "ddx", "ddy", "hit")


@dataclass
class Traces:
    """One row per camera frame (numpy arrays of equal length; NaN offsets where no detection)."""

    cols: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in FIELDS})
    detect_s: list[float] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    def add(self, **row: float) -> None:
        for k in FIELDS:
            self.cols[k].append(float(row[k]))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=np.float64) for k, v in self.cols.items()}

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            detect_s=np.asarray(self.detect_s),
            meta=np.asarray(json.dumps(self.meta)),
            **self.arrays(),
        )


def load_traces(path: Path) -> tuple[dict[str, np.ndarray], np.ndarray, dict[str, Any]]:
    with np.load(path) as z:
        cols = {k: np.asarray(z[k]) for k in FIELDS}
        return cols, np.asarray(z["detect_s"]), json.loads(str(z["meta"]))


class TimedDetector:
    """The product's detector, timed per frame."""

    def __init__(self, inner: Detector, times: list[float]) -> None:
        self.inner, self.times = inner, times

    def detect(self, image: np.ndarray) -> Detection | None:
        t0 = time.perf_counter()
        out = self.inner.detect(image)
        self.times.append(time.perf_counter() - t0)
        return out


class RecordingEnv(LandingEnv):
    """``LandingEnv`` that records every frame's truth and detection at its capture instant."""

    def __init__(self, cfg: EnvConfig, traces: Traces) -> None:
        self.traces, self.episode = traces, -1
        super().__init__(
            cfg, detector_factory=lambda: TimedDetector(default_detector(), traces.detect_s)
        )

    def _detect(self) -> Detection | None:
        assert self.world is not None
        t = self.truth()
        det = super()._detect()
        hit = False
        if det is not None and t.in_front and t.visible_fraction > 0:
            u, v = det.image_w_px / 2 + det.dx_px, det.image_h_px / 2 + det.dy_px
            outline = np.asarray(t.outline_px, np.float32).reshape(-1, 1, 2)
            hit = cv2.pointPolygonTest(outline, (float(u), float(v)), True) >= -HIT_TOLERANCE_PX
        self.traces.add(
            episode=self.episode,
            t_s=self.world.t_s,
            dx=t.dx_px,
            dy=t.dy_px,
            vis=t.visible_fraction if t.in_front else 0.0,
            in_front=t.in_front,
            height_m=t.height_above_deck_m,
            det=det is not None,
            ddx=det.dx_px if det is not None else math.nan,
            ddy=det.dy_px if det is not None else math.nan,
            hit=hit,
        )
        return det


def placement(seed: int, episode: int, cfg: EnvConfig) -> tuple[Placement, int]:
    """The episode's conditions and its environment seed (see the module docstring)."""
    rng = np.random.default_rng([seed, episode])
    r = cfg.boat_range_m
    p = Placement(
        boat_ne_m=(float(rng.uniform(-r, r)), float(rng.uniform(-r, r))),
        boat_heading_rad=float(rng.uniform(0, 2 * math.pi)),
        boat_speed_m_s=float(rng.uniform(0.0, 3.0)),
        world_seed=int(rng.integers(2**31)),
        sea_state=int(rng.integers(1, 4)),
        wind_speed_m_s=float(rng.uniform(0.0, 6.0)),
        wind_from_deg=float(rng.uniform(0, 360)),
    )
    return p, int(rng.integers(2**31))


def fly(
    episodes: int, seed: int, max_steps: int, progress: bool, path: Path, meta: dict[str, Any]
) -> Traces:
    """Fly the episodes; the traces so far (with ``meta``) are saved to ``path`` after each one,
    so a run that is stopped keeps its data."""
    from tqdm import tqdm  # type: ignore[import-untyped]

    cfg = dataclasses.replace(FLIGHT_ENV, max_steps=max_steps)
    traces = Traces()
    env = RecordingEnv(cfg, traces)
    agent = TrackAgent(cfg)
    outcomes = []
    with tqdm(total=episodes, unit="episode", file=sys.stderr, disable=not progress) as bar:
        for ep in range(episodes):
            p, env_seed = placement(seed, ep, cfg)
            env.episode = ep
            agent.reset()
            _, info = env.reset(seed=env_seed, options={"placement": p})
            while True:
                _, _, terminated, truncated, info = env.step_velocity(agent.act_ned(info))
                if terminated or truncated:
                    break
            outcomes.append(
                {
                    "episode": ep,
                    "boat_m_s": round(p.boat_speed_m_s, 2),
                    "sea_state": p.sea_state,
                    "wind_m_s": round(p.wind_speed_m_s, 2),
                    "outcome": info["outcome"] or "timeout",
                    "t_s": round(float(info["t_s"]), 2),
                }
            )
            traces.meta = meta | {"env": dataclasses.asdict(cfg), "outcomes": outcomes}
            traces.save(path)
            bar.set_postfix(frames=len(traces.detect_s), last=outcomes[-1]["outcome"])
            bar.update()
    return traces


def marginals(cols: dict[str, np.ndarray], detect_s: np.ndarray, source: str) -> Any:
    """The per-frame tables, fitted as the benchmark fits them (``detector_scoring``), and the
    number of boat-free frames; the false-positive rate is the shipped model's (see below)."""
    import detector_scoring
    from detector_scoring import Result, Row, fit_error_model

    # The benchmark's method on finer height bins at the bottom (see HEIGHT_EDGES_M).
    detector_scoring.HEIGHT_EDGES_M = HEIGHT_EDGES_M

    from flightapp.vision.error_model import DetectorErrorModel

    rows = []
    for i in range(len(cols["t_s"])):
        dx, dy, vis = cols["dx"][i], cols["dy"][i], cols["vis"][i]
        det = cols["det"][i] > 0
        err = math.hypot(cols["ddx"][i] - dx, cols["ddy"][i] - dy) if det else math.nan
        res = Result(det, cols["ddx"][i], cols["ddy"][i], cols["hit"][i] > 0, err, detect_s[i])
        in_view = cols["in_front"][i] > 0 and abs(dx) < W / 2 and abs(dy) < H / 2
        centre = (W / 2 + dx, H / 2 + dy)
        row = Row(None, dx, dy, centre, vis, cols["height_m"][i], in_view, W, H, {"h": res})  # type: ignore[arg-type]
        rows.append(row)
    free = int(sum(not r.boat_seen for r in rows))
    # fit_error_model measures false positives on boat-free frames; in these flights those are
    # the last frames of a touchdown (the deck under the lens), not open water: give it one
    # such frame and put the previous model's rate back.
    rows.append(
        dataclasses.replace(
            rows[0], visible=0.0, results={"h": Result(False, time_s=float(np.median(detect_s)))}
        )
    )
    model = fit_error_model(rows, "h", source, np.random.default_rng(0))
    fp = DetectorErrorModel.load().false_positive_rate
    note = f"; false_positive_rate {fp} kept from the previous model"
    validation = model.validation | {"false_positive_rate": fp, "false_positive_frames": None}
    model = dataclasses.replace(
        model, false_positive_rate=fp, source=source + note, validation=validation
    )
    return model, free


def fit_and_report(
    cols: dict[str, np.ndarray],
    detect_s: np.ndarray,
    meta: dict[str, Any],
    out: Path,
    cmd: str,
    report_path: Path,
) -> int:
    from flightapp.vision.error_fit import fit_correlation

    episodes = len(meta.get("outcomes", []))
    date = str(meta["date_utc"])[:10] if "date_utc" in meta else "date not recorded"
    flown = meta.get("command", "flights")
    refit = f", fitted by {cmd}" if flown != cmd else ""
    source = (
        f"{flown} ({date}, {episodes} pixels-mode episodes, {len(cols['t_s'])} frames, "
        f"hybrid detector, seed {meta.get('seed')}{refit})"
    )
    if meta.get("note"):
        source += f"; {meta['note']}"
    base, free = marginals(cols, detect_s, source)
    model, report = fit_correlation(base, cols, frame_period_s=1.0 / FLIGHT_ENV.camera_fps)
    model.save(out)
    report |= {"boat_free_frames": free, "outcomes": meta.get("outcomes"), "meta": meta}
    report_path.write_text(json.dumps(report, indent=1, default=str))
    print(markdown(model, report))
    print(f"\nmodel: {out}; report: {report_path}")
    return 0


def markdown(model: Any, report: dict[str, Any]) -> str:
    """The fitted numbers per height bin and the independence test, as Markdown."""
    lines = [
        "| height | pairs | miss rate | P(miss \\| hit) | P(miss \\| miss) (n) | lam (adj.) "
        "| coarse share | P(coarse \\| fine) | P(coarse \\| coarse) (n) | coarse offset m "
        "| fine sigma x / y px | rho x / y (pairs) | outliers / detection "
        "| P(out \\| out) (n) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    offsets = ["", *model.coarse_offset_m]
    for b, off in zip(report["bands"], offsets, strict=True):
        if not b["pairs"]:
            continue
        lam = b["miss_after_miss"] - b["miss_after_hit"]
        lines.append(
            f"| {b['band']} | {b['pairs']} | {b['miss_rate']:.3f} | {b['miss_after_hit']:.3f} "
            f"| {b['miss_after_miss']:.3f} ({b['miss_before']}) "
            f"| {lam:.2f} ({b['lam_adjusted']:.2f}) | {b['coarse_rate']:.2f} "
            f"| {b['coarse_after_fine']:.3f} | {b['coarse_after_coarse']:.3f} "
            f"({b['coarse_before']}) | {off if off == '' else f'{off:.2f}'} "
            f"| {b['sigma_px'][0]:.1f} / {b['sigma_px'][1]:.1f} "
            f"| {b['rho_x']:.3f} / {b['rho_y']:.3f} ({b['fine_pairs']}) "
            f"| {b['outlier_rate']:.4f} "
            f"| {b['outlier_after_outlier']:.2f} ({b['outlier_before']}) |"
        )
    ind = report["independence"]
    lines.append("")
    lines.append(
        "Lag-one autocorrelation (independent: within ±band): "
        + "; ".join(
            f"{k} {v['r']:+.3f} (±{v['band']:.3f}, {v['pairs']} pairs)" for k, v in ind.items()
        )
    )
    lines.append(f"Latency (median detector time): {model.latency_s * 1000:.2f} ms")
    outs = [o["outcome"] for o in report.get("outcomes") or []]
    lines.append(f"Episodes: {len(outs)}, outcomes {dict(sorted(Counter(outs).items()))}")
    return "\n".join(lines)


def machine() -> str:
    import os

    return f"{platform.machine()}, {os.cpu_count()} cpus, python {platform.python_version()}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--out", type=Path, required=True, help="the fitted error model (JSON)")
    ap.add_argument("--traces", type=Path, help="where to save the traces (.npz)")
    ap.add_argument("--from-traces", type=Path, help="refit from these traces, do not fly")
    ap.add_argument("--max-steps", type=int, default=FLIGHT_ENV.max_steps)
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes {args.episodes}: expected at least 1")
    cmd = "benchmarks/measure_error_model.py " + " ".join(sys.argv[1:] if argv is None else argv)
    path = args.from_traces or args.traces or args.out.with_suffix(".traces.npz")
    if args.from_traces:
        cols, detect_s, meta = load_traces(args.from_traces)
    else:
        t0 = time.monotonic()
        meta = {
            "command": cmd,
            "seed": args.seed,
            "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "machine": machine(),
        }
        tr = fly(args.episodes, args.seed, args.max_steps, not args.no_progress, path, meta)
        tr.meta["wall_s"] = round(time.monotonic() - t0, 1)
        tr.save(path)
        print(f"traces: {path} ({len(tr.detect_s)} frames, {tr.meta['wall_s']} s)")
        cols, detect_s, meta = tr.arrays(), np.asarray(tr.detect_s), tr.meta
    report = path.with_name(path.name.removesuffix(".npz").removesuffix(".traces") + ".report.json")
    return fit_and_report(cols, detect_s, meta, args.out, cmd, report)


if __name__ == "__main__":
    raise SystemExit(main())
