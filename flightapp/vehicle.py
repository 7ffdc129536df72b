"""The vehicle adapter: the only module that imports ``mavsdk`` (4.x, the native asyncio binding).

``MavsdkVehicle`` is an async context manager. It connects, sets the telemetry rates it needs,
keeps one long-lived subscription per stream feeding a ``TelemetryCache``, and offers the few
actions the mission uses, each with a timeout and a named error. Offboard is entered only after a
setpoint is streaming, and every mode change is confirmed in telemetry.

All MAVSDK unit and frame conversions live here: velocities go out in NED with an absolute
heading (``set_velocity_ned`` uses the yaw: ArduPilot would turn north on a 0), see
``flightapp.safety.types`` for why NED.

The ArduPilot quirks live here too (docs/FACTS.md §7, measured on ArduCopter SITL): every
telemetry rate is requested (ArduCopter streams nothing until asked, ``set_rate_health``
included); arming goes through GUIDED (MAVSDK's ``arm()`` from LAND, RTL or AUTO first selects
BRAKE, where ArduCopter refuses: "Arm: BRAKE mode not armable"), selected by a DO_SET_MODE of our
own through MAVSDK's MavlinkDirect plugin (MAVSDK has no mode setter) and confirmed in telemetry
(GUIDED is reported as OFFBOARD); every NED setpoint carries a heading (the current one when none
is given, never 0 by accident); and the failsafe parameters read include ``MAV_GCS_SYSID``, the
only id ArduCopter's GCS failsafe listens to.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from mavsdk import log_subscribe
from mavsdk.asyncio import Configuration, Mavsdk, MavsdkConnectionError, System
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.mavlink_direct import (
    MavlinkDirectAsync,
    MavlinkDirectError,
    MavlinkMessage,
)
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
from mavsdk.asyncio.plugins.server_utility import (
    ServerUtilityAsync,
    ServerUtilityError,
    StatusTextType,
)
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync, TelemetryError

from flightapp.errors import CommandFailed, ConnectTimeout, VehicleError, WaitTimeout
from flightapp.landing_target import (
    COPTER_LAND,
    PRECLAND_PARAMS,
    PX4_PRECLAND_MODE,
    PX4_PRECLAND_REPORTED,
    DeckFix,
    landing_target_fields,
)
from flightapp.linkguard import LinkGuard, guarded_url
from flightapp.operator import Severity
from flightapp.safety.types import VelocitySetpoint
from flightapp.telemetry import (
    Attitude,
    Battery,
    Health,
    PositionNed,
    Stamped,
    TelemetryCache,
    finite_or_none,
)

log = logging.getLogger("flightapp.vehicle")

T = TypeVar("T")

RATES_HZ = {
    "position_velocity_ned": 20.0,
    "position": 10.0,
    "attitude_euler": 20.0,
    "distance_sensor": 10.0,
    "health": 1.0,
    "battery": 1.0,
    "home": 0.5,
}
"""Set explicitly: ArduPilot streams nothing until asked (docs/FACTS.md §7); landed state is set
after the Action plugin exists, because creating it forces the rate to 1 Hz (§2)."""
LANDED_STATE_HZ = 5.0
OFFBOARD_PRESTREAM_S = 0.3
"""Setpoints stream this long before the switch: PX4 refuses OFFBOARD without a recent one."""
MODE_CONFIRM_S = 3.0
"""MAVSDK's own watchdog stops the setpoint stream if the mode is not seen within 3 s."""
TAKEOFF_SEEN_S = 2.0
"""A refused take-off: how long telemetry may take to show the climb all the same."""

FAILSAFE_PARAMS = {
    "px4": {
        "COM_OF_LOSS_T": float,
        "COM_OBL_RC_ACT": int,
        "COM_RCL_EXCEPT": int,
        "NAV_DLL_ACT": int,
    },
    "ardupilot": {
        "FS_GCS_ENABLE": int,
        "MAV_GCS_SYSID": int,
        "FS_OPTIONS": int,
        "GUID_TIMEOUT": float,
        "RTL_ALT": int,
        "PLND_ENABLED": int,
    },
}
"""What ``flightapp.preflight.failsafe_audit`` judges (and reports: ArduPilot's ``PLND_*``)."""
FALLBACK_PARAMS = {"MAV_GCS_SYSID": ("SYSID_MYGCS", int), "RTL_ALT": ("RTL_ALT_M", float)}
"""Read when the first name is unknown (ArduPilot 4.7 renamed parameters: ``SYSID_MYGCS`` became
``MAV_GCS_SYSID``, measured; ``RTL_ALT`` in cm became ``RTL_ALT_M`` in m, which MAVSDK itself
tries first, docs/FACTS.md §2); only the name that answered is reported."""
PLND_DETAIL_PARAMS = {"PLND_TYPE": int, "PLND_EST_TYPE": int}
"""Read only when ``PLND_ENABLED`` is set: ArduPilot hides the rest of the group until then
(``AP_PARAM_FLAG_ENABLE`` in AC_PrecLand.cpp; read in the source), and an unknown name costs
≈ 6 s of retries (docs/FACTS.md §7)."""
PARAM_READ_TIMEOUT_S = 5.0
"""MAVSDK itself gives up on an unknown parameter after 3 s."""
COPTER_GUIDED = 4
"""ArduCopter's GUIDED mode number (docs/FACTS.md §3), reported by MAVSDK as OFFBOARD."""
MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 176, 1
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED"}
MAV_RESULT_NAMES.update({4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"})


class Clock(Protocol):
    def __call__(self) -> float: ...


@dataclass(frozen=True)
class VehicleSettings:
    url: str
    """MAVSDK connection URL: udpin://0.0.0.0:14540, udpout://HOST:PORT, serial:///dev/ttyAMA0:921600."""
    system_id: int = 1
    component_id: int = 195
    """MAV_COMP_ID_ONBOARD_COMPUTER: a companion computer, not a ground station."""
    autopilot: str = "px4"
    connect_timeout_s: float = 30.0
    command_timeout_s: float = 5.0
    target_system_id: int | None = None
    """The vehicle's system id; None: the first autopilot seen (then locked: MAVSDK gives a
    System only that id's messages)."""
    link_guard: bool = True
    """UDP links go through ``flightapp.linkguard`` (only whole MAVLink frames reach MAVSDK)."""


class MavsdkVehicle:
    """One autopilot over MAVSDK. Use ``async with MavsdkVehicle(settings) as v:``."""

    def __init__(self, settings: VehicleSettings, clock: Clock = time.monotonic) -> None:
        self.settings = settings
        self.cache = TelemetryCache()
        self._clock = clock
        self._mavsdk: Mavsdk | None = None
        self._system: System | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self.guard: LinkGuard | None = None
        self.target_system_id: int | None = None
        """The system id this adapter is locked to, once connected."""
        self.action: ActionAsync
        self.offboard: OffboardAsync
        self.telemetry: TelemetryAsync
        self.param: ParamAsync
        self.server_utility: ServerUtilityAsync
        self.direct: MavlinkDirectAsync

    # -- lifetime -------------------------------------------------------------------------------
    async def __aenter__(self) -> MavsdkVehicle:
        log_subscribe(_forward_mavsdk_log)
        s = self.settings
        cfg = Configuration.create_manual(s.system_id, s.component_id, True)
        self._mavsdk = Mavsdk(cfg)
        await self._mavsdk.__aenter__()
        try:
            await self._connect()
        except BaseException:
            await self._close()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self._close()

    async def _connect(self) -> None:
        assert self._mavsdk is not None
        s = self.settings
        url = s.url
        if s.link_guard and guarded_url(s.url) is not None:
            try:
                self.guard = await LinkGuard(s.url).__aenter__()
            except OSError as e:
                raise VehicleError(f"cannot open connection {s.url!r}: {e}") from e
            url = self.guard.inner_url
        try:
            await self._mavsdk.add_any_connection(url)
        except MavsdkConnectionError as e:
            raise VehicleError(f"cannot open connection {s.url!r}: {e}") from e
        system = await self._find_autopilot()
        self._system = system
        self.target_system_id = await system.get_system_id()
        self.action, self.offboard = ActionAsync(system), OffboardAsync(system)
        self.telemetry, self.param = TelemetryAsync(system), ParamAsync(system)
        self.server_utility = ServerUtilityAsync(system)
        self.direct = MavlinkDirectAsync(system)
        await self._set_rates()
        # The connection-state stream does not replay: found means connected until it says not.
        self.cache.connected = Stamped(True, self._clock())
        self._start_subscriptions(system)
        log.info("connected to the autopilot on %s", s.url)

    async def _find_autopilot(self) -> System:
        """The configured vehicle, or the first autopilot seen when none is configured."""
        assert self._mavsdk is not None
        s = self.settings
        if s.target_system_id is None:
            system = await self._mavsdk.first_autopilot(timeout_s=s.connect_timeout_s)
            if system is None:
                raise ConnectTimeout(f"no autopilot on {s.url} within {s.connect_timeout_s:g} s")
            return system
        deadline = self._clock() + s.connect_timeout_s
        while True:
            for system in await self._mavsdk.get_systems():
                if await system.has_autopilot() and await system.get_system_id() == (
                    s.target_system_id
                ):
                    return system
            if self._clock() >= deadline:
                seen = await self.autopilot_ids()
                raise ConnectTimeout(
                    f"no autopilot with system id {s.target_system_id} on {s.url} within "
                    f"{s.connect_timeout_s:g} s (autopilots seen: {seen or 'none'}); "
                    "see vehicle.target_system_id"
                )
            await asyncio.sleep(0.1)

    async def autopilot_ids(self) -> list[int]:
        """System ids of every autopilot heard on the connection so far."""
        if self._mavsdk is None:
            return []
        ids = []
        for system in await self._mavsdk.get_systems():
            if await system.has_autopilot():
                ids.append(await system.get_system_id())
        return sorted(ids)

    async def _set_rates(self) -> None:
        rates = {**RATES_HZ, "landed_state": LANDED_STATE_HZ}
        for name, hz in rates.items():
            try:
                await getattr(self.telemetry, f"set_rate_{name}")(hz)
            except TelemetryError as e:
                log.warning("the autopilot refused %s at %g Hz: %s", name, hz, e)

    async def _close(self) -> None:
        for t in self._tasks:
            t.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        if self._mavsdk is not None:
            m, self._mavsdk = self._mavsdk, None
            await m.__aexit__(None, None, None)
        if self.guard is not None:
            g, self.guard = self.guard, None
            await g.__aexit__(None, None, None)

    # -- telemetry ------------------------------------------------------------------------------
    def _start_subscriptions(self, system: System) -> None:
        tel, c = self.telemetry, self.cache
        feeds: list[tuple[str, Callable[[], AsyncIterator[Any]], Callable[[Any, float], None]]] = [
            ("position_velocity_ned", tel.subscribe_position_velocity_ned, c_position(c)),
            (
                "position",
                tel.subscribe_position,
                c_setter(c, "relative_alt_m", lambda p: p.relative_altitude_m),
            ),
            (
                "distance_sensor",
                tel.subscribe_distance_sensor,
                c_setter(c, "rangefinder_m", lambda d: d.current_distance_m),
            ),
            (
                "attitude",
                tel.subscribe_attitude_euler,
                c_setter(c, "attitude", lambda a: Attitude(a.roll_deg, a.pitch_deg, a.yaw_deg)),
            ),
            (
                "landed_state",
                tel.subscribe_landed_state,
                c_setter(c, "landed_state", lambda s: s.name),
            ),
            ("in_air", tel.subscribe_in_air, c_setter(c, "in_air", bool)),
            ("armed", tel.subscribe_armed, c_flipping(c, "armed", bool)),
            (
                "flight_mode",
                tel.subscribe_flight_mode,
                c_flipping(c, "flight_mode", lambda m: m.name),
            ),
            (
                "health",
                tel.subscribe_health,
                c_setter(
                    c,
                    "health",
                    lambda h: Health(
                        bool(h.is_armable),
                        bool(h.is_global_position_ok),
                        bool(h.is_local_position_ok),
                        bool(h.is_home_position_ok),
                    ),
                ),
            ),
            (
                "battery",
                tel.subscribe_battery,
                c_setter(
                    c,
                    "battery",
                    lambda b: Battery(_frac(b.remaining_percent), finite_or_none(b.voltage_v)),
                ),
            ),
            ("connected", system.is_connected_state, c_setter(c, "connected", bool)),
            ("status_text", tel.subscribe_status_text, c_status(c)),
        ]
        for name, subscribe, sink in feeds:
            self._tasks.append(
                asyncio.create_task(self._feed(name, subscribe, sink), name=f"telemetry-{name}")
            )

    async def _feed(
        self,
        name: str,
        subscribe: Callable[[], AsyncIterator[Any]],
        sink: Callable[[Any, float], None],
    ) -> None:
        try:
            async for value in subscribe():
                sink(value, self._clock())
        except asyncio.CancelledError:
            raise
        except Exception:  # a broken stream must be visible, not silently stale
            log.exception("telemetry stream %s ended", name)

    # -- actions --------------------------------------------------------------------------------
    async def _command(self, what: str, call: Callable[[], Awaitable[T]]) -> T:
        # asyncio.timeout, not wait_for: on Python 3.11 wait_for drops a cancellation that
        # arrives as the call completes (CPython gh-86296), and the mission's stop signal is a
        # cancellation of the task sending a setpoint at 20 Hz (seen: 2 of 30 SIGTERMs ignored,
        # docs/RELIABILITY.md).
        try:
            async with asyncio.timeout(self.settings.command_timeout_s):
                return await call()
        except (ActionError, OffboardError, ParamError) as e:
            raise CommandFailed(f"{what}: {e}") from e
        except TimeoutError as e:
            raise CommandFailed(
                f"{what}: no answer in {self.settings.command_timeout_s:g} s"
            ) from e

    async def prepare_to_arm(self) -> None:
        """Put a disarmed vehicle in a mode it arms in, confirmed in telemetry.

        ArduPilot: GUIDED, from whatever mode it is in (docs/FACTS.md §7: after a landing in LAND
        or RTL, MAVSDK's ``arm()`` selects BRAKE and ArduCopter refuses "Arm: BRAKE mode not
        armable"; from GUIDED it arms, and the take-off wants GUIDED anyway). PX4: nothing (a
        PX4 left disarmed in OFFBOARD is switched to HOLD by the preflight)."""
        armed = self.cache.armed is not None and self.cache.armed.value
        if self.settings.autopilot != "ardupilot" or _mode_is(self.cache, "OFFBOARD") or armed:
            return  # an armed vehicle's mode is never ours to change (the preflight refuses it)
        await self._set_custom_mode(COPTER_GUIDED, "GUIDED")
        await self.wait_until(
            "GUIDED (reported as OFFBOARD)", lambda c: _mode_is(c, "OFFBOARD"), MODE_CONFIRM_S
        )

    async def _set_custom_mode(self, number: int, name: str, sub_mode: int = 0) -> None:
        """DO_SET_MODE (custom mode ``number``, docs/FACTS.md §3) as MAVSDK itself sends it for
        ``offboard.start()``, here through MavlinkDirect; a result other than ACCEPTED raises.
        (PX4 reads p2 as its main mode and p3 as the sub mode.)"""
        target = self.target_system_id or 1
        fields = {"target_system": target, "target_component": 1, "command": MAV_CMD_DO_SET_MODE}
        fields |= {"confirmation": 0, "param1": MAV_MODE_FLAG_CUSTOM_MODE_ENABLED}
        fields |= {f"param{i}": 0 for i in range(4, 8)}
        fields |= {"param2": number, "param3": sub_mode}
        message = MavlinkMessage("COMMAND_LONG", 0, 0, target, 1, json.dumps(fields))
        what = f"select {name}"
        try:
            async with asyncio.timeout(self.settings.command_timeout_s):
                ack = await self.direct.send_command(message)
        except MavlinkDirectError as e:
            raise CommandFailed(f"{what}: {e}") from e
        except TimeoutError as e:
            raise CommandFailed(
                f"{what}: no answer in {self.settings.command_timeout_s:g} s"
            ) from e
        result = json.loads(ack.fields_json or "{}").get("result")
        if result != 0:
            raise CommandFailed(f"{what}: {MAV_RESULT_NAMES.get(result, result)}")

    async def arm(self) -> None:
        """Arm (through ``prepare_to_arm``'s mode), confirmed in telemetry."""
        await self.prepare_to_arm()
        await self._command("arm", self.action.arm)
        await self.wait_until("armed", lambda c: bool(c.armed and c.armed.value), 3.0)

    async def disarm(self) -> None:
        await self._command("disarm", self.action.disarm)
        await self.wait_until("disarmed", lambda c: bool(c.armed and not c.armed.value), 3.0)

    async def takeoff(self, altitude_m: float) -> None:
        await self._command(
            "set takeoff altitude", lambda: self.action.set_takeoff_altitude(altitude_m)
        )
        try:
            await self._command("takeoff", self.action.takeoff)
        except CommandFailed as e:
            if not await self._leaving_the_ground():
                raise
            log.warning("%s, but the vehicle is leaving the ground: a resend refused", e)

    async def _leaving_the_ground(self) -> bool:
        """After a refused take-off: does telemetry show the vehicle taking off all the same?

        MAVSDK resends a command whose ACK was lost, and ArduCopter refuses a NAV_TAKEOFF once
        off the ground (docs/SIMULATION.md), so a lossy link can turn an accepted take-off
        into FAILED. Arming happened on the ground (the preflight refuses an armed vehicle):
        a landed state other than ON_GROUND after the command is this take-off's climb."""

        def off_ground(c: TelemetryCache) -> bool:
            state = c.landed_state
            return state is not None and state.value in ("TAKING_OFF", "IN_AIR")

        try:
            await self.wait_until("take-off seen", off_ground, TAKEOFF_SEEN_S)
        except WaitTimeout:
            return False
        return True

    async def hold(self) -> None:
        await self._command("hold", self.action.hold)

    async def return_to_launch(self) -> None:
        await self._command("return to launch", self.action.return_to_launch)

    async def land(self) -> None:
        await self._command("land", self.action.land)

    async def send_velocity(self, sp: VelocitySetpoint) -> None:
        """One NED velocity setpoint with an absolute heading (MAVSDK resends the last one at
        20 Hz by itself). No heading given: hold the current one (0 would turn ArduPilot north)."""
        yaw = sp.yaw_deg
        if yaw is None:
            att = self.cache.attitude
            yaw = att.value.yaw_deg if att is not None else math.nan
        if not (sp.is_finite() and math.isfinite(yaw)):
            raise ValueError(f"refusing a non-finite velocity setpoint {sp} (yaw {yaw})")
        ned = VelocityNedYaw(sp.north_m_s, sp.east_m_s, sp.down_m_s, yaw)
        await self._command("velocity setpoint", lambda: self.offboard.set_velocity_ned(ned))

    async def start_offboard(self) -> None:
        """Stream a zero setpoint, switch to offboard, and confirm the mode in telemetry."""
        await self.send_velocity(VelocitySetpoint.zero())
        await asyncio.sleep(OFFBOARD_PRESTREAM_S)
        await self._command("start offboard", self.offboard.start)
        await self.wait_until(
            "offboard mode",
            lambda c: bool(c.flight_mode and c.flight_mode.value == "OFFBOARD"),
            MODE_CONFIRM_S,
        )

    async def stop_offboard(self) -> None:
        """Leave offboard to the autopilot's hold (MAVSDK stops its setpoint stream)."""
        await self._command("stop offboard", self.offboard.stop)

    async def send_status_text(self, severity: Severity, text: str) -> None:
        """One STATUSTEXT from the app's own system/component id, for the ground station
        (``flightapp.operator`` keeps it to one frame: ≤ 49 ASCII characters). MAVSDK's
        StatusTextType has MAV_SEVERITY's names in the reverse order: mapped by name."""
        kind = StatusTextType[severity.name]
        try:
            async with asyncio.timeout(self.settings.command_timeout_s):
                await self.server_utility.send_status_text(kind, text)
        except ServerUtilityError as e:
            raise CommandFailed(f"status text: {e}") from e
        except TimeoutError as e:
            raise CommandFailed("status text: not sent within the command timeout") from e

    @property
    def precision_land_mode(self) -> str:
        """The flight mode MAVSDK reports while the autopilot's precision landing flies."""
        return "LAND" if self.settings.autopilot == "ardupilot" else PX4_PRECLAND_REPORTED

    async def start_precision_land(self) -> None:
        """PX4: AUTO.PRECLAND; ArduCopter: LAND (precision landing there is PLND_ENABLED's);
        confirmed in telemetry. MAVSDK's offboard stream goes on and is ignored outside
        OFFBOARD/GUIDED; ``start_offboard`` takes the vehicle back."""
        if self.settings.autopilot == "ardupilot":
            await self._set_custom_mode(COPTER_LAND, "LAND")
        else:
            main, sub = PX4_PRECLAND_MODE
            await self._set_custom_mode(main, "AUTO.PRECLAND", sub)
        mode = self.precision_land_mode
        await self.wait_until(mode, lambda c: _mode_is(c, mode), MODE_CONFIRM_S)

    async def send_landing_target(self, fix: DeckFix) -> None:
        """One LANDING_TARGET in the form this autopilot reads (``flightapp.landing_target``)."""
        fields = landing_target_fields(self.settings.autopilot, fix, int(time.time() * 1e6))
        target = self.target_system_id or 1
        message = MavlinkMessage("LANDING_TARGET", 0, 0, target, 1, json.dumps(fields))
        try:
            async with asyncio.timeout(self.settings.command_timeout_s):
                await self.direct.send_message(message)
        except MavlinkDirectError as e:
            raise CommandFailed(f"landing target: {e}") from e
        except TimeoutError as e:
            raise CommandFailed("landing target: not sent within the command timeout") from e

    async def read_precland_params(self) -> dict[str, float | int | None]:
        """The precision-landing parameters ``landing_target`` depends on (preflight)."""
        wanted: dict[str, type] = dict(PRECLAND_PARAMS.get(self.settings.autopilot, {}))
        if self.settings.autopilot == "ardupilot":
            enabled = await self._read_params({"PLND_ENABLED": int})
            if not enabled["PLND_ENABLED"]:  # the rest of PLND_* is hidden (AC_PrecLand.cpp)
                return enabled | {"PLND_TYPE": None, "PLND_STRICT": None}
            del wanted["PLND_ENABLED"]
            return enabled | await self._read_params(wanted)
        return await self._read_params(wanted)

    async def offboard_active(self) -> bool:
        return bool(await self.offboard.is_active())

    async def set_param_int(self, name: str, value: int) -> None:
        """Set an integer parameter and read it back (``flightapp check --fix``)."""
        await self._command(f"set {name}", lambda: self.param.set_param_int(name, value))
        got = await self._command(f"read {name}", lambda: self.param.get_param_int(name))
        if got != value:
            raise CommandFailed(f"set {name} = {value}: the autopilot reports {got}")

    async def read_failsafe_params(self) -> dict[str, float | int | None]:
        """The autopilot's own failsafe settings (None where it does not know the name); on
        ArduPilot also the old name of ``MAV_GCS_SYSID`` where the new one is unknown, and the
        precision-landing details where it is enabled."""
        out = await self._read_params(FAILSAFE_PARAMS.get(self.settings.autopilot, {}))
        if self.settings.autopilot == "ardupilot":
            for name, (other, kind) in FALLBACK_PARAMS.items():
                if name in out and out[name] is None:
                    found = await self._read_params({other: kind})
                    if found[other] is not None:
                        del out[name]
                        out.update(found)
            if out.get("PLND_ENABLED"):
                out.update(await self._read_params(PLND_DETAIL_PARAMS))
        return out

    async def _read_params(self, wanted: Mapping[str, type]) -> dict[str, float | int | None]:
        async def read(name: str, kind: type) -> float | int | None:
            get = self.param.get_param_int if kind is int else self.param.get_param_float
            try:
                async with asyncio.timeout(PARAM_READ_TIMEOUT_S):
                    return await get(name)
            except (ParamError, TimeoutError) as e:
                log.warning("cannot read parameter %s: %s", name, e)
                return None

        values = await asyncio.gather(*(read(n, k) for n, k in wanted.items()))
        return dict(zip(wanted, values, strict=True))

    async def wait_until(
        self,
        what: str,
        check: Callable[[TelemetryCache], bool],
        timeout_s: float,
        period_s: float = 0.02,
    ) -> None:
        """Wait for a condition on the telemetry cache, or raise ``WaitTimeout``."""
        deadline = self._clock() + timeout_s
        while not check(self.cache):
            if self._clock() >= deadline:
                raise WaitTimeout(f"{what}: not within {timeout_s:g} s")
            await asyncio.sleep(period_s)


def _mode_is(cache: TelemetryCache, name: str) -> bool:
    return bool(cache.flight_mode and cache.flight_mode.value == name)


def _frac(percent: float) -> float | None:
    """MAVSDK 4 reports remaining_percent in 0..100."""
    p = finite_or_none(percent)
    return None if p is None else max(0.0, min(1.0, p / 100.0))


def c_setter(
    cache: TelemetryCache, attr: str, convert: Callable[[Any], Any]
) -> Callable[[Any, float], None]:
    def sink(value: Any, t_s: float) -> None:
        setattr(cache, attr, Stamped(convert(value), t_s))

    return sink


def c_position(cache: TelemetryCache) -> Callable[[Any, float], None]:
    """Local position, refused (and counted as a conflict) when it jumps further than any
    vehicle can move: two vehicles with one system id interleave their positions."""

    def sink(pv: Any, t_s: float) -> None:
        p, v = pv.position, pv.velocity
        new = PositionNed(p.north_m, p.east_m, p.down_m, v.north_m_s, v.east_m_s, v.down_m_s)
        cache.offer_position(Stamped(new, t_s))

    return sink


def c_flipping(
    cache: TelemetryCache, attr: str, convert: Callable[[Any], Any]
) -> Callable[[Any, float], None]:
    """A heartbeat-derived value (armed, mode) that is also checked for flip-flopping back to
    the value it had moments ago: two vehicles with one system id (a conflict)."""

    def sink(value: Any, t_s: float) -> None:
        cache.offer_flipping(attr, Stamped(convert(value), t_s))

    return sink


def c_status(cache: TelemetryCache) -> Callable[[Any, float], None]:
    def sink(st: Any, t_s: float) -> None:
        cache.status_texts.append(Stamped(f"{st.type.name}: {st.text}", t_s))
        log.info("autopilot says %s: %s", st.type.name, st.text)

    return sink


def _forward_mavsdk_log(level: Any, message: str, file: str, line: int) -> bool:
    """MAVSDK's C++ log goes to our logger instead of stdout."""
    log.debug("mavsdk %s: %s", getattr(level, "name", level), message)
    return True
