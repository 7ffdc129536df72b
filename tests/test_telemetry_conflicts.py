"""Telemetry no single vehicle could send: two vehicles with one system id (MAVSDK merges them
into one System), seen as positions that jump and armed/mode values that flip back."""

from __future__ import annotations

import math

from flightapp.safety.testing import Harness, centred_detection
from flightapp.safety.types import Phase, Rule, SafetyAction
from flightapp.telemetry import RESET_AFTER, PositionNed, Stamped, TelemetryCache


def at(n: float, e: float, d: float) -> PositionNed:
    return PositionNed(n, e, d, 0.0, 0.0, 0.0)


def test_a_position_jump_no_vehicle_can_make_is_refused_and_counted() -> None:
    c = TelemetryCache()
    assert c.offer_position(Stamped(at(0, 0, -9.0), 0.00))
    assert c.offer_position(Stamped(at(0.5, 0, -9.0), 0.05))  # 10 m/s: fine
    assert not c.offer_position(Stamped(at(0.5, 0, 0.0), 0.10))  # 9 m down in 0.05 s
    assert c.position is not None and c.position.value.down_m == -9.0, "the old value stays"
    assert c.conflict_total == 1 and "jumped 9.0 m" in (c.recent_conflict(0.1) or "")
    assert c.recent_conflict(100.0) is None, "conflicts are forgotten after a while"


def test_interleaved_positions_from_two_vehicles_keep_the_first_one() -> None:
    c = TelemetryCache()
    t = 0.0
    for _ in range(50):
        c.offer_position(Stamped(at(0, 0, -9.0), t))  # ours, hovering
        c.offer_position(Stamped(at(3, 2, 0.0), t + 0.02))  # the other, on the ground
        t += 0.05
    assert c.position is not None and c.position.value.down_m == -9.0
    assert c.conflict_total == 50


def test_a_genuine_large_reset_is_believed_after_a_run_of_refusals() -> None:
    c = TelemetryCache()
    c.offer_position(Stamped(at(0, 0, -5.0), 0.0))
    results = [c.offer_position(Stamped(at(40, 0, -5.0), 0.05 * (i + 1))) for i in range(30)]
    assert results[:RESET_AFTER] == [False] * RESET_AFTER
    assert results[RESET_AFTER] is True


def test_a_nan_position_is_refused() -> None:
    c = TelemetryCache()
    c.offer_position(Stamped(at(0, 0, -5.0), 0.0))
    assert not c.offer_position(Stamped(at(math.nan, 0, -5.0), 0.05))


def test_armed_flipping_back_within_moments_is_a_conflict_but_a_real_disarm_is_not() -> None:
    c = TelemetryCache()
    c.offer_flipping("armed", Stamped(True, 0.0))
    c.offer_flipping("armed", Stamped(False, 10.0))  # a disarm
    assert c.conflict_total == 0
    c.offer_flipping("armed", Stamped(True, 10.4))  # and back within 0.4 s: two senders
    assert c.conflict_total == 1 and "armed flipped" in (c.recent_conflict(10.5) or "")


def test_a_normal_takeoff_is_not_a_conflict_though_every_heartbeat_repeats_the_mode() -> None:
    """MAVSDK calls the subscriber on every 1 Hz heartbeat: HOLD → TAKEOFF (repeated for 4 s)
    → HOLD → OFFBOARD. The window counts from when TAKEOFF first arrived."""
    c = TelemetryCache()
    beats = [(0.0, "HOLD"), (0.5, "TAKEOFF"), (1.5, "TAKEOFF"), (2.5, "TAKEOFF")]
    beats += [(3.5, "TAKEOFF"), (4.3, "HOLD"), (4.9, "OFFBOARD"), (5.9, "OFFBOARD")]
    for t, mode in beats:
        c.offer_flipping("flight_mode", Stamped(mode, t))
    assert c.conflict_total == 0


def test_the_supervisor_holds_on_conflicting_telemetry_before_judging_a_touchdown() -> None:
    """The critical case: a disarmed same-id vehicle on the ground must not be taken for our
    touchdown on the deck."""
    h = Harness(detection=centred_detection())
    h.tick()
    h.vehicle(
        armed=False,
        landed=True,
        height_m=0.0,
        telemetry_conflict="armed flipped True → False → True within 0.30 s",
    )
    d = h.tick()
    assert d.action == SafetyAction.HOLD and d.rule == Rule.CONFLICT
    assert all(x.action != SafetyAction.DISARM for x in h.decisions)


def test_no_conflict_rule_on_the_ground() -> None:
    h = Harness(phase=Phase.GROUND, proposed=None, expected_mode="HOLD")
    h.vehicle(armed=False, landed=True, in_air=False, flight_mode="HOLD", telemetry_conflict="x")
    assert h.tick().rule != Rule.CONFLICT
