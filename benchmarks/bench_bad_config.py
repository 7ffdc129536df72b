"""How long ``flightapp land`` takes to refuse each malformed config (exit 2), wall time.

The cases are the ones ``tests/test_config_hardening.py`` flies through the command line
(``CLI_CASES``: a binary file, /dev/zero, a FIFO without a writer, an alias bomb, duplicate keys,
a bool system id, a colour name for a hue, a string for a number, NaN, a bad URL, a log dir that
is a file or cannot be made); the tests check the exit code, the message and that nothing
connects, not the time. The target (issue: "exits 2 within 2 s") is checked here. Run::

    .venv/bin/python benchmarks/bench_bad_config.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_config_hardening import CLI_CASES, _bad_case, held_udp_port, run_cli  # noqa: E402

TARGET_S = 2.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(
        f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cpus, "
        f"python {platform.python_version()}, load {os.getloadavg()[0]:.1f}"
    )
    print(f"| case | exit | median s | max s (of {args.repeats}) |")
    print("|---|---:|---:|---:|")
    worst, wrong = 0.0, []
    for case in CLI_CASES:
        times, codes = [], set()
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp, held_udp_port() as listener:
                config, sets, _ = _bad_case(Path(tmp), case)
                t0 = time.perf_counter()
                out = run_cli("land", config, listener, Path(tmp) / "logs", sets)
                times.append(time.perf_counter() - t0)
                codes.add(out.returncode)
        worst = max(worst, max(times))
        if codes != {2}:
            wrong.append(case)
        code = ",".join(str(c) for c in sorted(codes))
        print(f"| {case} | {code} | {statistics.median(times):.2f} | {max(times):.2f} |")
    verdict = "within" if worst <= TARGET_S else "NOT within"
    print(f"slowest {worst:.2f} s: {verdict} the {TARGET_S:g} s target")
    if wrong:
        print(f"NOT refused with exit 2: {', '.join(wrong)}")


if __name__ == "__main__":
    main()
