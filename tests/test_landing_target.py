"""``controller.kind: landing_target``'s pure parts: the LANDING_TARGET each autopilot reads, when
the descent is handed over and taken back, and the preflight's judgement (docs/FACTS.md §10)."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flightapp.config import ControllerKind, load_config
from flightapp.errors import ConfigError
from flightapp.landing_target import (
    GATE_CLOSED_S,
    MAX_DECK_SPEED_M_S,
    MAX_ENGAGEMENTS,
    MODE_DWELL_S,
    SPEED_MIN_SPAN_S,
    TAKE_BACK_DECK_SPEED_M_S,
    TRACKED_FOR_S,
    DeckFix,
    DeckMotion,
    Engagement,
    deck_fix,
    landing_target_fields,
    precland_audit,
)
from flightapp.safety.types import Rule, SafetyAction, SafetyDecision, VelocitySetpoint
from flightapp.telemetry import FLIP_WINDOW_S
from sitl_stub.precland import copter_fix, px4_fix


def estimate(north: float, east: float, lost: bool = False) -> SimpleNamespace:
    return SimpleNamespace(north_m=north, east_m=east, lost=lost)


BOAT = Path(__file__).resolve().parents[1] / "configs" / "boat.yaml"
FIX = DeckFix(6.0, 3.0, -0.8, (2.0, 1.0, -6.0), 30.0)
"""The deck 4 m north, 2 m east and 5.2 m below a vehicle heading 30°."""


def test_the_deck_fix_is_the_estimate_at_the_height_below_the_vehicle() -> None:
    fix = deck_fix(estimate(6.0, 3.0), (2.0, 1.0, -6.0), 30.0, 5.2)
    assert fix == DeckFix(6.0, 3.0, pytest.approx(-0.8), (2.0, 1.0, -6.0), 30.0)


@pytest.mark.parametrize(
    ("est", "height"),
    [(None, 5.0), (estimate(1, 1, lost=True), 5.0), (estimate(1, 1), None), (estimate(1, 1), 0.0)],
)
def test_nothing_is_sent_without_a_usable_estimate_or_height(est: object, height: object) -> None:
    assert deck_fix(est, (0.0, 0.0, -5.0), 0.0, height) is None  # type: ignore[arg-type]


def test_a_non_finite_value_is_never_sent() -> None:
    assert deck_fix(estimate(math.nan, 1.0), (0.0, 0.0, -5.0), 0.0, 5.0) is None
    assert deck_fix(estimate(1.0, 1.0), (0.0, 0.0, -5.0), math.inf, 5.0) is None


def test_px4_gets_the_decks_local_ned_position_and_reads_it_back() -> None:
    msg = landing_target_fields("px4", FIX, 123)
    assert (msg["frame"], msg["position_valid"]) == (1, 1)  # MAV_FRAME_LOCAL_NED only
    assert (msg["x"], msg["y"], msg["z"]) == pytest.approx((6.0, 3.0, -0.8))
    read = px4_fix(SimpleNamespace(**msg), 0.0, np.zeros(3))
    assert not isinstance(read, str) and read is not None
    assert (read.north_m, read.east_m, read.down_m) == pytest.approx((6.0, 3.0, -0.8))


def test_ardupilot_gets_local_frd_angles_and_the_slant_range_and_reads_the_deck_back() -> None:
    msg = landing_target_fields("ardupilot", FIX, 123)
    assert (msg["frame"], msg["position_valid"]) == (20, 0)  # MAV_FRAME_LOCAL_FRD, angles
    assert msg["distance"] == pytest.approx(math.sqrt(4**2 + 2**2 + 5.2**2))
    pos = np.array(FIX.vehicle_ned_m)
    read = copter_fix(SimpleNamespace(**msg), 0.0, pos, math.radians(30.0), rangefinder_m=0.0)
    assert not isinstance(read, str) and read is not None
    assert (read.north_m, read.east_m, read.down_m) == pytest.approx((6.0, 3.0, -0.8))


def decision(action: SafetyAction, rule: str = "nominal") -> SafetyDecision:
    needs = action.commands_offboard
    return SafetyDecision(action, VelocitySetpoint.zero() if needs else None, "test", Rule(rule))


GO, STOP = decision(SafetyAction.CONTINUE), decision(SafetyAction.STOP, "target")
STILL = 0.05
"""A still deck's estimated speed, m/s."""


def tracked(e: Engagement, since: float = 0.0) -> Engagement:
    e.observe(True, since, True)
    return e


def test_the_descent_is_handed_over_after_a_second_of_tracking_in_the_descent_on_continue() -> None:
    assert not Engagement().should_engage(GO, True, 10.0, STILL)  # never tracked
    e = tracked(Engagement())
    assert not e.should_engage(GO, True, TRACKED_FOR_S - 0.1, STILL)  # a first fix flickers
    assert e.should_engage(GO, True, TRACKED_FOR_S, STILL)
    assert not e.should_engage(GO, False, 5.0, STILL)  # still searching
    assert not e.should_engage(STOP, True, 5.0, STILL)
    e.observe(False, 5.0, True)
    assert not e.should_engage(GO, True, 5.0, STILL)  # a break in tracking starts the count again
    assert not Engagement(engaged=True, tracking_since=0.0).should_engage(GO, True, 5.0, STILL)


def test_no_mode_change_of_ours_comes_within_the_flip_window_of_the_last() -> None:
    e = tracked(Engagement(switched_t=4.0))
    assert not e.should_engage(GO, True, 4.0 + MODE_DWELL_S - 0.1, STILL)
    assert e.should_engage(GO, True, 4.0 + MODE_DWELL_S, STILL)
    assert MODE_DWELL_S > FLIP_WINDOW_S
    e = Engagement(engaged=True, switched_t=4.0)
    assert e.take_back_reason(STOP, 4.0 + MODE_DWELL_S - 0.1, STILL) is None
    assert e.take_back_reason(STOP, 4.0 + MODE_DWELL_S, STILL) is not None


def test_the_supervisor_takes_it_back_on_its_own_stop_or_climb_but_not_on_continue() -> None:
    e = Engagement(engaged=True)
    assert e.take_back_reason(GO, 10.0, STILL) is None
    assert e.take_back_reason(STOP, 10.0, STILL) is not None
    assert e.take_back_reason(decision(SafetyAction.CLIMB_SEARCH, "camera"), 10.0, STILL)
    handover, our_pause = (
        decision(SafetyAction.HOLD, "link"),
        decision(SafetyAction.STOP, "setpoint"),
    )
    assert e.take_back_reason(handover, 10.0, STILL) is None
    assert e.take_back_reason(our_pause, 10.0, STILL) is None  # the autopilot flies on
    assert Engagement(engaged=False).take_back_reason(STOP, 10.0, STILL) is None


def test_a_moving_or_unknown_deck_or_a_closed_descent_gate_is_never_handed_over() -> None:
    e = tracked(Engagement())
    assert e.should_engage(GO, True, 5.0, MAX_DECK_SPEED_M_S)
    assert not e.should_engage(GO, True, 5.0, MAX_DECK_SPEED_M_S + 0.01)  # track lands it
    assert not e.should_engage(GO, True, 5.0, None)  # no estimate of the deck's motion
    e.observe(True, 5.0, False)  # the boat off-centre: the supervisor pauses the descent
    assert not e.should_engage(GO, True, 5.0, STILL)
    e.observe(True, 5.1, True)
    assert e.should_engage(GO, True, 5.1, STILL)


def test_it_is_taken_back_when_the_descent_gate_stays_closed_or_the_deck_moves() -> None:
    e = Engagement(engaged=True)
    e.observe(True, 10.0, False)
    assert e.take_back_reason(GO, 10.0 + GATE_CLOSED_S - 0.05, STILL) is None  # a flicker
    why = e.take_back_reason(GO, 10.0 + GATE_CLOSED_S, STILL)
    assert why is not None and "descent gate closed" in why
    e.observe(True, 11.0, True)
    assert e.take_back_reason(GO, 11.0, STILL) is None
    assert e.take_back_reason(GO, 11.0, TAKE_BACK_DECK_SPEED_M_S) is None
    why = e.take_back_reason(GO, 11.0, TAKE_BACK_DECK_SPEED_M_S + 0.01)
    assert why is not None and "deck moving" in why
    assert e.take_back_reason(GO, 11.0, None) is None  # the estimate lost: the camera rules act


def test_the_deck_speed_is_the_estimates_displacement_over_the_window() -> None:
    m = DeckMotion()
    for k in range(11):  # 0.5 m/s north for 2 s, at 5 Hz
        m.observe(k * 0.2, (0.1 * k, 0.0))
        if k * 0.2 < SPEED_MIN_SPAN_S - 1e-9:
            assert m.speed_m_s() is None  # a young track gives no speed
    assert m.speed_m_s() == pytest.approx(0.5)
    for k in range(11, 31):  # then still for 4 s: the window forgets the motion
        m.observe(k * 0.2, (1.0, 0.0))
    assert m.speed_m_s() == pytest.approx(0.0)
    m.observe(6.2, None)  # not tracked: the window ends
    assert m.speed_m_s() is None


def test_after_max_engagements_the_descent_stays_the_apps() -> None:
    e = tracked(Engagement(engagements=MAX_ENGAGEMENTS))
    assert not e.should_engage(GO, True, 10.0, STILL)


@pytest.mark.parametrize(
    ("params", "refused"),
    [
        ({"PLND_ENABLED": 0, "PLND_TYPE": None, "PLND_STRICT": None}, "PLND_ENABLED = 1"),
        ({"PLND_ENABLED": 1, "PLND_TYPE": 2, "PLND_STRICT": 1}, "PLND_TYPE = 1"),
        ({"PLND_ENABLED": None, "PLND_TYPE": None, "PLND_STRICT": None}, "PLND_ENABLED = 1"),
    ],
)
def test_ardupilot_without_mavlink_precision_landing_is_refused(
    params: dict[str, int | None], refused: str
) -> None:
    refusals, _ = precland_audit("ardupilot", dict(params))
    assert len(refusals) == 1 and refused in refusals[0]


def test_ardupilot_with_plnd_mavlink_passes_and_strict_0_is_a_warning() -> None:
    assert precland_audit("ardupilot", {"PLND_ENABLED": 1, "PLND_TYPE": 1, "PLND_STRICT": 1}) == (
        [],
        [],
    )
    refusals, warnings = precland_audit(
        "ardupilot", {"PLND_ENABLED": 1, "PLND_TYPE": 1, "PLND_STRICT": 0}
    )
    assert refusals == [] and "PLND_STRICT = 0" in warnings[0]


def test_px4_without_pld_params_is_refused_and_its_fallback_landing_is_a_warning() -> None:
    refusals, _ = precland_audit("px4", {"PLD_BTOUT": None})
    assert refusals and "PLD_BTOUT" in refusals[0]
    refusals, warnings = precland_audit(
        "px4", {"PLD_BTOUT": 5.0, "PLD_SRCH_TOUT": 10.0, "PLD_MAX_SRCH": 3}
    )
    assert refusals == [] and "normal landing" in warnings[0]


def test_the_config_takes_landing_target_and_names_a_wrong_kind() -> None:
    cfg = load_config(BOAT, {"controller.kind": "landing_target"})
    assert cfg.controller.kind == ControllerKind.LANDING_TARGET
    with pytest.raises(ConfigError, match=r"controller\.kind") as err:
        load_config(BOAT, {"controller.kind": "landing-target"})
    assert "landing_target" in str(err.value)  # what was expected
