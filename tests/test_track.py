"""The tracking controller, alone and in closed loop with the estimator on the shared world."""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from flightapp.estimation import CameraGeometry, PoseSample, TargetEstimate, UpdateStatus
from flightapp.policy.track import (
    TargetTracker,
    TrackController,
    TrackGains,
    descent_cone_m,
    track_command,
    turn_rate_of,
)
from flightapp.vision.detection import Detection
from sitl_stub.boat import BoatMotion, BoatParams, initial_boat
from sitl_stub.camera_model import CameraParams
from sitl_stub.render import frame_inputs, ground_truth
from sitl_stub.vehicle import initial_vehicle
from sitl_stub.wind import WindParams
from sitl_stub.world import Contact, PadParams, World, WorldParams

CAM = CameraParams()
GEOM = CameraGeometry(CAM.width_px, CAM.height_px, CAM.hfov_deg)
DECK_H = BoatParams().deck_height_m


def estimate(
    n: float = 0.0, e: float = 0.0, vn: float = 0.0, ve: float = 0.0, t: float = 0.0,
    lost: bool = False,
) -> TargetEstimate:  # fmt: skip
    cov = tuple(tuple(0.01 if i == j else 0.0 for j in range(4)) for i in range(4))
    return TargetEstimate(t, n, e, vn, ve, cov, 0.0, None, None, 0, lost)


def vehicle(
    t: float = 0.0, n: float = 0.0, e: float = 0.0, vn: float = 0.0, ve: float = 0.0
) -> PoseSample:
    return PoseSample(t, n, e, -10.0, vn, ve, 0.0, 0.0, 0.0, 0.0)


# -- the law --------------------------------------------------------------------------------------


def test_feed_forward_plus_position_and_velocity_terms() -> None:
    g = TrackGains(kp_per_s=0.8, kd=0.3, max_lead_m_s=math.inf, max_correction_m_s=math.inf)
    c = track_command(estimate(1.0, -2.0, 2.0, 0.5), vehicle(vn=1.0, ve=1.5), 5.0, g)
    assert c.tracking and not c.saturated
    assert c.north_m_s == pytest.approx(2.0 + 0.8 * 1.0 + 0.3 * (2.0 - 1.0))
    assert c.east_m_s == pytest.approx(0.5 + 0.8 * -2.0 + 0.3 * (0.5 - 1.5))
    assert c.error_m == pytest.approx(math.hypot(1.0, 2.0))
    p = track_command(estimate(1.0, -2.0, 2.0, 0.5), vehicle(vn=1.0, ve=1.5), 5.0,
                      dataclasses.replace(g, feedforward=False))  # fmt: skip
    assert (p.north_m_s, p.east_m_s) == pytest.approx((c.north_m_s - 2.0, c.east_m_s - 0.5))


def test_the_command_is_clipped_as_a_vector_to_the_speed_limit() -> None:
    g = TrackGains(max_lead_m_s=math.inf, max_correction_m_s=math.inf)
    c = track_command(estimate(30.0, 40.0, 1.0, 1.0), vehicle(), 10.0, g)
    assert c.saturated
    assert math.hypot(c.north_m_s, c.east_m_s) == pytest.approx(5.0)
    assert c.east_m_s / c.north_m_s == pytest.approx(41.0 / 31.0)  # direction kept


def test_the_correction_is_limited_but_not_the_feed_forward() -> None:
    """The speed relative to the boat (the scene's motion in the image) is bounded; the
    vehicle still rides along with a fast boat."""
    g = TrackGains(max_lead_m_s=math.inf, max_correction_m_s=1.5)
    c = track_command(estimate(6.0, 8.0, 3.0, 0.0), vehicle(vn=3.0), 10.0, g)
    assert c.saturated
    assert (c.north_m_s, c.east_m_s) == pytest.approx((3.0 + 0.9, 1.2))
    small = track_command(estimate(0.6, 0.8, 3.0, 0.0), vehicle(vn=3.0), 10.0, g)
    assert not small.saturated
    assert (small.north_m_s, small.east_m_s) == pytest.approx((3.6, 0.8))


def test_the_command_leads_the_vehicles_velocity_by_at_most_max_lead() -> None:
    """The demanded acceleration (and the camera's tilt) is bounded: the command stays within
    max_lead of what the vehicle flies now, in the direction the law asks for."""
    g = TrackGains(max_lead_m_s=0.75, max_correction_m_s=math.inf)
    c = track_command(estimate(3.0, 4.0), vehicle(vn=1.0, ve=0.0), 10.0, g)
    free = track_command(estimate(3.0, 4.0), vehicle(vn=1.0, ve=0.0), 10.0,
                         dataclasses.replace(g, max_lead_m_s=math.inf))  # fmt: skip
    assert c.saturated and not free.saturated
    lead = (c.north_m_s - 1.0, c.east_m_s)
    assert math.hypot(*lead) == pytest.approx(0.75)
    want = (free.north_m_s - 1.0, free.east_m_s)
    assert lead[1] / lead[0] == pytest.approx(want[1] / want[0])
    small = track_command(estimate(0.2, 0.0, 1.0), vehicle(vn=1.0), 10.0, g)
    assert not small.saturated and small.north_m_s == pytest.approx(1.2)


def test_descent_only_inside_the_cone() -> None:
    g = TrackGains()
    assert descent_cone_m(g, 10.0) == pytest.approx(2.5)
    assert descent_cone_m(g, 1.0) == pytest.approx(0.5)
    assert descent_cone_m(g, None) == pytest.approx(0.5)
    assert track_command(estimate(2.4), vehicle(), 10.0, g).down_m_s == pytest.approx(0.3)
    assert track_command(estimate(2.6), vehicle(), 10.0, g).down_m_s == 0.0
    assert track_command(estimate(0.45), vehicle(), 1.0, g).descending
    held = track_command(estimate(0.6), vehicle(), 1.0, g)
    assert not held.descending and held.down_m_s == 0.0 and held.north_m_s > 0


def test_the_final_approach_descends_at_its_own_rate_only_if_faster() -> None:
    g = TrackGains(descent_m_s=0.3, final_descent_m_s=0.7, commit_below_m=1.5)
    assert track_command(estimate(0.1), vehicle(), 1.4, g).down_m_s == pytest.approx(0.7)
    assert track_command(estimate(0.1), vehicle(), 1.6, g).down_m_s == pytest.approx(0.3)
    assert track_command(estimate(0.6), vehicle(), 1.4, g).down_m_s == 0.0  # outside the cone
    lost = track_command(estimate(0.1, lost=True), vehicle(), 1.0, g)
    assert lost.committed and lost.down_m_s == pytest.approx(0.7)
    fast = dataclasses.replace(g, descent_m_s=1.0)
    assert track_command(estimate(0.1), vehicle(), 1.4, fast).down_m_s == pytest.approx(1.0)
    off = dataclasses.replace(g, final_descent_m_s=0.0)
    assert track_command(estimate(0.1), vehicle(), 1.4, off).down_m_s == pytest.approx(0.3)


def test_no_estimate_or_a_lost_one_is_a_stop_and_hold() -> None:
    for est in (None, estimate(1.0, 1.0, 2.0, 2.0, lost=True)):
        c = track_command(est, vehicle(vn=2.0), 5.0)
        assert c.ned == (0.0, 0.0, 0.0) and not c.tracking and not c.descending


def test_in_the_final_approach_a_lost_estimate_is_still_flown() -> None:
    lost = estimate(0.2, 0.0, 2.0, 0.0, lost=True)
    c = track_command(lost, vehicle(vn=2.0), 1.0)
    assert c.tracking and c.committed and c.descending
    assert c.north_m_s == pytest.approx(2.0 + 0.2)
    above = track_command(lost, vehicle(vn=2.0), 1.6)
    assert not above.tracking and above.ned == (0.0, 0.0, 0.0)
    never = track_command(lost, vehicle(vn=2.0), 1.0, TrackGains(commit_below_m=0.0))
    assert not never.tracking
    assert not track_command(None, vehicle(), 1.0).tracking  # nothing to commit to


def test_the_estimate_is_moved_to_the_vehicles_time() -> None:
    """An estimate 0.2 s old of a deck at 2 m/s: the offset is taken 0.4 m further on."""
    g = TrackGains(max_lead_m_s=math.inf, max_correction_m_s=math.inf)
    c = track_command(estimate(1.0, 0.0, 2.0, 0.0, t=0.0), vehicle(t=0.2), 10.0, g)
    assert c.error_m == pytest.approx(1.4)
    assert c.north_m_s == pytest.approx(2.0 + 1.4)


def test_gains_are_checked() -> None:
    with pytest.raises(ValueError, match="kp_per_s"):
        TrackGains(kp_per_s=-1.0)
    with pytest.raises(ValueError, match="max_speed"):
        TrackGains(max_speed_m_s=0.0)
    assert TrackController(TrackGains(feedforward=False)).name == "track kp=1 kd=0 no-ff"


def test_the_tracker_pairs_detections_with_the_pose_at_capture() -> None:
    tr = TargetTracker(GEOM, deck_down_m=-0.8)
    det = Detection(0.0, -32.0, 0.0, 1.0, 640, 480)  # ahead: 32 px = 0.1 of the height
    assert tr.on_detection(det, 1.0) is None and tr.unpaired == 1  # no pose yet
    assert tr.command(1.0).ned == (0.0, 0.0, 0.0)
    tr.on_pose(PoseSample(0.9, 0.0, 0.0, -10.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    tr.on_pose(PoseSample(1.1, 2.0, 0.0, -10.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    res = tr.on_detection(det, 1.0)  # the vehicle was at north 1.0 then, 10 m above the deck
    assert res is not None and res.status == UpdateStatus.INITIALISED
    assert tr.last_measurement is not None
    assert (tr.last_measurement.north_m, tr.last_measurement.height_m) == pytest.approx((2.0, 10.0))
    c = tr.command(1.1)  # now at north 2.0: right over it, inside the cone
    assert c.tracking and c.error_m == pytest.approx(0.0, abs=1e-9) and c.descending
    # A given height wins over deck_down_m; a frame of another size is refused.
    res = tr.on_detection(det, 1.05, height_above_deck_m=5.0)
    assert res is not None and tr.last_measurement.height_m == 5.0
    with pytest.raises(ValueError, match="640x480"):
        tr.on_detection(Detection(0.0, 0.0, 0.0, 1.0, 320, 240), 1.05)
    tr.reset()
    assert len(tr.poses) == 0 and tr.estimate(1.1) is None and tr.unpaired == 0
    no_height = TargetTracker(GEOM)
    no_height.on_pose(PoseSample(0.0, 0.0, 0.0, -10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert no_height.on_detection(det, 0.0) is None and no_height.unpaired == 1


FULL_GAIN = TrackGains(velocity_above_m=0.0)
"""The filter's full velocity gain at every height (and so no turn handed to it)."""


@pytest.mark.parametrize(("height_m", "restarts"), [(1.5, False), (3.0, True)])
def test_close_to_the_deck_outliers_never_restart_the_filter(
    height_m: float, restarts: bool
) -> None:
    """A steady track of 10 s, then 1 s of detections 1 m off (the cabin, part of the hull):
    above ``restart_above_m`` (2 m) the filter restarts on them after ``reinit_after`` in a
    row; below, it never does and flies on its own prediction (the boat cannot jump). With
    the full velocity gain at every height, so that only the restart rule differs (a reduced
    gain near the deck leaves the velocity less certain and the gate wider, sooner)."""
    tr = TargetTracker(GEOM, FULL_GAIN, deck_down_m=-0.8)
    down = -0.8 - height_m
    px_per_m = CAM.width_px / 2 / (height_m * math.tan(math.radians(CAM.hfov_deg / 2)))
    n_track, n_off = 200, 20
    statuses = []
    for i in range(n_track + n_off):
        for t in (0.05 * i, 0.05 * i + 0.025):
            tr.on_pose(PoseSample(t, 0.0, 0.0, down, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        dy = 0.0 if i < n_track else -1.0 * px_per_m
        res = tr.on_detection(Detection(0.0, dy, 0.0, 1.0, 640, 480), 0.05 * i)
        assert res is not None
        statuses.append(res.status)
    n = tr.filter.params.reinit_after
    after = statuses[n_track:]
    assert after[: n - 1] == [UpdateStatus.REJECTED] * (n - 1)
    est = tr.estimate(0.05 * (n_track + n_off))
    assert est is not None
    if restarts:
        assert after[n - 1] == UpdateStatus.REINITIALISED
        assert est.north_m == pytest.approx(1.0, abs=0.1)
    else:
        assert UpdateStatus.REINITIALISED not in after
        assert after[: 2 * n] == [UpdateStatus.REJECTED] * (2 * n)
        # (the gate widens as the prediction ages, and a lasting offset is taken in at last,
        # by the filter's own weighting, not as a new start at rest)


@pytest.mark.parametrize(
    ("height_m", "gains", "share"),
    [
        (2.5, TrackGains(velocity_above_m=3.0, velocity_gain_below=0.2), 0.2),
        (2.5, TrackGains(velocity_above_m=3.0, velocity_gain_below=0.0), 0.0),
        (3.5, TrackGains(velocity_above_m=3.0, velocity_gain_below=0.0), 1.0),
        (2.5, TrackGains(), 0.2),  # the default (a static deck: both ways at the share)
        (2.5, FULL_GAIN, 1.0),
    ],
)
def test_near_the_deck_a_jump_moves_the_velocity_by_the_configured_share(
    height_m: float, gains: TrackGains, share: float
) -> None:
    """A steady track of 10 s on a static deck from 4 m, then one detection 0.3 m off from
    ``height_m``: below ``velocity_above_m`` the velocity moves by ``velocity_gain_below`` of
    what the full gain moves it (0: not at all); the position is corrected either way."""

    def jump(g: TrackGains) -> tuple[float, float]:
        tr = TargetTracker(GEOM, g, deck_down_m=-0.8)
        for i in range(201):
            t, h = 0.05 * i, (4.0 if i < 200 else height_m)
            tr.on_pose(PoseSample(t, 0.0, 0.0, -0.8 - h, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            px_per_m = CAM.width_px / 2 / (h * math.tan(math.radians(CAM.hfov_deg / 2)))
            dy = 0.0 if i < 200 else -0.3 * px_per_m
            res = tr.on_detection(Detection(0.0, dy, 0.0, 1.0, 640, 480), t)
            assert res is not None and res.applied
        est = tr.estimate(10.0)
        assert est is not None
        return est.north_m, est.vn_m_s

    north, vn = jump(gains)
    full_north, full_vn = jump(FULL_GAIN)
    assert full_vn > 0.05  # the jump is read as a velocity by the full gain
    assert vn == pytest.approx(share * full_vn, abs=1e-9)
    assert north == pytest.approx(full_north, abs=1e-9)  # the position gain is the same
    assert north > 0.05


def test_near_the_deck_a_fast_deck_keeps_the_full_gain_along_its_track() -> None:
    """A deck running north at 2 m/s, tracked from 4 m, then a detection 0.3 m ahead of it
    from 2.5 m: with ``along_track_above_m_s`` the speed change is the full gain's, without it
    ``velocity_gain_below`` of it."""

    def dvn(g: TrackGains) -> float:
        tr = TargetTracker(GEOM, g, deck_down_m=-0.8)
        before = 0.0
        for i in range(201):
            t, h = 0.05 * i, (4.0 if i < 200 else 2.5)
            tr.on_pose(PoseSample(t, 2.0 * t, 0.0, -0.8 - h, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            px_per_m = CAM.width_px / 2 / (h * math.tan(math.radians(CAM.hfov_deg / 2)))
            if i == 200:
                est = tr.estimate(t)
                assert est is not None
                before = est.vn_m_s
            dy = 0.0 if i < 200 else -0.3 * px_per_m
            res = tr.on_detection(Detection(0.0, dy, 0.0, 1.0, 640, 480), t)
            assert res is not None and res.applied
        after = tr.estimate(10.0)
        assert after is not None
        return after.vn_m_s - before

    near = {"velocity_above_m": 3.0, "velocity_gain_below": 0.2}
    full = dvn(FULL_GAIN)
    kept = dvn(TrackGains(**near, along_track_above_m_s=0.5))
    shared = dvn(TrackGains(**near, along_track_above_m_s=0.0))
    assert full > 0.05
    assert kept == pytest.approx(full, rel=1e-3)
    assert shared == pytest.approx(0.2 * full, rel=1e-3)
    # slower than the threshold: both ways at the share
    assert dvn(TrackGains(**near, along_track_above_m_s=3.0)) == pytest.approx(shared, rel=1e-9)


def test_the_velocity_share_is_checked() -> None:
    for bad in (-0.1, 1.5, math.nan):
        with pytest.raises(ValueError, match="velocity_gain_below"):
            TrackGains(velocity_gain_below=bad)


def _circle(w: float, speed: float, t: np.ndarray) -> list[tuple[float, float, float]]:
    return [(float(x), speed * math.cos(w * x), speed * math.sin(w * x)) for x in t]


def test_the_turn_rate_of_a_velocity_history() -> None:
    t = np.arange(0.0, 3.0, 0.05)
    assert turn_rate_of(_circle(0.1, 2.0, t), 3.0) == pytest.approx(0.1, rel=1e-6)
    assert turn_rate_of(_circle(-0.05, 1.0, t + 100.0), 3.0) == pytest.approx(-0.05, rel=1e-6)
    # through north-west-north (the heading wraps at ±180°)
    wrap = [(x, -2.0 * math.cos(0.2 * x), 2.0 * math.sin(0.2 * x)) for x in t - 1.5]
    assert turn_rate_of(wrap, 3.0) == pytest.approx(-0.2, rel=1e-6)
    assert turn_rate_of(_circle(3.0, 2.0, t), 3.0) == 0.5  # clipped
    assert turn_rate_of(_circle(0.1, 0.4, t), 3.0) == 0.0  # too slow for a heading
    assert turn_rate_of(_circle(0.1, 2.0, t[:20]), 3.0) == 0.0  # 1 s of a 3 s window
    assert turn_rate_of(_circle(0.1, 2.0, t), 0.0) == 0.0  # off
    assert turn_rate_of([], 3.0) == 0.0
    # only the last window counts: a straight run, then 3 s of turning
    hist = _circle(0.0, 2.0, np.arange(0.0, 5.0, 0.05))
    hist += [(5.0 + x, 2.0 * math.cos(0.1 * x), 2.0 * math.sin(0.1 * x)) for x in t]
    assert turn_rate_of(hist, 3.0) == pytest.approx(0.1, rel=1e-2)


def test_below_the_height_the_filter_predicts_along_the_turn_it_saw() -> None:
    """A deck on a 20 m circle at 2 m/s, tracked from 4 m: when the vehicle goes below
    ``velocity_above_m`` the tracker hands the turn rate of the last ``turn_window_s`` to the
    filter, and a 2 s prediction follows the arc (the straight one leaves it by v·ω·t²/2)."""
    w, r = 0.1, 20.0  # 2 m/s

    def deck(t: float) -> tuple[float, float]:  # centre (0, r): starts at the origin, heading north
        return r * math.sin(w * t), r * (1.0 - math.cos(w * t))

    def run(g: TrackGains) -> tuple[TargetTracker, float]:
        tr = TargetTracker(GEOM, g, deck_down_m=-0.8)
        t = 0.0
        for i in range(241):
            t = 0.05 * i
            h = 4.0 if i < 240 else 2.5
            n, e = deck(t)
            tr.on_pose(PoseSample(t, n, e, -0.8 - h, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            res = tr.on_detection(Detection(0.0, 0.0, 0.0, 1.0, 640, 480), t)
            assert res is not None and res.applied
        est = tr.estimate(t + 2.0)
        assert est is not None
        return tr, math.dist((est.north_m, est.east_m), deck(t + 2.0))

    turned, err_turn = run(TrackGains(velocity_above_m=3.0, turn_window_s=3.0))
    straight, err_straight = run(TrackGains(velocity_above_m=3.0, turn_window_s=0.0))
    assert turned.filter.turn_rate_rad_s == pytest.approx(w, rel=0.05)
    assert straight.filter.turn_rate_rad_s == 0.0
    assert err_straight > 0.3
    assert err_turn < 0.5 * err_straight
    # back above the height, the filter predicts straight again (it learns the velocity there)
    turned.on_pose(PoseSample(12.05, *deck(12.05), -4.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    turned.on_detection(Detection(0.0, 0.0, 0.0, 1.0, 640, 480), 12.05)
    assert turned.filter.turn_rate_rad_s == 0.0


# -- closed loop on the shared world ------------------------------------------------------------


@dataclasses.dataclass
class Flight:
    touchdown_error_m: float | None
    on_deck: bool
    t_s: float
    refused: int
    """Detections the tracker refused (at the image border)."""
    lags_m: list[float]
    """Along-track offset of the boat ahead of the vehicle (ground truth), each tick."""
    heights_m: list[float]


def fly(
    gains: TrackGains,
    boat_speed_m_s: float = 2.0,
    duration_s: float = 60.0,
    seed: int = 0,
    pixel_sigma_px: float = 3.0,
    detect_prob: float = 0.9,
    latency_s: float = 0.1,
    blind_below_m: float = 1.2,
    sea_state: int = 1,
    wind: WindParams | None = None,
    blackout_s: tuple[float, float] | None = None,
) -> Flight:
    """The world (``sitl_stub.world``: the vehicle's velocity loop, tilt, the boat, waves)
    stepped at 100 Hz; control at 20 Hz. Each tick the camera sees the boat (ground-truth
    projection, 3 px noise, 10 % dropouts, none below 1.2 m above the deck, as the real
    detector); a detection reaches the controller ``latency_s`` after its capture and is paired
    with the pose of its capture time from the pose buffer. The setpoint reaches the vehicle
    one tick (50 ms) later."""
    rng = np.random.default_rng(seed)
    boat = BoatParams(motion=BoatMotion.STRAIGHT, speed_m_s=boat_speed_m_s, sea_state=sea_state)
    far = PadParams(north_m=1e4, east_m=1e4)
    params = WorldParams(boat=boat, wind=wind or WindParams(), camera=CAM, pad=far, seed=seed)
    heading = math.radians(30.0)
    w = World(params, initial_vehicle((0.0, 0.0, -10.0)), initial_boat(boat, 2.5, -2.0, heading))
    tracker = TargetTracker(GEOM, gains, deck_down_m=-DECK_H)
    refused = 0
    pending: deque[tuple[float, float, float]] = deque()
    cmd = np.zeros(3)
    next_cmd = np.zeros(3)
    lags: list[float] = []
    heights: list[float] = []
    fwd = np.array([math.cos(heading), math.sin(heading)])
    for _ in range(round(duration_s * 20)):
        cmd = next_cmd
        for _ in range(5):
            w.step(0.01, cmd, None, True)
        if w.contact != Contact.AIR:
            break
        v = w.vehicle
        now = w.t_s
        (n, e, d), (vn, ve, vd) = (float(x) for x in v.pos_m), (float(x) for x in v.vel_m_s)
        att = (math.degrees(float(a)) for a in (v.roll_rad, v.pitch_rad, v.yaw_rad))
        assert tracker.on_pose(PoseSample(now, n, e, d, vn, ve, vd, *att))
        truth = ground_truth(CAM, boat, frame_inputs(w))
        dark = blackout_s is not None and blackout_s[0] <= now < blackout_s[1]
        seen = truth.in_view and truth.height_above_deck_m > blind_below_m and not dark
        if seen and rng.random() < detect_prob:
            dx = truth.dx_px + pixel_sigma_px * rng.standard_normal()
            dy = truth.dy_px + pixel_sigma_px * rng.standard_normal()
            pending.append((now, dx, dy))
        while pending and pending[0][0] <= now - latency_s + 1e-9:
            t_cap, dx, dy = pending.popleft()
            at_capture = tracker.poses.at(t_cap)
            assert at_capture is not None
            h = -at_capture.down_m - DECK_H + 0.05 * rng.standard_normal()  # altitude − freeboard
            det = Detection(dx, dy, 0.0, 1.0, CAM.width_px, CAM.height_px)
            if tracker.on_detection(det, t_cap, h) is None:
                refused += 1  # at the image border
        next_cmd = np.array(tracker.command(now).ned)
        h_now = -d - DECK_H
        rel = np.array([w.boat.north_m, w.boat.east_m]) - v.pos_m[:2]
        lags.append(float(rel @ fwd))
        heights.append(h_now)
    td = w.touchdowns[-1] if w.touchdowns else None
    return Flight(
        None if td is None else td.error_m,
        bool(td and td.on_deck),
        w.t_s,
        refused,
        lags,
        heights,
    )


def test_it_lands_on_a_boat_at_2_m_s_within_0_3_m() -> None:
    f = fly(TrackGains(kp_per_s=1.0, kd=0.0, descent_m_s=0.3))
    assert f.on_deck, f
    assert f.touchdown_error_m is not None and f.touchdown_error_m < 0.3, f.touchdown_error_m
    # 7.7 m at 0.3 m/s and the final 1.5 m at 0.7 m/s: 27.8 s, plus the first convergence.
    assert 28.0 < f.t_s < 33.0
    # While descending it kept up with the boat (after the first 5 s of convergence): measured
    # 0.03-0.08 m on seeds 0-7.
    assert max(abs(x) for x in f.lags_m[100:]) < 0.2


def test_it_lands_through_wind_waves_and_a_camera_blackout() -> None:
    """The evaluation's 2 m/s scenario (sea state 3, 4 m/s wind, 0.8 m/s gusts) with a 2 s
    camera blackout half-way down: the filter's prediction carries the vehicle through."""
    f = fly(
        TrackGains(),
        seed=3,
        sea_state=3,
        wind=WindParams(4.0, 120.0, 0.8),
        blackout_s=(15.0, 17.0),
    )
    assert f.on_deck, f
    assert f.touchdown_error_m is not None and f.touchdown_error_m < 0.3, f.touchdown_error_m
    during = f.lags_m[300:340]  # ticks at 15-17 s
    assert max(abs(x) for x in during) < 0.35  # stopping in the dark: 4 m


def test_without_the_feed_forward_it_lags_by_v_over_kp() -> None:
    """The P-law follows a 2 m/s boat v/kp = 2 m behind: outside the descent cone below 8 m,
    so it never lands; with the feed-forward the same gains ride over the deck."""
    kp = 1.0
    p_law = fly(TrackGains(kp_per_s=kp, feedforward=False), duration_s=30.0)
    lag = float(np.mean(p_law.lags_m[300:]))  # the last 15 s, steady
    assert lag == pytest.approx(2.0 / kp, rel=0.15), lag
    assert not p_law.on_deck
    assert min(p_law.heights_m) > 6.0  # held at the height where the cone is 2 m wide
    with_ff = fly(TrackGains(kp_per_s=kp), duration_s=30.0)
    assert abs(float(np.mean(with_ff.lags_m[300:]))) < 0.15
    # A stiffer P-law lags less but still by about v/kp.
    stiff = fly(TrackGains(kp_per_s=2.5, feedforward=False), duration_s=20.0)
    assert float(np.mean(stiff.lags_m[200:])) == pytest.approx(2.0 / 2.5, rel=0.2)


# -- in the evaluation environment -------------------------------------------------------------


def test_the_track_agent_lands_in_the_fast_environment_on_a_2_m_s_boat() -> None:
    """``LandingEnv.step_velocity`` + ``TrackAgent``: the error model's detections, every
    substep's pose, sea state 3 and wind; the P-controller loses this boat (EVALUATION.md)."""
    from flightapp.policy.env import EnvConfig, LandingEnv, Placement
    from flightapp.policy.evaluation import TrackAgent, run_attempt, scenario_env

    cfg = scenario_env(EnvConfig(control_period_s=0.1, extra_latency_s=0.05), "boat 2 m/s", "fast")
    env = LandingEnv(cfg)
    agent = TrackAgent(cfg)
    p = Placement((3.0, -2.5), math.radians(200.0), 2.0, world_seed=5, sea_state=3,
                  wind_speed_m_s=4.0, wind_from_deg=70.0)  # fmt: skip
    _, info = env.reset(seed=1, options={"placement": p})
    assert info["pose"].t_s == info["t_s"] and info["detections"][-1][0] == info["t_s"]
    _, _, _, _, info = env.step_velocity(agent.act_ned(info))
    assert len(info["poses"]) == 6  # 0.1 s: 2 camera frames x 3 substeps of 17 ms
    assert [t for t, _ in info["detections"]] == [info["t_s"]]
    with pytest.raises(ValueError, match="non-finite"):
        env.step_velocity((math.nan, 0.0, 0.0))
    result = run_attempt(env, agent, p, seed=1)
    assert result["outcome"] == "deck" and result["error_m"] < 0.3, result
    assert agent.last is not None and agent.last.tracking


def test_flightapp_evaluate_runs_the_tracking_controller(tmp_path: Path) -> None:
    import json

    from flightapp.policy import cli

    root = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(prog="flightapp")
    cli.add_parsers(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "eval.json"
    args = parser.parse_args(
        [
            *("evaluate", "--mode", "fast", "--tests", "2", "--attempts", "1"),
            *("--scenario", "boat 1 m/s", "--controller", "p+track", "--out", str(out)),
            *("--model", str(root / "models/actor.onnx"), "--track-set", "kp_per_s=0.8"),
            *("--baseline", str(root / "configs/baseline.yaml")),
        ]
    )
    assert cli.run(args) == cli.EXIT_OK
    report = json.loads(out.read_text())
    assert set(report["results"]) == {"boat 1 m/s / p-controller", "boat 1 m/s / track"}
    assert report["track_gains"]["kp_per_s"] == 0.8
    assert report["results"]["boat 1 m/s / track"]["summary"]["tests"] == 2
    bad = parser.parse_args(["evaluate", "--model", str(root / "models/actor.onnx"),
                             "--controller", "track", "--track-set", "kp=1"])  # fmt: skip
    assert cli.run(bad) == cli.EXIT_USAGE
