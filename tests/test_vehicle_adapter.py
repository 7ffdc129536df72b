"""flightapp's MAVSDK adapter against the stub: the telemetry cache fills, actions work with
named errors, offboard is entered only with a confirmed mode; judged on the stub's ground truth."""

from __future__ import annotations

import asyncio
from dataclasses import replace

import pytest
from conftest import StubFactory
from mavsdk.asyncio.plugins.action import ActionError, ActionResult
from mavsdk.asyncio.plugins.param import ParamError, ParamResult
from stubproc import free_udp_port

from flightapp.errors import CommandFailed, ConnectTimeout, PreflightError, VehicleError
from flightapp.mission_io import MonotonicClock
from flightapp.mission_preflight import arm as mission_arm
from flightapp.safety.types import VelocitySetpoint
from flightapp.telemetry import Stamped, TelemetryCache
from flightapp.vehicle import MavsdkVehicle, VehicleSettings

pytestmark = [pytest.mark.flight, pytest.mark.timeout(120)]


def settings(port: int, **kw: object) -> VehicleSettings:
    return VehicleSettings(url=f"udpin://127.0.0.1:{port}", connect_timeout_s=10.0, **kw)  # type: ignore[arg-type]


def healthy(c: TelemetryCache) -> bool:
    return bool(c.health and c.health.value.armable and c.health.value.home_ok)


async def test_a_flight_through_the_adapter(stub_factory: StubFactory) -> None:
    stub = stub_factory()
    async with MavsdkVehicle(settings(stub.port)) as v:
        await v.wait_until("health", healthy, 10.0)
        c = v.cache
        await v.wait_until(
            "the fast streams",
            lambda c: (
                c.position is not None
                and c.attitude is not None
                and c.rangefinder_m is not None
                and c.battery is not None
            ),
            5.0,
        )
        assert c.flight_mode is not None and c.armed is not None and not c.armed.value
        assert c.connected is not None and c.connected.value
        assert c.battery is not None and c.battery.value.remaining_frac == pytest.approx(1.0, 0.05)
        params = await v.read_failsafe_params()
        assert params["COM_OF_LOSS_T"] == pytest.approx(1.0)
        assert params["COM_OBL_RC_ACT"] == 0 and params["NAV_DLL_ACT"] == 0

        await v.arm()
        await v.takeoff(3.0)
        await v.wait_until(
            "3 m", lambda c: bool(c.position and c.position.value.down_m < -2.7), 15.0
        )
        start = stub.snapshot()["vehicle_ned_m"]
        await v.start_offboard()
        assert c.flight_mode is not None and c.flight_mode.value == "OFFBOARD"
        await v.send_velocity(VelocitySetpoint(1.0, 0.0, 0.0))
        await asyncio.sleep(2.0)
        await v.send_velocity(VelocitySetpoint.zero())
        await asyncio.sleep(1.0)
        moved = stub.snapshot()["vehicle_ned_m"]
        assert 1.4 < moved[0] - start[0] < 2.6, "about 1 m/s for 2 s, less the lag"
        assert abs(moved[1] - start[1]) < 0.2
        await v.send_velocity(
            VelocitySetpoint(-1.0, 0.0, 0.0)
        )  # and back over the pad: landing north is water
        await asyncio.sleep(2.0)
        await v.send_velocity(VelocitySetpoint.zero())
        await asyncio.sleep(1.0)

        await v.stop_offboard()
        await v.wait_until(
            "hold", lambda c: bool(c.flight_mode and c.flight_mode.value == "HOLD"), 3.0
        )
        await v.land()
        await v.wait_until(
            "disarmed after landing", lambda c: bool(c.armed and not c.armed.value), 30.0
        )
    assert stub.snapshot()["outcome"] == "touchdown_pad"


async def test_offboard_is_refused_cleanly_when_disarmed_on_the_ground(
    stub_factory: StubFactory,
) -> None:
    stub = stub_factory()
    async with MavsdkVehicle(settings(stub.port)) as v:
        await v.wait_until("health", healthy, 10.0)
        with pytest.raises(CommandFailed, match="takeoff"):
            await v.takeoff(3.0)  # not armed: the stub denies it, as PX4 does


async def test_no_autopilot_is_a_named_timeout() -> None:
    port = free_udp_port()
    with pytest.raises(ConnectTimeout, match=str(port)):
        async with MavsdkVehicle(
            VehicleSettings(url=f"udpin://127.0.0.1:{port}", connect_timeout_s=1.5)
        ):
            pass


async def test_a_malformed_url_names_itself() -> None:
    with pytest.raises(VehicleError, match="bogus"):
        async with MavsdkVehicle(VehicleSettings(url="bogus://nowhere", connect_timeout_s=1.0)):
            pass


def armable_with_position(c: TelemetryCache) -> bool:
    h = c.health.value if c.health else None
    return bool(h and h.armable and h.global_position_ok and h.home_ok and c.position)


async def test_on_arducopter_every_stream_is_requested_and_each_setpoint_keeps_the_heading(
    stub_factory: StubFactory,
) -> None:
    """docs/FACTS.md §7 on the stub's ArduCopter: nothing streams until asked, so every feed
    the cache has must arrive because the adapter asked for it; ``set_velocity_ned`` turns the
    copter to the yaw it is given, so a setpoint without a heading must carry the current one
    (not 0: a copter facing east would turn north); arming after a LAND landing goes through
    GUIDED (MAVSDK's own arm would select BRAKE and fail)."""
    stub = stub_factory(autopilot="ardupilot", sets={"pad.size_m": "8"})
    async with MavsdkVehicle(settings(stub.port, autopilot="ardupilot")) as v:
        await v.wait_until("health, position and home", armable_with_position, 10.0)
        await v.wait_until(
            "every feed",
            lambda c: all(
                getattr(c, name) is not None
                for name in ("attitude", "rangefinder_m", "battery", "landed_state", "in_air")
            ),
            5.0,
        )
        assert v.cache.relative_alt_m is not None
        params = await v.read_failsafe_params()
        assert params == {
            "FS_GCS_ENABLE": 0,
            "MAV_GCS_SYSID": 255,
            "FS_OPTIONS": 0,
            "GUID_TIMEOUT": pytest.approx(3.0),
            "RTL_ALT": 1500,
            "PLND_ENABLED": 0,
        }
        assert stub.snapshot()["autopilot"]["mode"] == "STABILIZE"
        await v.arm()
        assert stub.snapshot()["autopilot"]["mode"] == "GUIDED", "armed through GUIDED"
        await v.takeoff(3.0)
        await v.wait_until(
            "3 m", lambda c: bool(c.position and c.position.value.down_m < -2.7), 15.0
        )
        await v.start_offboard()
        await v.send_velocity(VelocitySetpoint(0.0, 0.0, 0.0, 90.0))  # face east
        await v.wait_until(
            "facing east",
            lambda c: bool(c.attitude and abs(c.attitude.value.yaw_deg - 90.0) < 3.0),
            10.0,
        )
        await v.send_velocity(VelocitySetpoint(0.0, 1.0, 0.0))  # no heading given: keep east
        await asyncio.sleep(2.0)
        await v.send_velocity(VelocitySetpoint(0.0, -1.0, 0.0))
        await asyncio.sleep(2.0)
        snap = stub.snapshot()
        assert abs(snap["autopilot"]["yaw_deg"] - 90.0) < 5.0, "kept east, not turned north"
        await v.send_velocity(VelocitySetpoint.zero())
        await v.land()
        await v.wait_until(
            "disarmed after landing", lambda c: bool(c.armed and not c.armed.value), 30.0
        )
        assert stub.snapshot()["autopilot"]["mode"] == "LAND"
        await v.arm()  # from LAND: GUIDED first, then arm (MAVSDK alone: BRAKE, refused)
        snap = stub.snapshot()
        assert snap["armed"] and snap["autopilot"]["mode"] == "GUIDED"
        assert not [e for e in snap["events"] if e["kind"] == "mode" and e["mode"] == "BRAKE"]
        await v.disarm()
    assert not stub.snapshot()["armed"]


async def test_a_refused_arm_through_the_adapter_is_a_refusal_naming_the_autopilots_words(
    stub_factory: StubFactory,
) -> None:
    """The adapter told the copter is PX4 (so no GUIDED first), the copter disarmed in LAND:
    MAVSDK's arm selects BRAKE and ArduCopter refuses (docs/FACTS.md §7). The mission's arm
    turns that into a ``PreflightError`` (exit 4) once a fresh heartbeat shows nothing armed,
    with the autopilot's own words. Told the truth, the adapter arms the same copter (now in
    BRAKE) through GUIDED."""
    stub = stub_factory(
        autopilot="ardupilot", sets={"faults": "[{at_s: 0.5, kind: pilot_mode, mode: LAND}]"}
    )
    async with MavsdkVehicle(settings(stub.port, autopilot="px4")) as v:
        await v.wait_until("health, position and home", armable_with_position, 10.0)
        await v.wait_until("LAND", lambda c: _mode(c) == "LAND", 5.0)
        with pytest.raises(PreflightError) as refused:
            await mission_arm(v, MonotonicClock())
        reason = str(refused.value)
        assert reason.startswith("arming refused (arm: ")
        assert "nothing was armed" in reason and "Arm: BRAKE mode not armable" in reason
        snap = stub.snapshot()
        assert not snap["armed"] and snap["autopilot"]["mode"] == "BRAKE"
        v.settings = replace(v.settings, autopilot="ardupilot")  # the truth, same connection
        await mission_arm(v, MonotonicClock())
        assert stub.snapshot()["armed"] and stub.snapshot()["autopilot"]["mode"] == "GUIDED"
        await v.disarm()
    assert not stub.snapshot()["armed"]


def _mode(c: TelemetryCache) -> str | None:
    return c.flight_mode.value if c.flight_mode else None


class _Params:
    """ParamAsync with a given table: an unknown name fails as MAVSDK's TIMEOUT does."""

    def __init__(self, table: dict[str, float]) -> None:
        self.table = table
        self.asked: list[str] = []

    async def _get(self, name: str) -> float:
        self.asked.append(name)
        if name not in self.table:
            raise ParamError(ParamResult.TIMEOUT, "get_param()", name)
        return self.table[name]

    get_param_int = get_param_float = _get


async def test_arducopters_renamed_parameters_are_read_by_their_other_name() -> None:
    """4.7 renamed SYSID_MYGCS to MAV_GCS_SYSID and RTL_ALT (cm) to RTL_ALT_M (m): whichever
    answers is reported, once; PLND details only when precision landing is enabled (ArduPilot
    hides them otherwise)."""
    v = MavsdkVehicle(VehicleSettings(url="udpin://127.0.0.1:9", autopilot="ardupilot"))
    old = {"FS_GCS_ENABLE": 1, "SYSID_MYGCS": 1, "FS_OPTIONS": 8, "GUID_TIMEOUT": 3.0}
    v.param = _Params({**old, "RTL_ALT": 1500, "PLND_ENABLED": 0})  # type: ignore[assignment]
    got = await v.read_failsafe_params()
    assert got == {**old, "RTL_ALT": 1500, "PLND_ENABLED": 0}
    new = {**old, "MAV_GCS_SYSID": 1, "RTL_ALT_M": 15.0, "PLND_ENABLED": 1, "PLND_TYPE": 1}
    del new["SYSID_MYGCS"]
    v.param = fake = _Params({**new, "PLND_EST_TYPE": 0})  # type: ignore[assignment]
    got = await v.read_failsafe_params()
    assert got == {**new, "PLND_EST_TYPE": 0}
    assert "SYSID_MYGCS" not in fake.asked, "the new name answered"


class _TakeoffAction:
    """MAVSDK's Action with a take-off answered FAILED (the resend of a lost ACK refused, as
    ArduCopter does once off the ground); ``climbs`` says whether the vehicle took off anyway."""

    def __init__(self, cache: TelemetryCache, climbs: bool) -> None:
        self.cache, self.climbs = cache, climbs

    async def set_takeoff_altitude(self, altitude_m: float) -> None:
        pass

    async def takeoff(self) -> None:
        self.cache.landed_state = Stamped("ON_GROUND", 0.0)
        if self.climbs:
            asyncio.get_running_loop().call_later(
                0.3, lambda: setattr(self.cache, "landed_state", Stamped("TAKING_OFF", 0.3))
            )
        raise ActionError(ActionResult.FAILED, "takeoff()")


@pytest.mark.parametrize("climbs", [True, False], ids=["climbing-anyway", "still-on-the-ground"])
async def test_a_refused_takeoff_counts_only_when_telemetry_shows_no_climb(climbs: bool) -> None:
    vehicle = MavsdkVehicle(settings(free_udp_port()))
    vehicle.action = _TakeoffAction(vehicle.cache, climbs)  # type: ignore[assignment]
    if climbs:
        await vehicle.takeoff(4.0)
        assert vehicle.cache.landed_state is not None
        assert vehicle.cache.landed_state.value == "TAKING_OFF"
    else:
        with pytest.raises(CommandFailed, match="takeoff: FAILED"):
            await vehicle.takeoff(4.0)
