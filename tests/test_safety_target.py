"""Lost target and attempts, the paper's episodes: stop, climb to widen the view, re-acquire,
descend again; at most ten attempts, then hold and return (never land on the water); below the
final-descent height, losing sight does not abort."""

from __future__ import annotations

import math

import pytest

from flightapp.safety.config import SafetyConfig
from flightapp.safety.target import Steadiness, TargetState
from flightapp.safety.testing import SETTLE_S, Harness, centred_detection
from flightapp.safety.types import Phase, Rule, SafetyAction, SafetyDecision, VelocitySetpoint

A = SafetyAction


def descending(**kwargs: object) -> Harness:
    """Tracking a centred boat 5 m above the water, descending at 0.3 m/s."""
    h = Harness(detection=centred_detection(), **kwargs)  # type: ignore[arg-type]
    h.run(0.5)
    assert h.last.action == A.CONTINUE and h.supervisor.attempt == 1
    return h


def lose_the_boat(h: Harness) -> None:
    h.detection_age_s, h.detection = None, None


def see_the_boat(h: Harness) -> None:
    h.detection_age_s, h.detection = 0.05, centred_detection()


def test_a_lost_boat_stops_then_climbs_then_is_reacquired_and_the_descent_resumes() -> None:
    h = descending(fly=True)
    lose_the_boat(h)
    d = h.tick()
    assert d.action == A.CONTINUE and d.setpoint is not None
    assert d.setpoint.down_m_s == 0.0, "a moment without the boat: no descent, not yet a loss"
    assert "descent paused" in d.reason

    t_lost = h.clock()
    d = h.run_until(lambda d: d.action != A.CONTINUE, timeout_s=2.0)
    assert d.action == A.STOP and d.rule == Rule.TARGET
    assert h.clock() - t_lost == pytest.approx(1.0, abs=0.06), "lost after lost_timeout_s"
    assert h.supervisor.attempt == 2 and "attempt 2 of 10 begins" in d.reason

    d = h.run_until(lambda d: d.action != A.STOP, timeout_s=1.0)
    assert d.action == A.CLIMB_SEARCH and d.setpoint is not None
    assert (d.setpoint.north_m_s, d.setpoint.east_m_s) == (0.0, 0.0), "no horizontal motion"
    assert d.setpoint.down_m_s < 0.0, "climbing"
    h.run(10.0)
    altitude = -h.snapshot.position_ned_m[2]
    assert altitude == pytest.approx(10.0, abs=0.35), "climbed to the search altitude"
    assert h.last.action == A.CLIMB_SEARCH

    see_the_boat(h)
    d = h.run_until(lambda d: d.action == A.CONTINUE, timeout_s=1.0)
    assert d.setpoint is not None and d.setpoint.down_m_s == 0.3, "descending again"
    assert h.supervisor.status().target == TargetState.TRACKING
    assert h.supervisor.attempt == 2


def test_one_glint_during_the_climb_does_not_restart_the_descent() -> None:
    h = descending()
    lose_the_boat(h)
    h.run_until(lambda d: d.action == A.CLIMB_SEARCH, timeout_s=3.0)
    see_the_boat(h)
    h.tick()
    lose_the_boat(h)
    h.run(1.0)
    assert h.last.action == A.CLIMB_SEARCH, "re-acquiring needs reacquire_confirm_s of sightings"


def test_a_detection_older_than_the_frame_age_limit_is_not_used() -> None:
    h = descending()
    h.detection_age_s = 0.35  # > max_frame_age_s 0.3: the frame is stale
    d = h.tick()
    assert d.setpoint is not None and d.setpoint.down_m_s == 0.0
    d = h.run_until(lambda d: d.action == A.STOP, timeout_s=1.5)
    assert "boat not seen" in d.reason


def test_the_descent_pauses_while_the_boat_is_far_off_centre() -> None:
    h = descending()
    h.detection = centred_detection(offset_frac=0.6)
    d = h.tick()
    assert d.action == A.CONTINUE and d.setpoint is not None and d.setpoint.down_m_s == 0.0
    assert d.rule == Rule.TARGET and "off-centre (0.60" in d.reason
    h.detection = centred_detection(offset_frac=0.2)
    d = h.tick()
    assert d.setpoint is not None and d.setpoint.down_m_s == 0.3


def test_after_the_last_attempt_it_holds_then_returns_and_never_lands() -> None:
    h = descending(config=SafetyConfig(max_attempts=3))
    actions: list[SafetyAction] = []
    for attempt in (1, 2, 3):
        assert h.supervisor.attempt == attempt
        lose_the_boat(h)
        h.run_until(lambda d: d.action != A.CONTINUE, timeout_s=2.0)
        actions.append(h.last.action)
        if attempt < 3:
            h.run_until(lambda d: d.action == A.CLIMB_SEARCH, timeout_s=1.0)
            see_the_boat(h)
            h.run_until(lambda d: d.action == A.CONTINUE, timeout_s=1.0)
    assert actions == [A.STOP, A.STOP, A.HOLD], "the third loss gives up"
    assert "attempt 3 of 3 was the last" in h.last.reason
    t_gave_up = h.clock()
    see_the_boat(h)  # too late: giving up is final
    d = h.run_until(lambda d: d.action != A.HOLD, timeout_s=3.0)
    assert d.action == A.RETURN and d.rule == Rule.TARGET
    assert h.clock() - t_gave_up == pytest.approx(2.0, abs=0.06), "HOLD for give_up_hold_s first"
    h.run(5.0)
    assert {d.action for d in h.decisions[-100:]} == {A.RETURN}
    assert A.LAND not in {d.action for d in h.decisions}


def test_ten_attempts_by_default() -> None:
    h = descending()
    for _ in range(9):
        lose_the_boat(h)
        h.run_until(lambda d: d.action == A.CLIMB_SEARCH, timeout_s=3.0)
        see_the_boat(h)
        h.run_until(lambda d: d.action == A.CONTINUE, timeout_s=1.0)
    assert h.supervisor.attempt == 10
    lose_the_boat(h)
    d = h.run_until(lambda d: d.action != A.CONTINUE, timeout_s=2.0)
    assert d.action == A.HOLD and "attempt 10 of 10 was the last" in d.reason


def test_below_the_final_descent_height_losing_sight_does_not_abort() -> None:
    h = Harness(detection=centred_detection(), fly=True)
    h.vehicle(position_ned_m=(0.0, 0.0, -1.2), height_m=1.2)
    h.run_until(lambda d: h.supervisor.status().target == TargetState.FINAL, timeout_s=3.0)
    assert h.snapshot.height_m is not None and h.snapshot.height_m <= 0.6
    lose_the_boat(h)
    h.frame_age_s = None  # even the camera going dark
    h.run(1.5)
    assert {d.action for d in h.decisions[-30:]} == {A.CONTINUE}
    assert all(d.setpoint is not None and d.setpoint.down_m_s == 0.3 for d in h.decisions[-30:])


def test_no_boat_at_the_search_altitude_gives_up() -> None:
    h = descending()
    lose_the_boat(h)
    h.run_until(lambda d: d.action == A.CLIMB_SEARCH, timeout_s=3.0)
    h.vehicle(position_ned_m=(0.0, 0.0, -10.0))
    d = h.run_until(lambda d: d.action == A.HOLD, timeout_s=10.5)
    assert "no boat after 10 s at the search altitude" in d.reason


def test_a_search_that_finds_nothing_gives_up_and_a_search_after_a_loss_keeps_the_count() -> None:
    h = Harness(phase=Phase.ACQUIRE, proposed=VelocitySetpoint(1.0, 0.0, 0.0), detection_age_s=None)
    h.vehicle(position_ned_m=(0.0, 0.0, -10.0))
    d = h.run_until(lambda d: d.action != A.CONTINUE, timeout_s=121.0)
    assert d.action == A.HOLD and "not found in 120 s" in d.reason

    h = descending()
    lose_the_boat(h)
    h.run_until(lambda d: d.action == A.CLIMB_SEARCH, timeout_s=3.0)
    h.phase, h.proposed = Phase.ACQUIRE, VelocitySetpoint(1.0, 0.0, 0.0)  # the mission searches
    assert h.tick().action == A.CONTINUE
    see_the_boat(h)
    h.phase, h.proposed = Phase.DESCEND, VelocitySetpoint(0.0, 0.0, 0.3)
    assert h.tick().action == A.CONTINUE and h.supervisor.attempt == 2


def test_a_mission_that_proposes_nothing_while_the_boat_is_lost_still_gets_the_climb() -> None:
    h = descending(fly=True)
    lose_the_boat(h)
    h.proposed = None  # the mission has nothing to steer on without the boat
    d = h.tick()
    assert d.action == A.STOP and d.rule == Rule.SETPOINT, "a dropout: stop, not silence"
    d = h.run_until(lambda d: d.action == A.CLIMB_SEARCH, timeout_s=2.0)
    assert d.rule == Rule.TARGET and d.setpoint is not None and d.setpoint.down_m_s < 0
    h.run(8.0)
    assert -h.snapshot.position_ned_m[2] > 9.5, "the supervisor flies the climb itself"


def test_in_the_final_descent_nothing_proposed_still_goes_down_at_the_last_horizontal() -> None:
    h = Harness(detection=centred_detection(), proposed=VelocitySetpoint(0.2, 0.0, 0.3))
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    assert h.run(SETTLE_S).action == A.CONTINUE
    assert h.supervisor.status().target == TargetState.FINAL
    lose_the_boat(h)
    h.proposed = None  # the mission has nothing to steer on: the deck fills the view
    d = h.tick()
    assert d.action == A.CONTINUE and d.rule == Rule.TARGET, d.reason
    assert d.setpoint == VelocitySetpoint(0.2, 0.0, 0.5, yaw_deg=0.0), "down at >= 0.5 m/s"


def test_the_lost_boat_climb_flies_the_missions_search_within_the_limits() -> None:
    """The tracker searches around where the lost boat is predicted to be, drifting with it; the
    climb carries that search's horizontal velocity, cut to the speed limit, and stays in place
    when the mission proposes none (test above) or the camera is blind."""
    h = descending(fly=True)
    lose_the_boat(h)
    h.proposed = VelocitySetpoint(1.2, -0.9, -0.2)
    d = h.run_until(lambda d: d.action == A.CLIMB_SEARCH, timeout_s=3.0)
    assert d.setpoint is not None and d.rule == Rule.TARGET
    assert (d.setpoint.north_m_s, d.setpoint.east_m_s) == pytest.approx((1.2, -0.9))
    assert d.setpoint.down_m_s < 0.0, "still climbing toward the search altitude"
    h.proposed = VelocitySetpoint(6.0, 8.0, 0.0)  # 10 m/s
    d = h.tick()
    limit = h.config.max_horizontal_speed_m_s
    assert d.action == A.CLIMB_SEARCH and d.setpoint is not None
    assert (d.setpoint.north_m_s, d.setpoint.east_m_s) == pytest.approx((0.6 * limit, 0.8 * limit))

    blind = descending(fly=True)
    lose_the_boat(blind)
    blind.proposed = VelocitySetpoint(1.2, -0.9, 0.0)
    blind.frame_age_s = 2.5  # no frames at all: the camera rule's climb
    d = blind.run_until(lambda d: d.action == A.CLIMB_SEARCH, timeout_s=3.0)
    assert d.rule == Rule.CAMERA and d.setpoint is not None
    assert (d.setpoint.north_m_s, d.setpoint.east_m_s) == (0.0, 0.0)


# -- a steady approach -----------------------------------------------------------------------------
def swing(h: Harness, seconds: float, speed_m_s: float = 0.6) -> list[SafetyDecision]:
    """The horizontal command reverses every tick, north and east (the shipped actor below 3 m
    swung ±1.4 m/s across the deck; at ±0.6 m/s each reversal is 1.7 m/s, under the 3 m/s
    limit alone: the window's sum decides); returns each tick's decision."""
    out: list[SafetyDecision] = []
    for i in range(round(seconds / 0.05)):
        s = speed_m_s if i % 2 else -speed_m_s
        h.proposed = VelocitySetpoint(s, -s, 0.3)
        out.append(h.tick())
    return out


def test_steadiness_is_the_commands_total_change_over_its_window() -> None:
    s = Steadiness(window_s=1.0, max_m_s=3.0)
    for i in range(21):  # a ramp 0 -> 2 m/s over 1 s: changed 2 m/s in all
        s.update(i * 0.05, 0.1 * i, 0.0)
    assert s.variation_m_s == pytest.approx(2.0) and s.steady
    for i in range(21, 31):  # now reversing by 0.4 m/s every tick for 0.5 s
        s.update(i * 0.05, 2.0 + (0.4 if i % 2 else 0.0), 0.0)
    assert s.variation_m_s > 3.0 and s.swinging and not s.steady
    s.update(1.6, math.nan, 0.0)  # nothing finite proposed: adds nothing, forgets nothing
    assert s.swinging
    s.update(2.6, None, None)  # a window without commands: the swing is forgotten ...
    assert not s.swinging and s.variation_m_s == 0.0
    assert not s.steady, "... but no command is no steady approach either"
    for i in range(4):  # 0.15 s of calm commands: too short to start the final descent on
        s.update(2.7 + 0.05 * i, 0.2, 0.0)
    assert not s.steady
    s.update(2.9, 0.2, 0.0)  # 0.2 s ...
    s.update(2.95, 0.2, 0.0)  # 0.25 s: a quarter of the window
    assert s.steady


def test_a_swing_that_dwells_at_its_extremes_is_still_a_swing() -> None:
    """±1.5 m/s held 0.5 s between reversals (the shipped actor's ditching, seed 4252 flight 8):
    a 1 s window holds one reversal at times, 2.1 m/s, under the limit alone; it stays a
    swing for a whole window after the last tick that showed two."""
    s = Steadiness(window_s=1.0, max_m_s=3.0)
    verdicts = []
    for i in range(80):  # 4 s at 20 Hz
        v = 1.5 if (i // 10) % 2 else -1.5
        s.update(i * 0.05, v, 0.0)
        if i >= 20:
            verdicts.append((s.variation_m_s <= 3.0, s.steady))
    assert any(calm for calm, _ in verdicts), "one reversal alone is under the limit at times"
    assert not any(steady for _, steady in verdicts), "but the swing is never steady"


def test_a_command_swinging_across_the_deck_never_starts_the_final_descent() -> None:
    h = Harness(detection=centred_detection(), proposed=VelocitySetpoint(0.0, 0.0, 0.3), fly=True)
    h.vehicle(position_ned_m=(0.0, 0.0, -1.2), height_m=1.2)  # the boat centred below
    decisions = swing(h, 5.0)  # 0.3 m/s down would be at the deck by now
    height = -h.snapshot.position_ned_m[2]
    assert h.supervisor.status().target == TargetState.TRACKING, "not FINAL"
    assert 0.5 < height <= h.config.final_descent_height_m + 0.05, height
    late = decisions[-10:]
    assert all(d.action == A.CONTINUE and d.setpoint and d.setpoint.down_m_s == 0.0 for d in late)
    assert "approach not steady" in late[-1].reason
    # steady again (a held command): the final descent begins
    h.proposed = VelocitySetpoint(0.2, 0.0, 0.3)
    d = h.run(2.1)
    assert h.supervisor.status().target == TargetState.FINAL, d.reason
    assert d.setpoint is not None and d.setpoint.down_m_s > 0.0


def test_in_the_final_descent_a_swinging_command_pauses_it() -> None:
    h = Harness(detection=centred_detection(), proposed=VelocitySetpoint(0.2, 0.0, 0.3))
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    assert h.run(SETTLE_S).action == A.CONTINUE
    assert h.supervisor.status().target == TargetState.FINAL
    decisions = swing(h, 1.0)
    assert h.supervisor.status().target == TargetState.FINAL, "still over the deck"
    d = decisions[-1]
    assert d.setpoint is not None and d.setpoint.down_m_s == 0.0, d.reason
    assert "final descent paused: approach not steady" in d.reason
    assert h.supervisor.descent_allowed, "an autopilot's precision landing is not taken back"


def test_a_blind_final_descent_after_a_swing_goes_straight_down() -> None:
    """The swing takes the boat out of view and nothing more is proposed: the blind final
    descent never keeps a swing's command (its first reversals still looked steady): once a
    swing is seen it goes straight down, after the swing has left the window."""
    h = Harness(detection=centred_detection(), proposed=VelocitySetpoint(0.2, 0.0, 0.3))
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    swing(h, 0.5, speed_m_s=1.4)
    lose_the_boat(h)
    h.proposed = None
    d = h.tick()
    assert d.setpoint is not None and d.setpoint.down_m_s == 0.0, "the swing is remembered"
    assert (d.setpoint.north_m_s, d.setpoint.east_m_s) == (0.0, 0.0), d.reason
    d = h.run(2.1)  # the swing has left the window, and a calm one followed: straight down
    assert d.setpoint == VelocitySetpoint(0.0, 0.0, 0.5, yaw_deg=0.0), d.reason


def test_after_a_gap_a_single_calm_command_does_not_start_the_final_descent() -> None:
    """Centred below the final height with nothing proposed for a while (a controller that had
    lost the boat), then one calm command: that says nothing about the next; a quarter of the
    window of them does."""
    h = Harness(detection=centred_detection(), proposed=None)
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(0.5)
    assert h.supervisor.status().target != TargetState.FINAL, "no command, no final descent"
    h.proposed = VelocitySetpoint(0.1, 0.0, 0.3)
    d = h.tick()
    assert h.supervisor.status().target != TargetState.FINAL, "one calm command is not enough"
    assert d.setpoint is not None and d.setpoint.down_m_s == 0.0
    d = h.run(SETTLE_S)
    assert h.supervisor.status().target == TargetState.FINAL, d.reason
