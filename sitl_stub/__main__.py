"""``python -m sitl_stub``: a PX4- or ArduCopter-flavoured MAVLink vehicle with a simulated world.

``--autopilot px4`` (the default) or ``--autopilot ardupilot`` (docs/SIMULATION.md). Prints one
line to stdout when it is ready (tests wait for it)::

    sitl_stub ready mavlink=udpout:127.0.0.1:14540 sysid=1 autopilot=px4 local=40123 \
        camera=http://127.0.0.1:8554/stream

(one line; broken here). ``local`` is the UDP port the stub's own MAVLink socket is bound to
(with ``udpout`` an ephemeral one: where the app's replies, and the fault campaign's malformed
frames, arrive).

Exit codes: 0 after a clean stop (SIGINT, SIGTERM, the time limit), 2 for a bad option or
scenario (the message names the key and the value).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flightapp.yamlconfig import parse_set
from sitl_stub.cli import add_log_level, configure_logging
from sitl_stub.link import parse_endpoint
from sitl_stub.runner import Runner, RunOptions
from sitl_stub.scenario import AutopilotKind, ScenarioError, load_scenario

EXIT_OK, EXIT_USAGE = 0, 2
DEFAULT_CAMERA_PORT = 8554
"""The RTSP port number by habit; the stream itself is MJPEG over HTTP."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl_stub", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", type=Path, help="scenario YAML (see configs/sim/)")
    p.add_argument(
        "--mavlink",
        default="udpout:127.0.0.1:14540",
        help="udpout:HOST:PORT (send to the app, which listens with udpin://) or "
        "udpin:HOST:PORT (listen; port 0 picks one) [%(default)s]",
    )
    p.add_argument(
        "--autopilot",
        choices=[k.value for k in AutopilotKind],
        help="speak as PX4 or as ArduCopter (overrides the scenario's autopilot; default px4)",
    )
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id [%(default)s]")
    p.add_argument("--camera-host", default="127.0.0.1", help="[%(default)s]")
    p.add_argument(
        "--camera-port",
        type=int,
        default=DEFAULT_CAMERA_PORT,
        help="HTTP port of the camera stream; 0 picks a free one [%(default)s]",
    )
    p.add_argument("--no-camera", action="store_true", help="no rendering, no camera server")
    p.add_argument("--record", type=Path, help="record the camera to this video file")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override, dotted key, YAML value (repeatable), "
        "e.g. --set boat.north_m=4 --set params.MIS_TAKEOFF_ALT=5",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="real-time factor: sim seconds per wall second [%(default)s]",
    )
    p.add_argument(
        "--warmup-s",
        type=float,
        default=1.0,
        help="estimator warm-up: no GPS health and no arming before this [%(default)s]",
    )
    p.add_argument(
        "--time-limit-s",
        type=float,
        help="end the run after this much sim time (scenario key time_limit_s, default 900)",
    )
    p.add_argument("--outcome", type=Path, help="write the outcome JSON here (exit, SIGUSR1)")
    add_log_level(p)
    p.add_argument("--log-json", type=Path, help="append a JSON line per event to this file")
    return p


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    return parse_set(list(items), ScenarioError)


def _options(args: argparse.Namespace) -> RunOptions:
    if not 1 <= args.sysid <= 255:
        raise ScenarioError(f"--sysid {args.sysid}: expected 1..255")
    if not (math.isfinite(args.speed) and 0.01 <= args.speed <= 100.0):
        raise ScenarioError(f"--speed {args.speed}: expected a factor in 0.01..100")
    if not (math.isfinite(args.warmup_s) and args.warmup_s >= 0.0):
        raise ScenarioError(f"--warmup-s {args.warmup_s}: expected >= 0")
    if not 0 <= args.camera_port <= 65535:
        raise ScenarioError(f"--camera-port {args.camera_port}: expected 0..65535")
    try:
        endpoint = parse_endpoint(args.mavlink)
    except ValueError as e:
        raise ScenarioError(str(e)) from None
    return RunOptions(
        endpoint=endpoint,
        sysid=args.sysid,
        camera=not args.no_camera,
        camera_host=args.camera_host,
        camera_port=args.camera_port,
        record_path=args.record,
        outcome_path=args.outcome,
        log_json_path=args.log_json,
        speed=args.speed,
        warmup_s=args.warmup_s,
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.log_level)
    log = logging.getLogger("sitl_stub")
    try:
        overrides = parse_overrides(args.set)
        if args.seed is not None:
            overrides["seed"] = args.seed
        if args.time_limit_s is not None:
            overrides["time_limit_s"] = args.time_limit_s
        if args.autopilot is not None:
            overrides["autopilot"] = args.autopilot
        scenario = load_scenario(args.scenario, overrides)
        options = _options(args)
        runner = Runner(scenario, options)
    except ScenarioError as e:
        print(f"sitl_stub: {e}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as e:  # the port is taken, the address is not ours, ...
        print(f"sitl_stub: cannot open {args.mavlink} / camera port: {e}", file=sys.stderr)
        return EXIT_USAGE
    if not options.endpoint.is_loopback:
        log.warning(
            "MAVLink on %s: not loopback, reachable from the network", options.endpoint.host
        )
    runner.install_signal_handlers()
    return runner.run(on_ready=lambda line: print(line, flush=True))


if __name__ == "__main__":
    sys.exit(main())
