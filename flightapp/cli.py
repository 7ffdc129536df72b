"""The ``flightapp`` command line.

``land`` and ``check`` fly (or check) with a config; ``sim`` starts the MAVLink vehicle stub;
``replay`` runs the detector over a video; ``train``, ``export`` and ``evaluate`` work on the
policy (they need the ``train`` extra). Exit codes: see ``flightapp.app``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import importlib.util
import logging
import os
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from flightapp import __version__
from flightapp.errors import ConfigError

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_CONFIG = 2
"""``flightapp.app.EXIT_CONFIG``, known here without importing the app (MAVSDK, OpenCV)."""


def _sim(rest: Sequence[str]) -> int:
    """Hand over to the stub's own command line (same options as ``python -m sitl_stub``)."""
    if importlib.util.find_spec("pymavlink") is None:
        print(
            "flightapp sim needs the simulation extra: pip install 'flightapp[sim]'",
            file=sys.stderr,
        )
        return EXIT_USAGE
    from sitl_stub.__main__ import main as stub_main

    return stub_main(list(rest))


_flight_over = False
"""Set by ``hold_late_signals``: a flight (``land``, ``check``) has ended in this process."""


def entry() -> NoReturn:
    """The ``flightapp`` command (and ``python -m flightapp``). After a flight the process ends
    with ``os._exit`` once the summary is printed and the logs are flushed: Python's own
    finalisation restores the default signal actions and then runs native teardown (MAVSDK's
    threads), and a SIGTERM in that window killed the app with -15 after its summary (fault
    campaign of 2026-12-24, flight 92: a second SIGTERM 1.6 s after the first,
    docs/RELIABILITY.md). By then nothing is left to do: the flight log is closed."""
    code = main()
    if _flight_over:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):  # a closed pipe: the code stands
                stream.flush()
        logging.shutdown()
        os._exit(code)
    sys.exit(code)


def hold_late_signals(code: int, exit_now: Callable[[int], object] = os._exit) -> None:
    """After the flight: the event loop is closed and with it the app's signal handlers (asyncio
    restores the default action, which kills). A SIGTERM/SIGINT now (``timeout`` and systemd send
    a second one) must not turn the flight's exit code into -15 (fault campaign: 1 of 12 double
    SIGTERMs, after the safe state and the summary): the first is noted, a second exits at once
    with the flight's code, for a teardown that hangs."""
    global _flight_over
    _flight_over = True
    late = 0

    def on_late(signum: int, _frame: object) -> None:
        nonlocal late
        late += 1
        print(f"flightapp: signal {signum} after the flight: exiting ({code})", file=sys.stderr)
        if late > 1:
            with contextlib.suppress(OSError, ValueError):  # a closed pipe: the code stands
                sys.stdout.flush()  # os._exit skips it: the summary lines must not be lost
            exit_now(code)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_late)


def _land(args: argparse.Namespace, *, check_only: bool) -> int:
    """Load and check the whole config first (before the heavy imports and before anything is
    opened); ``fly`` then creates the flight log before it connects to the vehicle."""
    from flightapp.config import load_config, parse_set

    try:
        cfg = load_config(args.config, parse_set(args.set))
        from flightapp.app import fly

        fix = bool(getattr(args, "fix", False))
        code, result = asyncio.run(fly(cfg, check_only=check_only, fix_params=fix))
        hold_late_signals(code)
    except ConfigError as e:
        print(f"flightapp: {e}", file=sys.stderr)
        return EXIT_CONFIG
    if result is not None:
        print(
            f"outcome: {result.outcome.value} ({result.reason}); attempts {result.attempts}; "
            f"{result.duration_s:.1f} s"
        )
        c = result.controller
        if c:
            sha = f"; model sha256 {c['sha256']}" if "sha256" in c else ""
            print(f"controller: {c['name']}{sha}")
    elif check_only and code == 0:
        print("check passed: ready to arm")
    return code


def _add_flight_parser(
    sub: argparse._SubParsersAction, name: str, help_text: str
) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text)
    p.add_argument("--config", type=Path, required=True, help="YAML config (configs/boat.yaml)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set vehicle.url=udpin://0.0.0.0:14550",
    )
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flightapp",
        description="Vision landing on a boat for PX4/ArduPilot multirotors.",
    )
    parser.add_argument("--version", action="version", version=f"flightapp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_flight_parser(sub, "land", "take off, find the boat, land on it (exit codes: README)")
    check = _add_flight_parser(sub, "check", "everything up to arming, without arming")
    check.add_argument(
        "--fix",
        action="store_true",
        help="set the recommended failsafe parameters (printed and logged) where the audit "
        "refuses the vehicle's, then check again",
    )
    sub.add_parser(
        "sim",
        help="run the MAVLink vehicle stub with its rendered camera (see `flightapp sim -h`)",
        add_help=False,
    )
    from flightapp.vision.replay import add_replay_parser

    add_replay_parser(sub)
    from flightapp.policy.cli import add_parsers as add_policy_parsers  # torch only when run

    add_policy_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if args.command == "sim":
        # Everything after `sim` belongs to the stub's own parser (it prints its own -h).
        return _sim(argv[argv.index("sim") + 1 :])
    if rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    logging.basicConfig(
        level=getattr(args, "log_level", "INFO"),
        format="%(asctime)s %(levelname).1s %(name)s: %(message)s",
    )
    if args.command in ("land", "check"):
        return _land(args, check_only=args.command == "check")
    if args.command == "replay":
        from flightapp.vision.replay import run_replay

        return run_replay(args)
    if args.command in ("train", "export", "evaluate"):
        from flightapp.policy.cli import run as run_policy

        return run_policy(args)
    raise AssertionError(f"unhandled command {args.command!r}")
