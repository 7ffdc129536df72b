"""The stub's ArduPilot flavour (``--autopilot ardupilot``) against the ArduCopter facts.

Each test names the fact it checks (docs/FACTS.md, §7 unless said otherwise: measured on real
ArduCopter SITL with MAVSDK 4.1). Three layers: the copter's modes and failsafes stepped on the
world's clock (no sockets); its MAVLink side with raw pymavlink frames over loopback; and real
MAVSDK against the stub process (``flight``: a vehicle left armed fails the test).
"""

from __future__ import annotations

import asyncio
import math
import select
import socket
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from mavsdk import log_subscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, ActionResult
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync
from pymavlink.dialects.v20 import common as mavlink2

from flightapp.errors import CommandFailed
from flightapp.telemetry import TelemetryCache
from sitl_stub.arducopter import LAND_DETECT_S, ArduCopter
from sitl_stub.autopilot import Severity
from sitl_stub.copter_modes import COPTER_PARAMS, CopterMode
from sitl_stub.flightcontroller import make_params
from sitl_stub.guidance import OffboardTarget
from sitl_stub.inprocess import InProcessVehicle
from sitl_stub.link import UdpLink, parse_endpoint
from sitl_stub.mavlink_vehicle import MavlinkVehicle
from sitl_stub.modes import LandedState as StubLanded
from sitl_stub.params import ParamTable
from sitl_stub.ports import free_udp_port
from sitl_stub.scenario import AutopilotKind, Scenario, ScenarioError, build_world, load_scenario
from sitl_stub.telemetry import Telemetry
from sitl_stub.world import Contact

DT_S = 0.01
WARMUP_S = 0.5
TAKEOFF_M = 5.0
BOAT = {"boat": {"north_m": 6.0, "east_m": 0.0}}


# -- the copter on the world's clock --------------------------------------------------------------
def make_copter(scenario: dict[str, Any] | None = None, **params: float) -> ArduCopter:
    table = ParamTable(COPTER_PARAMS, bytewise=False)
    table.apply_overrides(params)
    return ArduCopter(build_world(Scenario(**(scenario or {}))), table, warmup_s=WARMUP_S)


def run(ap: ArduCopter, seconds: float, setpoint: OffboardTarget | None = None) -> None:
    """Step the world; with ``setpoint``, stream it at 20 Hz as MAVSDK does (§2)."""
    next_sp = ap.t_s
    for _ in range(round(seconds / DT_S)):
        if setpoint is not None and ap.t_s >= next_sp - 1e-9:
            ap.offboard_setpoint(setpoint)
            next_sp += 0.05
        ap.step(DT_S)


def velocity(n: float, e: float, d: float, yaw_deg: float | None = None) -> OffboardTarget:
    yaw = None if yaw_deg is None else math.radians(yaw_deg)
    return OffboardTarget(None, (n, e, d), yaw, None, body_frame=False)


def hovering_in_guided(scenario: dict[str, Any] | None = None, **params: float) -> ArduCopter:
    """As MAVSDK's takeoff() leaves it: GUIDED, armed, at TAKEOFF_M above home (§2)."""
    ap = make_copter(scenario, **params)
    run(ap, WARMUP_S + 0.01)
    assert ap.request_mode(CopterMode.GUIDED).ok
    assert ap.request_arm().ok
    assert ap.request_takeoff(TAKEOFF_M).ok
    run(ap, 5.0)
    assert ap.height_above_home_m() == pytest.approx(TAKEOFF_M, abs=0.3)
    return ap


def pos(ap: ArduCopter) -> np.ndarray:
    return ap.world.vehicle.pos_m.copy()


def speed(ap: ArduCopter) -> float:
    return float(np.linalg.norm(ap.world.vehicle.vel_m_s))


def texts(ap: ArduCopter) -> list[str]:
    return [e.text for e in ap.take_events()]


def test_boots_disarmed_in_stabilize_and_arms_in_guided() -> None:
    """§3: copter modes are numbers (STABILIZE 0, GUIDED 4); §7: arming is allowed in GUIDED."""
    ap = make_copter()
    assert ap.mode == CopterMode.STABILIZE and ap.custom_mode() == 0 and not ap.armed
    run(ap, WARMUP_S + 0.01)
    assert ap.request_mode(CopterMode.GUIDED).ok and ap.custom_mode() == 4
    assert ap.request_arm().ok and ap.armed
    assert ap.request_disarm().ok


@pytest.mark.parametrize("mode", [CopterMode.BRAKE, CopterMode.LAND, CopterMode.RTL])
def test_arming_is_refused_in_brake_land_and_rtl(mode: CopterMode) -> None:
    """§7 "Arm: BRAKE mode not armable": MAVSDK's switch to BRAKE before arming is accepted,
    the arm is refused and the copter stays in BRAKE."""
    ap = make_copter()
    run(ap, WARMUP_S + 0.01)
    assert ap.request_mode(mode).ok  # accepted while disarmed
    verdict = ap.request_arm()
    assert not verdict.ok and verdict.reason == f"Arm: {mode.name} mode not armable"
    assert not ap.armed and ap.mode == mode
    assert f"Arm: {mode.name} mode not armable" in texts(ap)


def test_takeoff_needs_guided_climbs_to_p7_above_home_and_hovers_in_guided() -> None:
    """§2: MAVSDK's takeoff() switches to GUIDED, then NAV_TAKEOFF p7 = metres above home."""
    ap = make_copter()
    run(ap, WARMUP_S + 0.01)
    assert ap.request_arm().ok  # in STABILIZE
    assert not ap.request_takeoff(TAKEOFF_M).ok  # not GUIDED
    assert ap.request_mode(CopterMode.GUIDED).ok
    assert ap.request_takeoff(TAKEOFF_M).ok
    run(ap, 0.5)
    assert ap.landed_state() == StubLanded.TAKEOFF
    run(ap, 5.0)
    assert ap.mode == CopterMode.GUIDED and ap.landed_state() == StubLanded.IN_AIR
    start = pos(ap)
    run(ap, 5.0)  # no setpoint: hovers
    assert ap.height_above_home_m() == pytest.approx(TAKEOFF_M, abs=0.3)
    assert np.linalg.norm(pos(ap) - start) < 0.1 and ap.mode == CopterMode.GUIDED
    ap.request_mode(CopterMode.LAND)
    run(ap, 15.0)
    assert not ap.armed


def test_guided_velocity_is_kept_for_guid_timeout_then_the_copter_stops_and_hovers() -> None:
    """§7 GUID_TIMEOUT (3 s): after the client died the copter kept its last velocity for 3 s,
    stopped, then hovered in GUIDED indefinitely."""
    ap = hovering_in_guided()
    run(ap, 2.0, velocity(2.0, 0.0, 0.0, yaw_deg=0.0))
    assert ap.world.vehicle.vel_m_s[0] == pytest.approx(2.0, abs=0.1)
    run(ap, 2.8)  # the setpoints stop: still within GUID_TIMEOUT
    assert ap.world.vehicle.vel_m_s[0] == pytest.approx(2.0, abs=0.1)
    run(ap, 2.0)
    assert speed(ap) < 0.05
    stopped = pos(ap)
    run(ap, 20.0)
    assert np.linalg.norm(pos(ap) - stopped) < 0.1
    assert ap.mode == CopterMode.GUIDED and ap.armed


def test_guid_timeout_is_a_parameter() -> None:
    """§7: GUID_TIMEOUT sets how long the last velocity is kept."""
    ap = hovering_in_guided(GUID_TIMEOUT=1.0)
    run(ap, 2.0, velocity(2.0, 0.0, 0.0, yaw_deg=0.0))
    run(ap, 2.0)
    assert speed(ap) < 0.1


def test_setpoints_outside_guided_are_not_followed() -> None:
    """§2/§3: only GUIDED (MAVSDK's OFFBOARD) follows SET_POSITION_TARGET_LOCAL_NED."""
    ap = hovering_in_guided()
    assert ap.request_mode(CopterMode.LOITER).ok
    start = pos(ap)
    run(ap, 3.0, velocity(2.0, 0.0, 0.0))
    assert np.linalg.norm(pos(ap) - start) < 0.1
    assert ap.setpoints_received > 0 and ap.setpoints_in_offboard == 0
    assert ap.setpoint_t_s == pytest.approx(ap.t_s, abs=0.06)  # the newest, in any mode


def test_velocity_ned_turns_the_copter_to_its_yaw_and_body_velocity_follows_the_heading() -> None:
    """§7: set_velocity_ned (mask 0x09C7) uses yaw, "pass the current heading or the copter
    turns to face north"; set_velocity_body is rotated by the current yaw only."""
    ap = hovering_in_guided()
    run(ap, 3.0, velocity(0.0, 0.0, 0.0, yaw_deg=90.0))
    assert math.degrees(float(ap.world.vehicle.yaw_rad)) == pytest.approx(90.0, abs=1.0)
    run(ap, 3.0, velocity(0.0, 0.0, 0.0, yaw_deg=0.0))  # a 0 is north, not "keep"
    assert math.degrees(float(ap.world.vehicle.yaw_rad)) == pytest.approx(0.0, abs=1.0)
    run(ap, 3.0, velocity(0.0, 0.0, 0.0, yaw_deg=90.0))
    start = pos(ap)
    run(ap, 3.0, OffboardTarget(None, (1.0, 0.0, 0.0), None, 0.0, body_frame=True))
    moved = pos(ap) - start
    assert 2.3 < moved[1] < 3.5 and abs(moved[0]) < 0.2  # forward at heading 90° = east


@pytest.mark.parametrize("mode", [CopterMode.LAND, CopterMode.RTL])
def test_after_a_land_or_rtl_landing_it_disarms_and_stays_in_that_mode(mode: CopterMode) -> None:
    """§7: after a flight that ended in LAND or RTL the copter is disarmed in that mode, and
    the next arm fails through BRAKE; switching to GUIDED first makes it armable again."""
    ap = hovering_in_guided(RTL_ALT=600, RTL_LOIT_TIME=1000)
    if mode == CopterMode.RTL:  # away from home first (LAND comes down where it is: the pad)
        run(ap, 3.0, velocity(1.0, 0.0, 0.0, yaw_deg=0.0))
    assert ap.request_mode(mode).ok
    run(ap, 40.0)
    assert not ap.armed and ap.mode == mode
    assert ap.landed_state() == StubLanded.ON_GROUND
    if mode == CopterMode.RTL:
        assert ap.world.contact == Contact.PAD  # back at home
    assert not ap.request_arm().ok  # in LAND/RTL
    assert ap.request_mode(CopterMode.BRAKE).ok and not ap.request_arm().ok  # MAVSDK's path
    assert ap.request_mode(CopterMode.GUIDED).ok and ap.request_arm().ok  # the work-around
    assert ap.request_disarm().ok


def test_the_land_detector_lags_contact_and_disarming_waits_for_it() -> None:
    """§7: landed state follows ground contact by ≈ 1.8 s; until then a disarm is refused."""
    ap = hovering_in_guided()
    for _ in range(200):
        if ap.world.contact != Contact.AIR:
            break
        run(ap, 0.05, velocity(0.0, 0.0, 1.0, yaw_deg=0.0))
    touch_s = ap.t_s
    assert ap.landed_state() != StubLanded.ON_GROUND
    assert not ap.request_disarm().ok
    for _ in range(100):
        if ap.landed_state() == StubLanded.ON_GROUND:
            break
        run(ap, 0.05, velocity(0.0, 0.0, 0.3, yaw_deg=0.0))
    assert ap.t_s - touch_s == pytest.approx(LAND_DETECT_S, abs=0.1)
    assert ap.request_disarm().ok


def test_armed_on_the_ground_it_disarms_after_disarm_delay() -> None:
    """ArduCopter's DISARM_DELAY (10 s): armed and landed without a take-off."""
    ap = make_copter()
    run(ap, WARMUP_S + 0.01)
    assert ap.request_mode(CopterMode.GUIDED).ok and ap.request_arm().ok
    run(ap, 9.5)
    assert ap.armed
    run(ap, 1.0)
    assert not ap.armed


def test_gcs_failsafe_is_off_by_default() -> None:
    """§7: FS_GCS_ENABLE defaults to 0, no action at all when the companion dies."""
    ap = hovering_in_guided()
    ap.on_heartbeat(255, 6)
    run(ap, 10.0)
    assert ap.mode == CopterMode.GUIDED and not ap.gcs_failsafe


def test_gcs_failsafe_watches_only_mav_gcs_sysid_and_is_skipped_if_it_was_never_heard() -> None:
    """§7: with the app at id 1 (and MAVSDK's GCS at 245) and FS_GCS_ENABLE=1, a SIGKILL left
    the copter on its last velocity for GUID_TIMEOUT, then hovering in GUIDED indefinitely."""
    ap = hovering_in_guided(FS_GCS_ENABLE=1)
    for _ in range(3):
        ap.on_heartbeat(1, 18)
        ap.on_heartbeat(245, 6)
        run(ap, 1.0, velocity(1.0, 0.0, 0.0, yaw_deg=0.0))
    assert ap.gcs_heartbeat_t_s is None
    run(ap, 30.0)  # the app is dead
    assert ap.mode == CopterMode.GUIDED and ap.armed and speed(ap) < 0.05
    assert not ap.gcs_failsafe


@pytest.mark.parametrize(("enable", "mode"), [(1, CopterMode.RTL), (5, CopterMode.LAND)])
def test_gcs_failsafe_with_the_ids_matched_fires_after_fs_gcs_timeout(
    enable: int, mode: CopterMode
) -> None:
    """§7: with the ids matched, 5 s of silence → RTL (or LAND with FS_GCS_ENABLE=5), and the
    landing ends disarmed."""
    ap = hovering_in_guided(FS_GCS_ENABLE=enable, RTL_ALT=600, RTL_LOIT_TIME=1000)
    ap.on_heartbeat(255, 6)
    last_s = ap.t_s
    run(ap, 4.9)
    assert ap.mode == CopterMode.GUIDED
    run(ap, 0.3)
    assert ap.mode == mode and ap.gcs_failsafe
    assert ap.t_s - last_s == pytest.approx(5.0, abs=0.25)
    said = [(e.text, e.severity) for e in ap.take_events()]
    assert ("GCS Failsafe", Severity.WARNING) in said, said  # events.cpp announce_failsafe
    run(ap, 40.0)
    assert not ap.armed and ap.mode == mode
    ap.on_heartbeat(255, 6)
    assert not ap.gcs_failsafe and "GCS Failsafe Cleared" in texts(ap)


def test_gcs_failsafe_on_the_ground_is_only_announced() -> None:
    """§7: with the ids matched, each normal app exit also announces "GCS Failsafe" on the
    ground (no action)."""
    ap = make_copter(FS_GCS_ENABLE=1)
    run(ap, WARMUP_S + 0.01)
    ap.on_heartbeat(255, 6)
    run(ap, 6.0)
    assert ap.gcs_failsafe and "GCS Failsafe" in texts(ap)
    assert ap.mode == CopterMode.STABILIZE and not ap.armed


def test_gcs_failsafe_armed_on_the_ground_disarms_and_says_so() -> None:
    """events.cpp: ``should_disarm_on_failsafe`` → disarm, "GCS Failsafe - Disarming"."""
    ap = make_copter(FS_GCS_ENABLE=1)
    run(ap, WARMUP_S + 0.01)
    assert ap.request_mode(CopterMode.GUIDED).ok and ap.request_arm().ok
    ap.on_heartbeat(255, 6)
    run(ap, 6.0)
    assert not ap.armed and "GCS Failsafe - Disarming" in texts(ap)


def test_local_ned_is_relative_to_the_ekf_origin_and_home_moves_on_arming() -> None:
    """§7: local NED positions are relative to the EKF origin (first GPS fix), not to home."""
    ap = hovering_in_guided(BOAT)
    above_boat = OffboardTarget((6.0, 0.0, -4.0), None, 0.0, None, False)
    run(ap, 12.0, above_boat)  # a GUIDED position target (no GUID_TIMEOUT for positions)
    assert abs(ap.world.vehicle.pos_m[0] - 6.0) < 0.2
    for _ in range(200):
        if ap.world.contact != Contact.AIR:
            break
        run(ap, 0.05, velocity(0.0, 0.0, 1.0, yaw_deg=0.0))
    run(ap, LAND_DETECT_S + 0.1, velocity(0.0, 0.0, 0.3, yaw_deg=0.0))
    assert ap.world.contact == Contact.BOAT and ap.request_disarm().ok
    assert ap.request_arm().ok  # still in GUIDED: armable; home is now on the boat
    tel = Telemetry(ap.world, ap, 1)
    local, home = tel.local_position_ned(), tel.home_position()
    assert local.x == pytest.approx(6.0, abs=0.3) and home.x == pytest.approx(6.0, abs=0.3)
    assert ap.request_disarm().ok


def test_position_loss_in_guided_is_a_blind_land() -> None:
    """ArduCopter's EKF failsafe (FS_EKF_ACTION 1, LAND) for a mode that needs a position."""
    ap = hovering_in_guided()
    ap.take_events()
    ap.lose_position(60.0)
    run(ap, 0.1)
    assert ap.mode == CopterMode.LAND
    said = [(e.text, e.severity) for e in ap.take_events() if e.kind != "mode"]
    # ekf_check.cpp's words, in its order: the variance, then the mode it changed to
    assert said[-2:] == [
        ("EKF variance", Severity.CRITICAL),
        ("EKF Failsafe: changed to LAND Mode", Severity.CRITICAL),
    ], said
    run(ap, 20.0)
    assert not ap.armed


def test_scenario_autopilot_selects_the_flavour_and_its_pilot_modes() -> None:
    """The scenario's ``autopilot`` key: a pilot_mode fault must name that autopilot's mode."""
    fault = {"at_s": 1, "kind": "pilot_mode", "mode": "ALT_HOLD"}
    s = load_scenario(None, {"autopilot": "ardupilot", "faults": [fault]})
    assert s.autopilot == AutopilotKind.ARDUPILOT
    assert load_scenario(None).autopilot == AutopilotKind.PX4
    with pytest.raises(ScenarioError, match="faults"):
        load_scenario(None, {"faults": [fault]})  # not a PX4 mode
    with pytest.raises(ScenarioError, match="autopilot"):
        load_scenario(None, {"autopilot": "apm"})


async def test_the_in_process_vehicle_reaches_the_copter_as_mavsdk_does() -> None:
    """``InProcessVehicle(autopilot="ardupilot")``: §2's MAVSDK paths (takeoff selects GUIDED,
    reported as OFFBOARD; arm from LAND goes through BRAKE, reported as HOLD, and fails, §7)."""
    v = InProcessVehicle(build_world(Scenario()), autopilot="ardupilot", warmup_s=WARMUP_S)
    await v.clock.sleep(WARMUP_S + 0.1)
    await v.arm()
    await v.takeoff(TAKEOFF_M)

    def up(c: TelemetryCache) -> bool:
        return bool(c.position and -c.position.value.down_m > TAKEOFF_M - 0.3)

    await v.wait_until("take-off", up, 10.0)
    assert v.cache.flight_mode is not None and v.cache.flight_mode.value == "OFFBOARD"
    await v.start_offboard()
    await v.land()
    await v.wait_until("disarmed", lambda c: bool(c.armed and not c.armed.value), 30.0)
    assert v.cache.flight_mode.value == "LAND"
    with pytest.raises(CommandFailed, match="BRAKE mode not armable"):
        await v.arm()
    await v.clock.sleep(0.1)
    assert v.autopilot.mode == CopterMode.BRAKE and v.cache.flight_mode.value == "HOLD"
    assert (await v.read_failsafe_params()) == {"FS_GCS_ENABLE": 0, "GUID_TIMEOUT": 3.0}


def test_the_command_line_refuses_a_px4_parameter_for_the_ardupilot_flavour() -> None:
    """``--autopilot ardupilot`` takes ArduCopter's parameter names; a PX4 one exits 2 naming it
    (the process ends by itself; ``subprocess.run`` kills it on a hang)."""
    port = free_udp_port()
    args = ["--autopilot", "ardupilot", "--no-camera", "--mavlink", f"udpout:127.0.0.1:{port}"]
    done = subprocess.run(
        [sys.executable, "-m", "sitl_stub", *args, "--set", "params.COM_OBL_RC_ACT=5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "COM_OBL_RC_ACT" in done.stderr, done.stderr


# -- the MAVLink side, raw frames over loopback ---------------------------------------------------
SYSID = 43
GCS = (245, 190)


@dataclass
class Bench:
    vehicle: MavlinkVehicle
    ap: ArduCopter
    sock: socket.socket
    mav: Any
    port: int

    def send(self, msg: Any) -> list[Any]:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", self.port))
        select.select([self.vehicle.link], [], [], 1.0)
        self.vehicle.poll(self.ap.t_s)
        return self.replies()

    def replies(self) -> list[Any]:
        out: list[Any] = []
        while select.select([self.sock], [], [], 0.05)[0]:
            out += self.mav.parse_buffer(self.sock.recv(65535)) or []
        return out

    def command(self, cmd: int, *params: float) -> list[Any]:
        p = list(params) + [0.0] * (7 - len(params))  # MAVSDK sends 0 to ArduPilot (§2)
        return self.send(mavlink2.MAVLink_command_long_message(SYSID, 1, cmd, 0, *p))

    def ack(self, cmd: int, *params: float) -> int:
        (ack,) = [m for m in self.command(cmd, *params) if m.get_type() == "COMMAND_ACK"]
        return int(ack.result)

    def serviced(self, seconds: float) -> list[Any]:
        """Step and service for ``seconds``; every message the vehicle sent meanwhile."""
        out: list[Any] = []
        for _ in range(round(seconds / DT_S)):
            self.ap.step(DT_S)
            self.vehicle.service(self.ap.t_s)
            out += self.replies() if select.select([self.sock], [], [], 0)[0] else []
        return out + self.replies()


@pytest.fixture
def bench() -> Iterator[Bench]:
    world = build_world(Scenario(autopilot=AutopilotKind.ARDUPILOT))
    ap = ArduCopter(world, make_params(AutopilotKind.ARDUPILOT), warmup_s=WARMUP_S)
    link = UdpLink(parse_endpoint("udpin:127.0.0.1:0"))
    vehicle = MavlinkVehicle(link, ap, ap.params, SYSID)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink2.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
    mav.robust_parsing = True
    try:
        yield Bench(vehicle, ap, sock, mav, link.local_port)
    finally:
        sock.close()
        link.close()


def of_type(msgs: list[Any], mtype: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == mtype]


def test_heartbeat_is_ardupilotmega_quadrotor_with_the_copter_mode_number(bench: Bench) -> None:
    """§3: autopilot 3 (ARDUPILOTMEGA) selects MAVSDK's ArduPilot quirks, a multirotor type its
    copter mode table; custom_mode is the mode number, CUSTOM_MODE_ENABLED set."""
    bench.command(0)  # let the vehicle learn our address
    (hb,) = of_type(bench.serviced(0.01), "HEARTBEAT")
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.type == mavlink2.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == 0  # STABILIZE
    bench.serviced(WARMUP_S)
    assert bench.ack(176, 1, 4) == mavlink2.MAV_RESULT_ACCEPTED  # DO_SET_MODE p2 = GUIDED
    assert bench.ack(400, 1) == mavlink2.MAV_RESULT_ACCEPTED
    (hb,) = of_type(bench.serviced(0.01), "HEARTBEAT")  # at once on the change
    assert hb.custom_mode == 4 and hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert bench.ack(400, 0) == mavlink2.MAV_RESULT_ACCEPTED


def test_mode_numbers_by_do_set_mode_and_set_mode(bench: Bench) -> None:
    """§3: "In DO_SET_MODE for ArduPilot, p1 = base and p2 = mode number"; SET_MODE carries it
    in custom_mode. An unknown number fails."""
    bench.serviced(WARMUP_S)
    for mode in (CopterMode.LOITER, CopterMode.BRAKE, CopterMode.ALT_HOLD, CopterMode.GUIDED):
        assert bench.ack(176, 1, int(mode)) == mavlink2.MAV_RESULT_ACCEPTED
        assert bench.ap.mode == mode
    replies = bench.send(mavlink2.MAVLink_set_mode_message(SYSID, 1, int(CopterMode.LAND)))
    assert of_type(replies, "COMMAND_ACK")[0].result == mavlink2.MAV_RESULT_ACCEPTED
    assert bench.ap.mode == CopterMode.LAND
    assert bench.ack(176, 1, 99) == mavlink2.MAV_RESULT_FAILED
    assert bench.ack(176, 1, int(CopterMode.AUTO)) == mavlink2.MAV_RESULT_FAILED  # no mission


def test_arm_in_brake_fails_with_mav_result_failed_and_says_why(bench: Bench) -> None:
    """§7: "Arm: BRAKE mode not armable" (MAV_RESULT_FAILED). It is an "Arm:" check, not a
    "PreArm:" one: SYS_STATUS still says armable (issue 12, measured: `check` passed a vehicle
    in BRAKE that could not arm)."""
    bench.serviced(WARMUP_S)
    assert bench.ack(176, 1, int(CopterMode.BRAKE)) == mavlink2.MAV_RESULT_ACCEPTED
    (status,) = of_type(bench.command(512, 1), "SYS_STATUS")
    assert status.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    assert bench.ack(400, 1) == mavlink2.MAV_RESULT_FAILED
    for event in bench.ap.take_events():  # as the runner publishes them
        bench.vehicle.send_statustext(event)
    said = [m.text for m in of_type(bench.replies(), "STATUSTEXT")]
    assert "Arm: BRAKE mode not armable" in said


def test_nothing_streams_until_set_message_interval_or_request_data_stream(bench: Bench) -> None:
    """§7 "No telemetry until asked": stream rates are 0; only the heartbeat comes. Each
    set_rate_* is a SET_MESSAGE_INTERVAL that is accepted; REQUEST_DATA_STREAM asks by group."""
    bench.command(0)
    quiet = {m.get_type() for m in bench.serviced(2.0)}
    assert quiet <= {"HEARTBEAT", "COMMAND_ACK", "STATUSTEXT"}, quiet
    assert bench.ack(511, 33, 100_000) == mavlink2.MAV_RESULT_ACCEPTED  # position, 10 Hz
    got = bench.serviced(1.0)
    assert 9 <= len(of_type(got, "GLOBAL_POSITION_INT")) <= 11
    assert not of_type(got, "ATTITUDE") and not of_type(got, "SYS_STATUS")
    bench.send(mavlink2.MAVLink_request_data_stream_message(SYSID, 1, 10, 5, 1))  # EXTRA1 5 Hz
    assert 4 <= len(of_type(bench.serviced(1.0), "ATTITUDE")) <= 6
    bench.send(mavlink2.MAVLink_request_data_stream_message(SYSID, 1, 0, 0, 0))  # all off
    assert not of_type(bench.serviced(1.0), "ATTITUDE")


def test_int_params_are_carried_by_cast_and_plnd_params_exist(bench: Bench) -> None:
    """§3 "Int encoding": on ArduPilot ints are carried by cast (1500 → 1500.0); the PLND_*
    precision-landing parameters are present; the AUTOPILOT_VERSION says C_CAST."""
    read = bench.send(mavlink2.MAVLink_param_request_read_message(SYSID, 1, b"RTL_ALT", -1))
    (value,) = of_type(read, "PARAM_VALUE")
    assert value.param_value == 1500.0 and value.param_type == mavlink2.MAV_PARAM_TYPE_INT32
    set_msg = mavlink2.MAVLink_param_set_message(SYSID, 1, b"FS_GCS_ENABLE", 5.0, 6)
    (echo,) = of_type(bench.send(set_msg), "PARAM_VALUE")
    assert echo.param_value == 5.0 and bench.ap.params.get("FS_GCS_ENABLE") == 5
    listed = of_type(
        bench.send(mavlink2.MAVLink_param_request_list_message(SYSID, 1)), "PARAM_VALUE"
    )
    names = {m.param_id for m in listed}
    assert {"PLND_ENABLED", "PLND_TYPE", "GUID_TIMEOUT", "MAV_GCS_SYSID"} <= names
    assert "COM_OF_LOSS_T" not in names
    (version,) = of_type(bench.command(512, 148), "AUTOPILOT_VERSION")
    assert version.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not version.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


def test_only_heartbeats_from_mav_gcs_sysid_feed_the_gcs_failsafe(bench: Bench) -> None:
    """§7: FS_GCS_ENABLE watches heartbeats from MAV_GCS_SYSID (default 255) only; MAVSDK's
    ground-station identity is 245."""
    bench.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # from 245
    assert bench.ap.gcs_heartbeat_t_s is None
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    bench.sock.sendto(
        mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(gcs), ("127.0.0.1", bench.port)
    )
    select.select([bench.vehicle.link], [], [], 1.0)
    bench.vehicle.poll(bench.ap.t_s)
    assert bench.ap.gcs_heartbeat_t_s is not None


# -- real MAVSDK against the stub process ---------------------------------------------------------
CONNECT_TIMEOUT_S = 10.0


async def wait_until(
    what: str, check: Callable[[], Awaitable[bool]], timeout_s: float, period_s: float = 0.05
) -> None:
    deadline = time.monotonic() + timeout_s
    while not await check():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(period_s)


LOSSY = "[{at_s: 0, kind: link_loss, value: 0.05}]"
"""5 % of the packets dropped each way, as in tests/test_contract_mavsdk.py."""


@pytest.mark.flight
@pytest.mark.timeout(120)
@pytest.mark.parametrize("faults", ["[]", LOSSY], ids=["clean-link", "5pct-loss"])
async def test_mavsdk_flies_the_ardupilot_flavour_and_meets_the_brake_arming_trap(
    stub_factory: Any, faults: str
) -> None:
    """The §7 story with MAVSDK 4.1: no telemetry until every rate is set; health armable once
    SYS_STATUS is asked for; arm, takeoff (MAVSDK switches to GUIDED), GUIDED reported as
    OFFBOARD; offboard velocity; LAND → disarmed in LAND; the next arm() goes through BRAKE
    (reported as HOLD) and fails; takeoff() while disarmed selects GUIDED and then arm works."""
    # a wide pad: LAND comes down where the offboard leg left it, not in the water
    stub = stub_factory(autopilot="ardupilot", sets={"pad.size_m": "8", "faults": faults})
    assert stub.ready_fields["autopilot"] == "ardupilot"
    assert stub.ready_line.split()[-1].startswith("camera=")  # last: parsed as "the rest"
    log_subscribe(lambda *args: True)
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{stub.port}")
        system = await mavsdk.first_autopilot(timeout_s=CONNECT_TIMEOUT_S)
        assert system is not None
        action, offboard, tel = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)
        await asyncio.sleep(1.5)
        assert math.isnan((await tel.position()).latitude_deg)  # nothing streamed yet
        assert not (await tel.health()).is_armable
        for name, hz in [("position", 10.0), ("position_velocity_ned", 10.0), ("health", 2.0)]:
            await getattr(tel, f"set_rate_{name}")(hz)
        await tel.set_rate_landed_state(5.0)

        async def armable() -> bool:
            h = await tel.health()
            return bool(h.is_armable and h.is_global_position_ok)

        await wait_until("health armable", armable, 10.0)
        assert math.isfinite((await tel.position()).latitude_deg)
        await action.set_takeoff_altitude(4.0)
        await action.arm()
        try:
            await action.takeoff()
        except ActionError as e:  # the ACK lost, the resend refused once off the ground
            assert faults == LOSSY and e.result == ActionResult.FAILED, e

        async def mode_is(mode: FlightMode) -> bool:
            return bool(await tel.flight_mode() == mode)

        await wait_until("GUIDED reported as OFFBOARD", lambda: mode_is(FlightMode.OFFBOARD), 3.0)

        async def at_height() -> bool:
            return bool((await tel.position()).relative_altitude_m > 3.7)

        await wait_until("4 m up", at_height, 10.0)
        await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await asyncio.sleep(2.0)
        snap = await asyncio.to_thread(stub.snapshot)
        assert snap["autopilot"]["mode"] == "GUIDED" and snap["vehicle_ned_m"][0] > 0.8
        await offboard.stop()  # → BRAKE (§2), reported as HOLD
        await wait_until("BRAKE reported as HOLD", lambda: mode_is(FlightMode.HOLD), 3.0)
        await action.land()

        async def down() -> bool:
            return await tel.landed_state() == LandedState.ON_GROUND and not await tel.armed()

        await wait_until("landed and disarmed", down, 30.0)
        assert (await asyncio.to_thread(stub.snapshot))["autopilot"]["mode"] == "LAND"
        with pytest.raises(ActionError) as refused:
            await action.arm()
        assert refused.value.result == ActionResult.FAILED
        snap = await asyncio.to_thread(stub.snapshot)
        assert snap["autopilot"]["mode"] == "BRAKE" and not snap["armed"]
        with pytest.raises(ActionError):
            await action.takeoff()  # its switch to GUIDED succeeds, the takeoff is refused
        assert (await asyncio.to_thread(stub.snapshot))["autopilot"]["mode"] == "GUIDED"
        await action.arm()
        await action.disarm()
        assert not (await asyncio.to_thread(stub.snapshot))["armed"]
