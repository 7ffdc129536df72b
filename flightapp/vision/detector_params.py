"""The detector's settings: one frozen dataclass, every field documented (exposed through the
app's config as ``detector:`` overrides; ``flightapp replay --set KEY=VALUE``).

Every field has a type and bounds (``Bounds:`` in its docstring says why), checked on
construction: a bool where a number belongs, a string, a NaN or inf, or a value out of bounds
raises ``DetectorParamsError`` naming the field, the value and what was expected, so a bad
override fails at start-up and not in the air. Whole numbers for float fields become floats and
lists for pairs become tuples (YAML and JSON have no tuples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, TypeGuard


class DetectorParamsError(ValueError):
    """A detector setting that cannot be used; ``field`` lets a config name its own key."""

    def __init__(self, field_name: str, value: object, expected: str) -> None:
        super().__init__(f"DetectorParams.{field_name} = {value!r}: expected {expected}")
        self.field = field_name
        self.value = value
        self.expected = expected


def _whole(low: int, high: int) -> dict[str, Any]:
    return {"kind": "whole", "low": low, "high": high}


def _number(low: float, high: float, *, low_open: bool = False) -> dict[str, Any]:
    return {"kind": "number", "low": low, "high": high, "low_open": low_open}


def _span(low: float, high: float, *, optional: bool = False) -> dict[str, Any]:
    return {"kind": "span", "low": low, "high": high, "optional": optional}


_FLAG: dict[str, Any] = {"kind": "flag"}

DETECTOR_KINDS = ("classic", "water_model", "hybrid", "learned", "hybrid_learned")
"""``DetectorParams.kind``: which detector ``BoatDetector`` runs (docs/DETECTOR.md)."""


def _choice(options: tuple[str, ...]) -> dict[str, Any]:
    return {"kind": "choice", "options": options}


@dataclass(frozen=True)
class DetectorParams:
    """Detector settings (tuned on the benchmark's tuning seeds; see docs/DETECTOR.md). Sizes
    are in working pixels (``work_width_px`` wide) unless the name says ``full``."""

    kind: str = field(default="hybrid", metadata=_choice(DETECTOR_KINDS))
    """Which detector runs: ``hybrid`` (the default), the classic detector's answer where it finds
    the deck's paint on the boat that the water model finds, else the water model's;
    ``water_model``, the appearance-agnostic detector alone (no paint colour;
    ``flightapp/vision/water_detector.py``, its own settings: the fields below do not apply); or
    ``classic``, the paper's pipeline with the reflections as the water model and the deck's
    paint (the fields below), the flight default until 2026-12-15; ``learned``, the packaged
    network (``flightapp/vision/learned_detector.py``; the fields below do not apply);
    ``hybrid_learned``, the paint as in ``hybrid`` with the network in the water model's
    place. Bounds: one of those names
    (docs/DETECTOR.md, "An appearance-agnostic detector", has what each measures)."""
    work_width_px: int = field(default=320, metadata=_whole(32, 4096))
    """Width the frame is processed at: half of 640 quarters the work; offsets stay full-frame.
    Bounds: below 32 the smallest boat (600 full-frame px at 640) is under 2 working pixels;
    4096 is the widest camera (``camera.width_px``); frames are never upscaled."""
    blur_sigma_px: float = field(default=1.0, metadata=_number(0.0, 10.0))
    """Gaussian blur before everything else (the paper's equation 1). Bounds: 0 turns it off;
    beyond 10 px a boat tens of pixels wide is smeared into the water (and the kernel, 6 sigma
    wide, makes every frame slower)."""
    flow_max_points: int = field(default=0, metadata=_whole(0, 1000))
    """Corner points tracked by Lucas–Kanade per frame, as the paper does; 0 skips it (the
    dense change mask finds the glints; the benchmark measured no gain for 1.5 ms). Bounds: the
    neighbour test builds an N x N distance matrix: 1000 points is 8 MB and milliseconds per
    frame, 120 is what the benchmark tried."""
    flow_quality: float = field(default=0.05, metadata=_number(0.0, 1.0, low_open=True))
    """``goodFeaturesToTrack`` quality level, relative to the strongest corner. Bounds: OpenCV
    needs it > 0; above 1 no corner qualifies."""
    flow_min_distance_px: float = field(default=5.0, metadata=_number(0.0, 4096.0))
    """Bounds: a distance inside the widest working frame."""
    flow_px: float = field(default=1.0, metadata=_number(0.0, 4096.0, low_open=True))
    """A tracked point that moves this much unlike its neighbours is a reflection. Bounds: at 0
    every tracked point is a reflection; at most the widest working frame."""
    flow_win_px: int = field(default=9, metadata=_whole(3, 64))
    """Bounds: OpenCV's Lucas–Kanade needs a window of at least 3; the cost grows with its
    square, and 64 is already wider than the boat's features at the working width."""
    change_threshold: float = field(default=30.0, metadata=_number(0.0, 255.0, low_open=True))
    """Grey-level jump since the previous frame that marks a flickering (water) pixel; the
    boat's own edges moving by a pixel or two jump less than its contrast with the water.
    Bounds: at 0 sensor noise marks every pixel, the boat included; a jump between uint8 grey
    levels is at most 255."""
    change_dilate_px: int = field(default=3, metadata=_whole(0, 64))
    """Grow the flicker mask so the rims of glints fall out too. Bounds: 0 or 1 turns it off;
    a kernel wider than 64 px takes out the boat with the glints."""
    min_contrast: float = field(default=25.0, metadata=_number(0.0, 255.0))
    """The boat is at least this many grey levels brighter than the water... Bounds: uint8 grey
    levels."""
    min_ratio: float = field(default=2.0, metadata=_number(1.0, 255.0))
    """...and this many times as bright: the hull top is 3.5x the water, the deck 2.8x, sunlit
    water beside a cloud shadow only 1.8x (a ratio holds in shadow and under exposure steps).
    Bounds: brighter means a ratio of at least 1; 255 is the largest between uint8 levels."""
    max_gradient: float = field(default=60.0, metadata=_number(0.0, 255.0, low_open=True))
    """Largest 3x3 grey-level spread on the boat's surfaces: the deck's edge on the hull top is
    about 50, glints on dark water 150 or more. Bounds: at 0 no pixel is flat; a uint8 spread is
    at most 255."""
    open_px: int = field(default=5, metadata=_whole(0, 64))
    """Opening kernel: bright specks narrower than this are not the boat. Bounds: 0 or 1 turns
    it off; a 64 px kernel already erases the boat from 20 m."""
    close_px: int = field(default=5, metadata=_whole(0, 64))
    """The paper's dilation-then-erosion kernel: closes cuts along the boat's own edges.
    Bounds: 0 or 1 turns it off; wider than 64 px it joins the boat to the glints around it."""
    min_area_full_px: float = field(
        default=600.0, metadata=_number(0.0, 4096.0 * 4096.0, low_open=True)
    )
    """Smallest boat, full-frame pixels (the 7 m hull fully seen at 20 m is about 3,800 px).
    Bounds: > 0; at most the area of the largest frame (4096 x 4096)."""
    max_candidates: int = field(default=8, metadata=_whole(1, 100))
    """Contours examined per frame, largest first. Bounds: at least one; each costs several
    measurements per frame at 20 Hz, and the boat is among the largest few."""
    min_solidity: float = field(default=0.6, metadata=_number(0.0, 1.0))
    """Area over convex-hull area: a hull is convex (0.9; the cabin cuts a notch), glitter is
    ragged. Bounds: a share, 0..1."""
    max_texture: float = field(default=0.12, metadata=_number(0.0, 255.0))
    """Largest ``Candidate.texture`` (mean 3x3 spread over mean grey): painted surfaces are
    flat (0.03-0.11 measured), glitter and foam are not. Bounds: a spread of at most 255 over a
    mean grey of at least 1."""
    deck_hue_deg: tuple[float, float] | None = field(
        default=(20.0, 45.0), metadata=_span(0.0, 360.0, optional=True)
    )
    """Hue range of the deck's paint (amber: 33 degrees); None: grey only (a mono camera).
    Bounds: [low, high] degrees with 0 <= low < high <= 360."""
    deck_min_saturation: float = field(default=0.35, metadata=_number(0.0, 1.0))
    """Least saturation (0..1) of the deck's paint; the hull and glints are below 0.15.
    Bounds: saturation is 0..1."""
    deck_close_frac: float = field(default=0.15, metadata=_number(0.0, 1.0))
    """Closing kernel over the deck's marking, as a share of the hull's width. Bounds: a share;
    a kernel wider than the hull is meaningless."""
    deck_min_area_frac: float = field(default=0.05, metadata=_number(0.0, 1.0))
    """Least painted area, as a share of the hull's (the whole deck is about a third). Bounds:
    a share, 0..1."""
    deck_grow_frac: float = field(default=0.15, metadata=_number(0.0, 1.0))
    """Look for the deck this share of the hull's size beyond its contour. Bounds: up to one
    hull size; more scans the whole frame around a small boat."""
    grey_only_at_border: bool = field(default=True, metadata=_FLAG)
    """With colour: a candidate without the deck's paint is the boat only if it touches the
    image border (its deck may be outside); in full view the paint must show (measured: the
    grey path's false positives on open water were all away from the border). Bounds: true or
    false, not 0/1 or a string."""
    max_saturated: float = field(default=0.3, metadata=_number(0.0, 1.0))
    """Grey path: largest share of clipped pixels (glints clip; the boat has only its H).
    Bounds: a share, 0..1."""
    min_rectangularity: float = field(default=0.5, metadata=_number(0.0, 1.0))
    """Grey path: area over the minimum-area rectangle's (a hull is about 0.85). Bounds: a
    share, 0..1."""
    require_deck: bool = field(default=True, metadata=_FLAG)
    """Grey path: only a candidate with a darker deck on it is the boat. Bounds: true or false,
    not 0/1 or a string."""
    deck_aspect: tuple[float, float] = field(default=(0.7, 1.6), metadata=_span(0.0, 10.0))
    """Grey deck: its length over the hull's width (the deck is 2.6 m on a 2.4 m hull: 1.1).
    Bounds: [low, high] with 0 <= low < high <= 10 (a deck 10 times longer is a line)."""
    deck_band_frac: float = field(default=0.2, metadata=_number(0.0, 1.0, low_open=True))
    """Grey deck: half-width of the band on the hull's axis where the deck is measured, as a
    share of the hull's width (the H's legs lie outside it). Bounds: > 0 (at 0 the band is
    empty), at most the hull's width."""
    deck_gap_frac: float = field(default=0.25, metadata=_number(0.0, 1.0))
    """Grey deck: gaps along the hull allowed (the H's cross-bar and the blur around it).
    Bounds: a share of the hull's width, 0..1."""
    deck_min_frac: float = field(default=0.5, metadata=_number(0.0, 1.0))
    """Grey deck: a slice across the band is deck when this share of it is deck-dark. Bounds: a
    share, 0..1."""
    max_glint_density: float = field(default=0.004, metadata=_number(0.0, 1.0))
    """With the flow on: glint points per working pixel of area allowed inside the boat.
    Bounds: at most one point per pixel."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = _checked(f.name, getattr(self, f.name), f.metadata)
            object.__setattr__(self, f.name, value)  # frozen: normalise in place once


def _is_number(value: object) -> TypeGuard[int | float]:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False


def _in(value: float, low: float, high: float, low_open: bool = False) -> bool:
    return (low < value if low_open else low <= value) and value <= high


def _checked(name: str, value: object, bound: Any) -> object:
    """``value`` normalised (int → float, list → tuple), or ``DetectorParamsError``."""
    kind = bound["kind"]
    if kind == "choice":
        if not isinstance(value, str) or value not in bound["options"]:
            raise DetectorParamsError(name, value, "one of " + ", ".join(bound["options"]))
        return value
    if kind == "flag":
        if not isinstance(value, bool):
            raise DetectorParamsError(name, value, "true or false")
        return value
    low, high = bound["low"], bound["high"]
    if kind == "whole":
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise DetectorParamsError(name, value, f"a whole number in {low}..{high}")
        return value
    if kind == "number":
        if not _is_number(value) or not _in(value, low, high, bound["low_open"]):
            span = f"> {low:g} and <= {high:g}" if bound["low_open"] else f"in {low:g}..{high:g}"
            raise DetectorParamsError(name, value, f"a finite number {span}")
        return float(value)
    # a [low, high] pair
    if value is None and bound["optional"]:
        return None
    expected = f"[low, high] with {low:g} <= low < high <= {high:g}"
    if bound["optional"]:
        expected += ", or null"
    if not isinstance(value, tuple | list) or len(value) != 2 or not all(map(_is_number, value)):
        raise DetectorParamsError(name, value, expected)
    lo, hi = float(value[0]), float(value[1])
    if not low <= lo < hi <= high:
        raise DetectorParamsError(name, value, expected)
    return (lo, hi)
