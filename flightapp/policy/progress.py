"""A progress bar with an ETA for long evaluation runs: tqdm's when it is installed (the dev
extra), otherwise a line every tenth of the run. Written to stderr, so stdout keeps the results."""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import Any


class ProgressBar:
    """Counts finished items out of ``total``; ``enabled=False`` shows nothing."""

    def __init__(self, total: int, label: str, *, enabled: bool = True, unit: str = "test"):
        self.total, self.label, self.unit, self.enabled = total, label, unit, enabled
        self.done = 0
        self._t0 = time.monotonic()
        self._bar: Any = None
        if enabled:
            try:
                from tqdm import tqdm  # type: ignore[import-untyped]
            except ImportError:
                return
            self._bar = tqdm(
                total=total, desc=label, unit=unit, file=sys.stderr, dynamic_ncols=True
            )

    def update(self, n: int = 1) -> None:
        self.done += n
        if self._bar is not None:
            self._bar.update(n)
            return
        step = max(1, self.total // 10)
        if self.enabled and (self.done == self.total or self.done % step == 0):
            print(self.line(), file=sys.stderr, flush=True)

    def line(self) -> str:
        """The plain progress line: done/total, elapsed and the remaining time at this rate."""
        elapsed = time.monotonic() - self._t0
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        return (
            f"  {self.label}: {self.done}/{self.total} {self.unit}s, {elapsed:.0f} s, "
            f"ETA {eta:.0f} s"
        )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
