"""The stub's MAVLink side in-process: raw pymavlink frames over loopback UDP, no MAVSDK, no flight.

Covers the protocol details a MAVSDK run does not show directly: ACK targeting, refusal texts,
bytewise int params, NaN setpoints, unknown commands and REQUEST_MESSAGE.
"""

from __future__ import annotations

import math
import select
import socket
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_stub.autopilot import Autopilot
from sitl_stub.link import UdpLink, parse_endpoint
from sitl_stub.mavlink_vehicle import MavlinkVehicle
from sitl_stub.modes import FlightMode
from sitl_stub.params import ParamTable
from sitl_stub.scenario import Scenario, build_world

SYSID = 42
GCS = (245, 190)
NAN = math.nan


@dataclass
class Bench:
    vehicle: MavlinkVehicle
    ap: Autopilot
    sock: socket.socket
    mav: Any
    port: int

    def send(self, msg: Any) -> list[Any]:
        """Send one message, let the vehicle handle it, return every reply."""
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", self.port))
        select.select([self.vehicle.link], [], [], 1.0)
        self.vehicle.poll(self.ap.t_s)
        return self.replies()

    def replies(self) -> list[Any]:
        out: list[Any] = []
        while select.select([self.sock], [], [], 0.05)[0]:
            data = self.sock.recv(65535)
            out += self.mav.parse_buffer(data) or []
        return out

    def command(self, cmd: int, *params: float) -> list[Any]:
        p = list(params) + [NAN] * (7 - len(params))
        return self.send(mavlink2.MAVLink_command_long_message(SYSID, 1, cmd, 0, *p))

    def step(self, seconds: float) -> None:
        for _ in range(round(seconds / 0.01)):
            self.ap.step(0.01)


@pytest.fixture
def bench() -> Iterator[Bench]:
    world = build_world(Scenario())
    ap = Autopilot(world, ParamTable(), warmup_s=0.5)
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


def acks(msgs: list[Any]) -> list[Any]:
    return [m for m in msgs if m.get_type() == "COMMAND_ACK"]


def texts(msgs: list[Any]) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def test_arm_before_warmup_is_denied_with_a_reason_and_the_ack_targets_the_sender(
    bench: Bench,
) -> None:
    replies = bench.command(400, 1)
    (ack,) = acks(replies)
    assert ack.result == mavlink2.MAV_RESULT_DENIED
    assert (ack.target_system, ack.target_component) == GCS
    assert ack.get_srcSystem() == SYSID and ack.get_srcComponent() == 1
    bench.vehicle.service(bench.ap.t_s)
    bench.vehicle.send_statustext(bench.ap.take_events()[0])
    assert any("Arming denied" in t for t in texts(bench.replies()))


def test_arm_change_sends_a_heartbeat_at_once_with_px4_fields(bench: Bench) -> None:
    bench.step(0.6)
    bench.vehicle.service(bench.ap.t_s)
    bench.replies()
    assert acks(bench.command(400, 1))[0].result == mavlink2.MAV_RESULT_ACCEPTED
    bench.vehicle.service(bench.ap.t_s)
    beats = [m for m in bench.replies() if m.get_type() == "HEARTBEAT"]
    assert beats, "no HEARTBEAT right after arming"
    hb = beats[0]
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4 and hb.type == mavlink2.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == 4 << 16 | 3 << 24  # AUTO_LOITER
    assert hb.system_status == mavlink2.MAV_STATE_ACTIVE


def test_unknown_command_is_unsupported_and_request_message_sends_it(bench: Bench) -> None:
    assert acks(bench.command(31000))[0].result == mavlink2.MAV_RESULT_UNSUPPORTED
    replies = bench.command(512, 148)
    assert acks(replies)[0].result == mavlink2.MAV_RESULT_ACCEPTED
    assert any(m.get_type() == "AUTOPILOT_VERSION" for m in replies)


def test_int_param_set_is_echoed_bytewise(bench: Bench) -> None:
    wire = struct.unpack("<f", struct.pack("<i", 4))[0]
    replies = bench.send(mavlink2.MAVLink_param_set_message(SYSID, 1, b"COM_OBL_RC_ACT", wire, 6))
    (echo,) = [m for m in replies if m.get_type() == "PARAM_VALUE"]
    assert echo.param_id == "COM_OBL_RC_ACT" and echo.param_type == 6
    assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 4
    assert bench.ap.params.get("COM_OBL_RC_ACT") == 4


def test_unknown_param_gets_no_reply_as_on_px4(bench: Bench) -> None:
    replies = bench.send(mavlink2.MAVLink_param_request_read_message(SYSID, 1, b"NOPE", -1))
    assert not [m for m in replies if m.get_type() == "PARAM_VALUE"]


def test_nan_offboard_setpoint_is_ignored(bench: Bench) -> None:
    bench.send(
        mavlink2.MAVLink_set_position_target_local_ned_message(
            0, SYSID, 1, 1, 0x09C7, 0, 0, 0, NAN, 0.0, 0.0, 0, 0, 0, 0.0, 0.0
        )
    )
    assert bench.ap.setpoint is None
    bench.send(
        mavlink2.MAVLink_set_position_target_local_ned_message(
            0, SYSID, 1, 8, 0x05C7, 0, 0, 0, 1.0, 0.0, 0.0, 0, 0, 0, NAN, 0.2
        )
    )
    sp = bench.ap.setpoint
    assert sp is not None and sp.body_frame and sp.vel_m_s == (1.0, 0.0, 0.0)
    assert sp.yaw_rate_rad_s == pytest.approx(0.2)


def test_offboard_mode_needs_a_fresh_setpoint(bench: Bench) -> None:
    bench.step(0.6)
    assert acks(bench.command(176, 1, 6, 0))[0].result == mavlink2.MAV_RESULT_DENIED
    bench.send(
        mavlink2.MAVLink_set_position_target_local_ned_message(
            0, SYSID, 1, 1, 0x09C7, 0, 0, 0, 0.0, 0.0, 0.0, 0, 0, 0, 0.0, 0.0
        )
    )
    assert acks(bench.command(176, 1, 6, 0))[0].result == mavlink2.MAV_RESULT_ACCEPTED


def test_set_mode_message_changes_the_mode_as_px4_does(bench: Bench) -> None:
    """MAVProxy sends SET_MODE (#11); PX4 unpacks main/sub from custom_mode and answers with a
    DO_SET_MODE ACK (docs/FACTS.md §8)."""
    bench.step(1.0)
    hold = 4 << 16 | 3 << 24  # AUTO.LOITER
    bench.ap.request_mode(FlightMode.POSCTL)
    replies = bench.send(mavlink2.MAVLink_set_mode_message(SYSID, 1, hold))
    assert [a.result for a in acks(replies) if a.command == 176] == [0]
    assert bench.ap.mode == FlightMode.AUTO_LOITER


@pytest.mark.parametrize(
    ("base_mode", "mode"),
    [(64 | 8 | 16, FlightMode.POSCTL), (64 | 16, FlightMode.STABILIZED), (64, FlightMode.MANUAL)],
)
def test_do_set_mode_without_the_custom_flag_uses_the_base_mode_flags(
    bench: Bench, base_mode: int, mode: FlightMode
) -> None:
    bench.step(1.0)
    (ack,) = acks(bench.command(176, base_mode, 0, 0))
    assert ack.result == 0 and bench.ap.mode == mode


def test_do_set_mode_to_an_unknown_custom_mode_is_denied(bench: Bench) -> None:
    (ack,) = acks(bench.command(176, 1, 0, 0))
    assert ack.result == 2 and bench.ap.mode == FlightMode.AUTO_LOITER
