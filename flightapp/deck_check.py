"""Was the touchdown on the deck? A check from the rangefinder, independent of what steered.

While the vehicle descends with the boat centred below it (the detection within
``CENTRED_FRACTION`` of the image's half-width of the centre: 1 m at 4 m, 0.4 m at 1.5 m with a
90° lens; merely "in view" is not enough, the boat stays in view from beside the hull), a fresh
rangefinder reading r at altitude a
(the local position's height above home, m) puts the surface below at ``a - r``: the deck's
altitude, to within the sensor's mounting height and the deck's heave. At touchdown the vehicle
rests on whatever is below it; resting more than ``BELOW_DECK_M`` under that altitude means it
is not on the deck: beside the hull, in the water (0.8 m lower on the stub's boat).

Why: the supervisor takes any landing after the final descent began for a landing on the deck
(``flightapp/safety/target.py``: ``over_deck`` is the FINAL state, in which losing sight of the
boat no longer aborts). In a demo flight with a residual actor the vehicle slid off the deck's
edge 0.9 m above it; the rangefinder's surface dropped from -0.2 m to -1.0 m, the vehicle came
to rest at -1.0 m, and the app reported "touchdown on the deck confirmed" over a ditching
(docs/EVALUATION.md). Without a fresh rangefinder there are no samples and nothing is judged.
"""

from __future__ import annotations

import math
import statistics
from collections import deque

BELOW_DECK_M = 0.5
"""Resting this far below the deck's altitude is not on the deck: under the stub's 0.8 m
freeboard, over its 0.1 m sensor height plus a few tenths of heave."""
MAX_SAMPLE_HEIGHT_M = 4.0
"""Only readings from close above: higher up the beam may see the water beside a small deck."""
CENTRED_FRACTION = 0.25
"""The detection's offset from the image centre, over half the image width, for a sample."""
WINDOW = 40
"""The last 40 samples (2 s at 20 Hz): the deck's altitude just before touchdown."""


class DeckAltitude:
    """The deck's altitude from rangefinder samples taken with the boat centred below."""

    def __init__(self, window: int = WINDOW) -> None:
        self._samples: deque[float] = deque(maxlen=window)

    def reset(self) -> None:
        self._samples.clear()

    def observe(self, altitude_m: float, rangefinder_m: float | None, centred: bool) -> None:
        """One tick: the vehicle's altitude above home and a fresh rangefinder reading (None:
        none fresh). Kept only with the boat centred below (``is_centred``), from close above."""
        if not centred or rangefinder_m is None:
            return
        if not (math.isfinite(altitude_m) and math.isfinite(rangefinder_m)):
            return
        if 0.0 <= rangefinder_m <= MAX_SAMPLE_HEIGHT_M:
            self._samples.append(altitude_m - rangefinder_m)

    @property
    def deck_altitude_m(self) -> float | None:
        return statistics.median(self._samples) if self._samples else None

    def below_deck_m(self, altitude_m: float) -> float | None:
        """How far below the deck's altitude the vehicle is (negative: above); None: unknown."""
        deck = self.deck_altitude_m
        if deck is None or not math.isfinite(altitude_m):
            return None
        return deck - altitude_m

    def off_deck_reason(self, altitude_m: float) -> str | None:
        """Why a touchdown at ``altitude_m`` was not on the deck, or None if it may have been."""
        below = self.below_deck_m(altitude_m)
        if below is None or below <= BELOW_DECK_M:
            return None
        return (
            f"at rest {below:.1f} m below the deck's altitude (rangefinder): not on the deck, "
            "in the water?"
        )


def is_centred(dx_px: float, dy_px: float, image_w_px: int) -> bool:
    """Is a detection at (dx, dy) from the image centre close enough to it for a sample?"""
    return math.hypot(dx_px, dy_px) <= CENTRED_FRACTION * image_w_px / 2
