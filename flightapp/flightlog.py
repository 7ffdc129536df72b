"""The flight log: one JSON line per control tick and per event, flushed at once and synced to
disk every second, so a crash or a power cut loses at most the last second; a summary at the end.

Layout of a flight directory (``log.dir``/``YYYYmmdd-HHMMSS``)::

    ticks.jsonl     {"t": ..., "kind": "tick", "phase": ..., "telemetry": ..., "detection": ...}
    events.jsonl    transitions with their reasons, supervisor decisions that changed the action
    summary.json    outcome, attempts, times, touchdown error (written last, atomically)
    flight.png      plots (if enabled and matplotlib is installed)
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path
from typing import IO, Any

log = logging.getLogger("flightapp.log")

SYNC_PERIOD_S = 1.0


def _clean(value: Any) -> Any:
    """JSON has no NaN/inf: write them as null rather than produce an unreadable line."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


class FlightLog:
    def __init__(self, directory: Path, clock: Any = time.monotonic) -> None:
        self.directory = directory
        directory.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self._ticks: IO[str] = (directory / "ticks.jsonl").open("a", encoding="utf-8")
        self._events: IO[str] = (directory / "events.jsonl").open("a", encoding="utf-8")
        self._last_sync = clock()

    @classmethod
    def new(cls, root: Path) -> FlightLog:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path, n = root / stamp, 1
        while path.exists():
            path, n = root / f"{stamp}-{n}", n + 1
        return cls(path)

    def _write(self, f: IO[str], record: dict[str, Any]) -> None:
        f.write(json.dumps(_clean(record), separators=(",", ":")) + "\n")
        f.flush()
        now = self._clock()
        if now - self._last_sync >= SYNC_PERIOD_S:
            for g in (self._ticks, self._events):
                os.fsync(g.fileno())
            self._last_sync = now

    def tick(self, record: dict[str, Any]) -> None:
        self._write(self._ticks, {"kind": "tick", **record})

    def event(self, t_s: float, kind: str, **fields: Any) -> None:
        log.info("%s %s", kind, " ".join(f"{k}={v}" for k, v in fields.items()))
        self._write(self._events, {"t": round(t_s, 3), "kind": kind, **fields})

    def write_summary(self, summary: dict[str, Any]) -> Path:
        path = self.directory / "summary.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(_clean(summary), indent=1))
        os.replace(tmp, path)
        return path

    def close(self) -> None:
        for f in (self._ticks, self._events):
            if not f.closed:
                f.flush()
                os.fsync(f.fileno())
                f.close()

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """Every complete line; a torn last line (power cut mid-write) is skipped."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
