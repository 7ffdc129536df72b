"""Training curves of several runs on the same axes (the reward ablation of docs/EVALUATION.md).

    .venv/bin/python benchmarks/plot_training_runs.py --out docs/images/reward_ablation.png \\
        paper=out/abl_paper residual=out/abl_residual precise=out/abl_precise

Each run is LABEL=DIR, DIR being a ``flightapp train`` output directory (its ``episodes.csv``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightapp.policy.training_plots import plot_runs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", metavar="LABEL=DIR")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--window", type=int, default=20, help="moving average, in episodes")
    args = ap.parse_args(argv)
    runs: dict[str, Path] = {}
    for item in args.runs:
        label, sep, where = item.partition("=")
        csv_path = Path(where) / "episodes.csv"
        if not sep or not label or not csv_path.is_file():
            print(
                f"plot_training_runs: {item!r}: expected LABEL=DIR with DIR/episodes.csv",
                file=sys.stderr,
            )
            return 2
        runs[label] = csv_path
    print(f"wrote {plot_runs(runs, args.out, args.window)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
