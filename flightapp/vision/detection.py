"""What the detector says about one frame: where the boat is relative to the image centre."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Detection:
    """The boat in one frame. Offsets are from the image centre: +dx right, +dy down (the image's
    top is the vehicle's nose), in pixels of the frame the detector saw."""

    dx_px: float
    dy_px: float
    area_px: float
    """Area of the chosen contour."""
    confidence: float
    """0..1; how sure the detector is that this is the boat."""
    image_w_px: int
    image_h_px: int
    outline_px: NDArray[np.int32] | None = field(default=None, compare=False, repr=False)
    """The chosen contour, (N, 2), for overlays and logs."""

    @property
    def distance_px(self) -> float:
        """The paper's d = sqrt(dx² + dy²) (its equation 4)."""
        return float(np.hypot(self.dx_px, self.dy_px))
