"""Where to look for the boat when it is not in view: an expanding square at the search height.

Legs of 1, 1, 2, 2, 3, 3, ... times ``leg_m`` turning right each time (north, east, south, west),
so the camera's footprint sweeps outward without gaps when ``leg_m`` is at most the footprint's
width. It yields a level-frame (north, east) velocity towards the current leg's end; the safety
supervisor still clamps it at the geofence.

A boat under way does not stay where it was last seen. Given a *datum* that drifts (the boat's
last estimated position and velocity, as search-and-rescue patterns drift with the current), the
square is flown in the datum's moving frame: the vehicle first goes to the datum, then sweeps
around it, and the drift is added to every command. Without one the datum is where the search
began and does not move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

HEADINGS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


@dataclass
class ExpandingSquare:
    origin_ne_m: tuple[float, float]
    """The datum at ``t0_s``: the square's centre."""
    leg_m: float
    speed_m_s: float
    """Speed relative to the datum (the drift comes on top)."""
    drift_ne_m_s: tuple[float, float] = (0.0, 0.0)
    """The datum's velocity (north, east)."""
    start_ne_m: tuple[float, float] | None = None
    """Where the vehicle is when the search begins: farther than half a leg from the datum, the
    first leg is to the datum itself."""
    t0_s: float = 0.0
    _leg: int = 0
    _target: tuple[float, float] = field(init=False)
    """The current leg's end, in the datum's frame at ``t0_s``."""

    def __post_init__(self) -> None:
        if not (self.leg_m > 0 and self.speed_m_s > 0):
            raise ValueError("ExpandingSquare: leg_m and speed_m_s must be > 0")
        vals = (*self.origin_ne_m, *self.drift_ne_m_s, self.t0_s)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(
                f"ExpandingSquare: datum {self.origin_ne_m} drifting at "
                f"{self.drift_ne_m_s} (t0 {self.t0_s}) must be finite"
            )
        start = self.start_ne_m
        if start is not None and math.dist(start, self.origin_ne_m) > self.leg_m / 2:
            self._leg, self._target = -1, self.origin_ne_m
        else:
            self._target = self._leg_end(self.origin_ne_m, 0)

    def _leg_end(self, start: tuple[float, float], leg: int) -> tuple[float, float]:
        dn, de = HEADINGS[leg % 4]
        length = self.leg_m * (leg // 2 + 1)
        return start[0] + dn * length, start[1] + de * length

    def velocity_ne(
        self, position_ne_m: tuple[float, float], t_s: float | None = None
    ) -> tuple[float, float]:
        """Velocity (north, east) in m/s towards the current leg's end; advances the leg there.
        ``t_s`` (the clock of ``t0_s``) is needed only with a drift."""
        fn, fe = self.drift_ne_m_s
        dt = 0.0 if t_s is None else t_s - self.t0_s
        n, e = position_ne_m[0] - fn * dt, position_ne_m[1] - fe * dt  # in the datum's frame
        dn, de = self._target[0] - n, self._target[1] - e
        dist = math.hypot(dn, de)
        if dist < max(0.3, self.speed_m_s * 0.5):
            self._leg += 1
            self._target = self._leg_end(self._target, self._leg)
            dn, de = self._target[0] - n, self._target[1] - e
            dist = math.hypot(dn, de)
        scale = self.speed_m_s / dist if dist > 1e-9 else 0.0
        return fn + dn * scale, fe + de * scale

    @property
    def leg(self) -> int:
        """The current leg: 0, 1, 2, ... (-1: still on the way to the datum)."""
        return self._leg
