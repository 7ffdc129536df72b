"""The values that cross the safety boundary: frames, conversions, decision coherence."""

from __future__ import annotations

import math

import pytest

from flightapp.policy.interface import HorizontalVelocity
from flightapp.safety.types import (
    Phase,
    Rule,
    SafetyAction,
    SafetyDecision,
    VelocitySetpoint,
    normalize_modes,
)


def test_forward_at_heading_east_is_east_and_right_is_south() -> None:
    forward = VelocitySetpoint.from_body(1.0, 0.0, 0.2, heading_deg=90.0)
    right = VelocitySetpoint.from_body(0.0, 1.0, 0.2, heading_deg=90.0)
    assert forward.north_m_s == pytest.approx(0.0, abs=1e-12)
    assert forward.east_m_s == pytest.approx(1.0)
    assert right.north_m_s == pytest.approx(-1.0)
    assert right.east_m_s == pytest.approx(0.0, abs=1e-12)
    assert forward.down_m_s == 0.2


def test_body_to_ned_and_back_is_the_identity_at_any_heading() -> None:
    for heading in (0.0, 37.0, 181.0, -75.0):
        sp = VelocitySetpoint.from_body(0.25, -0.1, 0.3, heading_deg=heading)
        forward, right = sp.to_body(heading)
        assert (forward, right) == pytest.approx((0.25, -0.1))


def test_the_controllers_output_holds_the_current_heading() -> None:
    sp = VelocitySetpoint.from_horizontal(HorizontalVelocity(0.25, 0.0), 0.3, heading_deg=45.0)
    assert sp.yaw_deg == 45.0, "an ArduPilot copter given yaw 0 would turn to face north"
    assert sp.horizontal_speed_m_s == pytest.approx(0.25)


def test_a_nan_heading_gives_a_setpoint_the_nan_guard_will_stop() -> None:
    sp = VelocitySetpoint.from_body(0.25, 0.0, 0.3, heading_deg=math.nan)
    assert not sp.is_finite()
    assert VelocitySetpoint(0.0, 0.0, 0.0, yaw_deg=math.inf).is_finite() is False
    assert VelocitySetpoint.zero().is_finite()


def test_a_stop_always_carries_a_setpoint_and_a_handover_never_does() -> None:
    SafetyDecision(SafetyAction.STOP, VelocitySetpoint.zero(), "stop", Rule.LINK)
    SafetyDecision(SafetyAction.RETURN, None, "rtl", Rule.BATTERY)
    SafetyDecision(SafetyAction.CONTINUE, None, "takeoff: the autopilot flies", Rule.NOMINAL)
    with pytest.raises(ValueError, match="STOP"):
        SafetyDecision(SafetyAction.STOP, None, "stop without a setpoint", Rule.LINK)
    with pytest.raises(ValueError, match="RELEASE"):
        SafetyDecision(SafetyAction.RELEASE, VelocitySetpoint.zero(), "release", Rule.PILOT)


def test_handovers_escalate_hold_then_return_then_land() -> None:
    assert SafetyAction.HOLD.severity < SafetyAction.RETURN.severity < SafetyAction.LAND.severity
    assert not SafetyAction.STOP.hands_over and SafetyAction.STOP.commands_offboard
    assert not SafetyAction.RELEASE.commands_offboard and not SafetyAction.RELEASE.hands_over


def test_phases_and_modes_accept_the_strings_the_mission_writes() -> None:
    assert Phase("descend") is Phase.DESCEND and Phase.DESCEND.offboard and Phase.DESCEND.landing
    assert not Phase.TAKEOFF.offboard
    assert normalize_modes(" offboard ") == frozenset({"OFFBOARD"})
    assert normalize_modes(["takeoff", "HOLD"]) == frozenset({"TAKEOFF", "HOLD"})
