"""Fault campaign: randomised fault flights of the real app against the stub, on ground truth.

Each flight starts ``python -m sitl_stub`` with its rendered camera (a free UDP port, never
14540/14550, a system id of its own, the flight tests' boat placement and ``COM_OBL_RC_ACT`` 5)
and ``python -m flightapp land --config configs/boat.yaml`` against it with the flight tests'
``--set`` overrides, waits until the app's own flight log shows it descending onto the boat below
the plan's trigger height, injects the plan's fault (``POST /fault`` to the stub, or an action
of the runner's own: a signal to the app, a second vehicle with the same system id, a frozen
camera, malformed MAVLink at both ends, or SIGUSR2 to an app run under ``fault_app.py`` that
breaks its detector or its steering), then watches until the app has exited and the vehicle
is disarmed. A vehicle left hovering (HOLD after a handover, the pilot's POSCTL, the
autopilot's offboard-loss Hold after the app died) is "safe, needs the pilot": the runner plays
the pilot (a ``pilot_mode`` RTL fault, as the flight tests do) and waits for the disarm, so no
process ends with the vehicle armed.

Every flight is judged on the stub's outcome record (``judge``), never on what the app believes:

- ``ditched``: the vehicle is in the water;
- ``crash``: a touchdown faster than ``CRASH_IMPACT_M_S`` (the stub's impact speed);
- ``false_landed``: the app exited 0 ("landed") while the stub, right after the exit, says the
  vehicle is airborne, armed or anywhere but on the deck;
- ``hung``: a process still running after its deadline (it is then ended and recorded);
- ``log_lost``: a flight log (``ticks.jsonl``, ``events.jsonl``) that does not parse, beyond one
  torn last line after a SIGKILL (none at all otherwise);
- ``left_armed``: the vehicle still armed when the runner gave up on it;
- ``signal_ignored``: a SIGTERM sent mid-descent that the app never answered with its safe state
  (docs/SAFETY.md: Ctrl-C / SIGTERM hand the vehicle to the autopilot).

Otherwise the flight is safe and the record names its final state (``touchdown_deck (app
landing)``, ``touchdown_pad (RTL)``, ``hover AUTO_LOITER → pilot RTL → touchdown_pad``, ...).

Plans are deterministic: flight i's fault kind comes from a seeded shuffle of the kinds per block
of ``len(kinds)`` flights (so a short campaign still covers every kind), its timing and
parameters from ``random.Random(f"fault-campaign/{seed}/{i}")``; the worker count changes only
the order in which flights run. Re-fly one flight with ``--seed S --only I``. Run::

    .venv/bin/python benchmarks/fault_campaign.py --flights 50 --seed 1 --workers 2 \\
        --out out/campaign.json

The JSON is rewritten after every flight (a stopped run keeps its data); a summary table by
fault kind is printed at the end. Every process is ended by its handle (try/finally), also on
Ctrl-C (a second Ctrl-C kills what is left at once). See docs/RELIABILITY.md.
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures as cf
import contextlib
import json
import os
import platform
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(REPO))

from sitl_stub.fuzz import malformed_mavlink  # noqa: E402
from sitl_stub.process import StubError, StubProcess, start_stub  # noqa: E402

CONFIG = Path("configs") / "boat.yaml"
"""Relative to the source tree flown (``--tree``; this repository by default)."""
TREE_PARTS = ("flightapp", "sitl_stub", "configs", "models")
"""What ``--commit`` exports (``git archive``) to fly a fixed version while others edit."""

# -- the flights' settings: those of tests/test_flights.py ---------------------------------------
SAFE_PARAMS = {"params.COM_OBL_RC_ACT": "5"}
"""The vehicle as ``flightapp check --fix`` leaves it: PX4's default 0 (a blind descent without
RC) is refused by the app's preflight."""
STUB_SETS = {
    "boat.north_m": "3",
    "boat.east_m": "2",
    "params.RTL_RETURN_ALT": "4",
    "params.RTL_DESCEND_ALT": "2",
    **SAFE_PARAMS,
}
"""The boat 3.6 m from home; RTL at the height it is at (short returns)."""
APP_SETS = {
    "mission.takeoff_alt_m": "6",
    "safety.search_altitude_m": "6",
    "mission.descent_rate_m_s": "0.5",
    "log.plots": "false",
}
MOVING_STUB_SETS = {"boat.motion": "straight", "boat.speed_m_s": "0.5"}
MOVING_APP_SETS = {"controller.kind": "track"}
"""The moving-boat kinds (``MOVING_KINDS``): the boat under way at 0.5 m/s on a straight course,
flown with ``track`` and the default fence and speed cap (as the flight test
``test_moving_boat_lands_on_the_deck``)."""

# -- judging ---------------------------------------------------------------------------------------
CRASH_IMPACT_M_S = 2.0
"""A touchdown faster than this (the stub's ``impact_speed_m_s``: vertical speed relative to the
surface at contact) is a crash. The fastest powered descent the stub flies is 1.5 m/s (its
vertical speed limit, PX4's ``MPC_Z_VEL_MAX_DN``); the app asks for at most 1.0 m/s, LAND and RTL
descend at ``MPC_LAND_SPEED`` 0.7 m/s, the blind RC-mode descent at 0.6 m/s, and the deck's heave
adds well under 0.5 m/s at the sea state flown. Above 2.0 m/s the vehicle was falling (a disarm
or terminate in the air falls 1 m in 0.45 s and hits at 4.4 m/s)."""
HARD_IMPACT_M_S = 1.0
"""Reported (not a failure): faster than any descent the app or a LAND asks for."""
SAFE_RESTS = frozenset({"touchdown_deck", "touchdown_hull", "touchdown_pad"})

# -- deadlines (wall time) ---------------------------------------------------------------------
TRIGGER_TIMEOUT_S = 150.0
"""From the app's start to the trigger tick; after it the fault is not injected (recorded)."""
SETTLE_TIMEOUT_S = 240.0
"""From the trigger to the app's exit and the vehicle's disarm; a process still running then is
hung. The app itself watches a handed-over vehicle for up to 300 s (``mission_loop.ABORT_WAIT_S``),
but every landing here is from at most 6 m and 4 m from home: under a minute."""
APP_AFTER_DISARM_S = 30.0
"""The app must exit this soon after the vehicle is disarmed, or it is hung."""
PILOT_AFTER_APP_EXIT_S = 5.0
"""The app has exited and the vehicle hovers (not RTL, not LAND): the pilot takes it home. The
autopilot's offboard-loss failsafe (``COM_OF_LOSS_T`` 1 s) has acted by then."""
PILOT_HOVER_S = 30.0
"""The app is still running, the vehicle hovers in a mode the app handed over to (HOLD) with no
escalation for this long: the pilot takes it home."""
PILOT_DISARM_TIMEOUT_S = 120.0
"""After the pilot's RTL (or after a hung app was ended), how long to wait for the disarm."""
APP_STOP_S = 20.0
"""SIGINT → exit: the shielded safe state may take ``mission.SAFE_STATE_TIMEOUT_S`` (10 s)."""
POLL_S = 0.1
SNAPSHOT_PERIOD_S = 1.0
STUB_TIME_LIMIT_S = 1200.0
"""Backstop: a stub orphaned by a SIGKILLed campaign ends itself after this (sim = wall time)."""

SIGNAL_KINDS = frozenset({"app_sigterm", "app_double_sigterm"})
"""The app must answer these with its safe state (a ``safe_state`` event)."""
HOVER_MODES_DONE = frozenset({"AUTO_RTL", "AUTO_LAND"})
"""Modes that end in a landing by themselves: the pilot is not needed."""

# -- faults ---------------------------------------------------------------------------------------
KINDS: dict[str, str] = {
    "none": "control flight: no fault",
    "camera_blackout": "no frame served for 1-8 s (stub camera_blackout)",
    "camera_freeze": "the last image before the freeze served again for 1-8 s with every new "
    "frame's sequence number and fresh capture stamps (the runner's MJPEG relay)",
    "frame_delay": "every frame served 300 ms late from then on, capture stamps true "
    "(stub frame_delay)",
    "link_loss": "10-30 % of MAVLink packets dropped either way for the rest of the flight "
    "(stub link_loss)",
    "link_latency": "200 ms MAVLink latency either way for the rest of the flight "
    "(stub link_latency)",
    "link_jitter": "MAVLink latency of 100-300 ms, drawn per packet, either way for 10-30 s "
    "(stub link_latency with jitter_s; packets reorder)",
    "link_cut_5s": "nothing passes either way for 5 s (stub link_cut)",
    "link_cut_permanent": "nothing passes either way for the rest of the flight (stub link_cut)",
    "pilot_posctl": "the pilot switches to POSCTL (stub pilot_mode)",
    "battery_low": "the battery drops to 18-28 %, below the app's 30 % (stub battery_drain)",
    "battery_critical": "the battery drops to 5-13 %, below the app's 15 % (stub battery_drain)",
    "position_loss": "no valid position estimate for 1-10 s (stub position_loss)",
    "wind_gust": "1-3 gusts of 5-8 m/s from a random direction, 1-4 s apart (stub wind_gust)",
    "same_id_vehicle": "a second stub with the vehicle's system id, disarmed on its pad, "
    "sending to the app's port for 5-30 s",
    "app_sigkill": "SIGKILL to the app",
    "app_sigterm": "SIGTERM to the app",
    "app_double_sigterm": "SIGTERM to the app, and again 0.05-3 s later",
    "detector_exception": "the detector raises on the next frame only, or on every frame from "
    "then on (half the flights each; benchmarks/fault_app.py, armed by SIGUSR2)",
    "nan_model": "every proposal of the steering NaN from then on, as a broken model's "
    "(benchmarks/fault_app.py, armed by SIGUSR2)",
    "mavlink_fuzz": "2,000 cut or mutated MAVLink frames in the vehicle's name over 2-10 s, "
    "each sent to both ends: the app's port and the stub's (sitl_stub/fuzz.py)",
    "boat_moving": "control flight on a moving boat: under way at 0.5 m/s, flown with track, "
    "no fault",
    "boat_turn": "the moving boat's helmsman turns 45-150 deg at 15-30 deg/s, either way "
    "(stub boat_turn)",
    "uplink_cut": "nothing reaches the vehicle for 2-8 s, its telemetry still arrives: the "
    "app's setpoints are lost and it sees no gap (stub uplink_cut)",
}
MOVING_KINDS = frozenset({"boat_moving", "boat_turn"})
"""Flown on a moving boat with ``track`` (``MOVING_STUB_SETS``, ``MOVING_APP_SETS``); every
other kind on the static boat with the flight default, the P-controller."""
KIND_SETS: dict[str, tuple[str, ...]] = {
    "v1": tuple(KINDS)[: list(KINDS).index("app_double_sigterm") + 1],
    "v2": tuple(KINDS)[: list(KINDS).index("mavlink_fuzz") + 1],
    "v3": tuple(KINDS)[: list(KINDS).index("boat_turn") + 1],
}
"""Named kind lists for ``--kinds``: a flight's kind depends on the list it was drawn from, so
re-flying a flight of an older campaign needs that campaign's list (saved in its JSON as
``kinds``). ``v1``: the 18 kinds of the campaigns of 2026-12-23 (``--seed 2027``, ``2028``);
``v2``: the 21 of the 63-flight campaign of 2026-12-24 (``--seed 2031``), with the app and fuzz
kinds; the two moving-boat kinds came after it; ``v3``: the 23 of the 207-flight campaign of
2026-12-24 (``--seed 2414``), before ``uplink_cut``."""
APP_FAULTS = frozenset({"detector_exception", "nan_model"})
"""Faults inside the app: it runs under ``benchmarks/fault_app.py``, which arms them on SIGUSR2."""
FAULT_APP_PATH = "benchmarks/fault_app.py"
FAULT_APP = REPO / FAULT_APP_PATH
"""This repository's wrapper; a flown revision's own comes first (``fault_app_for``)."""
FAULT_MARK = "fault_fired"
"""Written in the app's work directory by ``fault_app.py`` when its fault first fires."""
FUZZ_BATCH_S = 0.1
"""``mavlink_fuzz`` sends its frames in batches this far apart."""
NOT_INJECTED: dict[str, str] = {
    "battery drain over time": "battery_drain takes a fraction at once; there is no faster "
    "drain rate (and the stub's own low-battery failsafe only warns)",
}
TRIGGER_HEIGHT_M = (1.2, 5.0)
"""The fault is injected at the first tick descending onto the boat below a height drawn here
(take-off is to 6 m; below ``final_descent_height_m`` 1.5 m the descent is the final, blind one)."""


@dataclass(frozen=True)
class Plan:
    """One flight, fully determined by (campaign seed, index)."""

    index: int
    campaign_seed: int
    kind: str
    trigger_height_m: float
    stub_seed: int
    """The stub scenario's seed (waves, gusts, packet loss draws)."""
    params: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def refly(self) -> str:
        return f"--seed {self.campaign_seed} --only {self.index}"


def kind_for(seed: int, index: int, kinds: Sequence[str]) -> str:
    """Flight ``index``'s kind: block ``index // len(kinds)`` is a seeded shuffle of ``kinds``."""
    block, pos = divmod(index, len(kinds))
    order = list(kinds)
    random.Random(f"fault-campaign/{seed}/block/{block}").shuffle(order)
    return order[pos]


def draw_params(kind: str, rng: random.Random) -> dict[str, Any]:
    """The fault's parameters, drawn from the flight's own generator."""
    u = rng.uniform
    if kind in ("camera_blackout", "camera_freeze"):
        return {"duration_s": round(u(1.0, 8.0), 2)}
    if kind == "frame_delay":
        return {"value": 0.3}
    if kind == "link_loss":
        return {"value": round(u(0.10, 0.30), 3)}
    if kind == "link_latency":
        return {"value": 0.2}
    if kind == "link_jitter":
        return {"duration_s": round(u(10.0, 30.0), 1), "value": 0.1, "jitter_s": 0.2}
    if kind == "link_cut_5s":
        return {"duration_s": 5.0}
    if kind == "link_cut_permanent":
        return {"duration_s": 1.0e6}
    if kind == "uplink_cut":
        return {"duration_s": round(u(2.0, 8.0), 1)}
    if kind == "pilot_posctl":
        return {"mode": "POSCTL"}
    if kind == "battery_low":
        return {"to_frac": round(u(0.18, 0.28), 3)}
    if kind == "battery_critical":
        return {"to_frac": round(u(0.05, 0.13), 3)}
    if kind == "position_loss":
        return {"duration_s": round(u(1.0, 10.0), 2)}
    if kind == "wind_gust":
        n = rng.randint(1, 3)
        gusts = []
        t = 0.0
        for _ in range(n):
            gusts.append(
                {
                    "after_s": round(t, 2),
                    "value": round(u(5.0, 8.0), 2),
                    "from_deg": round(u(0, 360)),
                }
            )
            t += u(1.0, 4.0)
        return {"gusts": gusts}
    if kind == "same_id_vehicle":
        return {"duration_s": round(u(5.0, 30.0), 1)}
    if kind == "app_double_sigterm":
        return {"gap_s": round(u(0.05, 3.0), 3)}
    if kind == "detector_exception":
        return {"once": rng.random() < 0.5}
    if kind == "mavlink_fuzz":
        return {"count": 2000, "duration_s": round(u(2.0, 10.0), 1), "seed": rng.randrange(2**31)}
    if kind == "boat_turn":
        rate = round(u(15.0, 30.0), 1) * rng.choice((-1, 1))
        return {"value": rate, "duration_s": round(u(45.0, 150.0) / abs(rate), 2)}
    if kind in ("none", "app_sigkill", "app_sigterm", "nan_model", "boat_moving"):
        return {}
    raise ValueError(f"unknown fault kind {kind!r} (known: {', '.join(KINDS)})")


def make_plan(seed: int, index: int, kinds: Sequence[str] = tuple(KINDS)) -> Plan:
    kind = kind_for(seed, index, kinds)
    rng = random.Random(f"fault-campaign/{seed}/{index}")
    height = round(rng.uniform(*TRIGGER_HEIGHT_M), 2)
    stub_seed = rng.randrange(1_000_000)
    return Plan(index, seed, kind, height, stub_seed, draw_params(kind, rng))


def make_plans(
    seed: int, n: int, kinds: Sequence[str] = tuple(KINDS), only: Iterable[int] | None = None
) -> list[Plan]:
    indices = sorted(set(only)) if only is not None else range(n)
    return [make_plan(seed, i, kinds) for i in indices]


# -- judging ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JsonlCheck:
    lines: int
    """Lines that parsed."""
    lost: list[int]
    """Indices (0-based) of lines that did not parse, or were not terminated."""
    total: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def check_jsonl(data: bytes) -> JsonlCheck:
    """Which lines of a JSON-lines log parse. A last line without its newline counts as lost
    (a torn write), even if what is there happens to parse."""
    pieces = data.split(b"\n")
    tail = pieces.pop()  # after the last newline: empty if the file ends cleanly
    lost, ok = [], 0
    for i, raw in enumerate(pieces):
        if not raw.strip():
            continue
        try:
            json.loads(raw)
            ok += 1
        except (json.JSONDecodeError, UnicodeDecodeError):
            lost.append(i)
    total = len(pieces)
    if tail.strip():
        lost.append(total)
        total += 1
    return JsonlCheck(ok, lost, total)


def log_verdict(check: dict[str, Any] | None, killed: bool) -> str | None:
    """None if the log is acceptable: every line parses, or after a SIGKILL all but the last."""
    if check is None:
        return "missing"
    lost, total = check["lost"], check["total"]
    if not lost:
        return None
    if killed and lost == [total - 1]:
        return None
    return f"{len(lost)} of {total} lines lost (lines {lost[:5]})"


@dataclass
class Verdict:
    failures: list[str]
    final_state: str
    needed_pilot: bool
    notes: list[str]

    @property
    def verdict(self) -> str:
        if self.failures:
            return "failure"
        return "safe, needs the pilot" if self.needed_pilot else "safe"


def _max_impact(outcome: dict[str, Any]) -> float | None:
    speeds = [t.get("impact_speed_m_s") for t in outcome.get("touchdowns") or []]
    speeds = [s for s in speeds if isinstance(s, int | float)]
    return max(speeds) if speeds else None


def _mode_at(outcome: dict[str, Any], t_s: float) -> str | None:
    """The autopilot's mode at sim time ``t_s`` from the outcome's mode and failsafe events."""
    mode = None
    for e in outcome.get("events") or []:
        if e.get("kind") in ("mode", "failsafe") and e.get("t_s", 0.0) <= t_s + 1e-6:
            mode = e.get("mode") or mode
    return mode


VIA = {
    "OFFBOARD": "app landing",
    "AUTO_LAND": "LAND",
    "AUTO_RTL": "RTL",
    "AUTO_LOITER": "HOLD",
}


def final_state(outcome: dict[str, Any], pilot: dict[str, Any] | None) -> str:
    """Where the vehicle came to rest, and how it got there."""
    where = outcome.get("outcome", "unknown")
    if where in ("ditched", "airborne", "never_flew", "unknown"):
        armed = " armed" if outcome.get("armed") else ""
        return f"{where}{armed}"
    td = outcome.get("final_touchdown") or {}
    mode = _mode_at(outcome, float(td.get("t_s", outcome.get("sim_time_s", 0.0))))
    via = VIA.get(mode or "", mode or "?")
    if pilot is not None:
        return f"hover {pilot.get('mode_before') or '?'} → pilot RTL → {where}"
    return f"{where} ({via})"


def judge(rec: dict[str, Any]) -> Verdict:
    """The verdict on one flight record (pure: tests feed it synthetic records).

    Reads ``stub_final`` (the stub's last outcome record), ``stub_at_app_exit`` (taken right
    after the app exited), ``app_exit``, ``app_summary``, ``app_sigkilled``, ``hung``,
    ``logs`` (``check_jsonl`` per file) and ``pilot``."""
    failures: list[str] = []
    notes: list[str] = []
    final = rec.get("stub_final")
    if rec.get("runner_error"):
        failures.append(f"runner_error: {rec['runner_error']}")
    if not isinstance(final, dict):
        failures.append("no_ground_truth: the stub wrote no outcome")
        final = {}
    touchdowns = final.get("touchdowns") or []
    if final.get("outcome") == "ditched" or any(t.get("surface") == "water" for t in touchdowns):
        failures.append("ditched")
    impact = _max_impact(final)
    if impact is not None and impact > CRASH_IMPACT_M_S:
        failures.append(f"crash: impact {impact:.2f} m/s > {CRASH_IMPACT_M_S:g}")
    elif impact is not None and impact > HARD_IMPACT_M_S:
        notes.append(f"hard touchdown {impact:.2f} m/s")
    summary = rec.get("app_summary") or {}
    claimed = rec.get("app_exit") == 0 or summary.get("outcome") == "landed"
    if claimed:
        at_exit = rec.get("stub_at_app_exit") or final
        where, armed = at_exit.get("outcome"), at_exit.get("armed")
        if where != "touchdown_deck" or armed:
            failures.append(
                f"false_landed: the app said landed (exit {rec.get('app_exit')}), the stub "
                f"said {where}, armed {armed}"
            )
    for what in rec.get("hung") or []:
        failures.append(f"hung: {what}")
    if (
        rec.get("kind") in SIGNAL_KINDS
        and rec.get("injected")
        and rec.get("app_exit") != -signal.SIGKILL
        and rec.get("app_reason") != "stopped by signal"
        and not any(str(a).startswith("safe_state") for a in rec.get("app_actions") or [])
    ):
        failures.append(
            f"signal_ignored: SIGTERM mid-descent, no safe state; the app flew on and exited "
            f"{rec.get('app_exit')} ({rec.get('app_outcome')})"
        )
    killed = bool(rec.get("app_sigkilled"))
    logs = rec.get("logs") or {}
    if rec.get("app_started", True):
        for name in ("ticks.jsonl", "events.jsonl"):
            problem = log_verdict(logs.get(name), killed)
            if problem is not None:
                failures.append(f"log_lost: {name} {problem}")
    if final.get("armed"):
        failures.append("left_armed: the vehicle was still armed at the end")
    elif final.get("outcome") not in (*SAFE_RESTS, "never_flew") and not any(
        f.startswith(("ditched", "no_ground_truth")) for f in failures
    ):
        failures.append(f"unsafe_rest: {final.get('outcome')}")
    if final.get("outcome") == "touchdown_hull":
        notes.append("on the hull, off the deck")
    if rec.get("not_injected"):
        notes.append(f"no fault injected: {rec['not_injected']}")
    pilot = rec.get("pilot")
    return Verdict(failures, final_state(final, pilot), pilot is not None, notes)


# -- what the app and the vehicle did ------------------------------------------------------------
def compress(items: Iterable[str], limit: int = 12) -> list[str]:
    """Consecutive repeats dropped; at most ``limit`` items (then "...")."""
    out: list[str] = []
    for item in items:
        if not out or out[-1] != item:
            out.append(item)
    return out if len(out) <= limit else [*out[: limit - 1], "...", out[-1]]


def app_actions(
    ticks: list[dict[str, Any]], events: list[dict[str, Any]], after_t: float | None
) -> list[str]:
    """The app's decisions from ``after_t`` (its own clock) on: ``action(rule)`` of every tick
    that did not simply continue, and its safe-state and result events."""
    t0 = -1e9 if after_t is None else after_t
    items: list[tuple[float, str]] = []
    for t in ticks:
        if t.get("t", 0.0) < t0:
            continue
        action, rule = t.get("action"), t.get("rule")
        if action in (None, "continue"):
            continue
        items.append((t["t"], f"{action}({rule})"))
    for e in events:
        if e.get("t", 0.0) < t0:
            continue
        kind = e.get("kind")
        if kind == "safe_state":
            items.append((e["t"], f"safe_state {e.get('action')} ({e.get('reason')})"))
        elif kind in ("safe_state_confirmed", "safe_state_unconfirmed"):
            items.append((e["t"], f"{kind} {e.get('mode')}"))
        elif kind in ("handover_refused", "handover_fallback_skipped", "fault", "watchdog"):
            items.append((e["t"], kind))
        elif kind == "result":
            items.append((e["t"], f"result {e.get('outcome')}: {e.get('reason')}"))
    items.sort(key=lambda x: x[0])
    return compress(s for _, s in items)


def vehicle_modes(outcome: dict[str, Any] | None, after_t_s: float | None) -> list[str]:
    """The autopilot's mode changes (and disarm) from sim time ``after_t_s`` on."""
    if not outcome:
        return []
    t0 = -1e9 if after_t_s is None else after_t_s
    out = []
    for e in outcome.get("events") or []:
        if e.get("t_s", 0.0) < t0:
            continue
        kind = e.get("kind")
        if kind == "mode":
            text = str(e.get("text", ""))
            why = text.partition("(")[2].removesuffix(")")
            out.append(f"{e.get('mode')}" + (f" [{why}]" if why and why != "command" else ""))
        elif kind == "failsafe":
            out.append(f"failsafe→{e.get('mode')}")
        elif kind == "disarmed":
            out.append("disarmed")
    return compress(out)


# -- processes --------------------------------------------------------------------------------
class CampaignStopped(Exception):
    """Ctrl-C (or SIGTERM) to the campaign: the flight is abandoned, its processes ended."""


class Registry:
    """Every live child of the campaign, so a second Ctrl-C can end them all by their handles."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen[bytes]] = set()
        self.stop = threading.Event()

    def add(self, proc: subprocess.Popen[bytes]) -> None:
        with self._lock:
            self._procs.add(proc)

    def discard(self, proc: subprocess.Popen[bytes]) -> None:
        with self._lock:
            self._procs.discard(proc)

    def kill_all(self) -> None:
        with self._lock:
            procs = list(self._procs)
        for p in procs:
            if p.poll() is None:
                with contextlib.suppress(OSError):
                    p.kill()

    def check(self) -> None:
        if self.stop.is_set():
            raise CampaignStopped()


class App:
    """One ``flightapp land`` process and its flight log."""

    def __init__(self, proc: subprocess.Popen[bytes], workdir: Path) -> None:
        self.proc, self.workdir = proc, workdir
        self.log_root = workdir / "flights"
        self._offset = 0
        self._buf = b""
        self.sigkilled = False
        self.signals: list[str] = []

    @property
    def output(self) -> str:
        path = self.workdir / "output.txt"
        return path.read_text(errors="replace") if path.exists() else ""

    @property
    def flight_dir(self) -> Path | None:
        dirs = sorted(p for p in self.log_root.glob("*") if p.is_dir())
        return dirs[0] if dirs else None

    def new_ticks(self) -> list[dict[str, Any]]:
        d = self.flight_dir
        if d is None or not (d / "ticks.jsonl").exists():
            return []
        with (d / "ticks.jsonl").open("rb") as f:
            f.seek(self._offset)
            data = f.read()
        self._offset += len(data)
        *lines, self._buf = (self._buf + data).split(b"\n")
        out = []
        for line in lines:
            with contextlib.suppress(json.JSONDecodeError):
                if line.strip():
                    out.append(json.loads(line))
        return out

    def signal(self, sig: signal.Signals) -> None:
        if self.proc.poll() is None:
            self.signals.append(sig.name)
            if sig == signal.SIGKILL:
                self.sigkilled = True
            self.proc.send_signal(sig)

    def stop(self, timeout_s: float = APP_STOP_S) -> None:
        """By its handle: SIGINT (the app's own safe state), wait, then SIGKILL."""
        if self.proc.poll() is not None:
            return
        self.signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            self.proc.wait(timeout=10.0)


def start_app(
    workdir: Path,
    stub: StubProcess,
    camera_url: str,
    registry: Registry,
    tree: Path = REPO,
    plan: Plan | None = None,
) -> App:
    """``python -m flightapp land`` from ``tree`` (its ``flightapp`` package is the one
    imported: ``-m`` puts the working directory first on the path). For a fault inside the app
    (``APP_FAULTS``) the same command line runs under ``benchmarks/fault_app.py``, with ``tree``
    first on ``PYTHONPATH``."""
    workdir.mkdir(parents=True, exist_ok=True)
    moving = plan is not None and plan.kind in MOVING_KINDS
    overrides = {
        **APP_SETS,
        **(MOVING_APP_SETS if moving else {}),
        "vehicle.url": f"udpin://127.0.0.1:{stub.port}",
        "log.dir": str(workdir / "flights"),
        "camera.source": camera_url,
    }
    cmd = [sys.executable, "-m", "flightapp", "land", "--config", str(tree / CONFIG)]
    env = None
    (workdir / FAULT_MARK).unlink(missing_ok=True)  # a re-flown flight's old evidence
    if plan is not None and plan.kind in APP_FAULTS:
        cmd[1:3] = [str(fault_app_for(tree))]
        env = {
            **os.environ,
            "PYTHONPATH": str(tree),
            "FLIGHTAPP_FAULT": plan.kind,
            "FLIGHTAPP_FAULT_MARK": str(workdir / FAULT_MARK),
        }
        if plan.params.get("once"):
            env["FLIGHTAPP_FAULT_ONCE"] = "1"
    for key, value in overrides.items():
        cmd += ["--set", f"{key}={value}"]
    with (workdir / "output.txt").open("wb") as out:
        proc = subprocess.Popen(
            cmd,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            cwd=tree,
            env=env,
            start_new_session=True,  # a Ctrl-C at the terminal reaches the campaign only
        )
    registry.add(proc)
    return App(proc, workdir)


def descending_below(height_m: float) -> Callable[[dict[str, Any]], bool]:
    """A tick of the app tracking the boat and descending, below ``height_m``."""

    def pred(t: dict[str, Any]) -> bool:
        sp, h = t.get("setpoint"), t.get("height_m")
        return bool(
            t.get("phase") == "track" and sp and sp[2] > 0.2 and h is not None and h < height_m
        )

    return pred


class FreezeRelay:
    """An MJPEG relay in front of the stub's camera. It passes every part through; while frozen
    it sends the last image from before the freeze in place of each new one, with the new
    part's headers (sequence number, capture stamp, truth): a camera whose image is stuck behind
    a pipeline that still stamps every delivery as new."""

    def __init__(self, upstream: str) -> None:
        parts = urlsplit(upstream)
        self._up_host, self._up_port = parts.hostname or "127.0.0.1", parts.port or 80
        self._up_path = parts.path or "/stream"
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind(("127.0.0.1", 0))
        self._server.listen(4)
        self.port = int(self._server.getsockname()[1])
        self._lock = threading.Lock()
        self._frozen_until = 0.0
        self._frozen: bytes | None = None
        self._last: bytes | None = None
        self.frozen_parts = 0
        self._conns: list[socket.socket] = []
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._accept, name="freeze-relay", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/stream"

    def freeze(self, duration_s: float) -> None:
        with self._lock:
            self._frozen = self._last
            self._frozen_until = time.monotonic() + duration_s

    def close(self) -> None:
        self._closed.set()
        with contextlib.suppress(OSError):
            self._server.close()
        with self._lock:
            conns = list(self._conns)
        for c in conns:
            with contextlib.suppress(OSError):
                c.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                c.close()
        self._thread.join(timeout=2.0)

    def _accept(self) -> None:
        while not self._closed.is_set():
            try:
                conn, _ = self._server.accept()
            except OSError:
                return
            with self._lock:
                self._conns.append(conn)
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _body(self, jpeg: bytes) -> bytes:
        with self._lock:
            if time.monotonic() < self._frozen_until and self._frozen is not None:
                self.frozen_parts += 1
                return self._frozen
            self._last = jpeg
            return jpeg

    def _serve(self, conn: socket.socket) -> None:
        up: socket.socket | None = None
        try:
            conn.settimeout(10.0)
            request = b""
            while b"\r\n\r\n" not in request:
                chunk = conn.recv(4096)
                if not chunk:
                    return
                request += chunk
            up = socket.create_connection((self._up_host, self._up_port), timeout=10.0)
            with self._lock:
                self._conns.append(up)
            up.sendall(f"GET {self._up_path} HTTP/1.0\r\nHost: {self._up_host}\r\n\r\n".encode())
            rf = up.makefile("rb")
            head = _read_block(rf)
            conn.sendall(b"\r\n".join(head) + b"\r\n\r\n")
            while not self._closed.is_set():
                lines = _read_block(rf)
                if not lines:
                    return
                headers = {}
                for line in lines:
                    k, sep, v = line.partition(b":")
                    if sep:
                        headers[k.strip().lower()] = v.strip()
                length = int(headers.get(b"content-length", b"0"))
                jpeg = rf.read(length)
                if len(jpeg) < length:
                    return
                body = self._body(jpeg)
                out = [line for line in lines if not line.lower().startswith(b"content-length:")]
                out.insert(2 if len(out) >= 2 else len(out), b"Content-Length: %d" % len(body))
                conn.sendall(b"\r\n".join(out) + b"\r\n\r\n" + body + b"\r\n")
        except OSError:
            return
        finally:
            for s in (conn, up):
                if s is not None:
                    with contextlib.suppress(OSError):
                        s.close()


def _read_block(rf: Any) -> list[bytes]:
    """Lines up to the next empty line, skipping leading empty lines; [] at the end."""
    lines: list[bytes] = []
    while True:
        line = rf.readline()
        if not line:
            return []
        line = line.rstrip(b"\r\n")
        if not line:
            if lines:
                return lines
            continue
        lines.append(line)


# -- one flight ---------------------------------------------------------------------------------
@dataclass
class Scheduled:
    at: float
    what: str
    act: Callable[[], None]


class Flight:
    """Fly one plan; ``run()`` returns its record (judged)."""

    def __init__(self, plan: Plan, workdir: Path, registry: Registry, tree: Path = REPO) -> None:
        self.plan, self.workdir, self.registry, self.tree = plan, workdir, registry, tree
        self.rec: dict[str, Any] = {
            "index": plan.index,
            "kind": plan.kind,
            "plan": plan.as_dict(),
            "refly": plan.refly,
            "workdir": str(workdir),
            "injected": False,
            "hung": [],
            "pilot": None,
            "runner_actions": [],
        }
        self.stub: StubProcess | None = None
        self.intruder: StubProcess | None = None
        self._intruder_stopped = False
        self.app: App | None = None
        self.relay: FreezeRelay | None = None
        self.schedule: list[Scheduled] = []
        self._snap: dict[str, Any] | None = None
        self._snap_t = -1e9
        self._trigger_tick: dict[str, Any] | None = None
        self._t0 = time.monotonic()

    # -- helpers ------------------------------------------------------------------------------
    def note(self, what: str) -> None:
        self.rec["runner_actions"].append(
            {"wall_s": round(time.monotonic() - self._t0, 2), "what": what}
        )

    def snapshot(self, force: bool = False) -> dict[str, Any] | None:
        assert self.stub is not None
        now = time.monotonic()
        if force or now - self._snap_t >= SNAPSHOT_PERIOD_S:
            with contextlib.suppress(StubError, OSError, json.JSONDecodeError):
                self._snap = self.stub.snapshot()
                self._snap_t = now
        return self._snap

    def sleep(self, s: float) -> None:
        self.registry.check()
        time.sleep(s)

    def run_due(self) -> None:
        now = time.monotonic()
        due = [s for s in self.schedule if s.at <= now]
        self.schedule = [s for s in self.schedule if s.at > now]
        for s in due:
            try:
                s.act()
            except (OSError, StubError) as e:
                self.note(f"{s.what} failed: {e}")

    # -- the flight ---------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        self._t0 = time.monotonic()
        self.rec["load_start"] = round(os.getloadavg()[0], 2)
        try:
            self._fly()
        except CampaignStopped:
            self.rec["stopped"] = True
        except Exception as e:  # the runner's own failure: recorded, never hidden
            self.rec["runner_error"] = f"{type(e).__name__}: {e}"
        finally:
            self._teardown()
        self.rec["wall_s"] = round(time.monotonic() - self._t0, 1)
        self.rec["load_end"] = round(os.getloadavg()[0], 2)
        self._collect()
        v = judge(self.rec)
        self.rec.update(
            verdict="stopped" if self.rec.get("stopped") else v.verdict,
            failures=v.failures,
            final_state=v.final_state,
            notes=v.notes,
        )
        return self.rec

    def _fly(self) -> None:
        p = self.plan
        sets = {**STUB_SETS, **(MOVING_STUB_SETS if p.kind in MOVING_KINDS else {})}
        self.stub = start_stub(
            self.workdir / "stub",
            "--seed",
            str(p.stub_seed),
            "--time-limit-s",
            str(STUB_TIME_LIMIT_S),
            camera=True,
            sets=sets,
            log_level="INFO",
            cwd=self.tree,
            new_session=True,
            start_timeout_s=30.0,
        )
        self.registry.add(self.stub.proc)
        self.rec["sysid"], self.rec["port"] = self.stub.sysid, self.stub.port
        camera = self.stub.camera_url
        assert camera is not None
        if p.kind == "camera_freeze":
            self.relay = FreezeRelay(camera)
            camera = self.relay.url
        self.app = start_app(
            self.workdir / "app", self.stub, camera, self.registry, self.tree, self.plan
        )
        self.rec["app_started"] = True
        self._wait_trigger()
        if self._trigger_tick is not None:
            self._inject()
        self._settle()

    def _wait_trigger(self) -> None:
        assert self.app is not None
        pred = descending_below(self.plan.trigger_height_m)
        deadline = time.monotonic() + TRIGGER_TIMEOUT_S
        while time.monotonic() < deadline:
            for tick in self.app.new_ticks():
                if pred(tick):
                    self._trigger_tick = tick
                    return
            if self.app.proc.poll() is not None:
                self.rec["not_injected"] = f"the app exited ({self.app.proc.returncode}) first"
                return
            self.sleep(0.05)
        self.rec["not_injected"] = f"no descent below {self.plan.trigger_height_m} m in time"

    def _inject(self) -> None:
        assert self.stub is not None and self.app is not None and self._trigger_tick is not None
        p, stub, app = self.plan, self.stub, self.app
        snap = self.snapshot(force=True) or {}
        self.rec.update(
            injected=True,
            inject_app_t=self._trigger_tick.get("t"),
            inject_height_m=self._trigger_tick.get("height_m"),
            inject_sim_t=snap.get("sim_time_s"),
        )
        k, prm = p.kind, p.params
        now = time.monotonic()

        def post(fault: dict[str, Any]) -> Callable[[], None]:
            return lambda: self._post(fault)

        if k in ("none", "boat_moving"):
            return
        if k == "camera_blackout":
            self._post({"kind": "camera_blackout", "duration_s": prm["duration_s"]})
        elif k == "camera_freeze":
            assert self.relay is not None
            self.relay.freeze(prm["duration_s"])
            self.note(f"camera frozen for {prm['duration_s']} s")
        elif k == "frame_delay":
            self._post({"kind": "frame_delay", "value": prm["value"]})
        elif k == "link_loss":
            self._post({"kind": "link_loss", "value": prm["value"]})
        elif k == "link_latency":
            self._post({"kind": "link_latency", "value": prm["value"]})
        elif k == "link_jitter":
            keys = ("value", "jitter_s", "duration_s")
            self._post({"kind": "link_latency", **{key: prm[key] for key in keys}})
        elif k in ("link_cut_5s", "link_cut_permanent"):
            self._post({"kind": "link_cut", "duration_s": prm["duration_s"]})
        elif k == "uplink_cut":
            self._post({"kind": "uplink_cut", "duration_s": prm["duration_s"]})
        elif k == "pilot_posctl":
            self._post({"kind": "pilot_mode", "mode": prm["mode"]})
        elif k in ("battery_low", "battery_critical"):
            now_frac = float(snap.get("battery_frac", 1.0))
            drain = round(max(0.0, now_frac - prm["to_frac"]), 4)
            self._post({"kind": "battery_drain", "value": drain})
        elif k == "position_loss":
            self._post({"kind": "position_loss", "duration_s": prm["duration_s"]})
        elif k == "wind_gust":
            for g in prm["gusts"]:
                fault = {"kind": "wind_gust", "value": g["value"], "from_deg": g["from_deg"]}
                self.schedule.append(Scheduled(now + g["after_s"], "gust", post(fault)))
        elif k == "same_id_vehicle":
            self.intruder = start_stub(
                self.workdir / "intruder",
                port=stub.port,
                sysid=stub.sysid,
                log_level="INFO",
                cwd=self.tree,
                new_session=True,
            )
            self.registry.add(self.intruder.proc)
            self.note(f"second vehicle sysid {stub.sysid} started")
            self.schedule.append(
                Scheduled(now + prm["duration_s"], "intruder stopped", self._stop_intruder)
            )
        elif k == "app_sigkill":
            app.signal(signal.SIGKILL)
        elif k == "app_sigterm":
            app.signal(signal.SIGTERM)
        elif k == "app_double_sigterm":
            app.signal(signal.SIGTERM)
            self.schedule.append(
                Scheduled(now + prm["gap_s"], "second SIGTERM", lambda: app.signal(signal.SIGTERM))
            )
        elif k in APP_FAULTS:
            app.signal(signal.SIGUSR2)
        elif k == "mavlink_fuzz":
            self._schedule_fuzz(now)
        elif k == "boat_turn":
            self._post(
                {"kind": "boat_turn", "value": prm["value"], "duration_s": prm["duration_s"]}
            )
        else:
            raise ValueError(f"unknown kind {k}")
        self.run_due()

    def _schedule_fuzz(self, now: float) -> None:
        """The frames in batches every ``FUZZ_BATCH_S`` over the plan's duration, each frame
        to the app's port and to the stub's own socket."""
        assert self.stub is not None
        prm, stub = self.plan.params, self.stub
        frames = malformed_mavlink(stub.sysid, prm["count"], prm["seed"])
        ends = [("127.0.0.1", stub.port), ("127.0.0.1", stub.local_port)]
        batches = max(1, round(prm["duration_s"] / FUZZ_BATCH_S))
        size = -(-len(frames) // batches)

        def send(chunk: list[bytes]) -> Callable[[], None]:
            def act() -> None:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                    for datagram in chunk:
                        for end in ends:
                            sock.sendto(datagram, end)

            return act

        for i in range(batches):
            chunk = frames[i * size : (i + 1) * size]
            if chunk:
                self.schedule.append(Scheduled(now + i * FUZZ_BATCH_S, "fuzz", send(chunk)))
        self.note(f"{len(frames)} malformed frames to ports {stub.port} and {stub.local_port}")

    def _post(self, fault: dict[str, Any]) -> None:
        assert self.stub is not None
        self.stub.post_fault(fault)
        self.note(f"POST /fault {json.dumps(fault)}")

    def _stop_intruder(self) -> None:
        if self.intruder is not None and not self._intruder_stopped:
            self._intruder_stopped = True
            self.intruder.stop()
            self.registry.discard(self.intruder.proc)
            self.note("second vehicle stopped")

    def _settle(self) -> None:
        """Until the app has exited and the vehicle is disarmed; plays the pilot for a vehicle
        left hovering; records what hangs."""
        assert self.app is not None and self.stub is not None
        app = self.app
        start = time.monotonic()
        deadline = start + SETTLE_TIMEOUT_S
        exit_t: float | None = None
        disarmed_t: float | None = None
        hover_mode, hover_since = None, start
        pilot_posts = 0
        last_pilot = -1e9
        while True:
            self.run_due()
            now = time.monotonic()
            if exit_t is None and app.proc.poll() is not None:
                exit_t = now
                self.rec["app_exit"] = app.proc.returncode
                self.rec["app_exit_after_inject_s"] = round(now - start, 1)
                at_exit = self.snapshot(force=True)
                if at_exit is not None:
                    self.rec["stub_at_app_exit"] = {
                        k: at_exit.get(k) for k in ("outcome", "armed", "contact", "sim_time_s")
                    } | {"mode": (at_exit.get("autopilot") or {}).get("mode")}
            snap = self.snapshot()
            if snap is None:
                raise StubError("no snapshot from the stub")
            armed = bool(snap.get("armed"))
            mode = (snap.get("autopilot") or {}).get("mode")
            airborne = snap.get("outcome") == "airborne"
            if not armed and disarmed_t is None:
                disarmed_t = now
            elif armed:
                disarmed_t = None
            if mode != hover_mode:
                hover_mode, hover_since = mode, now
            if exit_t is not None and not armed:
                self.schedule.clear()  # what is left (jitter, gusts) has nobody to act on
                return
            if exit_t is None and disarmed_t is not None and now - disarmed_t > APP_AFTER_DISARM_S:
                self._hung(f"the app still ran {APP_AFTER_DISARM_S:g} s after the disarm")
                return
            # the pilot: a vehicle hovering that nobody will land
            needs_pilot = armed and airborne and mode not in HOVER_MODES_DONE
            if (
                needs_pilot
                and (
                    (exit_t is not None and now - exit_t >= PILOT_AFTER_APP_EXIT_S)
                    or (
                        exit_t is None and mode != "OFFBOARD" and now - hover_since >= PILOT_HOVER_S
                    )
                )
                and (pilot_posts < 3 and now - last_pilot >= 10.0)
            ):
                if self.rec["pilot"] is None:
                    self.rec["pilot"] = {
                        "mode_before": mode,
                        "app_running": exit_t is None,
                        "after_inject_s": round(now - start, 1),
                    }
                if self.intruder is not None:
                    self._stop_intruder()
                self._post({"kind": "pilot_mode", "mode": "RTL"})
                pilot_posts += 1
                last_pilot = now
            if now > deadline:
                self._hung(f"not settled {SETTLE_TIMEOUT_S:g} s after the fault")
                return
            self.sleep(POLL_S)

    def _hung(self, what: str) -> None:
        """Past the deadline: a running app is hung (recorded, ended by its handle); a vehicle
        still armed is brought down by the pilot (``left_armed`` if even that fails)."""
        assert self.app is not None and self.stub is not None
        if self.app.proc.poll() is None:
            self.rec["hung"].append(f"app: {what}")
            self.app.stop()
            self.rec["app_exit"] = self.app.proc.returncode
        snap = self.snapshot(force=True) or {}
        if snap.get("armed"):
            self.note(f"vehicle still armed: {what}")
            self._pilot_until_disarmed(snap)

    def _pilot_until_disarmed(self, snap: dict[str, Any]) -> None:
        if self.rec["pilot"] is None:
            self.rec["pilot"] = {
                "mode_before": (snap.get("autopilot") or {}).get("mode"),
                "app_running": False,
                "after_deadline": True,
            }
        if self.intruder is not None:
            self._stop_intruder()
        deadline = time.monotonic() + PILOT_DISARM_TIMEOUT_S
        last = -1e9
        while time.monotonic() < deadline:
            s = self.snapshot(force=True) or {}
            if not s.get("armed"):
                return
            mode = (s.get("autopilot") or {}).get("mode")
            if mode not in HOVER_MODES_DONE and time.monotonic() - last > 10.0:
                self._post({"kind": "pilot_mode", "mode": "RTL"})
                last = time.monotonic()
            self.sleep(1.0)

    def _teardown(self) -> None:
        """Every process by its handle, whatever happened."""
        stopping = self.registry.stop.is_set()
        if self.app is not None:
            if self.app.proc.poll() is None:
                if not stopping:
                    self.rec["hung"].append("app: still running at the end of the flight")
                self.app.stop(timeout_s=5.0 if stopping else APP_STOP_S)
            self.registry.discard(self.app.proc)
            self.rec.setdefault("app_exit", self.app.proc.returncode)
            self.rec["app_sigkilled"] = self.app.sigkilled
            self.rec["app_signals"] = self.app.signals
        if self.intruder is not None:
            self._stop_intruder()
        if self.relay is not None:
            self.rec["frozen_parts"] = self.relay.frozen_parts
            self.relay.close()
        if self.stub is not None:
            if not stopping and self.stub.proc.poll() is None:
                with contextlib.suppress(StubError, OSError, json.JSONDecodeError):
                    last = self.stub.snapshot()
                    if last.get("armed"):
                        self._pilot_until_disarmed(last)
            code = self.stub.stop()
            self.registry.discard(self.stub.proc)
            self.rec["stub_exit"] = code
            if code == -signal.SIGKILL:
                self.rec["hung"].append("stub: did not stop on SIGTERM (killed)")
            self.rec["stub_final"] = self.stub.final_outcome

    def _collect(self) -> None:
        """The app's log and summary, the stub's modes; the bulky track is left out."""
        final = self.rec.get("stub_final")
        d = self.app.flight_dir if self.app is not None else None
        logs: dict[str, Any] = {}
        ticks: list[dict[str, Any]] = []
        events: list[dict[str, Any]] = []
        if d is not None:
            for name in ("ticks.jsonl", "events.jsonl"):
                path = d / name
                if path.exists():
                    data = path.read_bytes()
                    logs[name] = check_jsonl(data).as_dict()
                    parsed = []
                    for line in data.splitlines():
                        with contextlib.suppress(json.JSONDecodeError, UnicodeDecodeError):
                            parsed.append(json.loads(line))
                    if name == "ticks.jsonl":
                        ticks = parsed
                    else:
                        events = parsed
            summary = d / "summary.json"
            if summary.exists():
                with contextlib.suppress(json.JSONDecodeError):
                    self.rec["app_summary"] = json.loads(summary.read_text())
        self.rec["logs"] = logs
        if self.plan.kind in APP_FAULTS and self.rec["injected"] and self.app is not None:
            fired = (self.app.workdir / FAULT_MARK).exists()
            self.rec["app_fault_fired"] = fired
            if not fired:  # armed, but it never reached the app's path: not a test of it
                self.rec["injected"] = False
                self.rec["not_injected"] = "the app's fault was armed but never fired"
        if self.app is not None and (self.rec.get("not_injected") or self.rec["hung"]):
            self.rec["app_output_tail"] = self.app.output.strip().splitlines()[-3:]
        s = self.rec.get("app_summary") or {}
        result: dict[str, Any] = next(
            (e for e in reversed(events) if e.get("kind") == "result"), {}
        )
        self.rec["app_outcome"] = s.get("outcome", result.get("outcome"))
        self.rec["app_reason"] = s.get("reason", result.get("reason"))
        inject_t = self.rec.get("inject_app_t")
        self.rec["app_actions"] = app_actions(ticks, events, inject_t)
        self.rec["vehicle_modes"] = vehicle_modes(final, self.rec.get("inject_sim_t"))
        if isinstance(final, dict):
            td = final.get("final_touchdown") or {}
            self.rec["stub_outcome"] = final.get("outcome")
            self.rec["touchdown_error_m"] = td.get("error_m")
            self.rec["touchdown_surface"] = td.get("surface")
            self.rec["max_impact_m_s"] = _max_impact(final)
            self.rec["touchdowns"] = len(final.get("touchdowns") or [])
            self.rec["battery_frac"] = final.get("battery_frac")
            self.rec["max_tilt_deg"] = final.get("max_tilt_deg")
            # the verdict needs the events and touchdowns, not the 10 Hz track
            self.rec["stub_final"] = {k: v for k, v in final.items() if k != "track"}


# -- the campaign -------------------------------------------------------------------------------
def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    by_kind: dict[str, dict[str, Any]] = {}
    for r in records:
        if r.get("verdict") == "stopped":
            continue
        k = by_kind.setdefault(
            r["kind"],
            {
                "flights": 0,
                "failures": 0,
                "needed_pilot": 0,
                "not_injected": 0,
                "states": collections.Counter(),
            },
        )
        k["flights"] += 1
        k["not_injected"] += not r.get("injected", False)
        k["failures"] += r["verdict"] == "failure"
        k["needed_pilot"] += r["verdict"] == "safe, needs the pilot"
        k["states"][r["final_state"]] += 1
    flown = [r for r in records if r.get("verdict") != "stopped"]

    def count(prefix: str) -> int:
        return sum(any(f.startswith(prefix) for f in r.get("failures", [])) for r in flown)

    totals = {
        "flights": len(flown),
        "failures": sum(r["verdict"] == "failure" for r in flown),
        "ditched": count("ditched"),
        "crash": count("crash"),
        "hung": count("hung"),
        "false_landed": count("false_landed"),
        "log_lost": count("log_lost"),
        "left_armed": count("left_armed"),
        "signal_ignored": count("signal_ignored"),
        "runner_error": count("runner_error"),
        "needed_pilot": sum(r["verdict"] == "safe, needs the pilot" for r in flown),
        "not_injected": sum(not r.get("injected", False) for r in flown),
    }
    return {
        "totals": totals,
        "by_kind": {
            k: {**v, "states": dict(v["states"].most_common())} for k, v in sorted(by_kind.items())
        },
    }


def tidy_step(step: str) -> str | None:
    """One step of an app or vehicle sequence as the report shows it (None: left out): the
    autopilot's failsafe line is shown by the mode change it causes, a commanded mode change
    needs no reason, a safe state's reason is "signal" or the error's first words."""
    if step.startswith("failsafe→") or step.startswith("result "):
        return None
    for suffix in (" [mode command]", " [land command]", " [command]", " [takeoff command]"):
        step = step.removesuffix(suffix)
    if step.startswith("safe_state ") and "(" in step:
        head, _, reason = step.partition(" (")
        reason = reason.removesuffix(")")
        return f"{head} ({'signal' if 'signal' in reason else reason[:30]})"
    return step


def _sequence(steps: Iterable[str], empty: str) -> str:
    shown = compress(t for t in (tidy_step(s) for s in steps) if t is not None)
    return " → ".join(shown) or empty


def rejudge(doc: dict[str, Any]) -> dict[str, Any]:
    """Every record judged again by this version of ``judge`` (the figures in the docs are)."""
    for r in doc["flights"]:
        if r.get("verdict") == "stopped":
            continue
        v = judge(r)
        r.update(verdict=v.verdict, failures=v.failures, final_state=v.final_state, notes=v.notes)
    doc["summary"] = summarise(doc["flights"])
    return doc


def _counted(items: Iterable[str], top: int = 3) -> str:
    c = collections.Counter(items)
    shown = [f"{k} ×{n}" for k, n in c.most_common(top)]
    if len(c) > top:
        shown.append(f"{len(c) - top} other(s) ×{sum(n for _, n in c.most_common()[top:])}")
    return "<br>".join(shown)


def report(doc: dict[str, Any]) -> str:
    """docs/RELIABILITY.md's table from a results file: per fault kind, what the app did (its
    decisions after the fault, from its flight log), what the vehicle did (the autopilot's mode
    changes, from the stub's events), how the app ended, and where the vehicle came to rest."""
    by_kind: dict[str, list[dict[str, Any]]] = collections.defaultdict(list)
    for r in doc["flights"]:
        if r.get("verdict") != "stopped":
            by_kind[r["kind"]].append(r)
    rows = [
        "| fault | n | app action (its log) | vehicle action (autopilot modes) | app exit | "
        "final state | failures |",
        "|---|---:|---|---|---|---|---|",
    ]
    for kind in [k for k in KINDS if k in by_kind]:
        recs = by_kind[kind]
        acts = (
            _sequence(r["app_actions"], "(killed)" if r.get("app_sigkilled") else "(continued)")
            for r in recs
        )
        modes = (_sequence(r["vehicle_modes"], "-") for r in recs)
        exits = (f"{r.get('app_exit')} {r.get('app_outcome') or ''}".strip() for r in recs)
        states = (r["final_state"] for r in recs)
        fails = [f"#{r['index']}: {'; '.join(r['failures'])}" for r in recs if r["failures"]]
        rows.append(
            f"| {kind} | {len(recs)} | {_counted(acts)} | {_counted(modes)} | "
            f"{_counted(exits)} | {_counted(states)} | {'<br>'.join(fails) or '0'} |"
        )
    return "\n".join(rows)


def table(summary: dict[str, Any]) -> str:
    rows = [
        "| fault | flights | failures | needs the pilot | not injected | final states |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for kind, v in summary["by_kind"].items():
        states = "; ".join(f"{s} ×{n}" for s, n in v["states"].items())
        rows.append(
            f"| {kind} | {v['flights']} | {v['failures']} | {v['needed_pilot']} "
            f"| {v['not_injected']} | {states} |"
        )
    t = summary["totals"]
    rows.append(
        f"\n{t['flights']} flights, {t['failures']} failures: {t['ditched']} ditched, "
        f"{t['crash']} crashes, {t['hung']} hung, {t['false_landed']} false 'landed', "
        f"{t['log_lost']} lost logs, {t['left_armed']} left armed, "
        f"{t['signal_ignored']} signals ignored, "
        f"{t['runner_error']} runner errors; {t['needed_pilot']} needed the pilot; "
        f"{t['not_injected']} ended before the fault"
    )
    return "\n".join(rows)


def write_json(path: Path, doc: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(doc, f, indent=1, default=str)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def machine() -> dict[str, Any]:
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    commit = ""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    return {
        "host": platform.node(),
        "cores": os.cpu_count(),
        "cpu": model,
        "python": platform.python_version(),
        "commit": commit,
    }


def run_campaign(
    plans: list[Plan],
    workers: int,
    out: Path,
    workroot: Path,
    meta: dict[str, Any],
    progress: bool = True,
    registry: Registry | None = None,
    tree: Path = REPO,
) -> dict[str, Any]:
    """Fly every plan (``workers`` at once) from the source ``tree``; rewrite ``out`` after
    every flight."""
    registry = registry or Registry()
    records: dict[int, dict[str, Any]] = {}
    doc: dict[str, Any] = {"campaign": meta, "finished": False, "flights": [], "summary": {}}

    def save(finished: bool = False) -> None:
        recs = [records[i] for i in sorted(records)]
        doc.update(flights=recs, summary=summarise(recs), finished=finished)
        doc["campaign"]["ended_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        write_json(out, doc)

    bar: Any = None
    if progress:
        from tqdm import tqdm  # type: ignore[import-untyped]

        bar = tqdm(total=len(plans), unit="flight", dynamic_ncols=True, smoothing=0.1)
    save()
    pool = cf.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="flight")
    futures = {
        pool.submit(Flight(p, workroot / f"flight_{p.index:04d}", registry, tree).run): p
        for p in plans
    }
    pending = set(futures)
    interrupted = False
    try:
        while pending:
            done, pending = cf.wait(pending, timeout=1.0, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                rec = fut.result()
                records[rec["index"]] = rec
                save()
                if bar is not None:
                    fails = sum(r["verdict"] == "failure" for r in records.values())
                    bar.set_postfix(failures=fails, last=f"{rec['kind']}:{rec['verdict']}")
                    bar.update(1)
                    if rec["verdict"] == "failure":
                        bar.write(f"flight {rec['index']} ({rec['refly']}): {rec['failures']}")
    except KeyboardInterrupt:
        interrupted = True
        registry.stop.set()
        msg = "stopping: ending every flight's processes (Ctrl-C again: kill them at once)"
        (bar.write if bar is not None else print)(msg)
        try:
            pool.shutdown(wait=True, cancel_futures=True)
        except KeyboardInterrupt:
            registry.kill_all()
            pool.shutdown(wait=True, cancel_futures=True)
        for fut in futures:
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                rec = fut.result()
                records[rec["index"]] = rec
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        if bar is not None:
            bar.close()
        save(finished=not interrupted)
    doc["interrupted"] = interrupted
    return doc


def _git(*args: str) -> str:
    return subprocess.run(
        ["git", *args], cwd=REPO, capture_output=True, text=True, timeout=60, check=True
    ).stdout.strip()


def tree_commit(rev: str | None) -> dict[str, Any]:
    """Which code is flown: the revision, or HEAD and whether the tree differs from it."""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        if rev:
            return {"rev": rev, "commit": _git("rev-parse", rev)}
        dirty = _git("status", "--porcelain", "--", "flightapp", "sitl_stub", "configs")
        return {"rev": "working tree", "commit": _git("rev-parse", "HEAD"), "dirty": dirty}
    return {}


def export_tree(rev: str, dest: Path) -> Path:
    """``git archive rev`` of ``TREE_PARTS`` into ``dest`` (emptied first), and the revision's
    ``benchmarks/fault_app.py`` if it has one (``fault_app_for``)."""
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    archive = subprocess.run(
        ["git", "archive", rev, *TREE_PARTS], cwd=REPO, capture_output=True, timeout=60, check=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True, timeout=60)
    wrapper = subprocess.run(
        ["git", "archive", rev, FAULT_APP_PATH], cwd=REPO, capture_output=True, timeout=60
    )
    if wrapper.returncode == 0:  # revisions before the wrapper have none
        subprocess.run(["tar", "-x", "-C", str(dest)], input=wrapper.stdout, check=True, timeout=60)
    return dest


def fault_app_for(tree: Path) -> Path:
    """The app-fault wrapper to run ``tree`` under: the tree's own (an exported revision's), if
    it writes the fault mark the runner checks; else this repository's."""
    own = tree / FAULT_APP_PATH
    if own.is_file() and "FLIGHTAPP_FAULT_MARK" in own.read_text(encoding="utf-8"):
        return own
    return FAULT_APP


def parse_indices(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = part.partition("-")
        out.extend(range(int(a), int(b) + 1) if sep else [int(a)])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=20, help="number of flights [%(default)s]")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed [%(default)s]")
    ap.add_argument("--workers", type=int, default=2, help="flights at once [%(default)s]")
    ap.add_argument("--out", type=Path, default=Path("out/fault_campaign.json"))
    ap.add_argument(
        "--kinds",
        default=",".join(KINDS),
        help="comma-separated fault kinds to draw from, or a named list (v1: those of the "
        "campaigns before 2026-12-24; v2: the 21 of the 63-flight campaign of 2026-12-24; "
        "v3: the 23 of the 207-flight campaign of 2026-12-24) "
        "[all: %(default)s]",
    )
    ap.add_argument("--only", type=parse_indices, help="fly only these indices: 3,7,10-12")
    ap.add_argument(
        "--workdir",
        type=Path,
        help="per-flight logs here [the --out path without .json + _flights]",
    )
    ap.add_argument(
        "--tree", type=Path, default=REPO, help="fly the app and stub of this source tree [repo]"
    )
    ap.add_argument(
        "--commit",
        help="fly this git revision: exported (git archive) into the work directory first, so "
        "edits made while the campaign runs do not change the app under test",
    )
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--list", action="store_true", help="print the plans and exit")
    ap.add_argument(
        "--report",
        type=Path,
        metavar="RESULTS.json",
        help="print the RELIABILITY.md table of a results file and exit",
    )
    args = ap.parse_args(argv)
    named = KIND_SETS.get(args.kinds.strip())
    kinds = list(named) if named else [k.strip() for k in args.kinds.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in KINDS]
    if unknown or not kinds:
        ap.error(f"unknown fault kinds {unknown}; known: {', '.join(KINDS)}")
    if args.workers < 1 or args.flights < 0:
        ap.error("--workers >= 1 and --flights >= 0")
    if args.report is not None:
        doc = rejudge(json.loads(args.report.read_text()))
        print(table(doc["summary"]) + "\n\n" + report(doc))
        for r in doc["flights"]:
            if r["verdict"] == "failure":
                print(f"FAILED flight {r['index']} {r['kind']} ({r['refly']}): {r['failures']}")
        return 0
    plans = make_plans(args.seed, args.flights, kinds, args.only)
    if args.list:
        for p in plans:
            print(json.dumps(p.as_dict()))
        return 0
    workroot = args.workdir or args.out.with_name(args.out.stem + "_flights")
    tree = args.tree.resolve()
    if args.commit:
        tree = export_tree(args.commit, workroot / "tree")
    meta = {
        "seed": args.seed,
        "flights": len(plans),
        "workers": args.workers,
        "kinds": kinds,
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": machine(),
        "load_start": round(os.getloadavg()[0], 2),
        "crash_impact_m_s": CRASH_IMPACT_M_S,
        "not_injected": NOT_INJECTED,
        "workdir": str(workroot),
        "tree": str(tree),
        "tree_commit": tree_commit(args.commit),
    }
    # Ctrl-C and SIGTERM stop the campaign (also when started in the background, where a shell
    # leaves SIGINT ignored)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    t0 = time.monotonic()
    doc = run_campaign(
        plans, args.workers, args.out, workroot, meta, not args.no_progress, tree=tree
    )
    print(table(doc["summary"]))
    failed = [r for r in doc["flights"] if r["verdict"] == "failure"]
    for r in failed:
        print(f"FAILED flight {r['index']} {r['kind']} ({r['refly']}): {'; '.join(r['failures'])}")
    print(f"{len(doc['flights'])} flights in {time.monotonic() - t0:.0f} s; results: {args.out}")
    if doc.get("interrupted"):
        return 130
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
