"""The stub's flight modes and failsafes, stepped on the world's clock: no sockets, no wall time."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl_stub.autopilot import Autopilot, Severity
from sitl_stub.guidance import OffboardTarget
from sitl_stub.modes import FlightMode, LandedState
from sitl_stub.params import ParamTable
from sitl_stub.scenario import Scenario, build_world
from sitl_stub.world import Contact

DT_S = 0.01
WARMUP_S = 0.5


def make_autopilot(**params: float) -> Autopilot:
    table = ParamTable()
    table.apply_overrides(params)
    return Autopilot(build_world(Scenario()), table, warmup_s=WARMUP_S)


def run(ap: Autopilot, seconds: float, setpoint: OffboardTarget | None = None) -> None:
    """Step the world; with ``setpoint``, stream it at 20 Hz as MAVSDK does."""
    next_sp = ap.t_s
    for _ in range(round(seconds / DT_S)):
        if setpoint is not None and ap.t_s >= next_sp - 1e-9:
            ap.offboard_setpoint(setpoint)
            next_sp += 0.05
        ap.step(DT_S)


def velocity(n: float, e: float, d: float, yaw_deg: float | None = None) -> OffboardTarget:
    yaw = None if yaw_deg is None else math.radians(yaw_deg)
    return OffboardTarget(None, (n, e, d), yaw, None, body_frame=False)


def airborne(**params: float) -> Autopilot:
    """Armed, taken off to MIS_TAKEOFF_ALT and holding."""
    ap = make_autopilot(**params)
    run(ap, WARMUP_S + 0.01)
    assert ap.request_arm().ok
    assert ap.request_takeoff().ok
    run(ap, 6.0)
    assert ap.mode == FlightMode.AUTO_LOITER
    return ap


def pos(ap: Autopilot) -> np.ndarray:
    return ap.world.vehicle.pos_m.copy()


def test_arming_is_refused_while_the_estimator_warms_up() -> None:
    ap = make_autopilot()
    verdict = ap.request_arm()
    assert not verdict.ok and "GPS" in verdict.reason
    assert not ap.armed
    assert any(e.kind == "refused" for e in ap.take_events())
    run(ap, WARMUP_S + 0.01)
    assert ap.request_arm().ok and ap.armed


def test_arming_is_refused_during_position_loss_and_with_a_low_battery() -> None:
    ap = make_autopilot()
    run(ap, WARMUP_S + 0.01)
    ap.lose_position(2.0)
    assert not ap.request_arm().ok
    run(ap, 2.1)
    ap.world.vehicle = replace(ap.world.vehicle, battery_frac=np.asarray(0.05))
    verdict = ap.request_arm()
    assert not verdict.ok and "battery" in verdict.reason
    assert not ap.armed


def test_takeoff_climbs_to_mis_takeoff_alt_then_holds() -> None:
    ap = make_autopilot(MIS_TAKEOFF_ALT=4.0)
    run(ap, WARMUP_S + 0.01)
    assert not ap.request_takeoff().ok  # disarmed
    assert ap.request_arm().ok and ap.request_takeoff().ok
    run(ap, 0.5)
    assert ap.landed_state() == LandedState.TAKEOFF
    run(ap, 6.0)
    assert ap.mode == FlightMode.AUTO_LOITER
    assert ap.height_above_home_m() == pytest.approx(4.0, abs=0.1)
    assert ap.landed_state() == LandedState.IN_AIR
    start = pos(ap)
    run(ap, 3.0)
    assert np.linalg.norm(pos(ap) - start) < 0.1


def test_offboard_needs_streaming_setpoints_then_follows_velocity() -> None:
    ap = airborne()
    assert not ap.request_mode(FlightMode.OFFBOARD).ok  # no setpoints yet
    ap.offboard_setpoint(velocity(0, 0, 0))
    assert ap.request_mode(FlightMode.OFFBOARD).ok
    start = pos(ap)
    run(ap, 3.0, velocity(1.0, 0.0, 0.0, yaw_deg=90.0))
    moved = pos(ap) - start
    assert 2.3 < moved[0] < 3.5 and abs(moved[1]) < 0.2
    assert math.degrees(float(ap.world.vehicle.yaw_rad)) == pytest.approx(90.0, abs=1.0)


def test_body_frame_velocity_moves_along_the_heading() -> None:
    ap = airborne()
    ap.offboard_setpoint(velocity(0, 0, 0, yaw_deg=90.0))
    assert ap.request_mode(FlightMode.OFFBOARD).ok
    run(ap, 2.5, velocity(0, 0, 0, yaw_deg=90.0))
    start = pos(ap)
    run(ap, 3.0, OffboardTarget(None, (1.0, 0.0, 0.0), None, 0.0, body_frame=True))
    moved = pos(ap) - start
    assert 2.3 < moved[1] < 3.5 and abs(moved[0]) < 0.2  # heading 90° = east


@pytest.mark.parametrize(
    ("action", "mode"),
    [
        (5, FlightMode.AUTO_LOITER),
        (4, FlightMode.AUTO_LAND),
        (0, FlightMode.POSCTL),
        (3, FlightMode.AUTO_RTL),
    ],
)
def test_offboard_loss_triggers_com_obl_rc_act(action: int, mode: FlightMode) -> None:
    ap = airborne(COM_OBL_RC_ACT=action, COM_OF_LOSS_T=1.0)
    ap.offboard_setpoint(velocity(0, 0, 0))
    assert ap.request_mode(FlightMode.OFFBOARD).ok
    run(ap, 1.0, velocity(0.5, 0, 0))
    ap.take_events()
    run(ap, 0.95)
    assert ap.mode == FlightMode.OFFBOARD
    run(ap, 0.2)
    assert ap.mode == mode
    # PX4 announces a failsafe of its own as CRITICAL "Failsafe activated", before the mode
    # (docs/FACTS.md §7): the app tells it from a pilot by that (flightapp/safety/pilot.py).
    events = ap.take_events()
    said = [i for i, e in enumerate(events) if e.kind == "failsafe"]
    moved = [i for i, e in enumerate(events) if e.kind == "mode"]
    assert said and moved and said[0] < moved[0], events
    assert events[said[0]].text.startswith("Failsafe activated")
    assert events[said[0]].severity == Severity.CRITICAL


def test_offboard_loss_with_disarm_action_stops_the_motors() -> None:
    ap = airborne(COM_OBL_RC_ACT=7)
    ap.offboard_setpoint(velocity(0, 0, 0))
    assert ap.request_mode(FlightMode.OFFBOARD).ok
    run(ap, 1.5)
    assert not ap.armed


def test_land_touches_down_then_auto_disarms_after_com_disarm_land() -> None:
    """Contact, then PX4's land detector after ``land_detect_s`` ("landed" ≈ 14 s after a land
    command at 5–6 m on PX4 SIH, docs/FACTS.md §7), then COM_DISARM_LAND counted from there."""
    ap = airborne(MIS_TAKEOFF_ALT=3.0, COM_DISARM_LAND=2.0)
    assert ap.request_land().ok
    run(ap, 0.5)
    assert ap.landed_state() == LandedState.LANDING
    t0 = ap.t_s
    while ap.world.contact == Contact.AIR and ap.t_s < t0 + 10.0:
        ap.step(DT_S)
    touchdown_s = ap.t_s
    assert ap.world.contact == Contact.PAD and ap.armed
    assert ap.world.touchdowns[-1].impact_speed_m_s == pytest.approx(0.7, abs=0.15)
    detect_s = ap.land_detect_s
    assert 1.0 <= detect_s <= 6.0
    run(ap, detect_s - 0.2)
    assert ap.landed_state() == LandedState.LANDING and not ap.landed()
    assert not any(e.kind == "landed" for e in ap.take_events())
    run(ap, 0.3)
    assert ap.landed_state() == LandedState.ON_GROUND
    assert [e.kind for e in ap.take_events()] == ["landed"]
    run(ap, 1.8)
    assert ap.armed
    run(ap, 0.2)
    assert not ap.armed and ap.t_s - touchdown_s >= detect_s + 2.0


def test_disarm_on_contact_is_refused_until_the_land_detector_says_landed() -> None:
    ap = airborne(MIS_TAKEOFF_ALT=3.0, COM_DISARM_LAND=-1.0)
    assert ap.request_land().ok
    while ap.world.contact == Contact.AIR:
        ap.step(DT_S)
    assert not ap.request_disarm().ok
    run(ap, ap.land_detect_s + 0.1)
    assert ap.request_disarm().ok and not ap.armed


def test_the_land_detector_delay_is_drawn_per_world_seed() -> None:
    worlds = (build_world(Scenario(seed=seed)) for seed in range(8))
    delays = {round(Autopilot(w, ParamTable()).land_detect_s, 3) for w in worlds}
    assert len(delays) == 8 and min(delays) >= 1.0 and max(delays) <= 6.0


def test_land_does_not_follow_a_drift() -> None:
    ap = airborne()
    assert ap.request_land().ok
    start = pos(ap)
    run(ap, 2.0)
    assert np.linalg.norm((pos(ap) - start)[:2]) < 0.05


def test_rtl_climbs_returns_home_and_lands() -> None:
    ap = airborne(RTL_RETURN_ALT=6.0, RTL_DESCEND_ALT=4.0)
    ap.offboard_setpoint(velocity(0, 0, 0))
    assert ap.request_mode(FlightMode.OFFBOARD).ok
    run(ap, 4.0, velocity(0.0, -2.0, 0.0))  # away from the boat, to the west
    assert ap.request_mode(FlightMode.AUTO_RTL).ok
    max_h = 0.0
    for _ in range(3000):
        ap.step(DT_S)
        max_h = max(max_h, ap.height_above_home_m())
        if not ap.armed:
            break
    assert max_h == pytest.approx(6.0, abs=0.3)
    assert not ap.armed
    assert ap.world.touchdowns[-1].surface == Contact.PAD
    assert np.hypot(*(pos(ap) - ap.home_ned_m)[:2]) < 0.6


def test_a_return_entered_on_the_ground_stays_there_and_the_vehicle_disarms() -> None:
    """PX4's Return activated while landed goes to IDLE ("don't go into Return if landed",
    ``RtlDirect::getActivationState``, docs/FACTS.md §7): no take-off from where it landed
    (the deck of a boat), and COM_DISARM_LAND still ends it."""
    ap = airborne(MIS_TAKEOFF_ALT=3.0, COM_DISARM_LAND=2.0)
    assert ap.request_mode(FlightMode.AUTO_LOITER).ok
    ap.lose_position(60.0)  # PX4's blind descent, held on the ground in Hold
    while not ap.landed():
        ap.step(DT_S)
    ap.position_lost_until_s = ap.t_s  # the estimate is back on the ground
    ap.take_events()
    assert ap.request_mode(FlightMode.AUTO_RTL).ok and ap.mode == FlightMode.AUTO_RTL
    ground = pos(ap)
    run(ap, 1.5)
    assert ap.armed and ap.landed_state() == LandedState.ON_GROUND
    assert np.linalg.norm(pos(ap) - ground) < 0.05
    run(ap, 1.0)
    assert not ap.armed and ap.mode == FlightMode.AUTO_RTL
    assert not any(e.kind == "takeoff" for e in ap.take_events())


def test_pilot_mode_switch_takes_effect_and_holds() -> None:
    ap = airborne()
    ap.offboard_setpoint(velocity(0, 0, 0))
    assert ap.request_mode(FlightMode.OFFBOARD).ok
    rev = ap.revision
    assert ap.request_mode(FlightMode.from_name("POSCTL"), source="rc").ok
    assert ap.mode == FlightMode.POSCTL and ap.revision > rev
    start = pos(ap)
    run(ap, 2.0, velocity(1.0, 0, 0))  # setpoints keep coming but the pilot has control
    assert np.linalg.norm(pos(ap) - start) < 0.1


def test_position_loss_in_flight_lands_blind() -> None:
    ap = airborne()
    ap.lose_position(30.0)
    run(ap, 0.05)
    assert ap.mode == FlightMode.AUTO_LAND


def test_disarm_is_refused_in_the_air_unless_forced() -> None:
    ap = airborne()
    assert not ap.request_disarm().ok and ap.armed
    assert ap.request_disarm(force=True).ok and not ap.armed


def test_arming_without_a_takeoff_disarms_after_com_disarm_prflt() -> None:
    ap = make_autopilot(COM_DISARM_PRFLT=3.0)
    run(ap, WARMUP_S + 0.01)
    assert ap.request_arm().ok
    run(ap, 2.9)
    assert ap.armed
    run(ap, 0.2)
    assert not ap.armed


def test_data_link_loss_triggers_nav_dll_act_once_per_outage() -> None:
    ap = airborne(NAV_DLL_ACT=2, COM_DL_LOSS_T=5)  # 2 = Return
    ap.gcs_heartbeat()
    run(ap, 4.9)
    assert ap.mode == FlightMode.AUTO_LOITER
    run(ap, 0.2)
    assert ap.mode == FlightMode.AUTO_RTL
    assert ap.request_mode(FlightMode.AUTO_LOITER).ok  # the operator takes over again
    run(ap, 1.0)
    assert ap.mode == FlightMode.AUTO_LOITER  # still no heartbeat, but it fired already
    ap.gcs_heartbeat()
    assert any(e.text == "Data link regained" for e in ap.take_events())


def test_data_link_loss_is_ignored_when_nav_dll_act_is_disabled() -> None:
    ap = airborne()  # NAV_DLL_ACT 0, the PX4 default
    ap.gcs_heartbeat()
    run(ap, 11.0)
    assert ap.mode == FlightMode.AUTO_LOITER


def test_arming_sets_home_where_the_vehicle_is() -> None:
    ap = make_autopilot()
    run(ap, WARMUP_S + 0.01)
    rev = ap.home_revision
    assert ap.request_arm().ok
    assert ap.home_revision == rev + 1
    assert np.allclose(ap.home_ned_m, pos(ap))


# -- real-PX4 behaviours (docs/FACTS.md §7) ---------------------------------------------


def offboard_airborne(**params: float) -> Autopilot:
    ap = airborne(**params)
    ap.offboard_setpoint(velocity(0, 0, 0))
    assert ap.request_mode(FlightMode.OFFBOARD).ok
    return ap


@pytest.mark.parametrize("action", [0, 1, 2])
def test_offboard_loss_to_an_rc_mode_without_rc_is_a_blind_descent_with_the_wind(
    action: int,
) -> None:
    """docs/FACTS.md §7: POSCTL cannot run without sticks, so PX4 descends
    at ≈ 0.6 m/s holding no position; a wind carries it off."""
    ap = offboard_airborne(COM_OBL_RC_ACT=action, MIS_TAKEOFF_ALT=8.0)
    ap.world.params = replace(ap.world.params, wind=replace(ap.world.params.wind, speed_m_s=3.0))
    run(ap, 1.5)  # setpoints stop: the failsafe fires after COM_OF_LOSS_T
    assert ap.mode.name in ("POSCTL", "ALTCTL", "MANUAL")
    start, h0 = pos(ap), ap.height_above_home_m()
    run(ap, 4.0)
    assert h0 - ap.height_above_home_m() == pytest.approx(4 * 0.6, abs=0.5)
    assert float(np.hypot(*(pos(ap) - start)[:2])) > 2.0  # drifted, no position hold


def test_a_pilot_in_posctl_holds_position() -> None:
    """The pilot's own switch to POSCTL (RC present) is centred sticks: it holds."""
    ap = offboard_airborne()
    assert ap.request_mode(FlightMode.POSCTL, source="rc").ok
    start = pos(ap)
    run(ap, 4.0)
    assert np.linalg.norm(pos(ap) - start) < 0.2


def test_after_a_disarm_in_offboard_the_vehicle_stays_in_offboard_and_cannot_arm() -> None:
    """docs/FACTS.md §7: still OFFBOARD, offboard signal lost, not
    armable until a mode change; a switch to Hold makes it armable at once."""
    ap = offboard_airborne(MIS_TAKEOFF_ALT=3.0)
    t0 = ap.t_s
    while ap.world.contact == Contact.AIR and ap.t_s < t0 + 20.0:
        ap.offboard_setpoint(velocity(0, 0, 0.8))
        run(ap, 0.05)
    assert ap.world.contact != Contact.AIR
    run(ap, ap.land_detect_s, velocity(0, 0, 0.8))  # PX4's land detector first
    assert ap.request_disarm().ok
    run(ap, 2.0)  # the setpoint stream has stopped
    assert ap.mode == FlightMode.OFFBOARD
    refusal = ap.request_arm()
    assert not refusal.ok and "offboard" in refusal.reason
    assert ap.request_mode(FlightMode.AUTO_LOITER).ok
    assert ap.request_arm().ok


def test_after_an_offboard_loss_land_the_vehicle_returns_to_offboard_once_disarmed() -> None:
    ap = offboard_airborne(COM_OBL_RC_ACT=4, MIS_TAKEOFF_ALT=3.0, COM_DISARM_LAND=1.0)
    run(ap, 1.5)
    assert ap.mode == FlightMode.AUTO_LAND
    run(ap, 15.0)
    assert not ap.armed
    assert ap.mode == FlightMode.OFFBOARD and ap.arm_refusal() is not None


@pytest.mark.parametrize(
    ("action", "mode"), [(5, FlightMode.AUTO_LOITER), (3, FlightMode.AUTO_RTL)]
)
def test_setpoints_that_arrive_again_end_the_offboard_loss_fallback(
    action: int, mode: FlightMode
) -> None:
    """PX4's offboard loss is a mode fallback (``checkModeFallback``, docs/FACTS.md §7): OFFBOARD
    stays the intended mode, and the first setpoint after the gap puts the vehicle back in it,
    following that setpoint, with no new announcement."""
    ap = offboard_airborne(COM_OBL_RC_ACT=action, MIS_TAKEOFF_ALT=5.0)
    run(ap, 1.5)
    assert ap.mode == mode
    ap.take_events()
    run(ap, 0.5, velocity(0.6, 0, 0))
    assert ap.mode == FlightMode.OFFBOARD
    events = ap.take_events()
    assert [e.kind for e in events] == ["mode"] and "back to the user's mode" in events[0].text
    run(ap, 1.0, velocity(0.6, 0, 0))
    assert ap.world.vehicle.vel_m_s[0] == pytest.approx(0.6, abs=0.1)


def test_a_mode_command_in_the_fallback_makes_its_mode_the_users() -> None:
    """The app's own HOLD in the fallback: setpoints after it no longer return to OFFBOARD."""
    ap = offboard_airborne(COM_OBL_RC_ACT=5, MIS_TAKEOFF_ALT=5.0)
    run(ap, 1.5)
    assert ap.mode == FlightMode.AUTO_LOITER
    assert ap.request_mode(FlightMode.AUTO_LOITER).ok
    run(ap, 1.0, velocity(0.6, 0, 0))
    assert ap.mode == FlightMode.AUTO_LOITER


def test_a_data_link_failsafe_stays_when_setpoints_and_heartbeats_return() -> None:
    """NAV_DLL_ACT's action clears on a mode change or disarm only (ClearCondition::
    OnModeChangeOrDisarm), not when the link is back."""
    ap = offboard_airborne(NAV_DLL_ACT=2, COM_DL_LOSS_T=5, MIS_TAKEOFF_ALT=5.0)
    ap.gcs_heartbeat()
    run(ap, 5.2, velocity(0, 0, 0))
    assert ap.mode == FlightMode.AUTO_RTL
    ap.gcs_heartbeat()
    run(ap, 1.0, velocity(0, 0, 0))
    assert ap.mode == FlightMode.AUTO_RTL


def test_position_back_ends_the_blind_land_into_the_users_mode_or_the_offboard_loss_mode() -> None:
    """Position loss is a mode fallback too: back in OFFBOARD if setpoints still come, else in
    the offboard loss's mode (COM_OBL_RC_ACT 5: Hold) without a second announcement."""
    ap = offboard_airborne(COM_OBL_RC_ACT=5, MIS_TAKEOFF_ALT=6.0)
    ap.lose_position(1.0)
    run(ap, 0.5, velocity(0, 0, 0))
    assert ap.mode == FlightMode.AUTO_LAND
    run(ap, 0.7, velocity(0, 0, 0))
    assert ap.mode == FlightMode.OFFBOARD
    ap.lose_position(3.0)
    run(ap, 0.5, velocity(0, 0, 0))
    assert ap.mode == FlightMode.AUTO_LAND
    ap.take_events()
    run(ap, 3.0)  # no setpoints: the signal is lost at +1.5 s, the position back at +3 s
    assert ap.mode == FlightMode.AUTO_LOITER
    assert not any(e.kind == "failsafe" for e in ap.take_events())


def test_in_a_position_loss_hold_return_and_land_are_refused_and_change_nothing() -> None:
    """PX4 checks ``canRun`` on an armed mode change: without a position estimate Hold, Return
    and Land cannot run, so the command is refused and OFFBOARD stays the intended mode; once
    the estimate is back the fallback ends by itself (docs/FACTS.md §7)."""
    ap = offboard_airborne(COM_OBL_RC_ACT=5, MIS_TAKEOFF_ALT=6.0)
    ap.lose_position(2.0)
    run(ap, 0.2)
    assert ap.mode == FlightMode.AUTO_LAND
    for mode in (FlightMode.AUTO_LOITER, FlightMode.AUTO_RTL, FlightMode.AUTO_LAND):
        verdict = ap.request_mode(mode)
        assert not verdict.ok and "no valid position" in verdict.reason, mode
    assert not ap.request_land().ok and not ap.request_reposition(0.0, 0.0, -5.0).ok
    run(ap, 2.0)  # the estimate back, no setpoints: the offboard loss's Hold, not our Land
    assert ap.mode == FlightMode.AUTO_LOITER
    assert ap.request_land().ok and ap.mode == FlightMode.AUTO_LAND


def test_a_return_interrupted_by_a_position_loss_is_resumed_when_the_estimate_is_back() -> None:
    ap = airborne(MIS_TAKEOFF_ALT=6.0)
    assert ap.request_mode(FlightMode.AUTO_RTL).ok
    ap.lose_position(1.0)
    run(ap, 0.5)
    assert ap.mode == FlightMode.AUTO_LAND
    run(ap, 1.0)
    assert ap.mode == FlightMode.AUTO_RTL


@pytest.mark.parametrize("alt_amsl_offset_m", [-641.0, -1.0])
def test_takeoff_below_the_vehicle_or_in_the_air_is_refused(alt_amsl_offset_m: float) -> None:
    ap = airborne(MIS_TAKEOFF_ALT=5.0)
    assert not ap.request_takeoff().ok  # already flying
    ground = make_autopilot()
    run(ground, WARMUP_S + 0.01)
    assert ground.request_arm().ok
    origin = ground.world.params.origin_alt_m
    verdict = ground.request_takeoff(origin + alt_amsl_offset_m)
    assert not verdict.ok and "not above" in verdict.reason
    assert ground.mode != FlightMode.AUTO_TAKEOFF


def test_a_resent_takeoff_during_the_climb_is_accepted_and_keeps_the_climb() -> None:
    """MAVSDK resends NAV_TAKEOFF when its ACK is lost; PX4 answers ACCEPTED while taking off."""
    ap = make_autopilot(MIS_TAKEOFF_ALT=4.0)
    run(ap, WARMUP_S + 0.01)
    assert ap.request_arm().ok and ap.request_takeoff().ok
    run(ap, 1.0)
    assert ap.mode == FlightMode.AUTO_TAKEOFF and not ap.landed()
    assert ap.request_takeoff().ok
    assert not any(e.kind == "refused" for e in ap.events)
    run(ap, 6.0)
    assert ap.mode == FlightMode.AUTO_LOITER
    assert abs(ap.height_above_home_m() - 4.0) < 0.3
    assert not ap.request_takeoff().ok  # taken off and holding: a new take-off is refused


def test_a_mode_request_during_a_failsafe_becomes_the_users_intention() -> None:
    """The app asks for RTL while a failsafe already returns: once landed and disarmed the
    vehicle stays out of OFFBOARD (the user no longer wants it)."""
    ap = offboard_airborne(COM_OBL_RC_ACT=3, MIS_TAKEOFF_ALT=3.0, COM_DISARM_LAND=1.0)
    run(ap, 1.5)
    assert ap.mode == FlightMode.AUTO_RTL
    assert ap.request_mode(FlightMode.AUTO_RTL).ok
    run(ap, 40.0 + ap.land_detect_s)
    assert not ap.armed and ap.mode != FlightMode.OFFBOARD


def test_relative_altitude_is_off_by_metres_for_the_first_minutes_then_settles() -> None:
    """docs/FACTS.md §7: PX4's relative altitude jumped ±1.5 m for ~2 minutes (−2.4 m on the
    ground) and differed from the rangefinder by up to 1.7 m; the local position stays true."""
    ap = make_autopilot()
    errors = [ap.relative_alt_error.error_m(t) for t in np.arange(0.0, 120.0, 0.5)]
    assert max(abs(e) for e in errors) > 0.5
    assert max(abs(e) for e in errors) <= 1.7
    assert abs(ap.relative_alt_error.error_m(200.0)) <= 0.2
    other = Autopilot(build_world(Scenario(seed=1)), ParamTable(), warmup_s=WARMUP_S)
    assert [other.relative_alt_error.error_m(t) for t in (10.0, 50.0)] != [
        ap.relative_alt_error.error_m(t) for t in (10.0, 50.0)
    ], "seeded: another scenario seed, another error"
