"""Geofence: judged on where the vehicle will have stopped (v·latency + v²/2a), not only after
the breach; proposals near a bound are clamped so they do not drive into it."""

from __future__ import annotations

import pytest

from flightapp.safety.config import SafetyConfig
from flightapp.safety.geofence import (
    FenceState,
    Geofence,
    max_approach_speed_m_s,
    predict_ned_m,
    stopping_distance_m,
)
from flightapp.safety.target import TargetState
from flightapp.safety.testing import SETTLE_S, Harness, centred_detection
from flightapp.safety.types import Phase, Rule, SafetyAction, VelocitySetpoint

DT = 0.05


def test_stopping_distance_is_v_squared_over_two_a() -> None:
    assert stopping_distance_m(2.0, 2.0) == pytest.approx(1.0)
    # The fastest approach that fits a distance is the inverse of reaction + braking.
    for d in (0.1, 1.0, 7.5):
        v = max_approach_speed_m_s(d, 2.0, 0.2)
        assert v * 0.2 + stopping_distance_m(v, 2.0) == pytest.approx(d)
    assert max_approach_speed_m_s(-0.5, 2.0, 0.2) == 0.0


def test_prediction_adds_reaction_and_braking_along_the_velocity() -> None:
    n, e, d = predict_ned_m((10.0, 0.0, -5.0), (2.0, 0.0, -1.0), latency_s=0.2, decel_m_s2=2.0)
    assert n == pytest.approx(10.0 + 2.0 * 0.2 + 1.0)
    assert e == 0.0
    assert -d == pytest.approx(5.0 + 1.0 * 0.2 + 0.25)


def test_a_fast_drift_toward_the_fence_returns_before_the_breach() -> None:
    h = Harness(phase=Phase.ACQUIRE, proposed=VelocitySetpoint(0.0, 0.0, 0.0))
    n = 20.0
    while n < 30.0:
        n += 3.0 * DT  # a gust pushes the vehicle out at 3 m/s whatever we command
        h.vehicle(position_ned_m=(n, 0.0, -10.0), velocity_ned_m_s=(3.0, 0.0, 0.0))
        if h.tick(DT).action != SafetyAction.CONTINUE:
            break
    assert h.last.action == SafetyAction.RETURN and h.last.rule == Rule.GEOFENCE
    assert n < 30.0 - 2.0, f"RETURN came at {n:.2f} m, not with a stopping margin"
    assert "would stop" in h.last.reason


def test_the_same_place_flying_away_from_the_fence_is_fine() -> None:
    h = Harness(phase=Phase.ACQUIRE, proposed=VelocitySetpoint(-2.0, 0.0, 0.0))
    h.vehicle(position_ned_m=(28.7, 0.0, -10.0), velocity_ned_m_s=(-2.0, 0.0, 0.0))
    d = h.tick()
    assert d.action == SafetyAction.CONTINUE and d.rule == Rule.NOMINAL
    assert d.setpoint == VelocitySetpoint(-2.0, 0.0, 0.0, yaw_deg=0.0)
    # Toward the fence at the same spot, the stop would land 30.1 m out: RETURN now.
    h.vehicle(velocity_ned_m_s=(2.0, 0.0, 0.0))
    assert h.tick().action == SafetyAction.RETURN


def test_already_outside_the_fence_returns() -> None:
    h = Harness(phase=Phase.ACQUIRE)
    h.vehicle(position_ned_m=(0.0, -30.5, -10.0))
    assert h.tick().action == SafetyAction.RETURN
    assert "outside the 30 m fence" in h.last.reason


def test_the_fence_action_can_be_hold() -> None:
    h = Harness(SafetyConfig(fence_action=SafetyAction.HOLD), phase=Phase.ACQUIRE)
    h.vehicle(position_ned_m=(31.0, 0.0, -10.0))
    assert h.tick().action == SafetyAction.HOLD


def test_a_search_toward_the_fence_is_slowed_and_never_reaches_it() -> None:
    h = Harness(phase=Phase.ACQUIRE, proposed=VelocitySetpoint(2.0, 0.0, 0.0), fly=True)
    h.vehicle(position_ned_m=(20.0, 0.0, -10.0))
    h.run(30.0)
    assert all(d.action == SafetyAction.CONTINUE for d in h.decisions), "no RETURN needed"
    north = h.snapshot.position_ned_m[0]
    assert 28.5 < north < 29.0, "it creeps up to the margin (29 m) and stops there"
    assert h.last.rule == Rule.GEOFENCE and "outward speed" in h.last.reason


def test_the_clamp_removes_only_the_outward_part() -> None:
    fence = Geofence(SafetyConfig())
    sp = VelocitySetpoint(1.0, 1.0, 0.0, yaw_deg=10.0)
    clamped, note = fence.clamp(sp, (28.8, 0.0, -10.0), floor_active=True)
    assert clamped.east_m_s == 1.0, "sliding along the fence is allowed"
    assert clamped.north_m_s == pytest.approx(max_approach_speed_m_s(0.2, 2.0, 0.2))
    assert clamped.yaw_deg == 10.0 and note is not None
    assert fence.state == FenceState.CLAMPING
    far, note = fence.clamp(sp, (5.0, 0.0, -10.0), floor_active=True)
    assert far == sp and note is None


def test_a_climb_toward_the_ceiling_is_clamped_and_a_fast_one_returns() -> None:
    h = Harness(phase=Phase.ACQUIRE, proposed=VelocitySetpoint(0.0, 0.0, -2.0))
    h.vehicle(position_ned_m=(0.0, 0.0, -38.0))
    d = h.tick()
    assert d.action == SafetyAction.CONTINUE and d.setpoint is not None
    assert -d.setpoint.down_m_s == pytest.approx(max_approach_speed_m_s(1.0, 2.0, 0.2))
    h.vehicle(position_ned_m=(0.0, 0.0, -39.0), velocity_ned_m_s=(0.0, 0.0, -2.0))
    assert h.tick().action == SafetyAction.RETURN
    assert "ceiling" in h.last.reason


def test_the_floor_stops_a_descent_over_the_water_but_not_onto_the_deck() -> None:
    h = Harness(phase=Phase.ACQUIRE, proposed=VelocitySetpoint(0.0, 0.0, 1.0))
    h.vehicle(position_ned_m=(0.0, 0.0, -1.9))
    d = h.tick()
    assert d.setpoint is not None and d.setpoint.down_m_s == 0.0, "searching: no lower than 2 m"
    assert d.rule == Rule.GEOFENCE and "floor" in d.reason
    # Descending with the boat centred below: the floor is lifted.
    h = Harness(proposed=VelocitySetpoint(0.0, 0.0, 0.3), detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.9), height_m=0.9)
    d = h.tick()
    assert d.action == SafetyAction.CONTINUE and d.setpoint is not None
    assert d.setpoint.down_m_s == 0.3


def test_a_breach_in_the_final_descent_lands_on_the_deck_instead_of_leaving_it() -> None:
    """Without the final-descent allowance (the next test)."""
    h = Harness(
        SafetyConfig(fence_final_allowance_m=0.0),
        proposed=VelocitySetpoint(0.5, 0.0, 0.3),
        detection=centred_detection(),
    )
    h.vehicle(position_ned_m=(29.5, 0.0, -0.5), velocity_ned_m_s=(0.5, 0.0, 0.3), height_m=0.5)
    d = h.run(SETTLE_S)
    assert d.action == SafetyAction.CONTINUE, "following the deck in the final descent"
    assert d.setpoint == VelocitySetpoint(0.5, 0.0, 0.3, yaw_deg=0.0), "not clamped over the deck"
    h.vehicle(position_ned_m=(30.2, 0.0, -0.4))
    d = h.tick()
    assert d.action == SafetyAction.LAND and d.rule == Rule.GEOFENCE
    assert "landing instead" in d.reason


def test_over_a_moving_deck_the_landing_finishes_past_the_fence_within_the_allowance() -> None:
    """The final descent over the deck, riding a 2 m/s boat across the fence: the landing goes
    on (a LAND handover is vertical and the deck sails on); beyond the allowance the fence
    hands over again (over the deck: LAND); with no allowance at once."""
    cfg = SafetyConfig()
    h = Harness(cfg, detection=centred_detection(), proposed=VelocitySetpoint(2.0, 0.0, 0.7))
    n = cfg.fence_radius_m - 2.0
    h.vehicle(position_ned_m=(n, 0.0, -0.5), height_m=0.5, velocity_ned_m_s=(2.0, 0.0, 0.0))
    assert h.run(SETTLE_S, DT).action == SafetyAction.CONTINUE
    assert h.supervisor.status().target == TargetState.FINAL
    while n < cfg.fence_radius_m + cfg.fence_final_allowance_m - 0.1:
        n += 2.0 * DT
        h.vehicle(position_ned_m=(n, 0.0, -0.5), velocity_ned_m_s=(2.0, 0.0, 0.0))
        d = h.tick(DT)
        assert d.action == SafetyAction.CONTINUE, f"{n:.1f} m: {d.reason}"
        assert d.setpoint is not None and d.setpoint.down_m_s > 0.0, "still going down"
    h.vehicle(position_ned_m=(cfg.fence_radius_m + cfg.fence_final_allowance_m + 0.5, 0.0, -0.5))
    d = h.tick(DT)
    assert d.action == SafetyAction.LAND and d.rule == Rule.GEOFENCE

    strict = Harness(
        SafetyConfig(fence_final_allowance_m=0.0),
        detection=centred_detection(),
        proposed=VelocitySetpoint(2.0, 0.0, 0.7),
    )
    strict.vehicle(
        position_ned_m=(cfg.fence_radius_m - 2.0, 0.0, -0.5),
        height_m=0.5,
        velocity_ned_m_s=(2.0, 0.0, 0.0),
    )
    strict.run(SETTLE_S, DT)
    strict.vehicle(position_ned_m=(cfg.fence_radius_m - 0.5, 0.0, -0.5))
    d = strict.tick(DT)
    assert d.action == SafetyAction.LAND and "would stop" in d.reason
