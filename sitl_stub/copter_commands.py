"""MAV_CMD handling for the ArduPilot flavour: COMMAND_LONG / COMMAND_INT → ArduCopter → MAV_RESULT.

The differences from PX4's (``sitl_stub.commands``), each as MAVSDK 4.1 meets them (docs/FACTS.md):
- DO_SET_MODE p2 and SET_MODE ``custom_mode`` are the Copter mode number (§3); without the
  custom-mode flag in p1 the request is UNSUPPORTED.
- NAV_TAKEOFF p7 is the height above home in metres (§2: MAVSDK sends the takeoff altitude
  there, after switching to GUIDED itself).
- A refusal is MAV_RESULT_FAILED, as "Arm: BRAKE mode not armable" is (§7); MAVSDK raises it as
  ``FAILED`` rather than ``COMMAND_DENIED``.
- Unset params are 0, not NaN (§2), so nothing here treats 0 as "unset" where it matters.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from sitl_stub.arducopter import ArduCopter
from sitl_stub.autopilot import Verdict
from sitl_stub.commands import (
    ACCEPTED,
    CMD_ARM_DISARM,
    CMD_DO_CHANGE_SPEED,
    CMD_DO_FLIGHTTERMINATION,
    CMD_DO_REPOSITION,
    CMD_DO_SET_MODE,
    CMD_NAV_LAND,
    CMD_NAV_RTL,
    CMD_NAV_TAKEOFF,
    CUSTOM_MODE_ENABLED,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    UNSUPPORTED,
    Command,
    CommandReply,
    StreamCommands,
)
from sitl_stub.copter_modes import CopterMode
from sitl_stub.streams import StreamSchedule

ARM_FORCE_MAGIC = 2989
"""ArduPilot's MAV_CMD_COMPONENT_ARM_DISARM p2 that arms past the checks (21196 forces a disarm)."""


def _from(v: Verdict) -> CommandReply:
    return CommandReply(ACCEPTED if v.ok else FAILED)


class CopterCommandHandler:
    def __init__(
        self,
        copter: ArduCopter,
        streams: StreamSchedule,
        can_send: Callable[[int], bool],
        geo_to_ned: Callable[[float, float, float], tuple[float, float, float]],
    ) -> None:
        self.ap = copter
        self.geo_to_ned = geo_to_ned
        self._table: dict[int, Callable[[Command], CommandReply]] = {
            CMD_ARM_DISARM: self._arm_disarm,
            CMD_NAV_TAKEOFF: lambda c: _from(self.ap.request_takeoff(c.params[6])),
            CMD_NAV_LAND: lambda c: _from(self.ap.request_land()),
            CMD_NAV_RTL: lambda c: _from(self.ap.request_mode(CopterMode.RTL)),
            CMD_DO_SET_MODE: self._set_mode,
            CMD_DO_CHANGE_SPEED: self._change_speed,
            CMD_DO_REPOSITION: self._reposition,
            CMD_DO_FLIGHTTERMINATION: self._terminate,
            **StreamCommands(streams, can_send, lambda: copter.t_s).table(),
        }

    def handle(self, cmd: Command) -> CommandReply:
        fn = self._table.get(cmd.command)
        return CommandReply(UNSUPPORTED) if fn is None else fn(cmd)

    def _arm_disarm(self, c: Command) -> CommandReply:
        if not math.isfinite(c.params[0]):
            return CommandReply(DENIED, "Arm/disarm: param1 is not a number")
        if c.params[0] > 0.5:
            return _from(self.ap.request_arm(force=c.params[1] == ARM_FORCE_MAGIC))
        force = c.params[1] == FORCE_MAGIC
        reason = "kill command" if force else "disarm command"
        return _from(self.ap.request_disarm(force=force, reason=reason))

    def _set_mode(self, c: Command) -> CommandReply:
        base, number = c.params[0], c.params[1]
        if not (math.isfinite(base) and math.isfinite(number)):
            return CommandReply(DENIED, "Mode change: param1/param2 not numbers")
        return self.set_mode(int(base), int(number))

    def set_mode(self, base: int, number: int) -> CommandReply:
        """DO_SET_MODE and SET_MODE: the custom-mode flag and a Copter mode number (§3)."""
        if not base & CUSTOM_MODE_ENABLED:
            return CommandReply(UNSUPPORTED, "Mode change: only custom modes (Copter numbers)")
        try:
            mode = CopterMode(number)
        except ValueError:
            return CommandReply(FAILED, f"Mode change failed: no Copter mode {number}")
        return _from(self.ap.request_mode(mode))

    def _change_speed(self, c: Command) -> CommandReply:
        speed = c.params[1]
        self.ap.cruise_override_m_s = speed if math.isfinite(speed) and speed > 0 else None
        return CommandReply(ACCEPTED)

    def _reposition(self, c: Command) -> CommandReply:
        lat, lon, alt = c.params[4:7]
        if c.is_int:
            lat, lon = lat * 1e-7, lon * 1e-7
        if c.is_int and c.frame not in (0, 5):
            return CommandReply(UNSUPPORTED, "Reposition: only AMSL global frames")
        if not all(math.isfinite(v) for v in (lat, lon)):
            return CommandReply(DENIED, "Reposition: no position given")
        n, e, d = self.geo_to_ned(lat, lon, alt if math.isfinite(alt) else math.nan)
        return _from(self.ap.request_reposition(n, e, d))

    def _terminate(self, c: Command) -> CommandReply:
        if c.params[0] > 0.5:
            return _from(self.ap.request_disarm(force=True, reason="flight termination"))
        return CommandReply(ACCEPTED)
