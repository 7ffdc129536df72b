"""The supervisor as a whole: the priority order when several rules fire, the handover latch,
touchdown and disarm, the takeoff phase, shutdown, and total behaviour on garbage telemetry."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from flightapp.safety.config import SafetyConfig
from flightapp.safety.target import TargetState
from flightapp.safety.testing import SETTLE_S, Harness, centred_detection, healthy_snapshot
from flightapp.safety.types import Phase, Rule, SafetyAction, VelocitySetpoint

A = SafetyAction
Fault = Callable[[Harness], None]
IMMEDIATE = SafetyConfig(battery_debounce_s=0.0, estimator_grace_s=0.0)
"""Timed rules fire on their first tick, so that several fire together."""


def pilot(h: Harness) -> None:
    h.vehicle(flight_mode="POSCTL")


def landed_off_deck(h: Harness) -> None:
    h.vehicle(landed=True)


def link_lost(h: Harness) -> None:
    h.vehicle(link_ok=False)


def link_degraded(h: Harness) -> None:
    h.vehicle(telemetry_age_s=0.8)


def nan_proposal(h: Harness) -> None:
    h.proposed = VelocitySetpoint(math.nan, 0.0, 0.3)


def estimator_failed(h: Harness) -> None:
    h.vehicle(position_ok=False)


def battery_low(h: Harness) -> None:
    h.vehicle(battery_frac=0.2)


def fence_breach(h: Harness) -> None:
    h.vehicle(position_ned_m=(29.0, 0.0, -5.0), velocity_ned_m_s=(2.0, 0.0, 0.0))


def camera_blind(h: Harness) -> None:
    h.frame_age_s = 2.5


def target_lost(h: Harness) -> None:
    h.detection_age_s = 1.5


PRIORITY: list[tuple[str, Fault, Rule, SafetyAction]] = [
    ("pilot", pilot, Rule.PILOT, A.RELEASE),
    ("touchdown", landed_off_deck, Rule.TOUCHDOWN, A.HOLD),
    ("link lost", link_lost, Rule.LINK, A.HOLD),
    ("link degraded", link_degraded, Rule.LINK, A.STOP),
    ("nan", nan_proposal, Rule.NAN_GUARD, A.STOP),
    ("estimator", estimator_failed, Rule.ESTIMATOR, A.HOLD),
    ("battery", battery_low, Rule.BATTERY, A.RETURN),
    ("geofence", fence_breach, Rule.GEOFENCE, A.RETURN),
    ("camera", camera_blind, Rule.CAMERA, A.CLIMB_SEARCH),
]


def first_decision_with(*faults: Fault) -> Harness:
    h = Harness(IMMEDIATE)
    h.tick()
    for fault in faults:
        fault(h)
    h.tick()
    return h


PAIRS = [
    (higher, lower)
    for i, higher in enumerate(PRIORITY)
    for lower in PRIORITY[i + 1 :]
    if (higher[0], lower[0]) != ("link lost", "link degraded")  # one link, one state
]


@pytest.mark.parametrize(("higher", "lower"), PAIRS, ids=lambda case: case[0])
def test_the_higher_rule_decides_when_two_fire(
    higher: tuple[str, Fault, Rule, SafetyAction], lower: tuple[str, Fault, Rule, SafetyAction]
) -> None:
    h = first_decision_with(lower[1], higher[1])
    assert (h.last.rule, h.last.action) == (higher[2], higher[3]), h.last.reason


@pytest.mark.parametrize("case", PRIORITY, ids=lambda case: case[0])
def test_each_rule_alone_gives_its_action(case: tuple[str, Fault, Rule, SafetyAction]) -> None:
    h = first_decision_with(case[1])
    assert (h.last.rule, h.last.action) == (case[2], case[3]), h.last.reason


def test_camera_blindness_outranks_the_lost_target_it_causes() -> None:
    h = Harness(detection=centred_detection())
    h.tick()
    camera_blind(h)
    target_lost(h)
    d = h.run(1.5)
    assert d.rule == Rule.CAMERA and d.action == A.CLIMB_SEARCH
    assert h.supervisor.status().target == TargetState.LOST_STOP, "the loss is still counted"
    assert h.supervisor.attempt == 2


def test_everything_at_once_is_the_pilots() -> None:
    h = first_decision_with(*(fault for _, fault, _, _ in PRIORITY))
    assert h.last.action == A.RELEASE


def test_a_handover_only_escalates_hold_then_return_and_never_commands_again() -> None:
    h = Harness(SafetyConfig(battery_debounce_s=0.0))
    h.vehicle(position_ok=False)
    d = h.run_until(lambda d: d.action == A.HOLD, timeout_s=1.0)
    assert d.rule == Rule.ESTIMATOR
    handed_over = len(h.decisions) - 1
    h.vehicle(position_ok=True)
    h.run(1.0)
    assert h.last == d, "the estimator recovered, but the autopilot keeps the vehicle"
    h.vehicle(battery_frac=0.2)
    d = h.tick()
    assert d.action == A.RETURN and d.rule == Rule.BATTERY, "escalated"
    h.vehicle(position_ok=False)
    h.run(1.0)
    assert h.last.action == A.RETURN, "a weaker HOLD does not undo the RETURN"
    assert all(not d.action.commands_offboard for d in h.decisions[handed_over:])


def test_touchdown_on_the_deck_is_confirmed_before_disarming() -> None:
    h = Harness(detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.3), height_m=0.3)
    h.run(SETTLE_S)
    h.vehicle(landed=True, height_m=0.05)
    assert h.run(0.3).action == A.CONTINUE, "touching, not yet confirmed"
    h.vehicle(landed=False)  # the deck heaved away for a moment
    h.tick()
    h.vehicle(landed=True)
    assert h.run(0.4).action == A.CONTINUE, "the confirmation starts over"
    d = h.run_until(lambda d: d.action == A.DISARM, timeout_s=0.3)
    assert d.rule == Rule.TOUCHDOWN and "touchdown on the deck confirmed" in d.reason
    h.vehicle(armed=False)
    assert h.run(1.0).action == A.DISARM, "done, and it stays done"


def test_landed_away_from_the_deck_holds_rather_than_disarming_on_water() -> None:
    h = Harness()
    h.tick()
    h.vehicle(landed=True)
    d = h.tick()
    assert d.action == A.HOLD and "not disarming over what may be water" in d.reason


def test_during_takeoff_nothing_is_streamed_but_handovers_still_fire() -> None:
    h = Harness(phase=Phase.TAKEOFF, proposed=None, expected_mode="TAKEOFF")
    h.vehicle(flight_mode="TAKEOFF", telemetry_age_s=0.8)
    d = h.tick()
    assert d.action == A.CONTINUE and d.setpoint is None, "no stream to stop during takeoff"
    h.vehicle(telemetry_age_s=0.05, position_ned_m=(0.0, 0.0, -39.0), velocity_ned_m_s=(0, 0, -3))
    d = h.tick()
    assert d.action == A.RETURN and d.rule == Rule.GEOFENCE


def test_shutdown_in_the_air_returns() -> None:
    h = Harness(phase=Phase.ACQUIRE, proposed=VelocitySetpoint(1.0, 0.0, 0.0))
    h.tick()
    d = h.supervisor.on_shutdown()
    assert d.action == A.RETURN and d.setpoint is None and d.rule == Rule.SHUTDOWN
    assert h.tick().action == A.RETURN, "latched: the loop cannot take it back"


@pytest.mark.parametrize("armed", [True, False], ids=["armed", "disarmed"])
def test_shutdown_on_the_ground_disarms(armed: bool) -> None:
    h = Harness(phase=Phase.GROUND, proposed=None, expected_mode="HOLD")
    h.vehicle(armed=armed, landed=True, in_air=False, flight_mode="HOLD")
    h.tick()
    d = h.supervisor.on_shutdown()
    assert d.action == A.DISARM and d.setpoint is None


def test_shutdown_over_the_deck_lands_and_the_decision_is_latched() -> None:
    h = Harness(detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    d = h.supervisor.on_shutdown()
    assert d.action == A.LAND and d.rule == Rule.SHUTDOWN
    assert h.tick().action == A.LAND, "later ticks keep it"


def test_shutdown_can_hold_and_never_weakens_a_handover() -> None:
    h = Harness(SafetyConfig(shutdown_action=A.HOLD))
    h.tick()
    assert h.supervisor.on_shutdown().action == A.HOLD
    h = Harness(SafetyConfig(shutdown_action=A.HOLD, battery_debounce_s=0.0))
    h.vehicle(battery_frac=0.2)
    assert h.tick().action == A.RETURN
    assert h.supervisor.on_shutdown().action == A.RETURN


def test_garbage_telemetry_never_raises_and_never_continues() -> None:
    h = Harness()
    h.tick()
    nan = math.nan
    h.snapshot = healthy_snapshot(
        h.clock(), position_ned_m=(nan, nan, nan), velocity_ned_m_s=(nan, nan, nan),
        heading_deg=nan, height_m=nan, battery_frac=nan, battery_v=nan,
        telemetry_age_s=nan, heartbeat_age_s=-50.0,
    )  # fmt: skip
    for _ in range(20):
        d = h.tick()
        assert d.action != A.CONTINUE and d.reason
    assert h.last.action == A.HOLD


def test_untrustworthy_ages_count_as_never_seen() -> None:
    h = Harness(detection_age_s=-20.0)  # a stamp from another clock
    d = h.tick()
    assert d.setpoint is not None and d.setpoint.down_m_s == 0.0, "not a fresh detection"


def test_an_unknown_phase_is_a_programming_error() -> None:
    h = Harness()
    with pytest.raises(ValueError, match="landing"):
        h.supervisor.decide(h.snapshot, h.proposed, 0.05, 0.03, "OFFBOARD", "landing")


def test_every_decision_of_a_busy_flight_has_a_reason_and_the_status_is_loggable() -> None:
    h = Harness(detection=centred_detection(), fly=True)
    h.run(1.0)
    h.detection_age_s = None
    h.run(3.0)
    h.detection_age_s = 0.05
    h.run(2.0)
    h.vehicle(flight_mode="POSCTL")
    h.run(0.5)
    assert all(d.reason and d.rule for d in h.decisions)
    status = h.supervisor.status().as_dict()
    assert status["pilot"] == "overridden" and status["attempt"] == 2
    assert all(isinstance(v, str | int | type(None)) for v in status.values())


@pytest.mark.parametrize("fault", [link_lost, estimator_failed], ids=["link", "estimator"])
def test_a_handover_over_the_deck_lands_instead_of_hovering_off_a_moving_deck(
    fault: Fault,
) -> None:
    h = Harness(IMMEDIATE, detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    fault(h)
    d = h.tick()
    assert d.action == A.LAND and "over the deck in the final descent: landing instead" in d.reason


def test_giving_up_still_escalates_to_return_whatever_phase_the_mission_reports_next() -> None:
    h = Harness(SafetyConfig(max_attempts=1))
    h.detection_age_s = None
    d = h.run_until(lambda d: d.action == A.HOLD, timeout_s=2.0)
    assert d.rule == Rule.TARGET
    h.phase, h.proposed = Phase.TAKEOFF, None  # the mission stopped commanding
    d = h.run_until(lambda d: d.action != A.HOLD, timeout_s=2.5)
    assert d.action == A.RETURN


def test_after_a_handover_a_mission_reporting_ground_is_still_watched() -> None:
    h = Harness(SafetyConfig(battery_debounce_s=0.0))
    h.vehicle(telemetry_age_s=3.0)
    assert h.tick().action == A.HOLD
    h.phase, h.proposed = Phase.GROUND, None  # the mission calls its own state "aborted"
    h.vehicle(telemetry_age_s=0.05, flight_mode="HOLD", battery_frac=0.2)
    assert h.tick().action == A.RETURN, "the battery still escalates"
    h.vehicle(flight_mode="POSCTL")
    assert h.tick().action == A.RELEASE, "and the pilot is still noticed"


# -- the flight timeout, faults and the one link rule -------------------------------------------


def test_the_flight_timeout_returns_once_the_timer_runs_out() -> None:
    h = Harness()
    h.supervisor.start_flight_timer(2.0)
    assert h.run(1.9).action == A.CONTINUE
    d = h.run(0.2)
    assert d.action == A.RETURN and d.rule == Rule.TIMEOUT and "flight timeout (2 s)" in d.reason


def test_the_flight_timeout_never_overrides_the_touchdown_disarm() -> None:
    h = Harness(detection=centred_detection())
    h.supervisor.start_flight_timer(0.5)
    h.vehicle(position_ned_m=(0.0, 0.0, -0.3), height_m=0.3)
    h.tick()
    h.vehicle(landed=True, height_m=0.05)
    d = h.run_until(lambda d: d.action == A.DISARM, timeout_s=2.0)
    assert h.clock() > 1000.5, "the timer has run out by now"
    assert d.rule == Rule.TOUCHDOWN
    assert A.RETURN not in {d.action for d in h.decisions}, "never leave the deck for home"


def test_the_flight_timeout_never_overrides_the_pilot() -> None:
    h = Harness()
    h.supervisor.start_flight_timer(0.1)
    h.vehicle(flight_mode="POSCTL")
    h.run(0.5)
    assert {d.action for d in h.decisions} == {A.RELEASE}


def test_a_fault_in_a_tick_hands_over_like_a_shutdown_and_is_latched() -> None:
    h = Harness(phase=Phase.ACQUIRE)
    h.tick()
    d = h.supervisor.on_fault("TypeError: boom")
    assert d.action == A.RETURN and d.rule == Rule.FAULT and "TypeError: boom" in d.reason
    assert h.tick().action == A.RETURN, "latched"


def test_a_fault_over_the_deck_lands() -> None:
    h = Harness(detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    assert h.supervisor.on_fault("ValueError").action == A.LAND


@pytest.mark.parametrize(
    ("fields", "lost"),
    [
        ({}, False),
        ({"link_ok": False}, True),
        ({"heartbeat_age_s": 3.0}, True),
        ({"telemetry_age_s": 2.5}, True),
        ({"telemetry_age_s": 0.8}, False),  # degraded: stop, not lost
        ({"heartbeat_age_s": math.nan}, True),
    ],
)
def test_link_lost_outside_a_tick_is_the_link_rule(fields: dict[str, object], lost: bool) -> None:
    h = Harness()
    snap = healthy_snapshot(h.clock(), **fields)
    assert h.supervisor.link_lost(snap) is lost
    h.vehicle(**fields)
    ruled = h.tick()
    assert (ruled.rule == Rule.LINK and ruled.action == A.HOLD) is lost
