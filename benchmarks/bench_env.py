"""Environment steps per second: the training environments on one core, side by side.

Each environment steps random actions (uniform in [-0.3, 0.3]², so episodes run their course
rather than ending in a lost boat) from a fixed seed, resetting at each episode's end; blocks of
``--block`` steps are timed in turn (environment A's block, then B's, ...) so a busy machine
slows them alike, and the table gives the median rate over the blocks.

    .venv/bin/python benchmarks/bench_env.py [--steps 20000] [--block 2000] [--pixels-steps 400]

Rows: ``LandingEnv`` fast (observation v1, configs/train.yaml's conditions), the residual
environment fast (configs/train_residual_dr.yaml: the tracker, v3), and ``LandingEnv`` pixels
(renderer + the default detector; fewer steps, it is about 30× slower).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from flightapp.policy.env import LandingEnv
from flightapp.policy.residual_env import ResidualLandingEnv
from flightapp.policy.train_config import load_train_config

ROOT = Path(__file__).resolve().parents[1]


class Stepper:
    """One environment stepping random actions, episode after episode."""

    def __init__(self, env: Any, seed: int) -> None:
        self.env, self.rng = env, np.random.default_rng(seed)
        env.reset(seed=seed)
        self.episodes = 0

    def run(self, n: int) -> float:
        """Steps per second over ``n`` steps."""
        env, rng = self.env, self.rng
        t0 = time.perf_counter()
        for _ in range(n):
            a = rng.uniform(-0.3, 0.3, 2).astype(np.float32)
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
                self.episodes += 1
        return n / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000, help="per fast environment")
    ap.add_argument("--block", type=int, default=2_000)
    ap.add_argument("--pixels-steps", type=int, default=400, help="0: no pixels row")
    args = ap.parse_args(argv)
    v1 = load_train_config(ROOT / "configs" / "train.yaml").env
    res = load_train_config(ROOT / "configs" / "train_residual_dr.yaml")
    makers: dict[str, Callable[[], Any]] = {
        "LandingEnv fast (v1, configs/train.yaml)": lambda: LandingEnv(v1),
        "ResidualLandingEnv fast (v3, configs/train_residual_dr.yaml)": lambda: ResidualLandingEnv(
            res.env, res.residual_reward
        ),
    }
    steppers = {name: Stepper(make(), seed=1) for name, make in makers.items()}
    rates: dict[str, list[float]] = {name: [] for name in steppers}
    for _ in range(max(1, args.steps // args.block)):
        for name, stepper in steppers.items():
            rates[name].append(stepper.run(args.block))
    if args.pixels_steps > 0:
        import dataclasses

        pixels = Stepper(LandingEnv(dataclasses.replace(v1, mode="pixels")), seed=1)
        name = "LandingEnv pixels (v1, renderer + detector)"
        rates[name] = [pixels.run(args.pixels_steps)]
        steppers[name] = pixels
    print(
        f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.processor() or '?'}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print("| environment | steps/s (median of blocks) | min | blocks | episodes |")
    print("|---|---:|---:|---:|---:|")
    for name, r in rates.items():
        print(
            f"| {name} | {np.median(r):.0f} | {min(r):.0f} | {len(r)} | {steppers[name].episodes} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
