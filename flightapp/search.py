"""Where to look for the boat when it is not in view: an expanding square at the search height.

Legs of 1, 1, 2, 2, 3, 3, ... times ``leg_m`` turning right each time (north, east, south, west),
so the camera's footprint sweeps outward without gaps when ``leg_m`` is at most the footprint's
width. It yields a level-frame (north, east) velocity towards the current leg's end; the safety
supervisor still clamps it at the geofence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

HEADINGS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


@dataclass
class ExpandingSquare:
    origin_ne_m: tuple[float, float]
    leg_m: float
    speed_m_s: float
    _leg: int = 0
    _target: tuple[float, float] = field(init=False)

    def __post_init__(self) -> None:
        if not (self.leg_m > 0 and self.speed_m_s > 0):
            raise ValueError("ExpandingSquare: leg_m and speed_m_s must be > 0")
        self._target = self._leg_end(self.origin_ne_m, 0)

    def _leg_end(self, start: tuple[float, float], leg: int) -> tuple[float, float]:
        dn, de = HEADINGS[leg % 4]
        length = self.leg_m * (leg // 2 + 1)
        return start[0] + dn * length, start[1] + de * length

    def velocity_ne(self, position_ne_m: tuple[float, float]) -> tuple[float, float]:
        """Velocity (north, east) in m/s towards the current leg's end; advances the leg there."""
        n, e = position_ne_m
        dn, de = self._target[0] - n, self._target[1] - e
        dist = math.hypot(dn, de)
        if dist < max(0.3, self.speed_m_s * 0.5):
            self._leg += 1
            self._target = self._leg_end(self._target, self._leg)
            dn, de = self._target[0] - n, self._target[1] - e
            dist = math.hypot(dn, de)
        scale = self.speed_m_s / dist if dist > 1e-9 else 0.0
        return dn * scale, de * scale

    @property
    def leg(self) -> int:
        return self._leg
