"""Pilot override: a mode we did not ask for means someone else has the vehicle: stop commanding
at once, and never again in this flight."""

from __future__ import annotations

from flightapp.safety.testing import Harness
from flightapp.safety.touchdown import DISARM_CONFIRM_S
from flightapp.safety.types import Phase, Rule, SafetyAction

A = SafetyAction


def test_a_mode_change_by_the_pilot_releases_at_once_and_for_good() -> None:
    h = Harness()
    h.run(0.5)
    h.vehicle(flight_mode="POSCTL")
    d = h.tick()
    assert d.action == A.RELEASE and d.setpoint is None and d.rule == Rule.PILOT
    assert "flight mode POSCTL is not ours (expected OFFBOARD)" in d.reason
    h.vehicle(flight_mode="OFFBOARD")  # even if the pilot switches back
    h.run(2.0)
    assert all(d.action == A.RELEASE and d.setpoint is None for d in h.decisions[-40:])
    assert h.supervisor.setpoint_watchdog() is None
    assert h.supervisor.on_shutdown().action == A.RELEASE, "not even on Ctrl-C"


def test_our_own_mode_change_is_not_an_override_while_the_heartbeat_catches_up() -> None:
    h = Harness()
    h.tick()
    h.expected_mode = "HOLD"  # we asked for HOLD; the 1 Hz heartbeat still says OFFBOARD
    h.run(0.9)
    assert h.last.action != A.RELEASE
    h.vehicle(flight_mode="HOLD")
    h.run(5.0)
    assert h.last.action != A.RELEASE


def test_the_old_mode_after_the_grace_period_is_an_override() -> None:
    h = Harness()
    h.tick()
    h.expected_mode = "RETURN_TO_LAUNCH"
    d = h.run_until(lambda d: d.action == A.RELEASE, timeout_s=3.2)
    assert "expected RETURN_TO_LAUNCH" in d.reason


def test_a_third_mode_during_our_own_change_is_an_override_at_once() -> None:
    h = Harness()
    h.tick()
    h.expected_mode = "HOLD"
    h.tick()
    h.vehicle(flight_mode="ALTCTL")
    assert h.tick().action == A.RELEASE


def test_the_autopilot_ending_its_takeoff_in_hold_is_expected_if_the_mission_says_so() -> None:
    h = Harness(phase=Phase.TAKEOFF, proposed=None, expected_mode={"TAKEOFF", "HOLD"})
    h.vehicle(flight_mode="TAKEOFF")
    d = h.run(1.0)
    assert d.action == A.CONTINUE and d.setpoint is None, "takeoff: the autopilot flies"
    h.vehicle(flight_mode="HOLD")
    assert h.run(1.0).action == A.CONTINUE


def test_an_autopilot_failsafe_is_someone_else_too() -> None:
    h = Harness()
    h.vehicle(flight_mode="LAND")  # e.g. PX4's own offboard-loss or battery failsafe
    assert h.tick().action == A.RELEASE


def test_modes_are_not_judged_before_arming() -> None:
    h = Harness(phase=Phase.GROUND, proposed=None, expected_mode="HOLD")
    h.vehicle(armed=False, in_air=False, landed=True, flight_mode="MANUAL")
    assert h.run(1.0).action == A.CONTINUE


def test_a_disarm_in_the_air_by_someone_else_releases() -> None:
    h = Harness()
    h.tick()
    h.vehicle(armed=False)
    assert h.tick().action == A.CONTINUE, "not yet: it must hold for DISARM_CONFIRM_S"
    d = h.run_until(lambda d: d.action != A.CONTINUE, timeout_s=DISARM_CONFIRM_S + 0.2)
    assert d.action == A.RELEASE and d.rule == Rule.TOUCHDOWN and "disarmed in the air" in d.reason


def test_an_armed_state_that_flickers_is_not_a_disarm() -> None:
    """Two vehicles with one system id: their heartbeats alternate armed and disarmed."""
    h = Harness()
    h.tick()
    for _ in range(10):
        h.vehicle(armed=False)
        h.run(0.5)
        h.vehicle(armed=True)
        h.run(0.5)
    assert {d.action for d in h.decisions} == {A.CONTINUE}


def test_the_mode_of_our_own_handover_is_ours_even_if_the_mission_still_expects_offboard() -> None:
    h = Harness()
    h.vehicle(telemetry_age_s=3.0)
    assert h.tick().action == A.HOLD
    h.vehicle(telemetry_age_s=0.05, flight_mode="HOLD")  # the autopilot did what we asked
    assert h.run(1.5).action == A.HOLD  # (after give_up_hold_s of link the HOLD escalates)
    h.vehicle(flight_mode="POSCTL")  # and then the pilot takes it
    assert h.tick().action == A.RELEASE
