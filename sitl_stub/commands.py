"""MAV_CMD handling: COMMAND_LONG / COMMAND_INT → autopilot request → MAV_RESULT.

Unset params are NaN from MAVSDK for PX4 (docs/FACTS.md §2). Refusals by the autopilot already
produce a STATUSTEXT (an autopilot event); refusals decided here carry their text in the reply.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from sitl_stub.autopilot import Autopilot, Verdict
from sitl_stub.modes import FlightMode
from sitl_stub.streams import StreamSchedule

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
"""MAV_RESULT."""

FORCE_MAGIC = 21196
"""MAV_CMD_COMPONENT_ARM_DISARM p2: force (disarm in the air = kill; arm past the checks)."""
CUSTOM_MODE_ENABLED = 1

CMD_NAV_LAND, CMD_NAV_TAKEOFF, CMD_NAV_RTL = 21, 22, 20
CMD_DO_SET_MODE, CMD_DO_CHANGE_SPEED, CMD_DO_REPOSITION = 176, 178, 192
CMD_DO_FLIGHTTERMINATION = 185
CMD_ARM_DISARM = 400
CMD_GET_HOME_POSITION = 410
CMD_GET_MESSAGE_INTERVAL, CMD_SET_MESSAGE_INTERVAL, CMD_REQUEST_MESSAGE = 510, 511, 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
MSG_AUTOPILOT_VERSION, MSG_HOME_POSITION, MSG_MESSAGE_INTERVAL = 148, 242, 244


@dataclass(frozen=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT; for COMMAND_INT p5/p6 are x/y (lat/lon·1e7) and p7 z."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    is_int: bool = False
    frame: int = 0


@dataclass(frozen=True)
class CommandReply:
    result: int
    text: str = ""
    """STATUSTEXT to send (refusals decided here rather than by the autopilot)."""
    send_after: tuple[int, ...] = ()
    """Message ids to send after the ACK (REQUEST_MESSAGE and friends)."""
    interval_for: int | None = None
    """GET_MESSAGE_INTERVAL: the id whose MESSAGE_INTERVAL to send."""


def _from(v: Verdict) -> CommandReply:
    return CommandReply(ACCEPTED if v.ok else DENIED)


BASE_FLAG_AUTO, BASE_FLAG_GUIDED, BASE_FLAG_STABILIZE, BASE_FLAG_MANUAL_INPUT = 4, 8, 16, 64
"""MAV_MODE_FLAG bits PX4 reads when the custom-mode flag is not set."""


def _mode_from_base_flags(base: int) -> FlightMode | None:
    """PX4 Commander without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: AUTO → mission; manual input
    with GUIDED → POSCTL, with STABILIZE → STABILIZED, alone → MANUAL."""
    if base & BASE_FLAG_AUTO:
        return FlightMode.AUTO_MISSION
    if base & BASE_FLAG_MANUAL_INPUT:
        if base & BASE_FLAG_GUIDED:
            return FlightMode.POSCTL
        if base & BASE_FLAG_STABILIZE:
            return FlightMode.STABILIZED
        return FlightMode.MANUAL
    return None


def _int_param(value: float) -> int | None:
    return int(value) if math.isfinite(value) else None


class StreamCommands:
    """The commands both flavours answer alike: message intervals and requested messages."""

    def __init__(
        self, streams: StreamSchedule, can_send: Callable[[int], bool], now: Callable[[], float]
    ) -> None:
        self.streams, self.can_send, self.now = streams, can_send, now

    def table(self) -> dict[int, Callable[[Command], CommandReply]]:
        return {
            CMD_SET_MESSAGE_INTERVAL: self._set_interval,
            CMD_GET_MESSAGE_INTERVAL: self._get_interval,
            CMD_REQUEST_MESSAGE: self._request_message,
            CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda c: CommandReply(
                ACCEPTED, send_after=(MSG_AUTOPILOT_VERSION,)
            ),
            CMD_GET_HOME_POSITION: lambda c: CommandReply(
                ACCEPTED, send_after=(MSG_HOME_POSITION,)
            ),
        }

    def _set_interval(self, c: Command) -> CommandReply:
        msgid, interval_us = _int_param(c.params[0]), c.params[1]
        if msgid is None or not self.streams.set_interval(msgid, interval_us, self.now()):
            return CommandReply(DENIED, f"Message interval denied: cannot stream id {msgid}")
        return CommandReply(ACCEPTED)

    def _get_interval(self, c: Command) -> CommandReply:
        msgid = _int_param(c.params[0])
        if msgid is None:
            return CommandReply(DENIED)
        return CommandReply(ACCEPTED, interval_for=msgid)

    def _request_message(self, c: Command) -> CommandReply:
        msgid = _int_param(c.params[0])
        if msgid is None or not self.can_send(msgid):
            return CommandReply(UNSUPPORTED)
        return CommandReply(ACCEPTED, send_after=(msgid,))


class CommandHandler:
    def __init__(
        self,
        autopilot: Autopilot,
        streams: StreamSchedule,
        can_send: Callable[[int], bool],
        geo_to_ned: Callable[[float, float, float], tuple[float, float, float]],
    ) -> None:
        self.ap = autopilot
        self.streams = streams
        self.can_send = can_send
        self.geo_to_ned = geo_to_ned
        self._table: dict[int, Callable[[Command], CommandReply]] = {
            CMD_ARM_DISARM: self._arm_disarm,
            CMD_NAV_TAKEOFF: lambda c: _from(self.ap.request_takeoff(c.params[6])),
            CMD_NAV_LAND: lambda c: _from(self.ap.request_land()),
            CMD_NAV_RTL: lambda c: _from(self.ap.request_mode(FlightMode.AUTO_RTL)),
            CMD_DO_SET_MODE: self._set_mode,
            CMD_DO_CHANGE_SPEED: self._change_speed,
            CMD_DO_REPOSITION: self._reposition,
            CMD_DO_FLIGHTTERMINATION: self._terminate,
            **StreamCommands(streams, can_send, lambda: autopilot.t_s).table(),
        }

    def handle(self, cmd: Command) -> CommandReply:
        fn = self._table.get(cmd.command)
        if fn is None:
            return CommandReply(UNSUPPORTED)
        return fn(cmd)

    def _arm_disarm(self, c: Command) -> CommandReply:
        if not math.isfinite(c.params[0]):
            return CommandReply(DENIED, "Arm/disarm denied: param1 is not a number")
        arm, force = c.params[0] > 0.5, c.params[1] == FORCE_MAGIC
        if arm:
            return _from(self.ap.request_arm(force=force))
        return _from(
            self.ap.request_disarm(
                force=force, reason="kill command" if force else "disarm command"
            )
        )

    def _set_mode(self, c: Command) -> CommandReply:
        base, main, sub = (_int_param(p) for p in c.params[:3])
        if base is None:
            return CommandReply(DENIED, "Mode change denied: param1 (base mode) is not a number")
        return self.set_mode(base, main or 0, sub or 0)

    def set_mode(self, base: int, main: int, sub: int) -> CommandReply:
        """DO_SET_MODE, and SET_MODE (PX4 turns it into the same command with main and sub
        unpacked from ``custom_mode``). With the custom-mode flag the main/sub pair names the
        mode; without it PX4 picks one from the base-mode flags (docs/FACTS.md §8)."""
        if base & CUSTOM_MODE_ENABLED:
            mode = FlightMode.from_main_sub(main, sub)
            if mode is None:
                return CommandReply(DENIED, f"Mode change denied: unknown mode {main}.{sub}")
        else:
            mode = _mode_from_base_flags(base)
            if mode is None:
                return CommandReply(DENIED, f"Mode change denied: base mode {base} names no mode")
        return _from(self.ap.request_mode(mode))

    def _change_speed(self, c: Command) -> CommandReply:
        speed = c.params[1]
        self.ap.cruise_override_m_s = speed if math.isfinite(speed) and speed > 0 else None
        return CommandReply(ACCEPTED)

    def _reposition(self, c: Command) -> CommandReply:
        lat, lon, alt = c.params[4:7]
        if c.is_int:
            lat, lon = lat * 1e-7, lon * 1e-7
        if c.is_int and c.frame not in (0, 5):  # MAV_FRAME_GLOBAL, GLOBAL_INT (AMSL)
            return CommandReply(UNSUPPORTED, "Reposition: only AMSL global frames")
        if not all(math.isfinite(v) for v in (lat, lon)):
            return CommandReply(DENIED, "Reposition denied: no position given")
        n, e, d = self.geo_to_ned(lat, lon, alt if math.isfinite(alt) else math.nan)
        return _from(self.ap.request_reposition(n, e, d))

    def _terminate(self, c: Command) -> CommandReply:
        if c.params[0] > 0.5:
            return _from(self.ap.request_disarm(force=True, reason="flight termination"))
        return CommandReply(ACCEPTED)
