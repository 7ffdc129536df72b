"""Watchdogs: link loss, low battery, estimator health, camera, NaN from the model, and the
setpoint watchdog that replaces MAVSDK's forever-resent setpoint with a stop."""

from __future__ import annotations

import math

import pytest

from flightapp.safety.config import SafetyConfig
from flightapp.safety.target import TargetState
from flightapp.safety.testing import SETTLE_S, Harness, centred_detection
from flightapp.safety.types import Phase, Rule, SafetyAction, VelocitySetpoint

A = SafetyAction
NAN_SETPOINT = VelocitySetpoint(math.nan, 0.0, 0.3)


def over_the_deck(h: Harness) -> Harness:
    h.detection = centred_detection()
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    assert h.supervisor.status().target == TargetState.FINAL
    return h


# ── link ──────────────────────────────────────────────────────────────────────────────────


def test_stale_telemetry_stops_and_fresh_telemetry_resumes() -> None:
    h = Harness()
    h.vehicle(telemetry_age_s=0.6)
    d = h.tick()
    assert d.action == A.STOP and d.rule == Rule.LINK and d.setpoint == VelocitySetpoint.zero(0.0)
    h.vehicle(telemetry_age_s=0.05)
    assert h.tick().action == A.CONTINUE, "a short gap does not end the landing"


def test_a_lost_link_asks_for_hold_and_never_commands_again() -> None:
    h = Harness()
    h.vehicle(telemetry_age_s=2.5)
    d = h.tick()
    assert d.action == A.HOLD and d.setpoint is None and d.rule == Rule.LINK
    assert "autopilot's own link-loss failsafe" in d.reason
    h.vehicle(telemetry_age_s=0.05)
    h.run(1.5)
    assert h.last.action == A.HOLD, "the link must be back for give_up_hold_s first"
    assert h.last.setpoint is None


def test_a_link_back_after_a_loss_returns_instead_of_hovering_for_ever() -> None:
    """A lossy link (three heartbeats missed in a row) ended the landing in HOLD, and the HOLD
    lasted until the pilot (fault campaign, docs/RELIABILITY.md). Once the link has been back for
    give_up_hold_s the supervisor escalates to RETURN, which can then arrive; never offboard."""
    h = Harness()
    h.vehicle(heartbeat_age_s=2.6)
    assert h.tick().action == A.HOLD
    h.vehicle(heartbeat_age_s=0.3)
    h.run(1.0)
    h.vehicle(heartbeat_age_s=2.7)  # lost again: the count starts over
    assert h.tick().action == A.HOLD
    h.vehicle(heartbeat_age_s=0.3)
    h.run(1.5)
    assert h.last.action == A.HOLD
    d = h.run(1.0)
    assert d.action == A.RETURN and d.rule == Rule.LINK and d.setpoint is None
    assert "link back" in d.reason
    assert h.run(2.0).action == A.RETURN, "latched: never back to offboard"


@pytest.mark.parametrize(
    ("fields", "why"),
    [
        ({"link_ok": False}, "disconnected"),
        ({"heartbeat_age_s": 2.6}, "no heartbeat for 2.6 s"),
        ({"heartbeat_age_s": math.nan}, "no heartbeat"),
    ],
)
def test_heartbeat_loss_is_a_lost_link(fields: dict[str, object], why: str) -> None:
    h = Harness()
    h.vehicle(**fields)
    d = h.tick()
    assert d.action == A.HOLD and why in d.reason


def test_an_old_snapshot_counts_as_stale_telemetry() -> None:
    h = Harness()
    h.tick()
    h.clock.advance(0.6)  # the mission hands over a snapshot taken 0.6 s ago
    d = h.supervisor.decide(h.snapshot, h.proposed, 0.05, 0.03, "OFFBOARD", Phase.DESCEND)
    assert d.action == A.STOP and d.rule == Rule.LINK


# ── battery ───────────────────────────────────────────────────────────────────────────────


def test_low_battery_returns_after_the_debounce_and_a_short_sag_does_not() -> None:
    h = Harness()
    h.vehicle(battery_frac=0.25)
    h.run(1.0)
    assert h.last.action == A.CONTINUE, "a climb's sag"
    h.vehicle(battery_frac=0.6)
    h.run(1.5)
    h.vehicle(battery_frac=0.25)
    d = h.run_until(lambda d: d.action != A.CONTINUE, timeout_s=2.2)
    assert d.action == A.RETURN and d.rule == Rule.BATTERY and "25%" in d.reason
    h.vehicle(battery_frac=0.4)  # unloaded, the voltage recovers: the charge does not
    assert h.run(1.0).action == A.RETURN


def test_critical_battery_lands_over_the_deck_and_returns_elsewhere() -> None:
    fast = SafetyConfig(battery_debounce_s=0.0)
    h = Harness(fast)
    h.vehicle(battery_frac=0.10)
    d = h.tick()
    assert d.action == A.RETURN and "not over the deck" in d.reason
    h = over_the_deck(Harness(fast))
    h.vehicle(battery_frac=0.10)
    d = h.tick()
    assert d.action == A.LAND and d.rule == Rule.BATTERY


def test_low_battery_in_the_final_descent_finishes_the_landing() -> None:
    h = over_the_deck(Harness(SafetyConfig(battery_debounce_s=0.0)))
    h.vehicle(battery_frac=0.25)
    d = h.tick()
    assert d.action == A.CONTINUE and d.setpoint is not None and d.setpoint.down_m_s == 0.3


def test_a_voltage_threshold_works_without_a_charge_estimate() -> None:
    h = Harness(SafetyConfig(battery_warn_v=14.8, battery_debounce_s=0.0))
    h.vehicle(battery_frac=None, battery_v=14.6)
    assert h.tick().action == A.RETURN


# ── estimator ─────────────────────────────────────────────────────────────────────────────


def test_an_unhealthy_estimator_stops_then_holds_before_px4_would_blind_land() -> None:
    h = Harness()
    h.vehicle(position_ok=False)
    d = h.tick()
    assert d.action == A.STOP and d.rule == Rule.ESTIMATOR
    d = h.run_until(lambda d: d.action != A.STOP, timeout_s=0.6)
    assert d.action == A.HOLD and "position estimate not ok" in d.reason


@pytest.mark.parametrize(
    "fields",
    [
        {"home_ok": False},
        {"position_ned_m": (math.nan, 0.0, -5.0)},
        {"velocity_ned_m_s": (0.0, math.inf, 0.0)},
    ],
)
def test_no_home_or_a_nan_pose_is_an_unhealthy_estimator(fields: dict[str, object]) -> None:
    h = Harness(SafetyConfig(estimator_grace_s=0.0, estimator_action=A.RETURN))
    h.vehicle(**fields)
    d = h.tick()
    assert d.action == A.RETURN and d.rule == Rule.ESTIMATOR


def test_a_healthy_estimator_again_within_the_grace_resumes() -> None:
    h = Harness()
    h.vehicle(position_ok=False)
    h.run(0.2)
    h.vehicle(position_ok=True)
    assert h.tick().action == A.CONTINUE


# ── camera ────────────────────────────────────────────────────────────────────────────────


def test_a_dark_camera_climbs_then_holds_then_returns() -> None:
    h = Harness(frame_age_s=0.03)
    h.tick()
    h.frame_age_s, h.detection_age_s = None, None  # the stream stops
    d = h.run_until(lambda d: d.rule == Rule.CAMERA, timeout_s=2.2)
    assert d.action == A.CLIMB_SEARCH and "no frame for 2.0" in d.reason
    d = h.run_until(lambda d: d.action != A.CLIMB_SEARCH, timeout_s=3.2)
    assert d.action == A.HOLD and d.rule == Rule.CAMERA and "camera dead" in d.reason
    d = h.run_until(lambda d: d.action != A.HOLD, timeout_s=2.2)
    assert d.action == A.RETURN
    h.frame_age_s = 0.03  # too late: the vehicle has been handed over
    assert h.run(1.0).action == A.RETURN


def test_frames_coming_back_end_the_blindness() -> None:
    h = Harness(frame_age_s=2.5, detection_age_s=2.5)
    assert h.tick().action == A.CLIMB_SEARCH
    h.frame_age_s, h.detection_age_s = 0.03, 0.05
    d = h.run(0.5)
    assert d.rule != Rule.CAMERA


# ── NaN guard and the setpoint watchdog ───────────────────────────────────────────────────


def test_one_nan_from_the_model_stops_for_that_tick_only() -> None:
    h = Harness()
    h.proposed = NAN_SETPOINT
    d = h.tick()
    assert d.action == A.STOP and d.rule == Rule.NAN_GUARD and d.setpoint is not None
    assert d.setpoint.is_finite()
    h.proposed = VelocitySetpoint(0.1, 0.0, 0.3)
    assert h.tick().action == A.CONTINUE
    assert h.supervisor.status().nan_total == 1


def test_repeated_nan_from_the_model_holds() -> None:
    h = Harness()
    for _ in range(4):
        h.proposed = VelocitySetpoint(0.0, math.inf, 0.3)
        assert h.tick().action == A.STOP
        h.proposed = VelocitySetpoint(0.0, 0.0, 0.3)
        assert h.tick().action == A.CONTINUE
    h.proposed = NAN_SETPOINT
    d = h.tick()
    assert d.action == A.HOLD and "5 NaN/inf proposals within 1 s" in d.reason


def test_a_broken_policy_held_for_the_give_up_time_returns() -> None:
    """Fault campaign ``nan_model`` (2026-12-24): the HOLD hovered until the runner's pilot in
    3 of 4 flights. The mission stops proposing after the handover; the guard stays FAILED."""
    h = Harness(proposed=NAN_SETPOINT)
    d = h.run_until(lambda d: d.action == A.HOLD, timeout_s=1.0)
    held_t = h.clock()
    h.proposed = None  # handed over: the mission proposes nothing more
    h.phase = Phase.GROUND  # what the mission reports once aborted (mission_types.py)
    d = h.run_until(lambda d: d.action != A.HOLD, timeout_s=h.config.give_up_hold_s + 0.2)
    assert d.action == A.RETURN and d.rule == Rule.NAN_GUARD, d
    assert h.clock() - held_t >= h.config.give_up_hold_s
    assert "the policy is broken" in d.reason and "needs no policy" in d.reason
    assert h.run(3.0).action == A.RETURN


def test_nan_spread_wider_than_the_window_does_not_hold() -> None:
    h = Harness()
    for _ in range(8):
        h.proposed = NAN_SETPOINT
        assert h.tick().action == A.STOP
        h.proposed = VelocitySetpoint(0.0, 0.0, 0.3)
        h.run(0.5)
    assert h.last.action == A.CONTINUE


def test_a_missing_proposal_is_a_stop_not_silence() -> None:
    h = Harness(proposed=None)
    d = h.tick()
    assert (
        d.action == A.STOP and d.rule == Rule.SETPOINT and d.setpoint == VelocitySetpoint.zero(0.0)
    )


def test_a_stalled_control_loop_is_replaced_by_a_stop_at_once() -> None:
    h = Harness(proposed=VelocitySetpoint(2.0, 0.0, 0.0, yaw_deg=30.0))
    h.tick()
    h.clock.advance(0.25)
    assert h.supervisor.setpoint_watchdog() is None, "within setpoint_timeout_s"
    h.clock.advance(0.1)
    d = h.supervisor.setpoint_watchdog()
    assert d is not None and d.action == A.STOP and d.rule == Rule.WATCHDOG
    assert d.setpoint == VelocitySetpoint.zero(30.0), "zero velocity, same heading"
    assert h.supervisor.setpoint_watchdog() is not None, "and again at every poll while stalled"
    assert h.supervisor.status().watchdog_trips == 1
    h.tick()
    assert h.supervisor.setpoint_watchdog() is None, "the loop is back"


def test_the_watchdog_is_quiet_when_nothing_is_streamed() -> None:
    h = Harness()
    h.vehicle(telemetry_age_s=3.0)
    assert h.tick().action == A.HOLD
    h.clock.advance(5.0)
    assert h.supervisor.setpoint_watchdog() is None


def test_a_proposal_faster_than_the_limits_is_cut() -> None:
    h = Harness(proposed=VelocitySetpoint(3.0, 4.0, 2.0))
    d = h.tick()
    assert d.action == A.CONTINUE and d.rule == Rule.LIMITS and d.setpoint is not None
    assert d.setpoint.horizontal_speed_m_s == pytest.approx(2.0)
    assert d.setpoint.north_m_s == pytest.approx(1.2) and d.setpoint.down_m_s == 1.0
