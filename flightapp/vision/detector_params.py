"""The detector's settings: one frozen dataclass, every field documented (exposed through the
app's config as ``detector:`` overrides; ``flightapp replay --set KEY=VALUE``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DetectorParams:
    """Detector settings (tuned on the benchmark's tuning seeds; see docs/DETECTOR.md). Sizes
    are in working pixels (``work_width_px`` wide) unless the name says ``full``."""

    work_width_px: int = 320
    """Width the frame is processed at: half of 640 quarters the work; offsets stay full-frame."""
    blur_sigma_px: float = 1.0
    """Gaussian blur before everything else (the paper's equation 1)."""
    flow_max_points: int = 0
    """Corner points tracked by Lucas–Kanade per frame, as the paper does; 0 skips it (the
    dense change mask finds the glints; the benchmark measured no gain for 1.5 ms)."""
    flow_quality: float = 0.05
    """``goodFeaturesToTrack`` quality level, relative to the strongest corner."""
    flow_min_distance_px: float = 5.0
    flow_px: float = 1.0
    """A tracked point that moves this much unlike its neighbours is a reflection."""
    flow_win_px: int = 9
    change_threshold: float = 30.0
    """Grey-level jump since the previous frame that marks a flickering (water) pixel; the
    boat's own edges moving by a pixel or two jump less than its contrast with the water."""
    change_dilate_px: int = 3
    """Grow the flicker mask so the rims of glints fall out too."""
    min_contrast: float = 25.0
    """The boat is at least this many grey levels brighter than the water..."""
    min_ratio: float = 2.0
    """...and this many times as bright: the hull top is 3.5x the water, the deck 2.8x, sunlit
    water beside a cloud shadow only 1.8x (a ratio holds in shadow and under exposure steps)."""
    max_gradient: float = 60.0
    """Largest 3x3 grey-level spread on the boat's surfaces: the deck's edge on the hull top is
    about 50, glints on dark water 150 or more."""
    open_px: int = 5
    """Opening kernel: bright specks narrower than this are not the boat."""
    close_px: int = 5
    """The paper's dilation-then-erosion kernel: closes cuts along the boat's own edges."""
    min_area_full_px: float = 600.0
    """Smallest boat, full-frame pixels (the 7 m hull fully seen at 20 m is about 3,800 px)."""
    max_candidates: int = 8
    """Contours examined per frame, largest first."""
    min_solidity: float = 0.6
    """Area over convex-hull area: a hull is convex (0.9; the cabin cuts a notch), glitter is
    ragged."""
    max_texture: float = 0.12
    """Largest ``Candidate.texture`` (mean 3x3 spread over mean grey): painted surfaces are
    flat (0.03-0.11 measured), glitter and foam are not."""
    deck_hue_deg: tuple[float, float] | None = (20.0, 45.0)
    """Hue range of the deck's paint (amber: 33 degrees); None: grey only (a mono camera)."""
    deck_min_saturation: float = 0.35
    """Least saturation (0..1) of the deck's paint; the hull and glints are below 0.15."""
    deck_close_frac: float = 0.15
    """Closing kernel over the deck's marking, as a share of the hull's width."""
    deck_min_area_frac: float = 0.05
    """Least painted area, as a share of the hull's (the whole deck is about a third)."""
    deck_grow_frac: float = 0.15
    """Look for the deck this share of the hull's size beyond its contour."""
    grey_only_at_border: bool = True
    """With colour: a candidate without the deck's paint is the boat only if it touches the
    image border (its deck may be outside); in full view the paint must show (measured: the
    grey path's false positives on open water were all away from the border)."""
    max_saturated: float = 0.3
    """Grey path: largest share of clipped pixels (glints clip; the boat has only its H)."""
    min_rectangularity: float = 0.5
    """Grey path: area over the minimum-area rectangle's (a hull is about 0.85)."""
    require_deck: bool = True
    """Grey path: only a candidate with a darker deck on it is the boat."""
    deck_aspect: tuple[float, float] = (0.7, 1.6)
    """Grey deck: its length over the hull's width (the deck is 2.6 m on a 2.4 m hull: 1.1)."""
    deck_band_frac: float = 0.2
    """Grey deck: half-width of the band on the hull's axis where the deck is measured, as a
    share of the hull's width (the H's legs lie outside it)."""
    deck_gap_frac: float = 0.25
    """Grey deck: gaps along the hull allowed (the H's cross-bar and the blur around it)."""
    deck_min_frac: float = 0.5
    """Grey deck: a slice across the band is deck when this share of it is deck-dark."""
    max_glint_density: float = 0.004
    """With the flow on: glint points per working pixel of area allowed inside the boat."""

    def __post_init__(self) -> None:
        for name in ("work_width_px", "flow_win_px", "min_area_full_px", "max_candidates"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DetectorParams.{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("min_solidity", "deck_min_saturation", "max_saturated", "deck_min_frac"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(
                    f"DetectorParams.{name}: must be in 0..1, got {getattr(self, name)!r}"
                )
        if (
            self.deck_hue_deg is not None
            and not 0 <= self.deck_hue_deg[0] < self.deck_hue_deg[1] <= 360
        ):
            raise ValueError(
                f"DetectorParams.deck_hue_deg: {self.deck_hue_deg!r} is not a hue range"
            )
