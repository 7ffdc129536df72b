"""Pilot override: a mode we did not ask for means someone else has the vehicle: stop commanding
at once, and never again in this flight."""

from __future__ import annotations

from flightapp.safety.pilot import announced_hold_s, announces_failsafe
from flightapp.safety.supervisor import Supervisor
from flightapp.safety.testing import SETTLE_S, Harness, centred_detection
from flightapp.safety.touchdown import DISARM_CONFIRM_S
from flightapp.safety.types import Phase, Rule, SafetyAction, SafetyDecision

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
    h.vehicle(flight_mode="LAND")  # e.g. ArduPilot's own failsafe: nothing announces it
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


# ── the autopilot's own link-loss failsafe (fault campaign flight 176) ───────────────────────


def test_a_hold_of_the_failsafe_after_a_link_cut_over_the_deck_is_not_a_pilot() -> None:
    """Our LAND was lost in the cut; PX4's offboard-loss failsafe held instead. The LAND is
    still ours to deliver: no release, and the supervisor says it is undelivered."""
    h = Harness(detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    h.vehicle(telemetry_age_s=3.0, heartbeat_age_s=3.0)  # the cut
    assert h.tick().action == A.LAND
    assert h.supervisor.handover_undelivered is None, "not while the link is down"
    h.vehicle(telemetry_age_s=0.05, heartbeat_age_s=0.1, flight_mode="HOLD")  # link back
    d = h.run(1.0)
    assert d.action == A.LAND and d.rule == Rule.LINK
    assert h.supervisor.handover_undelivered == A.LAND
    h.run(10.0)
    assert all(d.action != A.RELEASE for d in h.decisions)
    h.vehicle(flight_mode="LAND")  # the resent LAND arrived
    assert h.tick().action == A.LAND
    assert h.supervisor.handover_undelivered is None


def test_offboard_again_after_a_lost_handover_is_ours_undelivered_not_a_pilot() -> None:
    """A two-way cut: PX4 fell back to HOLD, MAVSDK (seeing no heartbeat) went on streaming our
    zero setpoint, and when the link came back that setpoint put PX4 back in OFFBOARD, its
    intended mode (docs/FACTS.md §7). Our LAND never arrived: it goes again, no release (it
    used to release: "flight mode OFFBOARD is not ours (expected LAND)")."""
    h = Harness(detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    h.vehicle(telemetry_age_s=3.0, heartbeat_age_s=3.0)
    assert h.tick().action == A.LAND
    h.vehicle(telemetry_age_s=0.05, heartbeat_age_s=0.1, flight_mode="OFFBOARD")
    d = h.run(3.0)
    assert d.action == A.LAND and all(d.action != A.RELEASE for d in h.decisions)
    assert h.supervisor.handover_undelivered == A.LAND
    h.vehicle(flight_mode="LAND")
    assert h.tick().action == A.LAND
    assert h.supervisor.handover_undelivered is None


def test_offboard_when_we_expect_another_mode_without_a_handover_is_still_a_pilot() -> None:
    """Only a handover of ours explains OFFBOARD coming back: in the take-off, say, it does not."""
    h = Harness(phase=Phase.TAKEOFF, proposed=None, expected_mode={"TAKEOFF", "HOLD"})
    h.vehicle(flight_mode="TAKEOFF")
    h.run(1.0)
    h.vehicle(flight_mode="OFFBOARD")
    assert h.tick().action == A.RELEASE


# ── PX4's position fallback (docs/FACTS.md §7: blind Descend shown as LAND, then a silent HOLD) ──


def _position_lost_then_back(h: Harness) -> None:
    """The estimate lost: PX4 announces and descends blind (LAND shown); our commands are
    refused meanwhile. Then it is back, and PX4 goes to the offboard loss's HOLD in silence."""
    h.vehicle(position_ok=False, failsafe_said_t=h.clock())
    h.tick()
    h.vehicle(flight_mode="LAND")
    h.run(3.5)
    h.vehicle(position_ok=True, flight_mode="HOLD")


def test_the_position_fallbacks_silent_hold_over_the_deck_is_not_a_pilot_and_gets_our_land() -> (
    None
):
    h = Harness(detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    assert h.supervisor.over_deck
    _position_lost_then_back(h)
    d = h.run(1.0)
    assert d.action == A.LAND and all(d.action != A.RELEASE for d in h.decisions), d
    d = h.run(h.config.give_up_hold_s + 0.2)
    assert h.supervisor.handover_undelivered == A.LAND  # PX4 takes it now it can run


def test_px4s_blind_descent_away_from_the_deck_is_not_taken_up_as_a_landing() -> None:
    """Off the deck, PX4's Descend is no choice to land (its Hold cannot run): our handover is
    HOLD, then the give-up's RETURN, sent again once the position is back and PX4 holds. Taking
    up its LAND would have landed the vehicle on the water once the estimate was back."""
    h = Harness()
    h.run(SETTLE_S)
    _position_lost_then_back(h)
    h.run(0.5)
    actions = [d.action for d in h.decisions]
    assert A.LAND not in actions and A.RELEASE not in actions, set(actions)
    assert any("descends blind" in d.reason and d.action == A.HOLD for d in h.decisions)
    assert h.last.action == A.RETURN, h.last
    assert h.supervisor.handover_undelivered == A.RETURN


def _lagging_health(h: Harness) -> None:
    """As the stub and PX4 report it: the mode (and the announcement) at once, the health
    (SYS_STATUS, 1 Hz) a tick later, both ways."""
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="LAND")
    h.tick()
    h.vehicle(position_ok=False)
    h.run(3.5)
    h.vehicle(flight_mode="HOLD")  # the estimate is back; the report still says lost
    h.run(0.5)
    h.vehicle(position_ok=True)


def test_px4s_blind_descent_seen_before_the_health_report_lands_over_the_deck() -> None:
    h = Harness(detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    _lagging_health(h)
    h.run(h.config.give_up_hold_s + 0.2)
    assert all(d.action != A.RELEASE for d in h.decisions)
    assert h.last.action == A.LAND and h.supervisor.handover_undelivered == A.LAND


def _blind_then_holding(h: Harness, lost_s: float) -> SafetyDecision:
    """The estimate reported lost for ``lost_s`` under the failsafe's LAND; then PX4 holds
    (the report still says lost for 0.5 s: LAND stays); then the report says it is back."""
    h.vehicle(position_ok=False)
    h.run(lost_s)
    h.vehicle(flight_mode="HOLD")
    h.run(0.5)
    assert h.last.action == A.LAND
    h.vehicle(position_ok=True)
    return h.tick()


def test_px4s_blind_descent_seen_before_the_health_report_ends_in_a_return_off_the_deck() -> None:
    """Its LAND was taken up before the report said the position was lost. Off the deck that
    LAND never goes again (it would land on the water); once the estimate is back and PX4
    holds, the hold is the autopilot's like any other, given up for RETURN (fault campaign
    seed 2604, flights 9 and 14: the LAND stayed latched and the vehicle hovered for the
    pilot)."""
    h = Harness()
    h.run(SETTLE_S)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="LAND")
    assert h.tick().action == A.LAND
    # as the mission reports itself once it has handed over (``_airborne``)
    h.phase, h.expected_mode, h.proposed = Phase.GROUND, "LAND", None
    h.tick()
    d = _blind_then_holding(h, 3.5)
    assert d.action == A.HOLD and d.setpoint is None, d
    assert h.supervisor.handover_undelivered is None  # the vehicle shows it
    assert all(d.action != A.RELEASE for d in h.decisions)
    h.run(h.config.give_up_hold_s + 0.2)
    assert all(d.action != A.RELEASE for d in h.decisions)
    assert h.last.action == A.RETURN, h.last
    assert h.supervisor.handover_undelivered == A.RETURN


def test_a_failsafe_hold_on_the_ground_is_not_given_up_for_a_return() -> None:
    """PX4's blind descent reached the deck before the estimate came back (campaign seed 2604,
    flight 7, 7 s of loss at 1.5 m): the hold that follows is on the ground. A RETURN there
    would take off from the deck; the vehicle is left to the autopilot's auto-disarm."""
    h = Harness()
    h.run(SETTLE_S)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="HOLD", landed=True)
    assert h.tick().action == A.HOLD
    h.phase, h.expected_mode, h.proposed = Phase.GROUND, "HOLD", None  # handed over
    h.run(h.config.give_up_hold_s + 1.0)
    assert h.last.action == A.HOLD and h.supervisor.handover_undelivered is None, h.last
    assert all(d.action != A.RETURN for d in h.decisions)
    h.vehicle(landed=False)  # lifted off (a heave, or the pilot): the give-up goes on, once
    off_t = h.clock()  # it has stayed off the ground ``touchdown_confirm_s``
    h.run_until(lambda d: d.action == A.RETURN, timeout_s=h.config.touchdown_confirm_s + 0.2)
    assert h.clock() - off_t >= h.config.touchdown_confirm_s - 1e-6


def test_a_return_of_ours_is_not_sent_again_to_a_vehicle_on_the_ground() -> None:
    """Our give-up's RETURN is undelivered while the vehicle shows the failsafe's HOLD; on
    the ground it is not sent again (it would take off)."""
    h = Harness()
    h.run(SETTLE_S)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="HOLD")
    assert h.tick().action == A.HOLD
    h.phase, h.expected_mode, h.proposed = Phase.GROUND, "HOLD", None
    h.run_until(lambda d: d.action == A.RETURN, timeout_s=h.config.give_up_hold_s + 0.5)
    h.run(h.config.give_up_hold_s + 0.2)  # the vehicle still shows HOLD
    assert h.supervisor.handover_undelivered == A.RETURN
    h.vehicle(landed=True)
    h.tick()
    assert h.supervisor.handover_undelivered is None


def test_a_failsafe_hold_that_ends_disarmed_is_not_given_up_for_a_return() -> None:
    """The auto-disarm can come between two ticks, before the landed state reaches us."""
    h = Harness()
    h.run(SETTLE_S)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="HOLD")
    assert h.tick().action == A.HOLD
    h.phase, h.expected_mode, h.proposed = Phase.GROUND, "HOLD", None  # handed over
    h.run(h.config.give_up_hold_s - 0.2)
    h.vehicle(armed=False)
    h.run(1.0)
    assert all(d.action != A.RETURN for d in h.decisions), h.last


def test_px4s_blind_descent_after_a_hold_of_its_own_ends_in_a_return_too() -> None:
    """A HOLD latched before the blind LAND (here PX4's own, announced) makes HOLD an expected
    mode, so the silent HOLD after the estimate is back is not reported as the failsafe's; the
    mode shown is what ends the blind LAND (review of 013ae78)."""
    h = Harness()
    h.run(SETTLE_S)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="HOLD")
    assert h.tick().action == A.HOLD
    h.phase, h.expected_mode, h.proposed = Phase.GROUND, "HOLD", None  # handed over
    h.run(0.5)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="LAND")  # the blind Descend, announced
    assert h.tick().action == A.LAND
    assert _blind_then_holding(h, 3.0).action == A.HOLD
    h.run(h.config.give_up_hold_s + 0.2)
    assert h.last.action == A.RETURN and h.supervisor.handover_undelivered == A.RETURN
    assert all(d.action != A.RELEASE for d in h.decisions)


def test_on_ardupilot_a_hold_after_the_estimate_is_back_is_a_pilots() -> None:
    """ArduCopter's EKF failsafe stays in LAND when the estimate is back (docs/FACTS.md §7):
    the PX4 rule that takes a HOLD then for the autopilot's is off for it."""
    for autopilot, released in (("px4", False), ("ardupilot", True)):
        h = Harness()
        h.supervisor = Supervisor(h.config, h.clock, autopilot)
        h.run(SETTLE_S)
        _lagging_health(h)  # its LAND taken up before the report said the estimate was lost
        h.run(0.5)
        assert (h.last.action == A.RELEASE) == released, (autopilot, h.last)


def test_a_blind_land_of_the_failsafe_does_not_end_while_the_estimate_is_reported_lost() -> None:
    """The HOLD PX4 shows before the health report says the estimate is back may still be its
    refused-Hold: nothing is given up until the report says so."""
    h = Harness()
    h.run(SETTLE_S)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="LAND")
    h.tick()
    h.vehicle(position_ok=False)
    h.run(1.0)
    h.vehicle(flight_mode="HOLD")
    h.run(h.config.give_up_hold_s + 0.5)
    assert h.last.action == A.LAND and h.supervisor.handover_undelivered is None


def test_a_pilots_hold_after_our_return_showed_is_not_fought() -> None:
    """Our HOLD, then the give-up's RETURN, delivered and shown; then the operator clicks Hold.
    That HOLD is an earlier mode of ours, but our RETURN has shown: nothing is sent again."""
    h = Harness()
    h.tick()
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="HOLD")
    h.run_until(lambda d: d.action == A.RETURN, timeout_s=h.config.give_up_hold_s + 0.5)
    h.vehicle(flight_mode="RETURN_TO_LAUNCH")
    h.run(1.0)
    h.vehicle(flight_mode="HOLD")
    h.run(1.0)
    assert h.supervisor.handover_undelivered is None


def test_offboard_after_a_handover_of_ours_has_shown_is_a_pilot() -> None:
    """PX4 cannot fall back to OFFBOARD once our mode is its intended one; on ArduPilot
    MAVSDK's OFFBOARD is GUIDED, a pilot's (or a ground station's) to pick."""
    h = Harness()
    h.vehicle(telemetry_age_s=3.0)
    assert h.tick().action == A.HOLD
    h.expected_mode = "HOLD"  # as the mission expects after its handover
    h.vehicle(telemetry_age_s=0.05, flight_mode="HOLD")
    h.run(4.0)
    h.vehicle(flight_mode="OFFBOARD")
    assert h.tick().action == A.RELEASE


def test_a_hold_just_after_a_position_glitch_without_a_failsafe_is_a_pilot() -> None:
    """The position-fallback rule needs PX4's announcement of the loss: a pilot's HOLD soon
    after a glitch that PX4 did not act on is a pilot's."""
    h = Harness()
    h.run(SETTLE_S)
    h.vehicle(position_ok=False)
    h.run(0.2)
    h.vehicle(position_ok=True)
    h.run(0.5)
    h.vehicle(flight_mode="HOLD")
    assert h.tick().action == A.RELEASE


def test_a_hold_well_after_the_position_came_back_is_a_pilot() -> None:
    h = Harness()
    h.run(SETTLE_S)
    h.vehicle(position_ok=False)
    h.run(0.2)
    h.vehicle(position_ok=True)
    h.run(1.0 + h.config.mode_change_grace_s)
    h.vehicle(flight_mode="HOLD")
    assert h.tick().action == A.RELEASE


def _gap_then(h: Harness, gap_s: float, mode: str) -> SafetyDecision:
    """Telemetry ``gap_s`` old for a tick (under our 2 s link-loss rule: degraded, a STOP),
    then fresh again with the vehicle in ``mode``: the decision on that tick."""
    h.tick()
    h.vehicle(telemetry_age_s=gap_s)
    assert h.tick().action == A.STOP
    h.vehicle(telemetry_age_s=0.05, flight_mode=mode)
    return h.tick()


def test_a_hold_of_the_failsafe_after_a_short_gap_is_a_handover_that_returns() -> None:
    """A gap too short for our link-loss rule (telemetry 1.2 s old: degraded, a STOP) is long
    enough for PX4's ``COM_OF_LOSS_T`` (1 s): the HOLD is its failsafe, latched like ours,
    and the abandoned landing returns once the link has been back ``give_up_hold_s``."""
    h = Harness()
    d = _gap_then(h, 1.2, "HOLD")
    assert d.action == A.HOLD and d.rule == Rule.LINK
    assert "failsafe switched to HOLD" in d.reason
    d = h.run_until(lambda d: d.action != A.HOLD, timeout_s=h.config.give_up_hold_s + 0.2)
    assert d.action == A.RETURN and "link has been back" in d.reason
    h.vehicle(flight_mode="RETURN_TO_LAUNCH")
    assert h.run(5.0).action == A.RETURN


def test_a_hold_after_a_gap_too_short_for_the_failsafe_is_a_pilot() -> None:
    """0.8 s without telemetry: our rule stops (degraded), but PX4's offboard-loss failsafe
    needs ``COM_OF_LOSS_T`` (1 s) without a setpoint: the HOLD is someone else's."""
    d = _gap_then(Harness(), 0.8, "HOLD")
    assert d.action == A.RELEASE and "HOLD is not ours" in d.reason


def test_a_failsafe_mode_long_after_the_link_was_last_bad_is_a_pilot() -> None:
    h = Harness()
    h.tick()
    h.vehicle(telemetry_age_s=1.2)
    h.tick()
    h.vehicle(telemetry_age_s=0.05)
    h.run(h.config.mode_change_grace_s + 0.1)
    h.vehicle(flight_mode="HOLD")
    d = h.tick()
    assert d.action == A.RELEASE and "HOLD is not ours" in d.reason


def _cut_then_back(h: Harness, mode: str) -> SafetyDecision:
    """Nothing arrives for 3 s (our link-loss rule hands over); then the link is back and the
    vehicle shows ``mode``. Returns the decision on the cut's tick."""
    h.tick()
    h.vehicle(telemetry_age_s=3.0, heartbeat_age_s=3.0)
    during = h.tick()
    h.vehicle(telemetry_age_s=0.05, heartbeat_age_s=0.1, flight_mode=mode)
    return during


def test_a_mode_no_failsafe_picks_after_a_link_cut_is_a_pilot() -> None:
    h = Harness()
    assert _cut_then_back(h, "POSCTL").action == A.HOLD
    assert h.tick().action == A.RELEASE


def test_the_failsafe_mode_is_accepted_only_while_the_vehicle_stays_in_it() -> None:
    """HOLD of the failsafe, then the pilot's POSCTL: released. (Our own LAND latched over
    the deck, so the failsafe's HOLD never becomes an expected mode of ours.)"""
    h = Harness(detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    _cut_then_back(h, "HOLD")
    h.run(h.config.mode_change_grace_s + 1.0)
    assert h.last.action == A.LAND
    h.vehicle(flight_mode="POSCTL")
    assert h.tick().action == A.RELEASE
    h.vehicle(flight_mode="HOLD")
    assert h.tick().action == A.RELEASE, "latched"


def test_a_stronger_failsafe_mode_than_our_handover_is_taken_up() -> None:
    """Our HOLD on a lost link; the autopilot's data-link failsafe returns (NAV_DLL_ACT 2)."""
    h = Harness()
    assert _cut_then_back(h, "RETURN_TO_LAUNCH").action == A.HOLD
    d = h.tick()
    assert d.action == A.RETURN and "failsafe switched to RETURN_TO_LAUNCH" in d.reason
    assert h.supervisor.handover_undelivered is None


# ── the autopilot's announced failsafe: an uplink fault shows no gap (campaign flight 126) ─────


def test_announcing_a_failsafe_is_read_from_px4s_statustext() -> None:
    assert announces_failsafe("CRITICAL: Failsafe activated")
    assert announces_failsafe("CRITICAL: Failsafe activated\t")  # PX4's events marker
    assert announces_failsafe("CRITICAL: Failsafe activated: entering Hold for 5 seconds")
    assert announces_failsafe("Failsafe activated: offboard control lost, switching to HOLD")
    assert not announces_failsafe("INFO: Mode AUTO_LOITER (failsafe: offboard control lost)")
    assert not announces_failsafe("WARNING: Failsafe warning: low battery")
    assert not announces_failsafe("CRITICAL: the pilot said Failsafe activated")
    assert announced_hold_s("CRITICAL: Failsafe activated: entering Hold for 5 seconds") == 5.0
    assert announced_hold_s("CRITICAL: Failsafe activated") == 0.0


def test_ardupilots_failsafe_announcements_are_recognised_and_its_clearances_are_not() -> None:
    """ArduCopter's words (events.cpp ``announce_failsafe``, ekf_check.cpp; docs/FACTS.md §7)."""
    for text in (
        "WARNING: GCS Failsafe",
        "WARNING: Battery Failsafe",
        "WARNING: Radio Failsafe - Continuing Auto",
        "WARNING: Radio + Battery Failsafe - Continuing Landing",
        "CRITICAL: EKF Failsafe: changed to LAND Mode",
        "CRITICAL: Failsafe: Terrain data missing",
    ):
        assert announces_failsafe(text), text
    for text in (
        "WARNING: GCS Failsafe Cleared",
        "WARNING: Radio Failsafe Cleared",
        "CRITICAL: EKF Failsafe Cleared",
        "CRITICAL: EKF variance",
        "INFO: PrecLand: Failsafe Measures",
    ):
        assert not announces_failsafe(text), text


def test_an_announced_hold_over_the_deck_is_the_failsafes_and_lands() -> None:
    """Our setpoints stopped reaching PX4 (uplink only: telemetry never stale), its offboard-
    loss failsafe held at 0.5 m over the deck and said so: not a pilot. Over the deck in the
    final descent the handover becomes LAND, as for a HOLD of ours."""
    h = Harness(detection=centred_detection())
    h.vehicle(position_ned_m=(0.0, 0.0, -0.5), height_m=0.5)
    h.run(SETTLE_S)
    h.vehicle(failsafe_said_t=h.clock())
    h.tick()
    h.vehicle(flight_mode="HOLD")
    d = h.tick()
    assert d.action == A.LAND and d.rule == Rule.LINK, d
    assert "failsafe (announced: not a pilot) switched to HOLD" in d.reason
    h.vehicle(flight_mode="LAND")
    h.run(2.0)
    assert all(d.action == A.LAND for d in h.decisions[-40:])


def test_an_announced_hold_away_from_the_deck_returns_after_the_give_up_time() -> None:
    h = Harness()
    h.tick()
    said = h.clock()
    h.vehicle(failsafe_said_t=said, flight_mode="HOLD")
    d = h.tick()
    assert d.action == A.HOLD and d.rule == Rule.LINK, d
    d = h.run_until(lambda d: d.action != A.HOLD, timeout_s=h.config.give_up_hold_s + 0.2)
    assert d.action == A.RETURN and "has held 2.0 s" in d.reason
    assert h.clock() - said >= h.config.give_up_hold_s


def test_an_announced_delayed_hold_is_not_given_up_before_the_autopilots_own_action() -> None:
    """PX4 with ``COM_FAIL_ACT_T`` 5: "entering Hold for 5 seconds", then its own action. Our
    RETURN within those 5 s would be a takeover that cancels it (a LAND, say): we wait."""
    h = Harness()
    h.tick()
    said = h.clock()
    h.vehicle(failsafe_said_t=said, failsafe_hold_s=5.0, flight_mode="HOLD")
    h.tick()
    d = h.run_until(lambda d: d.action != A.HOLD, timeout_s=5.0 + h.config.give_up_hold_s + 0.2)
    assert d.action == A.RETURN
    assert h.clock() - said >= 5.0 + h.config.give_up_hold_s


def test_an_unannounced_or_stale_announcement_is_still_a_pilot() -> None:
    h = Harness()
    h.tick()
    h.vehicle(failsafe_said_t=h.clock())  # e.g. a failsafe long before that cleared
    h.run(h.config.mode_change_grace_s + 0.1)
    h.vehicle(flight_mode="HOLD")
    d = h.tick()
    assert d.action == A.RELEASE and "HOLD is not ours" in d.reason


def test_an_announced_failsafe_does_not_excuse_a_mode_no_failsafe_picks() -> None:
    h = Harness()
    h.tick()
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="POSCTL")
    assert h.tick().action == A.RELEASE


def test_one_announcement_explains_one_mode_change_and_the_pilots_answer_is_a_pilot() -> None:
    """PX4's battery failsafe returns and says so; the pilot answers with HOLD a second later:
    that HOLD is the pilot's (released), not the failsafe's to be overridden with a RETURN."""
    h = Harness()
    h.tick()
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="RETURN_TO_LAUNCH")
    assert h.tick().action == A.RETURN
    h.run(1.0)
    h.vehicle(flight_mode="HOLD")
    d = h.tick()
    assert d.action == A.RELEASE and "HOLD is not ours" in d.reason
    assert h.supervisor.handover_undelivered is None


def test_an_escalation_announced_again_is_the_failsafes() -> None:
    """A delayed failsafe: PX4 holds ("entering Hold for N seconds"), then announces its
    action (RETURN): both the failsafe's."""
    h = Harness()
    h.tick()
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="HOLD")
    assert h.tick().action == A.HOLD
    h.run(1.0)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="RETURN_TO_LAUNCH")
    assert h.tick().action == A.RETURN
    h.run(2.0)
    assert all(d.action == A.RETURN for d in h.decisions[-40:])


def test_a_weaker_failsafe_after_our_handover_showed_is_not_fought_until_it_gives_up() -> None:
    """Our RETURN (the battery) was delivered: the vehicle showed it. Then PX4's own failsafe
    announced a HOLD. That is the autopilot's choice, not our RETURN lost: not sent again while
    the hold lasts ``give_up_hold_s``; then, as for a HOLD of its own, ours goes again (else
    nothing would end the hover). (Flight 176's LAND, lost in a link cut before it ever
    showed, is sent again at once: the test above.)"""
    h = Harness()
    h.tick()
    h.vehicle(battery_frac=0.2)
    d = h.run_until(lambda d: d.action == A.RETURN, timeout_s=5.0)
    h.vehicle(flight_mode="RETURN_TO_LAUNCH")
    h.run(1.0)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="HOLD")
    d = h.tick()
    assert d.action == A.RETURN, d  # latched: never weakened
    assert h.supervisor.handover_undelivered is None
    h.run(h.config.give_up_hold_s - 0.2)
    assert h.supervisor.handover_undelivered is None
    h.run(0.4)
    assert h.supervisor.handover_undelivered == A.RETURN
    assert all(d.action != A.RELEASE for d in h.decisions)


def test_a_later_failsafe_episode_gets_its_own_hold_before_ours_goes_again() -> None:
    """PX4's announced LAND first (taken up as our LAND, shown); 10 s later it announces a HOLD
    (a weaker mode). Our LAND goes again after this hold's own ``give_up_hold_s``, not at once
    on the clock of the first episode."""
    h = Harness()
    h.tick()
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="LAND")
    assert h.tick().action == A.LAND
    h.run(10.0)
    h.vehicle(failsafe_said_t=h.clock(), flight_mode="HOLD")
    h.tick()
    assert h.supervisor.handover_undelivered is None, "the new hold has only begun"
    h.run(h.config.give_up_hold_s - 0.2)
    assert h.supervisor.handover_undelivered is None
    h.run(0.4)
    assert h.supervisor.handover_undelivered == A.LAND
