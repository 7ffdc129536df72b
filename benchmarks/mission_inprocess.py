"""The app's own mission, in-process on the stub's world, per controller on the same placements.

``flightapp evaluate`` flies the training environment's agents; this flies ``Mission`` itself
(the code ``flightapp land`` runs: the supervisor, the search, the tick log) against
``sitl_stub.inprocess`` on a virtual clock, faster than real time, with the in-process mission
tests' settings (``tests/test_mission.py``'s ``fly``: take-off to 8 m, 0.5 m/s descent). The
boat is placed 4.5–7 m from home in a random direction with a random heading (clear of the
launch pad), drawn from ``--seed``; every controller flies the same placements. Run::

    .venv/bin/python benchmarks/mission_inprocess.py --controller p --controller track \\
        --tests 10 --seed 11 [--speed 0.5] [--set safety.fence_radius_m=120] \\
        [--scenario sea.state=4]

``--controller landing_target`` flies the PX4 flavour's precision landing (the stub's).
``--track-set KEY=VALUE`` (repeatable) overrides a ``TrackGains`` field of ``track``'s law for
every flight (``flightapp.controllers.track_gains`` is wrapped for this process), e.g.
``--track-set velocity_above_m=3 --track-set velocity_gain_below=0.2``.

It prints one line per flight (outcome, attempts, the stub's verdict, touchdown error) and a
summary per controller: landed on the deck, first attempts, touchdown error median and max, and
the app's wrong claims: ``landed`` where the stub saw no touchdown on the deck, ``error`` where it
saw one (``flightapp/deck_check.py`` doubting a good landing).
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))

from test_mission import fly  # noqa: E402  (the in-process mission tests' harness)

from sitl_stub.outcome import classify  # noqa: E402


def placements(tests: int, seed: int) -> list[tuple[float, float, float]]:
    rng = random.Random(seed)
    out = []
    for _ in range(tests):
        bearing, r = rng.uniform(0, 2 * math.pi), rng.uniform(4.5, 7.0)
        out.append((r * math.cos(bearing), r * math.sin(bearing), rng.uniform(0, 360)))
    return out


def parse_sets(pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for kv in pairs:
        key, sep, value = kv.partition("=")
        if not sep:
            raise SystemExit(f"--set {kv!r}: expected KEY=VALUE")
        try:
            out[key] = float(value)
        except ValueError:
            out[key] = value
    return out


def override_track_gains(sets: dict[str, Any]) -> None:
    """Every tracker this process builds gets ``sets`` on top of the config's gains."""
    import dataclasses

    import flightapp.controllers as controllers
    from flightapp.policy.track import TrackGains

    known = {f.name for f in dataclasses.fields(TrackGains)}
    unknown = sorted(set(sets) - known)
    if unknown:
        raise SystemExit(f"--track-set {unknown}: not a TrackGains field ({sorted(known)})")
    base = controllers.track_gains
    controllers.track_gains = lambda cfg: dataclasses.replace(base(cfg), **sets)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--controller",
        action="append",
        default=[],
        choices=("p", "track", "actor", "landing_target"),
    )
    ap.add_argument("--tests", type=int, default=10)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--speed", type=float, default=0.0, help="boat speed, m/s (straight)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument(
        "--scenario",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a stub scenario key for every flight, e.g. sea.state=4",
    )
    ap.add_argument("--track-set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    if args.track_set:
        override_track_gains(parse_sets(args.track_set))
    extra = parse_sets(args.set)
    world_keys = parse_sets(args.scenario)
    for kind in args.controller or ["p", "track"]:
        rows = []
        for i, (north, east, heading) in enumerate(placements(args.tests, args.seed)):
            scenario: dict[str, Any] = {
                "boat.north_m": north,
                "boat.east_m": east,
                "boat.heading_deg": heading,
                "seed": args.seed * 100 + i,
            }
            if args.speed:
                scenario.update({"boat.motion": "straight", "boat.speed_m_s": args.speed})
            scenario.update(world_keys)
            with tempfile.TemporaryDirectory() as tmp:
                result, world, _, _ = fly(
                    Path(tmp), scenario=scenario, config={"controller.kind": kind, **extra}
                )
            td = world.touchdowns[-1] if world.touchdowns else None
            row = (result.outcome.value, result.attempts, classify(world), td and td.error_m)
            rows.append(row)
            err = "-" if row[3] is None else f"{row[3]:.2f} m"
            print(f"{kind} {i}: {row[0]}, {row[1]} attempts, {row[2]}, {err}", flush=True)
        deck = [r for r in rows if r[2] == "touchdown_deck"]
        errs = [r[3] for r in deck if r[3] is not None]
        summary = f"median {statistics.median(errs):.2f} m, max {max(errs):.2f} m" if errs else "-"
        first = sum(1 for r in deck if r[1] == 1)
        print(f"{kind}: on the deck {len(deck)}/{len(rows)}, first attempt {first}, {summary}")
        wrong = sum(1 for r in rows if r[0] == "landed" and r[2] != "touchdown_deck")
        doubted = sum(1 for r in rows if r[0] == "error" and r[2] == "touchdown_deck")
        print(f"{kind}: claimed landed off the deck {wrong}, reported error on the deck {doubted}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
