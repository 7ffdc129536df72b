"""Rewards of the landing environment: the paper's equation (5) and a shaped variant.

The paper (eq. 4-5), with d the boat's pixel distance from the image centre::

    r = 250    if d <= 10           (landing)
        0.1    if d_t <  d_{t-1}
        0      if d_t >= d_{t-1}
        -10    if d = 1e6           (target lost)

Our success is *physical*: the vehicle's feet touch the deck inside its footprint (the world's
touchdown record). How the paper's condition maps to it: at a camera height h above the deck, a
pixel distance d is a horizontal offset of ``d·h/f`` metres (f the focal length in pixels; 320 for
the default 640 px, 90° camera). So d <= 10 px puts the deck centre within ``10·h/f`` of the point
below the camera, which is inside the deck (half-size 1.0 × 1.3 m) for every h up to
``f·1.0/10`` = 32 m: below that height, the paper's "landing" is "hovering over the deck", and a
vertical descent from there touches down on it (``tests/test_env.py`` checks both this and the
converse at the deck's edge). Our rule is stricter: the vehicle must *stay* over the deck down to
contact, through waves, wind and the boat's motion. So the 250 goes to a touchdown on the deck;
any other touchdown (hull, water) has lost the boat from view on the way down and scores as lost.
"""

from __future__ import annotations

import enum
import math

LANDING_REWARD = 250.0
PROGRESS_REWARD = 0.1
LOST_REWARD = -10.0
LOST_D_PX = 1e6
"""The paper encodes "target lost" as d = 1e6."""
PAPER_LANDING_D_PX = 10.0


class RewardKind(enum.StrEnum):
    PAPER = "paper"
    """Equation (5) exactly, with "landing" = touchdown on the deck."""
    SHAPED = "shaped"
    """A variant: eq. (5)'s landing, and instead of its 0/0.1 progress term a dense penalty on
    the offset and on jerky actions, with a larger penalty for losing the boat (so that losing
    it on purpose never pays; see ``shaped_reward``)."""


def paper_reward(d_px: float, prev_d_px: float | None, landed_on_deck: bool) -> float:
    """Equation (5). ``d_px`` is LOST_D_PX when the target is lost (or the touchdown missed)."""
    if landed_on_deck:
        return LANDING_REWARD
    if d_px >= LOST_D_PX:
        return LOST_REWARD
    if prev_d_px is not None and d_px < prev_d_px:
        return PROGRESS_REWARD
    return 0.0


SHAPED_OFFSET_WEIGHT = 0.05
"""Per step, per unit of normalised offset (the image half-width)."""
SHAPED_JERK_WEIGHT = 0.02
"""Per step, per unit change of the action (smooth commands keep the camera level)."""
SHAPED_LOST_REWARD = -50.0


def shaped_reward(
    d_px: float,
    prev_d_px: float | None,
    landed_on_deck: bool,
    half_width_px: float,
    action_change: float,
) -> float:
    """The shaped variant (behind ``EnvConfig.reward = "shaped"``)."""
    if landed_on_deck:
        return LANDING_REWARD
    if d_px >= LOST_D_PX:
        return SHAPED_LOST_REWARD
    return -SHAPED_OFFSET_WEIGHT * d_px / half_width_px - SHAPED_JERK_WEIGHT * action_change


def reward(
    kind: RewardKind,
    d_px: float,
    prev_d_px: float | None,
    landed_on_deck: bool,
    half_width_px: float,
    action_change: float,
) -> float:
    if kind == RewardKind.PAPER:
        return paper_reward(d_px, prev_d_px, landed_on_deck)
    return shaped_reward(d_px, prev_d_px, landed_on_deck, half_width_px, action_change)


def pixel_radius_m(d_px: float, height_m: float, focal_px: float) -> float:
    """Horizontal offset (m) that a pixel distance ``d_px`` means at ``height_m`` (level camera)."""
    return d_px * height_m / focal_px


def max_height_paper_condition_on_deck_m(
    focal_px: float, deck_length_m: float, deck_width_m: float, d_px: float = PAPER_LANDING_D_PX
) -> float:
    """Up to this camera height, d <= ``d_px`` implies the point below the camera is on the deck."""
    return focal_px * min(deck_length_m, deck_width_m) / 2 / d_px


def distance_px(dx_px: float, dy_px: float) -> float:
    """The paper's equation (4)."""
    return math.hypot(dx_px, dy_px)
