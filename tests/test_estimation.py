"""The landing-target estimator: pose history, the detection → deck geometry, the Kalman filter.

Ground truth comes from the shared world (``sitl_stub``): a boat is put at a known NED position,
projected through the tilted camera to pixels, and the estimator must give the position back.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from collections.abc import Callable

import numpy as np
import pytest

from flightapp.estimation import (
    CameraGeometry,
    DeckMeasurement,
    FilterParams,
    MeasurementNoise,
    PoseBuffer,
    PoseSample,
    TargetFilter,
    UpdateStatus,
    deck_measurement,
    measurement_from_detection,
)
from flightapp.estimation.pose_buffer import wrap_deg
from flightapp.telemetry import Attitude, PositionNed
from flightapp.vision.detection import Detection
from sitl_stub.boat import BoatMotion, BoatParams, BoatState, initial_boat, step_boat
from sitl_stub.camera_model import CameraParams, camera_pose, project
from sitl_stub.render import frame_inputs, ground_truth
from sitl_stub.vehicle import VehicleState, initial_vehicle
from sitl_stub.world import PadParams, World, WorldParams

CAM = CameraParams()
GEOM = CameraGeometry(CAM.width_px, CAM.height_px, CAM.hfov_deg)
DECK_H = BoatParams().deck_height_m


def sample(t: float, **kw: float) -> PoseSample:
    base = dict.fromkeys(
        ("north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s"), 0.0
    ) | dict.fromkeys(("roll_deg", "pitch_deg", "yaw_deg"), 0.0)
    return PoseSample(t_s=t, **(base | kw))


# -- pose buffer -------------------------------------------------------------------------------


def test_pose_interpolation_is_linear_in_position_and_velocity() -> None:
    buf = PoseBuffer()
    assert buf.add(sample(1.0, north_m=0.0, east_m=10.0, down_m=-10.0, vn_m_s=1.0, roll_deg=2.0))
    assert buf.add(sample(1.1, north_m=0.2, east_m=9.0, down_m=-9.0, vn_m_s=3.0, roll_deg=6.0))
    p = buf.at(1.025)
    assert p is not None
    assert (p.t_s, p.north_m, p.east_m, p.down_m) == pytest.approx((1.025, 0.05, 9.75, -9.75))
    assert (p.vn_m_s, p.roll_deg) == pytest.approx((1.5, 3.0))
    assert buf.at(1.0) == buf.oldest
    assert buf.at(1.1) == buf.newest


@pytest.mark.parametrize(
    ("a", "b", "mid"),
    [(179.0, -179.0, 180.0), (-170.0, 170.0, 180.0), (-10.0, 20.0, 5.0), (350.0, 10.0, 0.0)],
)
def test_angles_are_interpolated_along_the_shorter_arc(a: float, b: float, mid: float) -> None:
    buf = PoseBuffer()
    buf.add(sample(0.0, yaw_deg=a, pitch_deg=a / 20))
    buf.add(sample(0.1, yaw_deg=b, pitch_deg=b / 20))
    p = buf.at(0.05)
    assert p is not None
    assert wrap_deg(p.yaw_deg - mid) == pytest.approx(0.0, abs=1e-9)
    assert -180.0 < p.yaw_deg <= 180.0


def test_wrap_deg() -> None:
    assert [wrap_deg(a) for a in (180.0, -180.0, 190.0, -190.0, 540.0, 0.0, -0.5)] == (
        pytest.approx([180.0, 180.0, -170.0, 170.0, 180.0, 0.0, -0.5])
    )


def test_the_buffer_extrapolates_a_little_and_no_further() -> None:
    buf = PoseBuffer(max_extrapolation_s=0.05)
    buf.add(sample(1.0, north_m=0.0, vn_m_s=2.0, yaw_deg=10.0))
    buf.add(sample(1.02, north_m=0.04, vn_m_s=2.0, yaw_deg=12.0))
    ahead = buf.at(1.06)
    assert ahead is not None
    assert (ahead.north_m, ahead.yaw_deg) == pytest.approx((0.12, 12.0))
    assert buf.at(1.0801) is None
    behind = buf.at(0.96)
    assert behind is not None and behind.north_m == pytest.approx(-0.08)
    assert buf.at(0.9499) is None
    assert PoseBuffer().at(1.0) is None


def test_the_buffer_refuses_gaps_old_samples_and_nan_and_stays_bounded() -> None:
    buf = PoseBuffer(capacity=10, max_gap_s=0.5)
    assert buf.add(sample(0.0))
    assert buf.add(sample(1.0))
    assert buf.at(0.5) is None  # a telemetry gap of 1 s: no interpolation across it
    assert not buf.add(sample(1.0))
    assert not buf.add(sample(0.9))
    assert not buf.add(sample(2.0, north_m=math.nan))
    for k in range(20):
        buf.add(sample(2.0 + 0.1 * k, north_m=float(k)))
    assert len(buf) == 10
    assert buf.oldest is not None and buf.oldest.t_s == pytest.approx(3.0)
    assert buf.at(2.5) is None  # dropped out of the ring
    p = buf.at(3.45)
    assert p is not None and p.north_m == pytest.approx(14.5)


def test_pose_from_the_telemetry_cache_values() -> None:
    p = PoseSample.from_telemetry(
        3.0, PositionNed(1.0, 2.0, -3.0, 0.1, 0.2, 0.3), Attitude(4.0, 5.0, 6.0)
    )
    assert (p.north_m, p.down_m, p.vd_m_s, p.roll_deg, p.yaw_deg) == (1.0, -3.0, 0.3, 4.0, 6.0)


# -- measurement geometry against the shared world -----------------------------------------------


def world_with(
    boat_ne: tuple[float, float],
    boat_heading_deg: float,
    vehicle_ned: tuple[float, float, float],
    roll_deg: float,
    pitch_deg: float,
    yaw_deg: float,
    sea_state: int = 0,
) -> World:
    boat = BoatParams(sea_state=sea_state)
    params = WorldParams(boat=boat, camera=CAM, pad=PadParams(north_m=1e4, east_m=1e4), seed=3)
    v = dataclasses.replace(
        initial_vehicle(vehicle_ned, math.radians(yaw_deg)),
        roll_rad=np.asarray(math.radians(roll_deg)),
        pitch_rad=np.asarray(math.radians(pitch_deg)),
    )
    return World(params, v, initial_boat(boat, *boat_ne, math.radians(boat_heading_deg)))


def pose_of(v: VehicleState, t_s: float) -> PoseSample:
    n, e, d = (float(x) for x in v.pos_m)
    vn, ve, vd = (float(x) for x in v.vel_m_s)
    return PoseSample(
        t_s,
        n,
        e,
        d,
        vn,
        ve,
        vd,
        math.degrees(float(v.roll_rad)),
        math.degrees(float(v.pitch_rad)),
        math.degrees(float(v.yaw_rad)),
    )


POSES = [
    # vehicle NED, roll, pitch, yaw (deg), boat NE: level, tilted both ways, headings round the
    # compass (a wrong yaw sign or axis swap shows up in at least one)
    ((0.0, 0.0, -10.0), 0.0, 0.0, 0.0, (3.0, -2.0)),
    ((5.0, -4.0, -12.0), 12.0, -8.0, 40.0, (7.5, -1.0)),
    ((-3.0, 2.0, -6.0), -15.0, 10.0, 170.0, (-5.0, 0.5)),
    ((0.0, 0.0, -20.0), 5.0, 20.0, -100.0, (5.8, -15.6)),
    ((1.0, 1.0, -4.0), -20.0, -20.0, -179.0, (3.5, 1.9)),
]


@pytest.mark.parametrize(("ned", "roll", "pitch", "yaw", "boat_ne"), POSES)
def test_the_measurement_recovers_the_worlds_deck_position(
    ned: tuple[float, float, float],
    roll: float,
    pitch: float,
    yaw: float,
    boat_ne: tuple[float, float],
) -> None:
    w = world_with(boat_ne, 35.0, ned, roll, pitch, yaw, sea_state=2)
    truth = ground_truth(CAM, w.params.boat, frame_inputs(w))
    assert truth.in_view
    m = deck_measurement(
        truth.dx_px, truth.dy_px, pose_of(w.vehicle, 7.0), truth.height_above_deck_m, GEOM
    )
    assert m is not None
    pose = w.boat_pose()
    assert (m.north_m, m.east_m) == pytest.approx((pose.north_m, pose.east_m), abs=1e-6)
    assert m.t_s == 7.0
    assert (m.rel_north_m, m.rel_east_m) == pytest.approx(
        (pose.north_m - ned[0], pose.east_m - ned[1]), abs=1e-6
    )


def test_a_boat_ahead_and_to_starboard_is_up_and_right_in_the_image() -> None:
    """The sign convention spelt out: nose north, boat north-east → dx > 0, dy < 0."""
    w = world_with((3.0, 2.0), 0.0, (0.0, 0.0, -10.0), 0.0, 0.0, 0.0)
    t = ground_truth(CAM, w.params.boat, frame_inputs(w))
    assert t.dx_px > 0 and t.dy_px < 0
    m = deck_measurement(t.dx_px, t.dy_px, pose_of(w.vehicle, 0.0), t.height_above_deck_m, GEOM)
    assert m is not None and m.rel_north_m > 0 and m.rel_east_m > 0


def test_detection_wrapper_and_refusals() -> None:
    det = Detection(40.0, -30.0, 500.0, 1.0, 640, 480)
    pose = sample(0.0, down_m=-10.0)
    m = measurement_from_detection(det, pose, 9.2, 90.0)
    assert m is not None
    assert (m.rel_north_m, m.rel_east_m) == pytest.approx((30 * 9.2 / 320, 40 * 9.2 / 320))
    assert deck_measurement(0.0, 0.0, pose, 0.0, GEOM) is None  # no height
    assert deck_measurement(math.nan, 0.0, pose, 5.0, GEOM) is None
    # A ray at or above the horizon (pitched 80° up, pixel at the top): no ground position.
    assert deck_measurement(0.0, -200.0, sample(0.0, pitch_deg=80.0), 5.0, GEOM) is None


def test_detections_at_the_image_border_are_distrusted_or_refused() -> None:
    """A boat cut off by the border: its visible contour's centre is pulled inwards (the error
    model clamps it to the border), so the pixel noise there is large and at the border the
    detection is refused."""
    pose = sample(0.0)
    no_rule = MeasurementNoise(edge_band_px=0.0, edge_reject_px=0.0)
    for dx, dy, axis in ((300.0, 0.0, 1), (0.0, -220.0, 0)):  # 20 px from the right / top
        near = deck_measurement(dx, dy, pose, 10.0, GEOM)
        plain = deck_measurement(dx, dy, pose, 10.0, GEOM, no_rule)
        assert near is not None and plain is not None
        assert (near.north_m, near.east_m) == (plain.north_m, plain.east_m)
        # The axis across that border: 30 px of noise instead of 4; the other axis unchanged.
        assert near.covariance[axis, axis] > 4 * plain.covariance[axis, axis]
        other = 1 - axis
        assert near.covariance[other, other] == pytest.approx(plain.covariance[other, other])
    for dx, dy in ((319.0, 0.0), (-320.0, 10.0), (0.0, 239.0), (50.0, -237.0)):
        assert deck_measurement(dx, dy, pose, 10.0, GEOM) is None, (dx, dy)
    assert deck_measurement(319.0, 0.0, pose, 10.0, GEOM, no_rule) is not None


def test_the_measurement_covariance_grows_with_height_and_pixel_noise() -> None:
    pose = sample(0.0, roll_deg=5.0)

    def sigma(h: float, noise: MeasurementNoise | None = None, dx: float = 60.0) -> float:
        m = deck_measurement(dx, -40.0, pose, h, GEOM, noise)
        assert m is not None
        return m.sigma_m

    assert sigma(2.0) < sigma(5.0) < sigma(10.0) < sigma(20.0)
    assert sigma(10.0, MeasurementNoise(pixel_sigma_px=2.0)) < sigma(
        10.0, MeasurementNoise(pixel_sigma_px=8.0)
    )
    # Pixel noise alone at the image centre: h·σ/f exactly.
    only_px = MeasurementNoise(
        pixel_sigma_px=4.0, tilt_sigma_deg=0, yaw_sigma_deg=0, height_sigma_m=0,
        height_sigma_frac=0, floor_sigma_m=0,
    )  # fmt: skip
    m = deck_measurement(0.0, 0.0, sample(0.0), 10.0, GEOM, only_px)
    assert m is not None
    assert m.covariance == pytest.approx(np.eye(2) * (10.0 * 4.0 / GEOM.focal_px) ** 2)
    # Further from the centre, a height error moves the point: the covariance grows with the
    # offset too.
    assert sigma(10.0, dx=250.0) > sigma(10.0, dx=0.0)


@pytest.mark.parametrize(
    "noise",
    [
        MeasurementNoise(floor_sigma_m=0.0),
        # Height error dominant: the error lies along the offset, north and east correlated.
        MeasurementNoise(1.0, 0.2, 0.2, 0.0, 0.15, 0.0),
    ],
)
def test_the_measurement_covariance_matches_monte_carlo_of_its_inputs(
    noise: MeasurementNoise,
) -> None:
    """R = J Σ Jᵀ: perturb every input by its sigma, the spread of the results must match."""
    pose = sample(0.0, roll_deg=10.0, pitch_deg=-6.0, yaw_deg=70.0)
    dx, dy, h = 150.0, -90.0, 12.0
    m = deck_measurement(dx, dy, pose, h, GEOM, noise)
    assert m is not None
    rng = np.random.default_rng(5)
    n = 4000
    pts = np.empty((n, 2))
    sh = math.hypot(noise.height_sigma_m, noise.height_sigma_frac * h)
    for i in range(n):
        e = rng.standard_normal(6)
        p = dataclasses.replace(
            pose,
            roll_deg=pose.roll_deg + noise.tilt_sigma_deg * e[2],
            pitch_deg=pose.pitch_deg + noise.tilt_sigma_deg * e[3],
            yaw_deg=pose.yaw_deg + noise.yaw_sigma_deg * e[4],
        )
        mi = deck_measurement(
            dx + noise.pixel_sigma_px * e[0], dy + noise.pixel_sigma_px * e[1], p,
            h + sh * e[5], GEOM, noise,
        )  # fmt: skip
        assert mi is not None
        pts[i] = mi.position
    emp = np.cov(pts.T)
    assert np.sqrt(np.diag(emp)) == pytest.approx(np.sqrt(np.diag(m.covariance)), rel=0.08)
    corr = lambda c: c[0, 1] / math.sqrt(c[0, 0] * c[1, 1])  # noqa: E731
    assert corr(emp) == pytest.approx(corr(m.covariance), abs=0.08)


def test_the_pose_at_capture_time_matters() -> None:
    """A rolling vehicle: the pose interpolated at the capture time gives the boat back; the
    newest pose (100 ms later, 4° more roll) puts it ~0.7 m off."""
    boat_ne = (2.0, 1.0)
    buf = PoseBuffer()
    for k in range(20):  # 50 Hz telemetry, rolling at 40°/s
        t = 0.02 * k
        buf.add(sample(t, down_m=-10.0, roll_deg=40.0 * t, yaw_deg=30.0))
    t_cap = 0.231  # between two samples
    roll_cap = 40.0 * t_cap
    cam = camera_pose(np.array([0.0, 0.0, -10.0]), math.radians(roll_cap), 0.0, math.radians(30))
    (u, v), _ = project(CAM, cam, np.array([*boat_ne, -DECK_H]))
    dx, dy, h = u - CAM.cx, v - CAM.cy, 10.0 - DECK_H
    paired = buf.at(t_cap)
    assert paired is not None
    m = deck_measurement(dx, dy, paired, h, GEOM)
    late = buf.at(t_cap + 0.1)
    assert late is not None
    m_late = deck_measurement(dx, dy, late, h, GEOM)
    assert m is not None and m_late is not None
    assert np.linalg.norm(m.position - boat_ne) < 0.01
    assert np.linalg.norm(m_late.position - boat_ne) > 0.5


# -- the filter: scenarios on the shared boat model -----------------------------------------------


Follower = Callable[[float, BoatState], tuple[tuple[float, float, float], float, float, float]]


def fly(
    boat: BoatParams,
    start: BoatState,
    duration_s: float,
    rng: np.random.Generator,
    vehicle: Follower,
    *,
    rate_hz: float = 20.0,
    pixel_sigma_px: float = 3.0,
    height_sigma_m: float = 0.1,
    skip: Callable[[float], bool] = lambda t: False,
    filt: TargetFilter | None = None,
    inject: Callable[[float, DeckMeasurement], DeckMeasurement] | None = None,
) -> tuple[TargetFilter, list[tuple[float, BoatState]], list[UpdateStatus]]:
    """Move the boat (sitl_stub.boat), project its deck centre through the camera of a vehicle
    at ``vehicle(t, boat)``, add pixel and height noise, measure and update the filter."""
    f = filt or TargetFilter()
    state, t, dt = start, 0.0, 1.0 / rate_hz
    history: list[tuple[float, BoatState]] = []
    statuses: list[UpdateStatus] = []
    for _ in range(round(duration_s * rate_hz)):
        state = step_boat(boat, state, dt, rng)
        t += dt
        history.append((t, state))
        if skip(t):
            continue
        ned, roll, pitch, yaw = vehicle(t, state)
        cam = camera_pose(np.array(ned), math.radians(roll), math.radians(pitch), math.radians(yaw))
        (u, v), front = project(CAM, cam, np.array([state.north_m, state.east_m, -DECK_H]))
        assert front and 0 <= u < CAM.width_px and 0 <= v < CAM.height_px
        dx = u - CAM.cx + pixel_sigma_px * rng.standard_normal()
        dy = v - CAM.cy + pixel_sigma_px * rng.standard_normal()
        h = -ned[2] - DECK_H + height_sigma_m * rng.standard_normal()
        pose = sample(t, north_m=ned[0], east_m=ned[1], down_m=ned[2], roll_deg=roll,
                      pitch_deg=pitch, yaw_deg=yaw)  # fmt: skip
        m = deck_measurement(dx, dy, pose, h, GEOM)
        assert m is not None
        if inject is not None:
            m = inject(t, m)
        statuses.append(f.update(m).status)
    return f, history, statuses


def hover_tilted(t: float, _: BoatState) -> tuple[tuple[float, float, float], float, float, float]:
    """A vehicle hovering at 10 m, rocking ±6° (its camera with it)."""
    return (0.0, 0.0, -10.0), 6.0 * math.sin(2.1 * t), 4.0 * math.cos(1.3 * t), 25.0


def boat_velocity(s: BoatState) -> np.ndarray:
    return s.speed_m_s * np.array([math.cos(s.heading_rad), math.sin(s.heading_rad)])


def test_the_filter_converges_on_a_boat_at_2_m_s() -> None:
    boat = BoatParams(motion=BoatMotion.STRAIGHT, speed_m_s=2.0)
    start = initial_boat(boat, -3.0, -2.0, math.radians(40.0))
    rng = np.random.default_rng(11)
    early, hist1, _ = fly(boat, start, 1.0, np.random.default_rng(11), hover_tilted)
    est1 = early.predict(hist1[-1][0])
    assert est1 is not None  # the large initial velocity variance lets it learn the speed fast
    assert float(np.linalg.norm(est1.velocity - boat_velocity(hist1[-1][1]))) < 0.3
    f, hist, statuses = fly(boat, start, 3.0, rng, hover_tilted)
    t, s = hist[-1]
    est = f.predict(t)
    assert est is not None
    v_err = float(np.linalg.norm(est.velocity - boat_velocity(s)))
    p_err = float(np.linalg.norm(est.position - [s.north_m, s.east_m]))
    assert v_err < 0.12, v_err  # seeds 11-14 give 0.04-0.08 m/s; q = 2 m²/s³ gives up to 0.3
    assert p_err < 0.1, p_err
    assert statuses[0] == UpdateStatus.INITIALISED
    assert statuses.count(UpdateStatus.REJECTED) <= 1
    assert not est.lost and est.age_s == pytest.approx(0.0, abs=1e-9)
    # Its covariance is honest: the error is within 3 sigma.
    assert v_err < 3 * est.velocity_sigma_m_s and p_err < 3 * est.position_sigma_m


def test_the_filter_follows_a_turning_boat() -> None:
    """1 m/s on a 20 m radius (0.05 m/s² centripetal), the vehicle following 1.5 m behind."""
    boat = BoatParams(motion=BoatMotion.CIRCLE, speed_m_s=1.0, turn_rate_rad_s=1.0 / 20.0)
    start = initial_boat(boat, 2.0, 1.0, math.radians(-60.0))

    def follow(t: float, s: BoatState) -> tuple[tuple[float, float, float], float, float, float]:
        back = 1.5 * np.array([math.cos(s.heading_rad), math.sin(s.heading_rad)])
        return (s.north_m - back[0], s.east_m - back[1], -9.0), 3.0 * math.sin(t), -4.0, 60.0

    rng = np.random.default_rng(12)
    f, hist, statuses = fly(boat, start, 20.0, rng, follow)
    t, s = hist[-1]
    est = f.predict(t)
    assert est is not None
    # After 20 s the boat has turned 57°: a filter that froze its first velocity would be
    # 0.95 m/s off; one without process noise (q = 0) lags the turn by 0.15 m/s and 0.15 m,
    # and its gate starts refusing good measurements.
    assert float(np.linalg.norm(est.velocity - boat_velocity(s))) < 0.12
    assert float(np.linalg.norm(est.position - [s.north_m, s.east_m])) < 0.1
    assert UpdateStatus.REJECTED not in statuses
    # And after only 3 s (a second run, its own seed).
    f3, hist3, _ = fly(boat, start, 3.0, np.random.default_rng(13), follow)
    est3 = f3.predict(hist3[-1][0])
    assert est3 is not None
    assert float(np.linalg.norm(est3.velocity - boat_velocity(hist3[-1][1]))) < 0.15


def test_gating_rejects_a_10_m_outlier_and_the_estimate_stays_put() -> None:
    boat = BoatParams(motion=BoatMotion.STRAIGHT, speed_m_s=1.0)
    start = initial_boat(boat, 1.0, 1.0, 0.0)
    outlier_t = 4.0

    def inject(t: float, m: DeckMeasurement) -> DeckMeasurement:
        if abs(t - outlier_t) < 1e-6:
            return dataclasses.replace(m, north_m=m.north_m + 6.0, east_m=m.east_m + 8.0)
        return m

    rng = np.random.default_rng(21)
    f, hist, statuses = fly(boat, start, 4.0, rng, hover_tilted, inject=inject)
    assert statuses[-1] == UpdateStatus.REJECTED
    est = f.predict(hist[-1][0])
    assert est is not None
    assert est.nis is not None and est.nis > 10 * f.params.gate_chi2
    assert est.innovation_ne_m is not None and math.hypot(*est.innovation_ne_m) > 9.5
    assert est.rejections == 1
    assert est.age_s == pytest.approx(0.05, abs=1e-6)  # since the last *accepted* one
    truth = np.array([hist[-1][1].north_m, hist[-1][1].east_m])
    assert float(np.linalg.norm(est.position - truth)) < 0.2
    # The same measurement without the gate drags the estimate metres away.
    ungated = TargetFilter(FilterParams(gate_chi2=math.inf))
    _, _, st = fly(boat, start, 4.0, np.random.default_rng(21), hover_tilted, inject=inject,
                   filt=ungated)  # fmt: skip
    assert st[-1] == UpdateStatus.ACCEPTED
    bad = ungated.predict(hist[-1][0])
    assert bad is not None and float(np.linalg.norm(bad.position - truth)) > 1.0


def test_a_wrong_first_fix_cannot_lock_the_filter_out() -> None:
    """The first detection is a false positive 10 m away; after ``reinit_after`` rejections
    the filter restarts on the boat."""
    boat = BoatParams()
    start = initial_boat(boat, 2.0, -1.0, 0.0)

    def inject(t: float, m: DeckMeasurement) -> DeckMeasurement:
        if t < 0.06:
            return dataclasses.replace(m, north_m=m.north_m - 10.0)
        return m

    f, hist, statuses = fly(boat, start, 2.0, np.random.default_rng(4), hover_tilted,
                            inject=inject)  # fmt: skip
    n = f.params.reinit_after
    assert statuses[0] == UpdateStatus.INITIALISED
    assert statuses[1:n] == [UpdateStatus.REJECTED] * (n - 1)
    assert statuses[n] == UpdateStatus.REINITIALISED
    assert set(statuses[n + 1 :]) <= {UpdateStatus.ACCEPTED, UpdateStatus.REJECTED}
    est = f.predict(hist[-1][0])
    assert est is not None and float(np.linalg.norm(est.position - [2.0, -1.0])) < 0.15


def test_prediction_through_a_1_s_blackout_and_through_latency() -> None:
    boat = BoatParams(motion=BoatMotion.STRAIGHT, speed_m_s=2.0)
    start = initial_boat(boat, -1.0, -5.0, math.radians(80.0))
    rng = np.random.default_rng(31)
    f, hist, _ = fly(boat, start, 5.0, rng, hover_tilted, skip=lambda t: t > 4.0)
    t_last = 4.0
    t_end, s_end = hist[-1]
    assert t_end == pytest.approx(5.0)
    est = f.predict(t_end)
    assert est is not None
    truth = np.array([s_end.north_m, s_end.east_m])
    err = float(np.linalg.norm(est.position - truth))
    assert err < 0.2, err  # holding the last fix instead would be 2 m off
    assert est.age_s == pytest.approx(t_end - t_last, abs=1e-6)
    before = f.predict(t_last)
    assert before is not None and est.position_sigma_m > before.position_sigma_m
    assert not est.lost
    # predict() did not move the state: a late measurement captured at 4.5 s is still applied
    # at its capture time (latency), and the prediction to 5 s is then as good.
    s_cap = next(s for t, s in hist if abs(t - 4.5) < 1e-6)
    pose = sample(4.5, down_m=-10.0)
    cam = camera_pose(np.array([0.0, 0.0, -10.0]), 0.0, 0.0, 0.0)
    (u, v), _ = project(CAM, cam, np.array([s_cap.north_m, s_cap.east_m, -DECK_H]))
    m = deck_measurement(u - CAM.cx, v - CAM.cy, pose, 10.0 - DECK_H, GEOM)
    assert m is not None
    assert f.update(m).status == UpdateStatus.ACCEPTED
    after = f.predict(t_end)
    assert after is not None
    assert float(np.linalg.norm(after.position - truth)) < 0.2
    assert after.age_s == pytest.approx(0.5, abs=1e-6)
    # A measurement captured before the state's time is refused, not applied out of order.
    assert f.update(dataclasses.replace(m, t_s=4.2)).status == UpdateStatus.STALE


def test_the_estimate_is_lost_after_a_long_blackout_and_a_new_fix_starts_over() -> None:
    boat = BoatParams(motion=BoatMotion.STRAIGHT, speed_m_s=1.0)
    start = initial_boat(boat, 0.0, 0.0, 0.0)
    f, _, _ = fly(boat, start, 3.0, np.random.default_rng(41), hover_tilted)
    assert not f.lost(4.0)
    assert f.lost(30.0)
    est = f.predict(30.0)
    assert est is not None and est.lost and est.position_sigma_m > f.params.lost_sigma_m
    # When it becomes lost follows from the filter's own covariance growth.
    t_lost = next(t for t in np.arange(3.0, 60.0, 0.1) if f.lost(float(t)))
    assert 3.0 < t_lost - 3.0 < 8.0, t_lost  # about 4.4 s after the last fix with the defaults
    m = DeckMeasurement(30.0, 50.0, 50.0, ((0.04, 0.0), (0.0, 0.04)), 0.0, 0.0, 9.0)
    assert f.update(m).status == UpdateStatus.INITIALISED
    again = f.predict(30.0)
    assert again is not None and not again.lost
    assert (again.north_m, again.east_m, again.vn_m_s) == (50.0, 50.0, 0.0)
    assert TargetFilter().predict(0.0) is None and TargetFilter().lost(0.0)


def test_a_velocity_prior_seeds_the_next_initialisation_only() -> None:
    """The mission's restart after a loss or the take-off: the new track starts moving as the
    datum did, with the prior's sigma; the one after starts at rest again."""
    f = TargetFilter()
    f.velocity_prior(1.8, -0.6, 0.5)
    fix = DeckMeasurement(1.0, 2.0, 3.0, ((0.04, 0.0), (0.0, 0.04)), 0.0, 0.0, 9.0)
    assert f.update(fix).status == UpdateStatus.INITIALISED
    est = f.predict(1.0)
    assert est is not None
    assert (est.vn_m_s, est.ve_m_s) == (1.8, -0.6)
    assert (est.covariance[2][2], est.covariance[3][3]) == pytest.approx((0.25, 0.25))
    later = f.predict(2.0)
    assert later is not None and later.north_m == pytest.approx(2.0 + 1.8)
    f.reset()
    f.update(fix)
    plain = f.predict(1.0)
    assert plain is not None and (plain.vn_m_s, plain.ve_m_s) == (0.0, 0.0)
    assert plain.covariance[2][2] == pytest.approx(f.params.init_velocity_sigma_m_s**2)
    for bad in ((math.nan, 0.0, 0.5), (0.0, 0.0, 0.0), (0.0, math.inf, 1.0)):
        with pytest.raises(ValueError, match="velocity prior"):
            f.velocity_prior(*bad)


def test_a_velocity_gain_below_one_scales_the_velocitys_correction_only() -> None:
    """``update(velocity_gain=g)``: the velocity moves by g of the full gain's correction
    (0: not at all), the position as with the full gain, the covariance stays symmetric and
    positive; a gain outside [0, 1] is refused."""
    cov = ((0.01, 0.0), (0.0, 0.01))

    def after_jump(g: float) -> TargetFilter:
        f = TargetFilter()
        for i in range(100):
            f.update(DeckMeasurement(0.05 * i, 1.0, 2.0, cov, 0.0, 0.0, 3.0))
        res = f.update(DeckMeasurement(5.0, 1.3, 2.0, cov, 0.0, 0.0, 3.0), velocity_gain=g)
        assert res.status == UpdateStatus.ACCEPTED
        return f

    full, none, part = after_jump(1.0), after_jump(0.0), after_jump(0.25)
    prior = TargetFilter()
    for i in range(100):
        prior.update(DeckMeasurement(0.05 * i, 1.0, 2.0, cov, 0.0, 0.0, 3.0))
    predicted = prior.predict(5.0)
    assert predicted is not None
    dv_full = full.x[2] - predicted.vn_m_s
    assert dv_full > 0.05
    assert none.x[2] == pytest.approx(predicted.vn_m_s, abs=1e-12)
    assert part.x[2] - predicted.vn_m_s == pytest.approx(0.25 * dv_full, rel=1e-9)
    for f in (none, part):
        assert f.x[0] == pytest.approx(full.x[0], abs=1e-12)
        assert np.allclose(f.p, f.p.T) and np.linalg.eigvalsh(f.p).min() > 0
        # the velocity was corrected less, so it is at least as uncertain as after the full one
        assert f.p[2, 2] >= full.p[2, 2] - 1e-12
    for bad in (-0.5, 1.01, math.nan):
        with pytest.raises(ValueError, match="velocity_gain"):
            prior.update(DeckMeasurement(6.0, 1.0, 2.0, cov, 0.0, 0.0, 3.0), velocity_gain=bad)


def test_an_along_track_gain_keeps_the_speed_change_and_drops_the_sideways_one() -> None:
    """A deck running north at 2 m/s, then a measurement 0.3 m ahead and 0.3 m east of the
    prediction: with ``velocity_gain=0, along_track_gain=1`` the velocity takes the full
    gain's change along the track (north) and none across it (east)."""
    cov = ((0.01, 0.0), (0.0, 0.01))

    def run(**kw: float) -> tuple[TargetFilter, np.ndarray]:
        f = TargetFilter()
        for i in range(100):
            f.update(DeckMeasurement(0.05 * i, 2.0 * 0.05 * i, 0.0, cov, 0.0, 0.0, 3.0))
        before = f.predict(5.0)
        assert before is not None
        res = f.update(DeckMeasurement(5.0, 10.3, 0.3, cov, 0.0, 0.0, 3.0), **kw)  # type: ignore[arg-type]
        assert res.status == UpdateStatus.ACCEPTED
        return f, f.x[2:] - before.velocity

    full, dv_full = run()
    _, dv = run(velocity_gain=0.0, along_track_gain=1.0)
    assert dv_full[1] > 0.05  # the full gain turns the velocity east
    assert dv[0] == pytest.approx(dv_full[0], rel=1e-3)  # the speed change is kept
    assert abs(dv[1]) < 0.02 * abs(dv_full[1])  # the sideways one is not
    with pytest.raises(ValueError, match="along_track_gain"):
        full.update(DeckMeasurement(6.0, 12.0, 0.0, cov, 0.0, 0.0, 3.0), along_track_gain=2.0)


def test_the_coordinated_turn_transition_follows_the_arc() -> None:
    """With a turn rate the prediction keeps the speed and turns the velocity; a quarter
    circle at 2 m/s and 0.1 rad/s ends 20 m east and 20 m north of its start, heading east."""
    f = TargetFilter()
    f.update(DeckMeasurement(0.0, 0.0, 0.0, ((0.01, 0.0), (0.0, 0.01)), 0.0, 0.0, 3.0))
    f.x[2:] = [2.0, 0.0]
    f.turn_rate_rad_s = 0.1
    est = f.predict(math.pi / 2 / 0.1)
    assert est is not None
    assert (est.north_m, est.east_m) == pytest.approx((20.0, 20.0), abs=1e-9)
    assert (est.vn_m_s, est.ve_m_s) == pytest.approx((0.0, 2.0), abs=1e-9)
    f.turn_rate_rad_s = 0.0
    straight = f.predict(1.0)
    assert straight is not None and (straight.north_m, straight.east_m) == pytest.approx((2.0, 0.0))
    f.reset()
    assert f.turn_rate_rad_s == 0.0


def test_estimate_record_for_the_log() -> None:
    f = TargetFilter()
    f.update(DeckMeasurement(1.0, 2.0, 3.0, ((0.04, 0.0), (0.0, 0.04)), 0.0, 0.0, 9.0))
    est = f.predict(1.5)
    assert est is not None
    d = est.as_dict()
    assert d["ne"] == [2.0, 3.0] and d["age_s"] == 0.5 and d["lost"] is False
    assert d["innov"] is None and d["nis"] is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.north_m = 0.0  # type: ignore[misc]


def test_filter_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="accel_psd"):
        FilterParams(accel_psd_m2_s3=-1.0)
    with pytest.raises(ValueError, match="reinit_after"):
        FilterParams(reinit_after=0)
    with pytest.raises(ValueError, match="pixel_sigma"):
        MeasurementNoise(pixel_sigma_px=math.nan)


def test_the_estimator_imports_neither_the_simulator_nor_torch() -> None:
    code = (
        "import sys, flightapp.estimation, flightapp.policy.track\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('sitl_stub', 'torch', 'asyncio')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("restart", [True, False])
def test_a_lost_estimate_starts_a_new_track_and_keeps_its_velocity_only_without_restart(
    restart: bool,
) -> None:
    """A deck at 1 m/s north tracked for 5 s, then 6 s without a fix: the estimate is lost and
    the next fix starts a new track either way; ``restart=False`` (the tracker's final
    approach) starts it at the old track's velocity, not at rest."""
    f = TargetFilter()
    cov = ((0.01, 0.0), (0.0, 0.01))
    for i in range(101):
        t = 0.05 * i
        f.update(DeckMeasurement(t, 1.0 * t, 0.0, cov, 0.0, 0.0, 5.0))
    est = f.predict(5.0)
    assert est is not None and est.vn_m_s == pytest.approx(1.0, abs=0.05)
    assert not f.lost(9.0) and f.lost(11.0)
    res = f.update(DeckMeasurement(11.0, 11.0, 0.0, cov, 0.0, 0.0, 1.5), restart=restart)
    assert res.status == UpdateStatus.INITIALISED
    new = f.predict(11.0)
    assert new is not None and (new.north_m, new.east_m) == (11.0, 0.0)
    if restart:
        assert (new.vn_m_s, new.ve_m_s) == (0.0, 0.0)
        assert new.velocity_sigma_m_s == pytest.approx(f.params.init_velocity_sigma_m_s)
    else:
        assert new.vn_m_s == pytest.approx(1.0, abs=0.05)
        assert new.velocity_sigma_m_s < 1.0
