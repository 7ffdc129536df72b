"""The final descent's jump gate (flightapp/safety/jump_gate.py): in FINAL a detection that puts
the deck further from the last admitted one than ``max_jump_m`` is not flown."""

from __future__ import annotations

import math

import pytest

from flightapp.safety.jump_gate import GatePose, JumpGate
from flightapp.vision.detection import Detection


def det(dx: float, dy: float, w: int = 640) -> Detection:
    return Detection(dx, dy, 1000.0, 0.9, w, w * 3 // 4)


def test_offsets_are_metres_on_the_deck_plane() -> None:
    gate = JumpGate(0.3, 90.0)  # f = 320 px at 640 px
    assert gate.offset_m(det(320, -160), 2.0) == pytest.approx((2.0, -1.0))
    assert gate.offset_m(det(160, 0, w=320), 1.0) == pytest.approx((1.0, 0.0))


def test_the_learned_detectors_jump_at_one_metre_is_rejected_in_the_final_descent() -> None:
    """The flight of the module's docstring: (-7, 10) px then (199, -131) px at 1.03 m."""
    gate = JumpGate(0.3, 90.0)
    assert gate.judge(det(-7, 10), 1, 1.05, final=True).admitted
    verdict = gate.judge(det(199, -131), 2, 1.03, final=True)
    assert not verdict.admitted and verdict.jump_m == pytest.approx(0.80, abs=0.02)
    # what followed agreed with it, but never with the last admitted answer: all rejected
    for seq, (dx, dy, h) in enumerate([(296, -169, 0.98), (296, -153, 0.88), (265, -152, 0.86)]):
        assert not gate.judge(det(dx, dy), 3 + seq, h, final=True).admitted
    assert gate.judge(det(-5, 12), 9, 0.8, final=True).admitted  # the deck again


def test_above_the_final_descent_every_detection_is_admitted_and_becomes_the_reference() -> None:
    gate = JumpGate(0.3, 90.0)
    assert gate.judge(det(0, 0), 1, 3.0, final=False).admitted
    jumped = gate.judge(det(200, 0), 2, 3.0, final=False)
    assert jumped.admitted and jumped.jump_m == pytest.approx(1.875)
    # the same place seen lower: 1.875 m is 429 px at 1.4 m (the vehicle came straight down)
    assert gate.judge(det(428, 0), 3, 1.4, final=True).admitted
    assert not gate.judge(det(200, 0), 4, 1.4, final=True).admitted  # the old pixels: 1 m off


def test_small_steps_in_the_final_descent_move_the_reference() -> None:
    """A deck drifting across the view frame by frame stays admitted, however far it goes."""
    gate = JumpGate(0.3, 90.0)
    for i in range(40):
        assert gate.judge(det(10.0 * i, 0), i, 1.0, final=True).admitted


def test_a_gust_that_moved_the_vehicle_off_a_deck_it_could_not_see_is_taken_out() -> None:
    """Fault campaign 2026-12-24, seed 2415, flight 35: a 6.7 m/s gust in a 0.9 s gap pushed
    the vehicle 0.3 m; the deck came back 0.31-0.33 m off in the image. In the local frame,
    the vehicle's own motion taken out, it had not moved."""
    for heading in (0.0, 90.0, 217.0):
        gate = JumpGate(0.3, 90.0)
        here = GatePose(3.0, 2.0, 0.0, 0.0, heading)
        assert gate.judge(det(0, 0), 1, 1.0, final=True, pose=here).admitted
        # 0.5 m to the vehicle's right: the deck now shows 0.5 m to the left (160 px at 1 m)
        c, s = math.cos(math.radians(heading)), math.sin(math.radians(heading))
        moved = GatePose(3.0 - 0.5 * s, 2.0 + 0.5 * c, 0.0, 0.0, heading)
        # the same without a pose: rejected (a reference with a pose is not compared with
        # one without, so a fresh gate)
        blind = JumpGate(0.3, 90.0)
        blind.judge(det(0, 0), 1, 1.0, final=True)
        assert not blind.judge(det(-160, 0), 2, 1.0, final=True).admitted
        assert gate.judge(det(-160, 0), 3, 1.0, final=True, pose=moved).admitted
        # a false answer is still one, with the pose: 0.8 m away in both frames
        assert not gate.judge(det(96, 0), 4, 1.0, final=True, pose=moved).admitted


def test_a_deck_the_vehicle_follows_keeps_its_offset_and_is_admitted() -> None:
    """A moving boat: the vehicle moved 1 m north with it between two frames, the offset did
    not change: admitted (the offset test), though the place moved 1 m."""
    gate = JumpGate(0.3, 90.0)
    assert gate.judge(det(20, 10), 1, 1.0, final=True, pose=GatePose(0, 0, 0, 0, 0)).admitted
    assert gate.judge(det(20, 10), 2, 1.0, final=True, pose=GatePose(1, 0, 0, 0, 0)).admitted


def test_each_frame_is_judged_once() -> None:
    gate = JumpGate(0.3, 90.0)
    gate.judge(det(0, 0), 1, 1.0, final=True)
    first = gate.judge(det(300, 0), 2, 1.0, final=True)
    assert not first.admitted
    assert gate.judge(det(300, 0), 2, 1.0, final=True) == first  # same frame, same answer
    assert gate.judged_seq == 2


def test_without_a_height_there_is_no_scale_and_nothing_is_rejected() -> None:
    gate = JumpGate(0.3, 90.0)
    gate.judge(det(0, 0), 1, 1.0, final=True)
    assert gate.judge(det(300, 0), 2, None, final=True).admitted
    assert gate.judge(det(300, 0), 3, math.nan, final=True).admitted


def test_the_image_down_is_behind_the_vehicle_in_the_local_frame() -> None:
    """Heading east: a deck that shows 160 px below the centre at 1 m is 0.5 m west of the
    vehicle. The vehicle then moves 0.5 m west and sees it below itself: the same place."""
    gate = JumpGate(0.3, 90.0)
    assert gate.judge(det(0, 160), 1, 1.0, final=True, pose=GatePose(0, 0, 0, 0, 90)).admitted
    assert gate.judge(det(0, 0), 2, 1.0, final=True, pose=GatePose(0, -0.5, 0, 0, 90)).admitted
    wrong_way = JumpGate(0.3, 90.0)
    wrong_way.judge(det(0, 160), 1, 1.0, final=True, pose=GatePose(0, 0, 0, 0, 90))
    assert not wrong_way.judge(
        det(0, 0), 2, 1.0, final=True, pose=GatePose(0, 0.5, 0, 0, 90)
    ).admitted


def test_the_cameras_tilt_is_taken_out() -> None:
    """A gust rolls the vehicle 20° over a deck that has not moved: at 1 m the deck's image
    moves by tan(20°) ≈ 0.36 m (116 px), which a level camera model would reject."""
    gate = JumpGate(0.3, 90.0)
    assert gate.judge(det(0, 0), 1, 1.0, final=True, pose=GatePose(0, 0, 0, 0, 0)).admitted
    # rolled right, the camera's axis swings to the left: the deck below shows to the right
    dx = 320 * math.tan(math.radians(20))
    assert gate.judge(det(dx, 0), 2, 1.0, final=True, pose=GatePose(0, 0, 20, 0, 0)).admitted
    level = JumpGate(0.3, 90.0)
    level.judge(det(0, 0), 1, 1.0, final=True)
    assert not level.judge(det(dx, 0), 2, 1.0, final=True).admitted


def test_the_reference_stays_however_long_ago_it_was() -> None:
    """No re-anchoring in FINAL: a false answer that persists stays rejected."""
    gate = JumpGate(0.3, 90.0)
    gate.judge(det(0, 0), 1, 1.0, final=True)
    assert not any(gate.judge(det(128, 0), seq, 1.0, final=True).admitted for seq in range(2, 60))


def test_a_pose_that_comes_or_goes_still_compares_with_the_level_model() -> None:
    """A false answer must not slip in at the tick the attitude appears or goes (NaN)."""
    gate = JumpGate(0.3, 90.0)
    gate.judge(det(0, 0), 1, 1.0, final=True)
    nan_pose = GatePose(0, 0, math.nan, 0, 0)
    assert not gate.judge(det(300, 0), 2, 1.0, final=True, pose=GatePose(0, 0, 0, 0, 0)).admitted
    assert gate.judge(det(20, 0), 3, 1.0, final=True, pose=GatePose(0, 0, 0, 0, 0)).admitted
    assert not gate.judge(det(300, 0), 4, 1.0, final=True, pose=nan_pose).admitted


def test_a_ray_above_the_horizon_is_not_flown_in_the_final_descent() -> None:
    gate = JumpGate(0.3, 90.0)
    over = GatePose(0, 0, 80.0, 0, 0)  # rolled 80°: the image's left edge looks up
    assert not gate.judge(det(-320, 0), 1, 1.0, final=True, pose=over).admitted
    assert gate.judge(det(-320, 0), 2, 1.0, final=False, pose=over).admitted


@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan])
def test_a_bad_limit_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="max_jump_m"):
        JumpGate(bad, 90.0)
