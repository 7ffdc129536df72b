"""A camera frame as it travels through flightapp: the image plus when it was captured."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Frame:
    image: NDArray[np.uint8]
    """H x W x 3, BGR (OpenCV order)."""
    seq: int
    """Sequence number from the source; gaps mean dropped frames."""
    capture_monotonic_s: float
    """CLOCK_MONOTONIC seconds at capture (the source's stamp where it has one)."""
    truth: dict[str, Any] | None = field(default=None, compare=False)
    """Ground truth, only from the simulated camera (for scoring, never for steering in flight)."""
    sim_time_s: float | None = None
