"""How much correction a residual model flies at each height: a residual and ``track`` (the law it
rides on, residual 0) on the same placements, fast mode (or pixels mode: the rendered camera
and the real detector, about 15 s a run).

    .venv/bin/python benchmarks/residual_trace.py MODEL.onnx [--scenario paper] [--tests 6]
        [--seed 777] [--mode fast|pixels]

For each placement and each of the two: the outcome, the touchdown error, the mean magnitude
of the residual (m/s) in height bands above the deck, and its mean north and east components
above ``blind_below_m`` (a residual that is one constant push, fought by ``track``, shows there
as a mean close to its magnitude). A residual still correcting in the blind
final approach (below ``blind_below_m``, 1.5 m) moves the touchdown away from where ``track``
puts it.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from flightapp.policy.actor import OnnxActor
from flightapp.policy.env import LandingEnv
from flightapp.policy.evaluation import placements, scenario_env
from flightapp.policy.residual_eval import ResidualAgent, evaluation_env
from flightapp.policy.train_config import load_train_config

ROOT = Path(__file__).resolve().parents[1]
BANDS_M = ((0.0, 1.5), (1.5, 3.0), (3.0, 6.0), (6.0, 30.0))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--tests", type=int, default=6)
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--mode", choices=("fast", "pixels"), default="fast")
    args = ap.parse_args(argv)
    base = load_train_config(ROOT / "configs" / "train_residual_dr.yaml").env
    cfg = evaluation_env(scenario_env(base, args.scenario, args.mode))
    actor = OnnxActor.load(args.model)
    residual = ResidualAgent(cfg, actor)
    track = ResidualAgent(cfg, None, gains=residual.tracker.controller.gains)
    bands = " | ".join(f"{a:g}-{b:g} m" for a, b in BANDS_M)
    print(
        f"| test | controller | outcome | error m | mean residual m/s: {bands} "
        f"| mean N / E above {cfg.blind_below_m:g} m |"
    )
    print("|---:|---|---|---:|---|---|")
    for i, placement in enumerate(placements(cfg, args.tests, seed=args.seed)):
        for name, agent in (("residual", residual), ("track", track)):
            landing = LandingEnv(cfg)  # a fresh environment for each run
            _, info = landing.reset(seed=i, options={"placement": placement})
            agent.reset()
            rows, done = [], False
            while not done:
                ned = agent.act_ned(info)
                _, _, terminated, truncated, info = landing.step_velocity(ned)
                done = terminated or truncated
                rn, re = agent.tracker.last_residual_m_s
                rows.append((info["height_m"], math.hypot(rn, re), rn, re))
            h, r, rn_all, re_all = np.array(rows).T
            means = []
            for a, b in BANDS_M:
                inside = (h >= a) & (h < b)
                means.append(f"{r[inside].mean():.3f}" if inside.any() else "–")
            err = info.get("touchdown_error_m")
            err_s = "–" if err is None else f"{err:.2f}"
            above = h >= cfg.blind_below_m
            ne = (
                f"{rn_all[above].mean():+.3f} / {re_all[above].mean():+.3f}" if above.any() else "–"
            )
            print(f"| {i} | {name} | {info['outcome']} | {err_s} | {' / '.join(means)} | {ne} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
