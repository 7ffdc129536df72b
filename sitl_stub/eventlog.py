"""The stub's event log: a JSON object per line (``--log-json``), kept in memory for the outcome."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

MAX_KEPT = 2000
"""Events kept for the outcome record; a long run with many commands keeps only the newest."""


class EventLog:
    def __init__(self, path: Path | None, sim_clock: Callable[[], float]) -> None:
        self._file: IO[str] | None = path.open("a", encoding="utf-8") if path else None
        self._sim_clock = sim_clock
        self.kept: list[dict[str, Any]] = []

    def record(self, kind: str, fields: dict[str, Any]) -> None:
        entry = {
            "t_s": round(self._sim_clock(), 3),
            "wall_s": round(time.time(), 3),
            "kind": kind,
            **fields,
        }
        if kind != "command":  # commands go to the file only: MAVSDK's retries are many
            self.kept.append(entry)
            del self.kept[:-MAX_KEPT]
        if self._file is not None:
            self._file.write(json.dumps(entry) + "\n")
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
