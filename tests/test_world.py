"""The shared world against physics and geometry we can work out by hand."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sitl_stub import boat as boat_mod
from sitl_stub.boat import BoatMotion, BoatParams, initial_boat
from sitl_stub.camera_model import (
    CameraParams,
    camera_pose,
    ground_homography,
    pixel_rays_ned,
    project,
)
from sitl_stub.scenario import ScenarioError, build_world, load_scenario
from sitl_stub.vehicle import VehicleParams, initial_vehicle, step_vehicle
from sitl_stub.wind import WindParams
from sitl_stub.world import Contact, World, WorldParams

DT = 0.01


def fly(
    world: World,
    seconds: float,
    vel: tuple[float, float, float],
    *,
    motors: bool = True,
    yaw: float | None = None,
) -> None:
    for _ in range(round(seconds / DT)):
        world.step(DT, np.array(vel), yaw, motors)


def airborne_world(alt_m: float = 10.0, **kw: object) -> World:
    params = WorldParams(**kw)  # type: ignore[arg-type]
    far_boat = initial_boat(params.boat, 200.0, 200.0, 0.0)
    return World(params, initial_vehicle((0.0, 0.0, -alt_m)), far_boat)


def test_velocity_follows_the_command_with_a_first_order_lag() -> None:
    w = airborne_world()
    fly(w, 3.0, (2.0, 0.0, 0.0))
    # x(t) = v (t - tau (1 - e^{-t/tau})) ~ 2 (3 - 0.25) = 5.5 m (docs/FACTS.md measured 5.46 m).
    assert w.vehicle.pos_m[0] == pytest.approx(5.5, abs=0.15)
    assert w.vehicle.vel_m_s[0] == pytest.approx(2.0, abs=0.02)
    assert abs(w.vehicle.pos_m[1]) < 1e-6


def test_accelerating_north_pitches_nose_down_and_east_rolls_right() -> None:
    p = VehicleParams()
    s0 = initial_vehicle((0, 0, -10))
    north = step_vehicle(p, s0, np.array([3.0, 0, 0]), None, np.zeros(3), DT)
    east = step_vehicle(p, s0, np.array([0, 3.0, 0]), None, np.zeros(3), DT)
    assert north.pitch_rad < -0.1 and abs(north.roll_rad) < 1e-9
    assert east.roll_rad > 0.1 and abs(east.pitch_rad) < 1e-9
    # Facing east, an eastward push is "forward": pitch, not roll.
    facing_east = replace(s0, yaw_rad=np.asarray(math.pi / 2))
    fwd = step_vehicle(p, facing_east, np.array([0, 3.0, 0]), None, np.zeros(3), DT)
    assert fwd.pitch_rad < -0.1 and abs(fwd.roll_rad) < 1e-6


def test_tilt_never_exceeds_the_limit_even_while_braking_a_climb() -> None:
    w = airborne_world()
    fly(w, 2.0, (0.0, 0.0, -3.0))
    fly(w, 1.0, (12.0, 12.0, 1.5))
    assert w.max_tilt_rad <= VehicleParams().max_tilt_rad + 1e-6


def test_steady_wind_costs_a_tilt_into_the_wind_but_no_drift() -> None:
    w = airborne_world(wind=WindParams(speed_m_s=6.0, from_deg=270.0))  # from the west
    fly(w, 30.0, (0.0, 0.0, 0.0))
    assert np.linalg.norm(w.vehicle.vel_m_s[:2]) < 0.05
    assert w.vehicle.roll_rad < -0.05, "leans west, into the wind"
    start = w.vehicle.pos_m.copy()
    w.inject_gust(0.0, 8.0)
    fly(w, 2.0, (0.0, 0.0, 0.0))
    assert w.vehicle.pos_m[1] - start[1] > 0.3, "a gust pushes the vehicle downwind"


def test_batched_vehicles_step_exactly_like_single_ones() -> None:
    p = VehicleParams()
    cmds = np.array([[1.0, 0, 0], [0, -2.0, 0.5], [3.0, 3.0, -1.0]])
    singles = [initial_vehicle((0, 0, -5)) for _ in cmds]
    batch = initial_vehicle((0, 0, -5))
    batch = replace(
        batch,
        pos_m=np.tile(batch.pos_m, (3, 1)),
        vel_m_s=np.zeros((3, 3)),
        yaw_rad=np.zeros(3),
        roll_rad=np.zeros(3),
        pitch_rad=np.zeros(3),
        wind_est_m_s=np.zeros((3, 3)),
        battery_frac=np.ones(3),
    )
    for _ in range(50):
        singles = [
            step_vehicle(p, s, c, 0.3, np.zeros(3), DT) for s, c in zip(singles, cmds, strict=True)
        ]
        batch = step_vehicle(p, batch, cmds, 0.3, np.zeros(3), DT)
    for i, s in enumerate(singles):
        np.testing.assert_allclose(batch.pos_m[i], s.pos_m, atol=1e-12)
        assert batch.pitch_rad[i] == pytest.approx(float(s.pitch_rad))


def test_battery_drains_faster_when_manoeuvring() -> None:
    hover, busy = airborne_world(), airborne_world()
    fly(hover, 10.0, (0, 0, 0))
    for i in range(10):
        fly(busy, 1.0, (4.0 if i % 2 else -4.0, 0, 0))
    assert 0.0 < 1.0 - float(hover.vehicle.battery_frac) < 1.0 - float(busy.vehicle.battery_frac)


def test_the_same_seed_gives_the_same_world_and_another_seed_does_not() -> None:
    def run(seed: int) -> np.ndarray:
        params = WorldParams(
            seed=seed,
            wind=WindParams(speed_m_s=3, gust_sigma_m_s=1.0),
            boat=BoatParams(motion=BoatMotion.RANDOM, speed_m_s=1.0, sea_state=3),
        )
        w = World(params, initial_vehicle((0, 0, -10)), initial_boat(params.boat, 5, 5, 0))
        fly(w, 5.0, (1.0, 0.5, 0.0))
        return np.r_[w.vehicle.pos_m, w.boat.north_m, w.boat.east_m, w.boat_pose().heave_m]

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.allclose(run(3), run(4))


@pytest.mark.parametrize(
    ("motion", "speed", "turn"),
    [(BoatMotion.STRAIGHT, 1.0, 0.0), (BoatMotion.CIRCLE, 2.0, 0.2)],
)
def test_boat_moves_along_its_heading(motion: BoatMotion, speed: float, turn: float) -> None:
    p = BoatParams(motion=motion, speed_m_s=speed, turn_rate_rad_s=turn)
    s = initial_boat(p, 0.0, 0.0, math.radians(45))
    rng = np.random.default_rng(0)
    for _ in range(1000):
        s = boat_mod.step_boat(p, s, DT, rng)
    if turn == 0.0:
        assert s.north_m == pytest.approx(10 * math.cos(math.radians(45)), rel=1e-6)
        assert s.east_m == pytest.approx(10 * math.sin(math.radians(45)), rel=1e-6)
    else:
        radius = speed / turn
        # On a circle: after 10 s at 0.2 rad/s the chord is 2 r sin(1) from the start.
        assert math.hypot(s.north_m, s.east_m) == pytest.approx(
            2 * radius * math.sin(1.0), rel=1e-3
        )
        assert s.heading_rad == pytest.approx(math.radians(45) + 2.0, abs=1e-6)


def test_a_speed_profile_is_followed_at_the_acceleration_limit_and_reached() -> None:
    """From 1 m/s the helmsman aims at 3 m/s from t = 2 s and at 0.5 m/s from t = 20 s: the
    speed holds, then climbs at 0.3 m/s² exactly, holds 3 m/s, falls at 0.3 m/s² to 0.5; the
    distance sailed is the integral of that speed."""
    p = BoatParams(
        motion=BoatMotion.STRAIGHT,
        speed_m_s=1.0,
        speed_profile=((2.0, 3.0), (20.0, 0.5)),
        accel_m_s2=0.3,
    )
    s = initial_boat(p, 0.0, 0.0, 0.0)
    rng = np.random.default_rng(0)
    speeds = [s.speed_m_s]
    for k in range(4000):  # 40 s
        s = boat_mod.step_boat(p, s, DT, rng, k * DT)
        speeds.append(s.speed_m_s)
    v = np.array(speeds)
    accel = np.diff(v) / DT
    assert np.all(np.abs(accel) <= 0.3 + 1e-9)
    assert v.min() == pytest.approx(0.5) and v.max() == pytest.approx(3.0)
    assert v[150] == pytest.approx(1.0)  # t = 1.5 s: still the start speed
    assert v[500] == pytest.approx(1.0 + 0.3 * 3.0)  # t = 5 s: 3 s into the climb
    assert v[1500] == pytest.approx(3.0) and v[-1] == pytest.approx(0.5)
    # Distance: 2 s at 1, 6.67 s climbing to 3 (13.33 m), 3 m/s to t = 20 s, 8.33 s down to
    # 0.5 (14.58 m), 0.5 m/s for the last 11.67 s.
    climb_s, fall_s = 2.0 / 0.3, 2.5 / 0.3
    expected = 2.0 + 2.0 * climb_s + 3.0 * (18.0 - climb_s) + 1.75 * fall_s
    expected += 0.5 * (20.0 - fall_s)
    assert s.north_m == pytest.approx(expected, rel=1e-6) and s.east_m == pytest.approx(0.0)


def test_a_turning_boat_that_changes_speed_keeps_its_radius() -> None:
    p = BoatParams(
        motion=BoatMotion.CIRCLE,
        speed_m_s=2.0,
        turn_rate_rad_s=0.1,  # 20 m
        speed_profile=((0.0, 1.0),),
        accel_m_s2=0.3,
    )
    s = initial_boat(p, 0.0, 0.0, 0.0)
    rng = np.random.default_rng(0)
    points = []
    for k in range(3000):
        s = boat_mod.step_boat(p, s, DT, rng, k * DT)
        points.append((s.north_m, s.east_m))
    assert s.speed_m_s == pytest.approx(1.0)
    centre = (0.0, 20.0)  # to starboard of a north-going boat
    radii = [math.hypot(n - centre[0], e - centre[1]) for n, e in points]
    assert max(radii) == pytest.approx(20.0, rel=1e-3) and min(radii) == pytest.approx(
        20.0, rel=1e-3
    )


def test_a_speed_profile_without_an_acceleration_limit_is_refused() -> None:
    with pytest.raises(ValueError, match="accel_m_s2"):
        BoatParams(motion=BoatMotion.STRAIGHT, speed_profile=((1.0, 2.0),))
    with pytest.raises(ValueError, match="speed_profile"):
        BoatParams(speed_profile=((5.0, 2.0), (1.0, 1.0)), accel_m_s2=0.3)


def test_a_drawn_speed_profile_stays_in_its_range_and_changes_by_half_of_it() -> None:
    rng = np.random.default_rng(7)
    start, profile = boat_mod.speed_profile(rng, 0.5, 3.0, 8.0, 100.0)
    assert 0.5 <= start <= 3.0 and 0.0 <= profile[0][0] < 8.0
    assert len(profile) in (12, 13)
    targets = [start] + [v for _, v in profile]
    assert all(0.5 <= v <= 3.0 for v in targets)
    for a, b in itertools.pairwise(targets):
        assert (a < 1.75) != (b < 1.75)  # each change crosses the middle of the range
    assert [t for t, _ in profile] == pytest.approx(
        [profile[0][0] + 8.0 * k for k in range(len(profile))]
    )


def test_static_boat_stays_put_and_waves_grow_with_sea_state() -> None:
    rng = np.random.default_rng(1)
    calm = boat_mod.make_wave_motion(0, rng)
    rough = boat_mod.make_wave_motion(4, rng)
    ts = np.linspace(0, 60, 600)
    calm_heave = [boat_mod.wave_offsets(calm, t)[0] for t in ts]
    rough_heave = [boat_mod.wave_offsets(rough, t)[0] for t in ts]
    assert max(map(abs, calm_heave)) == 0.0
    assert 0.1 < max(map(abs, rough_heave)) <= 0.25 * 2.5 + 1e-9
    with pytest.raises(ValueError, match="sea_state"):
        boat_mod.make_wave_motion(9, rng)


def world_over_boat(offset_ne: tuple[float, float], **boat_kw: object) -> World:
    bp = BoatParams(**boat_kw)  # type: ignore[arg-type]
    params = WorldParams(boat=bp)
    boat = initial_boat(bp, 20.0, 0.0, 0.0)
    v = initial_vehicle((20.0 + offset_ne[0], offset_ne[1], -6.0))
    return World(params, v, boat)


def test_descending_onto_the_deck_records_a_touchdown_where_it_happened() -> None:
    w = world_over_boat((0.5, -0.3))
    fly(w, 10.0, (0.0, 0.0, 1.0))
    assert w.contact == Contact.BOAT
    td = w.touchdowns[-1]
    assert td.on_deck
    assert (td.deck_x_m, td.deck_y_m) == pytest.approx((0.5, -0.3), abs=0.01)
    assert td.impact_speed_m_s == pytest.approx(1.0, abs=0.05)
    deck_now = boat_mod.deck_height_at(BoatParams(), w.boat_pose(), 0.5, -0.3)
    assert w.altitude_m() == pytest.approx(deck_now, abs=1e-9), "it rests on the heaving deck"
    assert abs(deck_now - BoatParams().deck_height_m) < 0.05


def test_landing_beside_the_deck_but_on_the_hull_is_not_on_deck() -> None:
    w = world_over_boat((-2.5, 0.0))  # aft of the deck, still on the hull
    fly(w, 10.0, (0.0, 0.0, 1.0))
    assert w.contact == Contact.BOAT and not w.touchdowns[-1].on_deck


def test_descending_onto_water_is_a_ditching_and_the_motors_stop() -> None:
    w = world_over_boat((0.0, 5.0))
    fly(w, 10.0, (0.0, 0.0, 1.0))
    assert w.ditched and w.contact == Contact.WATER
    fly(w, 2.0, (0.0, 0.0, -2.0))
    assert w.altitude_m() == pytest.approx(w.water_height_m(), abs=1e-9), (
        "a ditched vehicle floats and does not take off again"
    )


def test_the_water_beside_the_hull_stays_the_freeboard_below_the_deck_in_a_rough_sea() -> None:
    """The boat floats on the water: with flat water a 1 m heave (sea state 5) took the deck
    below the water beside it, and the rangefinder saw no edge leaving the deck."""
    w = world_over_boat((0.0, 5.0), sea_state=5)  # hovering beside the hull at 6 m
    heights = []
    for _ in range(300):
        fly(w, 0.1, (0.0, 0.0, 0.0))
        assert w.surface_below()[0] == Contact.WATER
        deck = boat_mod.deck_height_at(BoatParams(), w.boat_pose(), 0.0, 0.0)
        heights.append((w.boat_pose().heave_m, deck - w.surface_below()[1]))
    assert max(abs(h) for h, _ in heights) > BoatParams().deck_height_m  # the heave is large
    assert all(f == pytest.approx(BoatParams().deck_height_m) for _, f in heights)


def test_a_vehicle_on_a_moving_deck_rides_it_and_can_lift_off() -> None:
    w = world_over_boat((0.0, 0.0), motion=BoatMotion.STRAIGHT, speed_m_s=1.0)
    fly(w, 10.0, (1.0, 0.0, 1.0))
    assert w.contact == Contact.BOAT
    before = w.vehicle.pos_m[0] - w.boat.north_m
    fly(w, 3.0, (0.0, 0.0, 0.0))
    assert w.vehicle.pos_m[0] - w.boat.north_m == pytest.approx(before, abs=1e-6)
    fly(w, 1.0, (0.0, 0.0, -1.0))
    assert w.contact == Contact.AIR and w.altitude_m() > BoatParams().deck_height_m + 0.3


def test_falling_with_motors_off_ends_on_what_is_below() -> None:
    w = world_over_boat((0.0, 0.0))
    fly(w, 3.0, (0.0, 0.0, 0.0), motors=False)
    assert w.contact == Contact.BOAT and w.touchdowns[-1].impact_speed_m_s > 5.0


def test_the_vehicle_starts_resting_on_the_launch_pad() -> None:
    w = build_world(load_scenario(None))
    assert w.contact == Contact.PAD
    fly(w, 1.0, (1.0, 0.0, 0.0))
    assert w.contact == Contact.PAD, "no lift-off without a climb command"
    fly(w, 2.0, (0.0, 0.0, -1.0))
    assert w.contact == Contact.AIR


def test_projection_straight_below_hits_the_image_centre_and_rays_invert_it() -> None:
    cam = CameraParams()
    pose = camera_pose(np.array([3.0, 4.0, -10.0]), 0.05, -0.1, 0.7)
    below = pose.pos_m + pose.cam_to_ned @ np.array([0.0, 0.0, 10.0])
    uv, front = project(cam, pose, below)
    assert front and uv == pytest.approx((cam.cx, cam.cy), abs=1e-9)
    us, vs = np.array([10.0, 320.0, 600.0]), np.array([20.0, 240.0, 470.0])
    rays = pixel_rays_ned(cam, pose, us, vs)
    points = pose.pos_m + rays * (10.0 / rays[:, 2:3])  # onto the plane z = 0
    uv2, _ = project(cam, pose, points)
    np.testing.assert_allclose(uv2, np.c_[us, vs], atol=1e-6)
    h = ground_homography(cam, pose, 0.0)
    hom = (h @ np.c_[points[:, :2], np.ones(3)].T).T
    np.testing.assert_allclose(hom[:, :2] / hom[:, 2:3], np.c_[us, vs], atol=1e-6)


def test_image_axes_follow_the_mounting_convention() -> None:
    cam = CameraParams()
    level = camera_pose(np.array([0.0, 0.0, -10.0]), 0.0, 0.0, 0.0)
    (u_n, v_n), _ = project(cam, level, np.array([2.0, 0.0, 0.0]))
    (u_e, v_e), _ = project(cam, level, np.array([0.0, 2.0, 0.0]))
    assert v_n < cam.cy and u_n == pytest.approx(cam.cx), "ahead (north) is up in the image"
    assert u_e > cam.cx and v_e == pytest.approx(cam.cy), "right (east) is right in the image"
    assert u_e - cam.cx == pytest.approx(cam.focal_px * 2.0 / 10.0)


def test_bad_scenario_values_are_named_in_the_error() -> None:
    with pytest.raises(ScenarioError, match=r"sea\.state"):
        load_scenario(None, {"sea.state": 9})
    with pytest.raises(ScenarioError, match=r"boat\.north_m"):
        load_scenario(None, {"boat.north_m": float("nan")})
    with pytest.raises(ScenarioError, match=r"boat\.colour"):
        load_scenario(None, {"boat.colour": "red"})
    with pytest.raises(ScenarioError, match=r"accel_m_s2"):
        load_scenario(None, {"boat.speed_profile": [[1.0, 2.0]]})
    with pytest.raises(ScenarioError, match=r"boat\.speed_profile"):
        load_scenario(None, {"boat.speed_profile": [[1.0, -2.0]], "boat.accel_m_s2": 0.3})


def test_the_stubs_changing_speed_scenario_changes_the_boats_speed() -> None:
    root = Path(__file__).resolve().parents[1]
    w = build_world(load_scenario(root / "configs/sim/changing_speed_boat.yaml"))
    speeds = []
    for _ in range(5000):  # 50 s: 0.5 m/s, up to 3 from 20 s, down to 1 from 40 s
        w.step(DT, np.zeros(3), None, False)
        speeds.append(w.boat.speed_m_s)
    assert speeds[1900] == pytest.approx(0.5)
    assert max(speeds) == pytest.approx(3.0) and speeds[-1] == pytest.approx(1.0)
    assert np.max(np.abs(np.diff(speeds))) <= 0.3 * DT + 1e-12


def _boat_world(motion: BoatMotion, speed: float, turn_deg_s: float = 0.0) -> World:
    bp = BoatParams(motion=motion, speed_m_s=speed, turn_rate_rad_s=math.radians(turn_deg_s))
    params = WorldParams(boat=bp)
    return World(params, initial_vehicle((0.0, 0.0, -10.0)), initial_boat(bp, 0.0, 0.0, 0.0))


def test_a_boat_turn_changes_the_course_by_rate_times_duration_and_then_holds_it() -> None:
    w = _boat_world(BoatMotion.STRAIGHT, 1.0)
    fly(w, 1.0, (0.0, 0.0, 0.0))
    assert w.boat.heading_rad == pytest.approx(0.0, abs=1e-9)
    w.turn_boat(math.radians(30.0), 3.0)
    fly(w, 3.0, (0.0, 0.0, 0.0))
    assert math.degrees(w.boat.heading_rad) == pytest.approx(90.0, abs=0.5)
    n, e = w.boat.north_m, w.boat.east_m
    fly(w, 5.0, (0.0, 0.0, 0.0))
    assert math.degrees(w.boat.heading_rad) == pytest.approx(90.0, abs=0.5), "straight on after"
    assert w.boat.east_m - e == pytest.approx(5.0, abs=0.05)
    assert w.boat.north_m - n == pytest.approx(0.0, abs=0.05)
    # The turn itself: a quarter circle of radius v / rate = 1.91 m, from heading north.
    r = 1.0 / math.radians(30.0)
    assert n == pytest.approx(1.0 + r, abs=0.05)
    assert e == pytest.approx(r, abs=0.05)


def test_a_circling_boat_goes_back_to_its_own_rate_after_a_turn() -> None:
    w = _boat_world(BoatMotion.CIRCLE, 1.0, turn_deg_s=5.0)
    w.turn_boat(math.radians(-20.0), 2.0)
    fly(w, 1.0, (0.0, 0.0, 0.0))
    assert math.degrees(w.boat.turn_rate_rad_s) == pytest.approx(-20.0)
    w.turn_boat(math.radians(-25.0), 1.0)  # a turn during a turn replaces it
    fly(w, 2.0, (0.0, 0.0, 0.0))
    assert math.degrees(w.boat.turn_rate_rad_s) == pytest.approx(5.0)
    # 1 s at -20, 1 s at -25, then 1 s at +5 deg/s
    assert math.degrees(w.boat.heading_rad) == pytest.approx(-40.0, abs=0.5)


def test_a_turn_overrides_a_speed_profiled_circle_and_a_wandering_boat() -> None:
    profiled = BoatParams(
        motion=BoatMotion.CIRCLE,
        speed_m_s=1.0,
        turn_rate_rad_s=math.radians(5.0),
        speed_profile=((0.0, 2.0),),
        accel_m_s2=0.5,
    )
    for bp in (profiled, BoatParams(motion=BoatMotion.RANDOM, speed_m_s=1.0)):
        w = World(
            WorldParams(boat=bp), initial_vehicle((0.0, 0.0, -10.0)), initial_boat(bp, 0, 0, 0)
        )
        w.turn_boat(math.radians(-20.0), 1.0)
        fly(w, 0.5, (0.0, 0.0, 0.0))
        assert math.degrees(w.boat.turn_rate_rad_s) == pytest.approx(-20.0), bp.motion
        assert math.degrees(w.boat.heading_rad) == pytest.approx(-10.0, abs=0.3), bp.motion
    assert w.boat.speed_m_s == pytest.approx(1.0)  # the wandering boat's speed is its own
