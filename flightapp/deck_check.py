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

The centred samples are not enough on their own. In a ``landing_target`` flight on a 1 m/s boat
(docs/SAFETY.md) the vehicle hovered 1.4 m above the deck with the boat 230 px off-centre, so
no deck sample was kept; it then slid off the deck's edge, and beside the hull at 1 m the detector
found the hull's side 56 px from the centre. The only samples were of the water, and the
touchdown in the water was claimed as landed. So every fresh reading from close above is also
kept with its time, centred or not, and the surface under the vehicle is watched for an edge: a
step of more than ``BELOW_DECK_M`` between the medians of the quarter second before and after one
moment (``STEP_S``), in the last ``EDGE_WINDOW_S`` before the touchdown. If the last such edge is
a step down (a step back up, over the boat again, clears it) and the vehicle rests more than
``BELOW_DECK_M`` below the surface it left, the touchdown is not on the deck. A beam crossing an
edge jumps within a reading; heave is smooth: the stub's heave rate is at most 0.4 hs m/s
(``sitl_stub/boat.py``: amplitude 0.25 hs, at most 1.6 rad/s), so over a quarter second at most
0.4 m even in sea state 5 (hs 4 m). Real decks were not measured. A step down from something
higher than the deck (a cabin roof) onto the deck reads the same, and such a landing is reported
as an error: a landing we cannot vouch for is not claimed.

The deck samples' altitude is compared with the rest only where the readings do not run
unbroken (``GAP_S``) from the last deck sample to the touchdown. On a heaving deck the samples,
seconds old, are the wrong reference: at sea state 4 the deck fell 1 m in the 3 s after the
last of them, and a good landing was reported 0.6 m below the deck's altitude (docs/SAFETY.md;
the median of only the last 10 samples did worse). Where the readings run unbroken, the vehicle
came down on the surface it saw as the deck, unless an edge says otherwise; a deck always
stands its freeboard above the water beside it, so leaving it is an edge.
"""

from __future__ import annotations

import itertools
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
EDGE_WINDOW_S = 8.0
"""How far back before the touchdown the surface is watched for an edge."""
STEP_S = 0.25
"""An edge: the median surface of the quarter second before a moment against that after it."""
STEP_MIN_SAMPLES = 3
"""Fewer readings than this on either side of a moment judge nothing (5 at 20 Hz)."""
GAP_S = 0.5
"""Readings further apart than this break the trace from the deck samples to the touchdown."""


class DeckAltitude:
    """The deck's altitude from rangefinder samples taken with the boat centred below."""

    def __init__(self, window: int = WINDOW) -> None:
        self._samples: deque[float] = deque(maxlen=window)
        self._surface: deque[tuple[float, float]] = deque()  # (time s, surface altitude m)
        self._centred_t: float | None = None  # the last deck sample's time

    def reset(self) -> None:
        self._samples.clear()
        self._surface.clear()
        self._centred_t = None

    def observe(
        self, t_s: float, altitude_m: float, rangefinder_m: float | None, centred: bool
    ) -> None:
        """One tick at ``t_s``: the vehicle's altitude above home and a fresh rangefinder reading
        (None: none fresh), from close above. Every such reading is kept for the edge check; a
        deck sample only with the boat centred below (``is_centred``)."""
        if rangefinder_m is None or not math.isfinite(altitude_m):
            return
        if not 0.0 <= rangefinder_m <= MAX_SAMPLE_HEIGHT_M:  # NaN is not in range either
            return
        surface = altitude_m - rangefinder_m
        self._surface.append((t_s, surface))
        while self._surface and self._surface[0][0] < t_s - EDGE_WINDOW_S:
            self._surface.popleft()
        if centred:
            self._samples.append(surface)
            self._centred_t = t_s

    @property
    def deck_altitude_m(self) -> float | None:
        return statistics.median(self._samples) if self._samples else None

    def below_deck_m(self, altitude_m: float) -> float | None:
        """How far below the deck's altitude the vehicle is (negative: above); None: unknown."""
        deck = self.deck_altitude_m
        if deck is None or not math.isfinite(altitude_m):
            return None
        return deck - altitude_m

    def off_deck_reason(self, altitude_m: float, t_s: float) -> str | None:
        """Why a touchdown at rest at ``altitude_m``, judged at ``t_s``, was not on the deck, or
        None if it may have been. The edge check first; the deck samples' altitude only where
        the trace of readings does not link the last of them to the touchdown (``linked``)."""
        edge = self.edge_crossed(altitude_m, t_s)
        if edge is not None:
            drop, left_m, ago_s = edge
            return (
                f"the surface below dropped {drop:.1f} m at once {ago_s:.1f} s before (an edge "
                f"crossed) and the vehicle rests {left_m:.1f} m below the surface it left: not on "
                "the deck, in the water?"
            )
        below = self.below_deck_m(altitude_m)
        if below is None or below <= BELOW_DECK_M or self.linked():
            return None
        return (
            f"at rest {below:.1f} m below the deck's altitude (rangefinder): not on the deck, "
            "in the water?"
        )

    def linked(self) -> bool:
        """Do readings no more than ``GAP_S`` apart run from the last deck sample to the last
        reading? Then the vehicle came down on the surface it saw as the deck, heave and all,
        unless an edge says otherwise; the deck samples' altitude, seconds old on a heaving
        deck, is not compared with the rest."""
        if self._centred_t is None or not self._surface or self._surface[0][0] > self._centred_t:
            return False
        times = [t for t, _ in self._surface if t >= self._centred_t]
        return all(b - a <= GAP_S for a, b in itertools.pairwise(times))

    def edge_crossed(self, altitude_m: float, t_s: float) -> tuple[float, float, float] | None:
        """The last edge the surface below crossed in the last ``EDGE_WINDOW_S`` before ``t_s``
        (a step of more than ``BELOW_DECK_M`` between the ``STEP_S`` medians either side of a
        reading), if it was a step down that leaves the vehicle at rest more than
        ``BELOW_DECK_M`` below the surface before it: (drop m, rest below that surface m,
        seconds ago). A later step up (back over the boat) clears it."""
        if not math.isfinite(altitude_m):
            return None
        seen = [(t, s) for t, s in self._surface if t >= t_s - EDGE_WINDOW_S]
        steps: list[tuple[float, float, float]] = []  # (moment, step m, median before)
        for moment, _ in seen:
            before = [s for t, s in seen if moment - STEP_S <= t < moment]
            after = [s for t, s in seen if moment <= t < moment + STEP_S]
            if len(before) >= STEP_MIN_SAMPLES and len(after) >= STEP_MIN_SAMPLES:
                left = statistics.median(before)
                steps.append((moment, statistics.median(after) - left, left))
        last = [k for k, (_, step, _) in enumerate(steps) if abs(step) > BELOW_DECK_M]
        if not last or steps[last[-1]][1] > 0:
            return None
        k = last[-1]  # the edge: the run of steps down that ends with the last one
        edge = steps[k]
        while k > 0 and steps[k - 1][1] < -BELOW_DECK_M:
            k -= 1
            edge = min(edge, steps[k], key=lambda e: e[1])
        moment, step, left = edge
        if left - altitude_m <= BELOW_DECK_M:
            return None
        return -step, left - altitude_m, t_s - moment


def is_centred(dx_px: float, dy_px: float, image_w_px: int) -> bool:
    """Is a detection at (dx, dy) from the image centre close enough to it for a sample?"""
    return math.hypot(dx_px, dy_px) <= CENTRED_FRACTION * image_w_px / 2
