"""PX4's relative altitude as an app sees it: wrong by metres for the first minutes.

Measured on PX4 SITL (docs/FACTS.md §7): ``relative_altitude_m`` jumped by ±1.5 m for about two
minutes after start (−2.4 m on the ground) while PX4 re-corrected the home altitude, and differed
from the rangefinder by up to 1.7 m during a descent. The stub reproduces that as a seeded step
error on GLOBAL_POSITION_INT.relative_alt and ALTITUDE.altitude_relative; the local position
(LOCAL_POSITION_NED) and the rangefinder stay true. An app that takes its height from the
relative altitude is then off by metres, as on the real autopilot.
"""

from __future__ import annotations

import numpy as np

SETTLE_S = 120.0
"""After this the error shrinks to ``RESIDUAL_M``."""
STEP_EVERY_S = (4.0, 12.0)
"""A new error is drawn after a random interval in this range."""
RESIDUAL_M = 0.2


class RelativeAltitudeError:
    """The error to add to the true height above home at sim time ``t_s`` (deterministic)."""

    def __init__(self, seed: int, amplitude_m: float = 1.7) -> None:
        rng = np.random.default_rng([seed, 0xA17])
        times, values, t = [0.0], [0.0], 0.0
        while t < SETTLE_S:
            t += float(rng.uniform(*STEP_EVERY_S))
            times.append(min(t, SETTLE_S))
            values.append(float(rng.uniform(-amplitude_m, amplitude_m)))
        values[-1] = float(rng.uniform(-RESIDUAL_M, RESIDUAL_M))
        self._times = np.array(times)
        self._values = np.array(values)
        self.amplitude_m = amplitude_m

    def error_m(self, t_s: float) -> float:
        if self.amplitude_m == 0.0:
            return 0.0
        i = int(np.searchsorted(self._times, t_s, side="right")) - 1
        return float(self._values[max(i, 0)])
