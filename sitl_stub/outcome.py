"""The stub's outcome record: how the flight ended, judged on ground truth, as JSON.

Written at exit and on request. Tests and evaluation score against this, never against what the
application believes happened.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

from sitl_stub.world import Contact, Touchdown, World

OUTCOME_SCHEMA_VERSION = 1


def classify(world: World) -> str:
    """One word for the end state: where the vehicle is resting now, or that it is still flying."""
    if world.ditched:
        return "ditched"
    if world.contact == Contact.AIR:
        return "airborne"
    if not world.touchdowns:
        return "never_flew"
    last = world.touchdowns[-1]
    if last.surface == Contact.PAD:
        return "touchdown_pad"
    return "touchdown_deck" if last.on_deck else "touchdown_hull"


def _touchdown(t: Touchdown) -> dict[str, Any]:
    d = asdict(t)
    d["surface"] = t.surface.value
    d["error_m"] = t.error_m
    return d


def outcome_record(
    world: World, *, armed: bool, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Everything a test or an evaluation needs to judge the flight."""
    touchdowns = [_touchdown(t) for t in world.touchdowns]
    record: dict[str, Any] = {
        "schema": OUTCOME_SCHEMA_VERSION,
        "outcome": classify(world),
        "sim_time_s": round(world.t_s, 3),
        "armed": armed,
        "contact": world.contact.value,
        "final_touchdown": touchdowns[-1] if touchdowns else None,
        "touchdowns": touchdowns,
        "max_tilt_deg": round(math.degrees(world.max_tilt_rad), 2),
        "battery_frac": round(float(world.vehicle.battery_frac), 4),
        "vehicle_ned_m": [round(float(c), 3) for c in world.vehicle.pos_m],
        "boat": {
            "north_m": world.boat.north_m,
            "east_m": world.boat.east_m,
            "heading_deg": math.degrees(world.boat.heading_rad),
        },
        "seed": world.params.seed,
        "track": [asdict(p) for p in world.track],
    }
    if extra:
        record.update(extra)
    return record


def write_outcome(path: Path, record: dict[str, Any]) -> None:
    """Write atomically (temp file + rename) so a reader never sees half a record."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(record, f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
