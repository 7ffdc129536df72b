"""The ``flightapp`` command line.

Sub-commands that exist today: ``sim`` (start the MAVLink vehicle stub with its rendered camera).
``land``, ``check``, ``train``, ``export``, ``evaluate`` and ``replay`` arrive with the mission
runner, the detector and the policy; until then they are not offered, rather than offered broken.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from collections.abc import Sequence

from flightapp import __version__

EXIT_OK = 0
EXIT_USAGE = 2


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flightapp",
        description="Vision landing on a boat for PX4/ArduPilot multirotors.",
    )
    parser.add_argument("--version", action="version", version=f"flightapp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser(
        "sim",
        help="run the MAVLink vehicle stub with its rendered camera (see `flightapp sim -h`)",
        add_help=False,
    )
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
    raise AssertionError(f"unhandled command {args.command!r}")
