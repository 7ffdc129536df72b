"""The stub's camera renderer against geometry worked out from the camera model, and against the
properties of sun glints that the paper's detector relies on (they move and flicker)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import cast

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from sitl_stub import render_boat
from sitl_stub.boat import BoatMotion, BoatParams, BoatPose, boat_to_ned, deck_outline, initial_boat
from sitl_stub.camera_model import CameraParams, camera_pose, project
from sitl_stub.render import FrameInputs, Renderer, RenderParams, frame_inputs, ground_truth
from sitl_stub.vehicle import initial_vehicle
from sitl_stub.world import World, WorldParams

Image = NDArray[np.uint8]
CAM = CameraParams()
BOAT = BoatParams(sea_state=0)
FAR_BOAT = BoatPose(500.0, 500.0, 0.0, 0.0, 0.0, 0.0, np.zeros(3))
BOAT_COLOURS = (
    render_boat.HULL_TOP,
    render_boat.HULL_SIDE,
    render_boat.DECK,
    render_boat.DECK_MARK,
    render_boat.CABIN_TOP,
    render_boat.CABIN_SIDE,
)


def make_world(
    height_above_deck_m: float,
    *,
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
    yaw_deg: float = 0.0,
    boat_ne_m: tuple[float, float] = (0.0, 0.0),
    boat_heading_deg: float = 0.0,
    boat: BoatParams = BOAT,
    camera: CameraParams = CAM,
) -> World:
    """A world with the vehicle hovering at a height above the deck with a given attitude."""
    params = WorldParams(boat=boat, camera=camera)
    alt = boat.deck_height_m + height_above_deck_m
    vehicle = initial_vehicle((0.0, 0.0, -alt), math.radians(yaw_deg))
    vehicle = replace(
        vehicle,
        roll_rad=np.asarray(math.radians(roll_deg)),
        pitch_rad=np.asarray(math.radians(pitch_deg)),
    )
    state = initial_boat(boat, boat_ne_m[0], boat_ne_m[1], math.radians(boat_heading_deg))
    return World(params, vehicle, state)


def clean_render(world: World, seed: int = 0) -> Image:
    cam = world.params.camera
    return Renderer(cam, world.params.boat, RenderParams.clean(), seed).render(frame_inputs(world))


def colour_mask(img: Image, colour: tuple[float, float, float], tol: float = 40.0) -> Image:
    diff = np.abs(img.astype(np.int16) - np.array(colour, np.int16)).max(axis=-1)
    out: Image = (diff <= tol).astype(np.uint8)
    return out


def boat_mask(img: Image) -> Image:
    out = np.zeros(img.shape[:2], np.uint8)
    for colour in BOAT_COLOURS:
        out |= colour_mask(img, colour, tol=12.0)
    return out


def deck_contour(img: Image) -> NDArray[np.int32]:
    """Outer contour of the amber deck (the white H inside it is a hole, so it is filled in)."""
    contours, _ = cv2.findContours(
        colour_mask(img, render_boat.DECK), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
    )
    assert contours, "no deck in the image"
    return cast(NDArray[np.int32], max(contours, key=cv2.contourArea))


def centroid_px(mask: Image) -> tuple[float, float]:
    """Area centroid in camera_model's convention: pixel i covers [i, i + 1)."""
    v, u = np.nonzero(mask)
    return float(u.mean() + 0.5), float(v.mean() + 0.5)


def diagonals_meet(contour: NDArray[np.int32]) -> tuple[float, float]:
    """Where the diagonals of the imaged deck quadrilateral cross."""
    quad = cv2.approxPolyDP(contour, 0.02 * cv2.arcLength(contour, True), True)[:, 0, :]
    assert len(quad) == 4, f"deck outline is not a quadrilateral: {len(quad)} corners"
    p = quad.astype(np.float64) + 0.5
    d1, d2, r = p[2] - p[0], p[3] - p[1], p[1] - p[0]

    def cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
        return float(a[0] * b[1] - a[1] * b[0])

    x = p[0] + cross(r, d2) / cross(d1, d2) * d1
    return float(x[0]), float(x[1])


def water_inputs(
    t_s: float, wind_m_s: float, alt_m: float = 10.0, north_m: float = 0.0, east_m: float = 0.0
) -> FrameInputs:
    pose = camera_pose(np.array([north_m, east_m, -alt_m]), 0.0, 0.0, 0.0)
    return FrameInputs(t_s, pose, FAR_BOAT, wind_m_s)


def grey(img: Image) -> Image:
    return cast(Image, cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))


# -- geometry ---------------------------------------------------------------------------------

POSES = [  # height above deck, roll, pitch, yaw, boat heading relative to the vehicle (degrees),
    # and the boat's offset (north, east; m) from where the optical axis meets the deck plane.
    # Off-centre boats have their stern towards the nadir: the other way round, the cabin's
    # parallax hides part of the deck (as it should), and the deck is no longer a quadrilateral.
    (2.0, 0.0, 0.0, 0.0, 90.0, (0.2, -0.3)),
    (2.0, 10.0, 0.0, 30.0, 90.0, (-0.2, 0.1)),
    (2.0, 0.0, -10.0, -45.0, 95.0, (0.1, 0.2)),
    (5.0, 20.0, 0.0, 45.0, 10.0, (1.0, -1.5)),
    (5.0, 0.0, 20.0, -60.0, 200.0, (-1.0, 1.0)),
    (10.0, -10.0, 10.0, 90.0, 33.0, (3.0, 2.0)),
    (10.0, 0.0, 0.0, 170.0, 60.0, (-3.0, -4.0)),
    (20.0, 20.0, -10.0, 180.0, -70.0, (5.0, -6.0)),
    (20.0, 0.0, 0.0, 0.0, 180.0, (-7.0, 9.0)),
]


@pytest.mark.parametrize(("height", "roll", "pitch", "yaw", "heading", "offset"), POSES)
def test_the_imaged_deck_centre_is_the_ground_truth_centre(
    height: float,
    roll: float,
    pitch: float,
    yaw: float,
    heading: float,
    offset: tuple[float, float],
) -> None:
    # Put the boat near where the optical axis meets the deck plane, so the deck is in view.
    probe = make_world(height, roll_deg=roll, pitch_deg=pitch, yaw_deg=yaw)
    axis = probe.camera_pose().cam_to_ned[:, 2]
    reach = height * axis[:2] / axis[2] + np.array(offset)
    world = make_world(
        height,
        roll_deg=roll,
        pitch_deg=pitch,
        yaw_deg=yaw,
        boat_ne_m=(float(reach[0]), float(reach[1])),
        boat_heading_deg=yaw + heading,
    )
    truth = ground_truth(CAM, BOAT, frame_inputs(world))
    corners, _ = project(
        CAM,
        world.camera_pose(),
        boat_to_ned(world.boat_pose(), deck_outline(BOAT), BOAT.deck_height_m),
    )
    assert np.all((corners > 1) & (corners < [CAM.width_px - 1, CAM.height_px - 1])), "deck cut"
    assert truth.in_view and truth.height_above_deck_m == pytest.approx(height)
    assert math.dist(truth.centre_px, (CAM.cx, CAM.cy)) > 15  # off-centre: a real check

    img = clean_render(world)
    contour = deck_contour(img)
    # A projective map keeps incidence, so the diagonals of the imaged deck meet at the image of
    # the deck centre at any tilt; the area centroid does not (perspective shifts it), except
    # with a level camera over a level deck, where the map is a similarity.
    meet = diagonals_meet(contour)
    assert math.dist(meet, truth.centre_px) < 2.0, (meet, truth.centre_px)
    if roll == pitch == 0.0:
        filled = np.zeros(img.shape[:2], np.uint8)
        cv2.drawContours(filled, [contour], -1, 1, thickness=cv2.FILLED)
        assert math.dist(centroid_px(filled), truth.centre_px) < 2.0


def test_boat_ahead_is_above_centre_and_boat_east_is_right() -> None:
    ahead = ground_truth(CAM, BOAT, frame_inputs(make_world(10.0, boat_ne_m=(4.0, 0.0))))
    east = ground_truth(CAM, BOAT, frame_inputs(make_world(10.0, boat_ne_m=(0.0, 4.0))))
    assert ahead.dy_px < -50 and abs(ahead.dx_px) < 1
    assert east.dx_px > 50 and abs(east.dy_px) < 1
    facing_east = make_world(10.0, yaw_deg=90.0, boat_ne_m=(0.0, 4.0))
    truth = ground_truth(CAM, BOAT, frame_inputs(facing_east))
    assert truth.dy_px < -50 and abs(truth.dx_px) < 1
    # And the renderer draws it there.
    u, v = centroid_px(boat_mask(clean_render(facing_east)))
    assert v - CAM.cy < -50 and abs(u - CAM.cx) < 15


def test_boat_far_outside_the_footprint_is_not_drawn() -> None:
    world = make_world(10.0, boat_ne_m=(60.0, -40.0))
    truth = ground_truth(CAM, BOAT, frame_inputs(world))
    assert not truth.in_view and truth.visible_fraction == 0.0
    assert boat_mask(clean_render(world)).sum() == 0


def test_boat_half_off_the_edge_is_cut_at_the_border() -> None:
    height = 10.0
    half_width_m = height * CAM.width_px / 2 / CAM.focal_px  # footprint at deck height
    world = make_world(height, boat_ne_m=(0.0, half_width_m), boat_heading_deg=90.0)
    truth = ground_truth(CAM, BOAT, frame_inputs(world))
    assert 0.35 < truth.visible_fraction < 0.65
    mask = boat_mask(clean_render(world))
    assert mask[:, -1].sum() > 20, "the hull should run into the right border"
    full = render_boat.polygon_area(truth.outline_px)
    assert mask.sum() == pytest.approx(truth.visible_fraction * full, rel=0.1)


def test_boat_seen_from_half_the_height_covers_four_times_the_pixels() -> None:
    near = boat_mask(clean_render(make_world(5.0, boat_heading_deg=30.0))).sum()
    far = boat_mask(clean_render(make_world(10.0, boat_heading_deg=30.0))).sum()
    assert near / far == pytest.approx((10.0 / 5.0) ** 2, rel=0.15)


def test_low_tilted_camera_with_the_hull_behind_it_renders_a_bounded_polygon() -> None:
    # Nose-down 35 degrees, 0.5 m above the deck: the stern is behind the image plane.
    world = make_world(0.5, pitch_deg=-35.0, boat_ne_m=(0.5, 0.0))
    truth = ground_truth(CAM, BOAT, frame_inputs(world))
    assert 0.0 < truth.visible_fraction <= 1.0
    img = clean_render(world)
    assert img.shape == (480, 640, 3)
    assert boat_mask(img).mean() > 0.3  # the deck fills much of the view, drawn without folding


def test_camera_on_the_deck_or_in_the_water_still_renders() -> None:
    on_deck = make_world(0.0)  # the vehicle has landed: its camera is at deck height
    assert clean_render(on_deck).shape == (480, 640, 3)
    params = WorldParams(boat=BOAT)
    far = initial_boat(BOAT, 300.0, 0.0, 0.0)
    ditched = World(params, initial_vehicle((20.0, 20.0, 0.0)), far)  # away from the pad
    assert ditched.camera_pose().pos_m[2] == 0.0  # sitting on the water
    img = Renderer(CAM, BOAT, RenderParams(), 0).render(frame_inputs(ditched))
    assert img.shape == (480, 640, 3)


def test_launch_pad_is_drawn_only_when_asked() -> None:
    world = make_world(5.0, boat_ne_m=(60.0, 0.0))  # the vehicle is over the pad at home
    inputs = frame_inputs(world)
    shown = Renderer(CAM, BOAT, RenderParams.clean(show_pad=True), 0).render(inputs)
    hidden = Renderer(CAM, BOAT, RenderParams.clean(), 0).render(inputs)
    assert colour_mask(shown, render_boat.PAD_TOP, tol=8).sum() > 1000
    assert colour_mask(hidden, render_boat.PAD_TOP, tol=8).sum() == 0


def test_near_plane_clipping_keeps_only_the_part_in_front() -> None:
    tri = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]])
    clipped = render_boat.clip_near(tri, 0.1)
    assert len(clipped) == 4 and np.all(clipped[:, 2] >= 0.1 - 1e-12)
    square = np.array([[-1.0, 0.0], [1.0, 0.0], [1.0, 2.0], [-1.0, 2.0]])
    assert render_boat.polygon_area(render_boat.clip_to_rect(square, 5.0, 5.0)) == 2.0


def test_moving_boat_leaves_a_foam_wake_and_a_still_one_does_not() -> None:
    def brightness_behind(speed_m_s: float) -> float:
        boat = BoatParams(sea_state=0, motion=BoatMotion.STRAIGHT, speed_m_s=speed_m_s)
        world = make_world(15.0, boat_ne_m=(6.0, 0.0), boat=boat)  # heading north: wake south
        img = grey(clean_render(world))
        u, v = ground_truth(CAM, boat, frame_inputs(world)).centre_px
        return float(img[int(v) + 80 : int(v) + 140, int(u) - 10 : int(u) + 10].mean())

    assert brightness_behind(4.0) > brightness_behind(0.0) + 15


# -- glints -----------------------------------------------------------------------------------


def test_glints_move_and_flicker_between_frames() -> None:
    renderer = Renderer(CAM, BOAT, RenderParams(noise=False, lighting=False), seed=1)
    a, b = (grey(renderer.render(water_inputs(t, wind_m_s=6.0))) for t in (0.0, 1 / 30))
    bright_a, bright_b = a > 200, b > 200
    assert bright_a.sum() > 500
    changed = np.logical_xor(bright_a, bright_b).sum() / np.logical_or(bright_a, bright_b).sum()
    assert changed > 0.1, "glints should not be frozen"

    corners = cv2.goodFeaturesToTrack(a, maxCorners=300, qualityLevel=0.05, minDistance=5)
    assert corners is not None and len(corners) > 50
    moved, status, _ = cv2.calcOpticalFlowPyrLK(a, b, corners, None)
    tracked = status[:, 0] == 1
    motion = np.linalg.norm((moved - corners)[:, 0, :], axis=-1)[tracked]
    assert tracked.sum() > 20 and (motion > 0.2).sum() > 10


def test_water_texture_is_locked_to_the_world() -> None:
    # The camera moves 0.3 m east at the same instant: the sea shifts f·0.3/h pixels left.
    renderer = Renderer(CAM, BOAT, RenderParams(noise=False, lighting=False), seed=2)
    a = grey(renderer.render(water_inputs(1.0, 6.0, alt_m=10.0))).astype(np.float32)
    b = grey(renderer.render(water_inputs(1.0, 6.0, alt_m=10.0, east_m=0.3))).astype(np.float32)
    (dx, dy), _ = cv2.phaseCorrelate(a, b)
    assert dx == pytest.approx(-CAM.focal_px * 0.3 / 10.0, abs=0.5) and abs(dy) < 0.5


def test_stronger_wind_spreads_more_glints_cox_munk() -> None:
    def glint_pixels(wind_m_s: float) -> float:
        renderer = Renderer(CAM, BOAT, RenderParams(noise=False, lighting=False), seed=3)
        frames = [grey(renderer.render(water_inputs(k / 30, wind_m_s))) for k in range(3)]
        return float(np.mean([(f > 200).sum() for f in frames]))

    counts = [glint_pixels(u) for u in (2.0, 6.0, 12.0)]
    assert counts[0] < counts[1] < counts[2], counts


def test_glints_off_leaves_no_bright_water_and_clouds_shade_the_sun() -> None:
    dull = Renderer(CAM, BOAT, RenderParams.clean(), seed=4).render(water_inputs(0.0, 6.0))
    assert (grey(dull) > 200).sum() == 0
    sunny = Renderer(CAM, BOAT, RenderParams(noise=False, lighting=False), seed=4)
    cloudy = Renderer(CAM, BOAT, RenderParams(noise=False, cloud_cover=1.0), seed=4)
    inputs = water_inputs(0.0, 6.0)
    assert (grey(cloudy.render(inputs)) > 200).sum() < 0.05 * (
        grey(sunny.render(inputs)) > 200
    ).sum()


# -- determinism, shapes, parameters ----------------------------------------------------------


def test_same_seed_and_inputs_give_identical_frames_and_another_seed_does_not() -> None:
    world = make_world(8.0, boat_ne_m=(2.0, 1.0), boat=BoatParams(sea_state=3))
    seq = [replace(frame_inputs(world), t_s=k / 30) for k in range(3)]
    params = RenderParams(jpeg_quality=80, blur_px=0.7)

    def frames(seed: int) -> list[Image]:
        renderer = Renderer(CAM, world.params.boat, params, seed)
        return [renderer.render(i) for i in seq]

    first, again, other = frames(7), frames(7), frames(8)
    assert all(np.array_equal(x, y) for x, y in zip(first, again, strict=True))
    assert not np.array_equal(first[0], other[0])


def test_default_frame_is_640x480_bgr_uint8_and_a_small_camera_works() -> None:
    img = Renderer(CAM, BOAT, RenderParams(), 0).render(frame_inputs(make_world(6.0)))
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    small_cam = CameraParams(width_px=320, height_px=240)
    world = make_world(6.0, camera=small_cam, boat_ne_m=(1.0, 1.0))
    small = clean_render(world)
    assert small.shape == (240, 320, 3) and small.dtype == np.uint8
    truth = ground_truth(small_cam, BOAT, frame_inputs(world))
    assert math.dist(diagonals_meet(deck_contour(small)), truth.centre_px) < 2.0


def test_render_params_reject_nonsense_naming_the_field() -> None:
    with pytest.raises(ValueError, match="noise_sigma"):
        RenderParams(noise_sigma=-1.0)
    with pytest.raises(ValueError, match="jpeg_quality"):
        RenderParams(jpeg_quality=0)
    with pytest.raises(ValueError, match="glint_tolerance"):
        RenderParams(glint_tolerance=float("nan"))
