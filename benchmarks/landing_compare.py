"""Touchdown error of ``flightapp land`` against the stub, per controller and autopilot flavour.

Each run starts ``python -m sitl_stub`` (the default scenario: a static boat 6.7 m from home;
its rendered camera; a free UDP port, a system id of its own) and ``python -m flightapp land
--config configs/boat.yaml`` against it with ``controller.kind`` set, then reads the stub's
ground truth (``final_touchdown.error_m``: the touchdown's horizontal distance from the deck
centre) and the app's exit code. Both processes are ended by their handles. Run::

    .venv/bin/python benchmarks/landing_compare.py --runs 3 \\
        --controller track --controller landing_target --autopilot px4 --autopilot ardupilot \\
        [--stub-set boat.north_m=-4 ...]

The vehicle is set up as ``flightapp check --fix`` leaves it (PX4 ``COM_OBL_RC_ACT`` 5;
ArduCopter ``FS_GCS_ENABLE`` 1, ``MAV_GCS_SYSID`` = the app's id) and, on ArduCopter,
``PLND_ENABLED`` 1, ``PLND_TYPE`` 1 for every controller alike. The app flies the flight tests'
settings (take-off to 6 m, 0.5 m/s descent) unless ``--set`` says otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from sitl_stub.process import start_stub

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "configs" / "boat.yaml"
APP_SETS = {
    "mission.takeoff_alt_m": "6",
    "safety.search_altitude_m": "6",
    "mission.descent_rate_m_s": "0.5",
    "log.plots": "false",
}
STUB_SETS = {
    "px4": {"params.COM_OBL_RC_ACT": "5"},
    "ardupilot": {
        "params.FS_GCS_ENABLE": "1",
        "params.MAV_GCS_SYSID": "1",
        "params.PLND_ENABLED": "1",
        "params.PLND_TYPE": "1",
    },
}
FLIGHT_TIMEOUT_S = 240.0
"""Wall time a flight may take; then the app is stopped by SIGINT (its safe state), the
vehicle's own landing awaited, and the flight recorded with exit ``"timeout"``."""
STOP_TIMEOUT_S = 20.0
LANDED_TIMEOUT_S = 90.0


def _wait_disarmed(stub: Any) -> None:
    """After the app's safe state, until the stub's vehicle is disarmed (or the limit)."""
    deadline = time.monotonic() + LANDED_TIMEOUT_S
    while time.monotonic() < deadline:
        try:
            if not stub.snapshot()["armed"]:
                return
        except Exception:  # the stub is gone: its final record says what is known
            return
        time.sleep(1.0)


def one_flight(
    workdir: Path,
    autopilot: str,
    controller: str,
    extra: dict[str, str],
    stub_extra: dict[str, str] | None = None,
) -> dict[str, Any]:
    stub_sets = {**STUB_SETS[autopilot], **(stub_extra or {})}
    stub = start_stub(workdir / "stub", camera=True, sets=stub_sets, autopilot=autopilot)
    app: subprocess.Popen[bytes] | None = None
    try:
        sets = {
            **APP_SETS,
            "vehicle.url": f"udpin://127.0.0.1:{stub.port}",
            "vehicle.autopilot": autopilot,
            "camera.source": stub.camera_url or "",
            "controller.kind": controller,
            "log.dir": str(workdir / "flights"),
            **extra,
        }
        cmd = [sys.executable, "-m", "flightapp", "land", "--config", str(CONFIG)]
        for key, value in sets.items():
            cmd += ["--set", f"{key}={value}"]
        with (workdir / "app.txt").open("wb") as out:
            app = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=REPO)
        try:
            code: int | str = app.wait(timeout=FLIGHT_TIMEOUT_S)
        except subprocess.TimeoutExpired:  # still flying: stop it as a user would (safe state)
            app.send_signal(signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                app.wait(timeout=STOP_TIMEOUT_S)
            code = "timeout"
            _wait_disarmed(stub)
    finally:
        if app is not None and app.poll() is None:
            app.kill()
            app.wait()
        stub.stop()
    outcome = stub.final_outcome or {}
    touchdown = outcome.get("final_touchdown") or {}
    return {
        "autopilot": autopilot,
        "controller": controller,
        "exit": code,
        "outcome": outcome.get("outcome"),
        "error_m": touchdown.get("error_m"),
        "sim_time_s": outcome.get("sim_time_s"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--controller", action="append", default=[])
    ap.add_argument("--autopilot", action="append", default=[])
    ap.add_argument("--set", action="append", default=[], help="app KEY=VALUE")
    ap.add_argument(
        "--stub-set", action="append", default=[], help="scenario KEY=VALUE, e.g. boat.north_m=-4"
    )
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    extra = dict(s.split("=", 1) for s in args.set)
    stub_extra = dict(s.split("=", 1) for s in args.stub_set)
    results = []
    combos = itertools.product(args.autopilot or ["px4"], args.controller or ["track"])
    with tempfile.TemporaryDirectory(prefix="landing_compare_") as tmp:
        for (autopilot, controller), run in itertools.product(combos, range(args.runs)):
            workdir = Path(tmp) / f"{autopilot}_{controller}_{run}"
            r = one_flight(workdir, autopilot, controller, extra, stub_extra)
            print(json.dumps(r), flush=True)
            results.append(r)
    for (autopilot, controller), group in itertools.groupby(
        results, key=lambda r: (r["autopilot"], r["controller"])
    ):
        rows = list(group)
        errs = [r["error_m"] for r in rows if r["outcome"] == "touchdown_deck"]
        landed = sum(r["exit"] == 0 and r["outcome"] == "touchdown_deck" for r in rows)
        med = f"{statistics.median(errs):.3f}" if errs else "-"
        top = f"{max(errs):.3f}" if errs else "-"
        print(
            f"{autopilot:9s} {controller:14s} landed {landed}/{len(rows)}"
            f"  error m: median {med} max {top}"
        )
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
