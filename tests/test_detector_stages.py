"""Each detector stage on synthetic images whose answer is known."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flightapp.vision import deck, flow, stages
from flightapp.vision.stages import BadFrame

AMBER = (60, 150, 225)
HULL = (212, 214, 214)
WHITE = (245, 245, 245)


def boat_image(
    centre: tuple[int, int] = (160, 120), water: int = 60, size: tuple[int, int] = (320, 240)
) -> np.ndarray:
    """Dark water with a grey hull 140x50 px along x, an amber deck 52x42 centred on it with a
    white H, and a dark cabin ahead of the deck."""
    w, h = size
    img = np.full((h, w, 3), water, np.uint8)
    cx, cy = centre
    cv2.rectangle(img, (cx - 70, cy - 25), (cx + 70, cy + 24), HULL, -1)
    cv2.rectangle(img, (cx + 30, cy - 16), (cx + 50, cy + 15), (130, 95, 60), -1)  # cabin
    cv2.rectangle(img, (cx - 26, cy - 21), (cx + 25, cy + 20), AMBER, -1)  # deck
    for y0 in (-14, 9):  # the H's legs and bar
        cv2.rectangle(img, (cx - 15, cy + y0), (cx + 14, cy + y0 + 4), WHITE, -1)
    cv2.rectangle(img, (cx - 2, cy - 10), (cx + 1, cy + 9), WHITE, -1)
    return img


# -- grey, blur ---------------------------------------------------------------------------------
def test_to_grey_downscales_and_reports_the_scale() -> None:
    g = stages.to_grey(np.zeros((480, 640, 3), np.uint8), 320)
    assert (
        g.grey.shape == (240, 320) and g.scale == 2.0 and (g.full_w_px, g.full_h_px) == (640, 480)
    )
    small = stages.to_grey(np.zeros((120, 160), np.uint8), 320)
    assert small.grey.shape == (120, 160) and small.scale == 1.0, "never upscaled"


@pytest.mark.parametrize(
    ("image", "says"),
    [
        (np.zeros((48, 64, 3), np.float32), "uint8"),
        (np.zeros((48, 64, 2), np.uint8), "shape"),
        (np.zeros((0, 0, 3), np.uint8), "shape|small"),
        (np.zeros((8, 8, 3), np.uint8), "small"),
        ([[1, 2], [3, 4]], "numpy"),
    ],
)
def test_a_bad_frame_is_refused_with_the_reason(image: object, says: str) -> None:
    with pytest.raises(BadFrame, match=says):
        stages.to_grey(image, 320)  # type: ignore[arg-type]


def test_blur_smooths_and_zero_sigma_leaves_the_image() -> None:
    noise = np.random.default_rng(0).integers(0, 255, (64, 64), dtype=np.uint8)
    assert stages.blur(noise, 0.0) is noise
    assert stages.blur(noise, 1.5).std() < noise.std() / 2


# -- the water and the mask --------------------------------------------------------------------
def test_otsu_split_puts_the_threshold_between_two_surfaces() -> None:
    values = np.concatenate([np.full(600, 60), np.full(400, 200)]).astype(np.uint8)
    t, low, high = stages.otsu_split(values)
    assert (low, high) == (60.0, 200.0) and t == 130.0


def test_the_water_level_and_threshold_follow_a_ratio_of_the_water() -> None:
    img = cv2.cvtColor(boat_image(), cv2.COLOR_BGR2GRAY)
    w = stages.water_level(img, min_contrast=25, min_ratio=2.0)
    assert w.level == pytest.approx(60, abs=1) and w.threshold == pytest.approx(120, abs=2)
    dim = (img * 0.5).astype(np.uint8)  # the same scene in a cloud's shadow
    assert stages.water_level(dim, 25, 2.0).threshold == pytest.approx(w.threshold / 2, abs=13)


def test_flat_mask_keeps_painted_surfaces_and_drops_glitter() -> None:
    img = np.full((40, 80), 60, np.uint8)
    img[:, 40:] = 110  # a 50-level step (the deck's edge on the hull): flat enough
    img[5:35:4, 5:35:4] = 250  # glints on water: not flat
    flat = stages.flat_mask(stages.gradient(img), 60) > 0
    assert flat[20, 60] and flat[20, 40] and flat[20, 38]
    assert not flat[9, 9] and not flat[10, 10]


def test_opening_removes_specks_and_closing_mends_cuts() -> None:
    m = np.zeros((40, 40), np.uint8)
    m[5:35, 5:18] = m[5:35, 20:35] = 255  # a block cut by a 2-px gap
    m[2, 38] = 255  # a speck
    closed = stages.dilate_erode(m, 5)
    assert closed[20, 18] == 255 and closed[20, 19] == 255
    assert stages.open_mask(m, 3)[2, 38] == 0 and stages.open_mask(m, 3)[20, 10] == 255


def test_roi_mask_is_a_disc_around_the_centre() -> None:
    m = stages.roi_mask((100, 100), (30.0, 60.0), 10)
    assert m[60, 30] == 255 and m[60, 39] == 255 and m[60, 42] == 0 and m.sum() // 255 > 300


# -- changes since the previous frame ------------------------------------------------------------
def test_the_change_mask_finds_flicker_and_ignores_an_exposure_step() -> None:
    rng = np.random.default_rng(1)
    prev = rng.integers(40, 80, (60, 80), dtype=np.uint8)
    cur = cv2.convertScaleAbs(prev, alpha=1.3)  # the whole frame 30 % brighter
    gain = flow.gain_ratio(prev, cur)
    assert gain == pytest.approx(1.3, abs=0.05)
    assert not flow.change_mask(prev, cur, 30, gain).any()
    cur[10:13, 20:23] = 250  # a glint appears
    changed = flow.change_mask(prev, cur, 30, gain)
    assert changed[11, 21] and changed.sum() // 255 == 9
    assert flow.mask_centroid(changed) == pytest.approx((21.0, 11.0))
    assert flow.mask_centroid(np.zeros((4, 4), np.uint8)) is None


def test_lucas_kanade_marks_the_points_that_move_unlike_their_neighbours() -> None:
    prev = np.full((120, 160), 50, np.uint8)
    for x in range(20, 140, 30):  # static corners (a boat, the camera hovering)
        cv2.rectangle(prev, (x, 20), (x + 10, 30), 200, -1)
    cur = prev.copy()
    for i, (mx, my) in enumerate([(4, 0), (-4, 0), (0, 4), (0, -4), (3, 3), (-3, -3)]):
        x, y = 40 + 18 * i, 85  # glints, each moving its own way
        cv2.rectangle(prev, (x, y), (x + 1, y + 1), 255, -1)
        cv2.rectangle(cur, (x + mx, y + my), (x + mx + 1, y + my + 1), 255, -1)
    f = flow.glint_flow(
        prev, cur, max_points=50, quality=0.05, min_distance_px=3, flow_px=1.0, win_px=9
    )
    static = f.prev_pts[:, 1] < 40
    assert static.sum() >= 8 and not f.changed[static].any()
    assert (~static).sum() == 6 and f.changed[~static].all()
    c = flow.centroid(f.glint_pts)
    assert c == pytest.approx((86.0, 86.0), abs=1.0)


def test_a_blob_moving_as_one_is_not_a_reflection() -> None:
    """Corners that move together (a boat under way) agree with their neighbours."""
    prev = np.full((120, 160), 50, np.uint8)
    cur = prev.copy()
    cv2.rectangle(prev, (60, 50), (90, 70), 210, -1)
    cv2.rectangle(cur, (65, 50), (95, 70), 210, -1)
    f = flow.glint_flow(
        prev, cur, max_points=50, quality=0.05, min_distance_px=3, flow_px=1.0, win_px=9
    )
    assert len(f.prev_pts) >= 4 and not f.changed.any()


def test_no_corners_give_an_empty_flow() -> None:
    flat = np.full((40, 40), 90, np.uint8)
    f = flow.glint_flow(
        flat, flat, max_points=10, quality=0.1, min_distance_px=3, flow_px=1, win_px=9
    )
    assert len(f.prev_pts) == 0 and flow.centroid(f.glint_pts) is None


# -- contours and centres ------------------------------------------------------------------------
def test_a_painted_block_is_a_solid_flat_rectangular_candidate() -> None:
    grey = np.full((100, 140), 60, np.uint8)
    grey[30:70, 20:120] = 210
    grey[5:15, 125:135] = 255  # a clipped glint, too small
    bright = stages.bright_mask(grey, 120)
    c = stages.candidates(bright, bright, grey, stages.gradient(grey), min_area_px=200)
    assert len(c) == 1
    (cand,) = c
    assert cand.area_px == pytest.approx(99 * 39, rel=0.02)
    assert cand.solidity > 0.98 and cand.rectangularity > 0.98 and cand.fill > 0.98
    assert cand.texture < 0.01 and cand.saturated == 0 and not cand.touches_border


def test_the_rectangle_centre_of_a_hull_is_its_middle_unlike_its_area_centroid() -> None:
    hull = np.array([[0, 0], [80, 0], [100, 20], [80, 40], [0, 40]], np.int32).reshape(-1, 1, 2)
    assert stages.rect_centre(hull) == pytest.approx((50.0, 20.0), abs=0.5)
    assert stages.moments_centre(hull)[0] < 47, "the pointed bow pulls the area centroid"


def test_longest_run_bridges_short_gaps() -> None:
    flags = np.array([0, 1, 1, 0, 1, 1, 1, 0, 0, 0, 0, 1], bool)
    assert deck.longest_run(flags, max_gap=1) == (1, 6)
    assert deck.longest_run(flags, max_gap=0) == (4, 6)
    assert deck.longest_run(np.zeros(3, bool), 1) is None


def _hull(img: np.ndarray) -> stages.Candidate:
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    bright = stages.bright_mask(grey, 120)
    cleaned = stages.dilate_erode(bright, 5)
    return stages.candidates(cleaned, bright, grey, stages.gradient(grey), 100)[0]


def test_the_deck_is_found_by_its_paint_at_the_right_centre() -> None:
    img = boat_image(centre=(150, 130))
    d = deck.colour_deck(
        img, _hull(img), 1.0, hue_deg=(20, 45), min_saturation=0.35, grow_frac=0.15,
        close_frac=0.15, min_area_frac=0.05,
    )  # fmt: skip
    assert d is not None
    assert d.centre == pytest.approx((149.5, 129.5), abs=0.6)  # pixel indices, the deck's middle
    assert d.area_px == pytest.approx(51 * 41, rel=0.1)


def test_a_grey_hull_has_no_painted_deck() -> None:
    img = boat_image()
    img[:] = cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    d = deck.colour_deck(
        img, _hull(img), 1.0, hue_deg=(20, 45), min_saturation=0.35, grow_frac=0.15,
        close_frac=0.15, min_area_frac=0.05,
    )  # fmt: skip
    assert d is None


def test_the_deck_is_found_in_grey_as_the_darker_surface_on_the_hull() -> None:
    img = boat_image(centre=(150, 130))
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    bright = stages.bright_mask(grey, 120)
    flat = cv2.bitwise_and(bright, stages.flat_mask(stages.gradient(grey), 60))
    d = deck.deck_centre(
        grey, flat, bright, _hull(img), grow_frac=0.15, band_frac=0.2, gap_frac=0.25,
        min_deck_frac=0.5,
    )  # fmt: skip
    assert d is not None
    assert d.centre == pytest.approx((149.5, 129.5), abs=1.5)
    assert abs(d.axis[0]) > 0.99, "the hull lies along x"
