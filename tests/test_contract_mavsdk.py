"""MAVSDK 4.x against the stub process over UDP: the contract the app relies on, on ground truth.

Every test starts its own stub (free port, unique sysid, no camera) and its own MAVSDK instance,
flies a short story and checks what really happened from the stub's outcome record (SIGUSR1
snapshots), not from what MAVSDK reports. A flight that leaves the vehicle armed fails (see
``conftest.stub_factory``).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from mavsdk import log_subscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, ActionResult
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityBodyYawspeed, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError, ParamResult
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync
from stubproc import StubProcess

pytestmark = pytest.mark.flight

CONNECT_TIMEOUT_S = 10.0
HEALTH_TIMEOUT_S = 10.0
TAKEOFF_ALT_M = 4.0
COM_OF_LOSS_T_S = 1.0
LOSSY = "[{at_s: 0, kind: link_loss, value: 0.05}]"
"""5 % of the packets dropped each way from the start, like MAVSDK's own lossy system tests."""

_logs_silenced = False


class WaitTimeout(AssertionError):
    """A condition was not reached (or not held) in time; the message says which."""


@dataclass
class Drone:
    action: ActionAsync
    offboard: OffboardAsync
    tel: TelemetryAsync
    param: ParamAsync


@contextlib.asynccontextmanager
async def connect(stub: StubProcess) -> AsyncIterator[Drone]:
    """A ground station's MAVSDK on the stub's port; destroyed (setpoints stop) on exit."""
    global _logs_silenced
    if not _logs_silenced:
        log_subscribe(lambda *args: True)
        _logs_silenced = True
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{stub.port}")
        system = await mavsdk.first_autopilot(timeout_s=CONNECT_TIMEOUT_S)
        if system is None:
            raise WaitTimeout(f"no autopilot on port {stub.port} within {CONNECT_TIMEOUT_S} s")
        yield Drone(
            ActionAsync(system), OffboardAsync(system), TelemetryAsync(system), ParamAsync(system)
        )


# -- waits ---------------------------------------------------------------------------------------
async def wait_until(
    what: str, check: Callable[[], Awaitable[bool]], timeout_s: float, period_s: float = 0.05
) -> None:
    deadline = time.monotonic() + timeout_s
    while not await check():
        if time.monotonic() > deadline:
            raise WaitTimeout(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(period_s)


async def wait_and_maintain(
    what: str, check: Callable[[], Awaitable[bool]], duration_s: float, period_s: float = 0.1
) -> None:
    """``check`` must hold at every sample for ``duration_s`` (not just once)."""
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        if not await check():
            raise WaitTimeout(f"{what} did not hold for {duration_s} s")
        await asyncio.sleep(period_s)


async def truth(stub: StubProcess) -> dict[str, Any]:
    return await asyncio.to_thread(stub.snapshot)


def ned(rec: dict[str, Any]) -> np.ndarray:
    return np.array(rec["vehicle_ned_m"])


def height_above_home(rec: dict[str, Any]) -> float:
    return float(rec["autopilot"]["home_ned_m"][2] - rec["vehicle_ned_m"][2])


def failsafes(rec: dict[str, Any]) -> list[dict[str, Any]]:
    return [e for e in rec["events"] if e["kind"] == "failsafe"]


# -- steps ---------------------------------------------------------------------------------------
async def wait_healthy(d: Drone) -> None:
    async def ok() -> bool:
        h = await d.tel.health()
        return bool(h.is_armable and h.is_global_position_ok and h.is_home_position_ok)

    await wait_until("health: armable, global position and home ok", ok, HEALTH_TIMEOUT_S)


async def wait_mode(d: Drone, mode: FlightMode, timeout_s: float) -> None:
    async def now() -> bool:
        return bool(await d.tel.flight_mode() == mode)

    await wait_until(f"flight mode {mode.name}", now, timeout_s)


async def take_off(d: Drone, stub: StubProcess, alt_m: float) -> None:
    await d.action.set_takeoff_altitude(alt_m)
    assert await d.action.get_takeoff_altitude() == pytest.approx(alt_m)
    await d.action.arm()
    await d.action.takeoff()
    await wait_mode(d, FlightMode.HOLD, 5.0 + alt_m / 1.5)

    async def at_alt() -> bool:
        return abs(height_above_home(await truth(stub)) - alt_m) < 0.3

    await wait_until(f"{alt_m} m above home (ground truth)", at_alt, 5.0)


async def start_offboard(d: Drone, yaw_deg: float = 0.0) -> None:
    await d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, yaw_deg))
    await d.offboard.start()
    await wait_mode(d, FlightMode.OFFBOARD, 3.0)


async def land_and_wait_disarmed(d: Drone, timeout_s: float = 20.0) -> None:
    await d.action.land()

    async def down() -> bool:
        landed = await d.tel.landed_state() == LandedState.ON_GROUND
        return landed and not await d.tel.armed()

    await wait_until("landed and disarmed", down, timeout_s)


# -- tests ---------------------------------------------------------------------------------------
@pytest.mark.timeout(120)
@pytest.mark.parametrize("faults", ["[]", LOSSY], ids=["clean-link", "5pct-loss"])
async def test_takeoff_offboard_ned_and_body_hold_then_land_on_the_pad(
    stub_factory: Any, faults: str
) -> None:
    stub = stub_factory(sets={"faults": faults})
    async with connect(stub) as d:
        await wait_healthy(d)
        await take_off(d, stub, TAKEOFF_ALT_M)

        # 3 s at 1 m/s north, turning to face south: NED velocity ignores the heading.
        await start_offboard(d, yaw_deg=180.0)
        a = await truth(stub)
        await d.offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 180.0))
        await asyncio.sleep(3.0)
        moved = ned(await truth(stub)) - ned(a)
        assert 2.3 <= moved[0] <= 3.5 and abs(moved[1]) < 0.3 and abs(moved[2]) < 0.3, moved

        await d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 180.0))
        await asyncio.sleep(1.5)
        c = await truth(stub)
        assert abs(abs(c["autopilot"]["yaw_deg"]) - 180.0) < 3.0, c["autopilot"]["yaw_deg"]

        # 3 s at 1 m/s forward in the body frame: along the heading (south), back toward the pad.
        await d.offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(3.0)
        moved = ned(await truth(stub)) - ned(c)
        along, cross = -moved[0], moved[1]
        assert 2.3 <= along <= 3.5 and abs(cross) < 0.3, moved

        # Stopping offboard while moving: Hold brakes and keeps the point where it was entered.
        await d.offboard.stop()
        await wait_mode(d, FlightMode.HOLD, 3.0)
        held = ned(await truth(stub))

        async def near_held() -> bool:
            return float(np.linalg.norm(ned(await truth(stub)) - held)) < 0.5

        await wait_and_maintain("Hold within 0.5 m", near_held, 3.0, period_s=0.25)

        await land_and_wait_disarmed(d)
    final = await truth(stub)
    assert final["outcome"] == "touchdown_pad", final["final_touchdown"]
    assert not final["armed"]
    assert final["final_touchdown"]["impact_speed_m_s"] < 1.0
    if faults == LOSSY:
        assert final["link"]["dropped"] > 0, final["link"]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("why", ["warming-up", "position-loss"])
async def test_arming_is_refused_while_the_vehicle_is_not_ready(
    stub_factory: Any, why: str
) -> None:
    if why == "warming-up":
        stub = stub_factory(warmup_s=60.0)
    else:
        stub = stub_factory(sets={"faults": "[{at_s: 0, kind: position_loss, duration_s: 600}]"})
    async with connect(stub) as d:

        async def sys_status_seen() -> bool:
            return bool((await d.tel.health()).is_gyrometer_calibration_ok)

        await wait_until("a SYS_STATUS", sys_status_seen, 3.0)
        health = await d.tel.health()
        assert not health.is_armable and not health.is_global_position_ok

        with pytest.raises(ActionError) as refused:
            await d.action.arm()
        assert refused.value.result == ActionResult.COMMAND_DENIED

        async def disarmed() -> bool:
            return not await d.tel.armed()

        await wait_and_maintain("disarmed", disarmed, 1.5)
    rec = await truth(stub)
    assert not rec["armed"]
    assert any("Arming denied" in e["text"] for e in rec["events"] if e["kind"] == "refused")


@pytest.mark.timeout(90)
async def test_offboard_loss_on_a_link_cut_switches_to_hold_after_com_of_loss_t(
    stub_factory: Any,
) -> None:
    cut_at_s, cut_s = 9.0, 3.0
    stub = stub_factory(
        sets={
            "params": f"{{COM_OBL_RC_ACT: 5, COM_OF_LOSS_T: {COM_OF_LOSS_T_S}}}",
            "faults": f"[{{at_s: {cut_at_s}, kind: link_cut, duration_s: {cut_s}}}]",
        }
    )
    async with connect(stub) as d:
        await wait_healthy(d)
        await take_off(d, stub, 3.0)
        await start_offboard(d)
        start = await truth(stub)
        assert start["sim_time_s"] < cut_at_s - 0.5, "set-up too slow for the scheduled cut"

        async def failsafe_seen() -> bool:
            return bool(failsafes(await truth(stub)))

        await wait_until(
            "the offboard-loss failsafe",
            failsafe_seen,
            cut_at_s - start["sim_time_s"] + COM_OF_LOSS_T_S + 2.0,
        )
        rec = await truth(stub)
        t_fs = failsafes(rec)[0]["t_s"]
        # The last setpoint before the cut is at most one 20 Hz period old.
        assert cut_at_s + COM_OF_LOSS_T_S - 0.1 <= t_fs <= cut_at_s + COM_OF_LOSS_T_S + 0.2
        assert rec["autopilot"]["mode"] == "AUTO_LOITER"
        assert float(np.linalg.norm(ned(rec) - ned(start))) < 0.5

        await wait_mode(d, FlightMode.HOLD, cut_s + 3.0)  # the link is back
        await land_and_wait_disarmed(d)


@pytest.mark.timeout(60)
async def test_offboard_loss_when_the_app_dies_lands_per_com_obl_rc_act(stub_factory: Any) -> None:
    stub = stub_factory(sets={"params": "{COM_OBL_RC_ACT: 4}"})
    async with connect(stub) as d:
        await wait_healthy(d)
        await take_off(d, stub, 3.0)
        await start_offboard(d)
        last_alive = await truth(stub)
    # MAVSDK is destroyed here: its 20 Hz setpoint resend stops with it.

    async def landing() -> bool:
        return bool((await truth(stub))["autopilot"]["mode"] == "AUTO_LAND")

    await wait_until("the failsafe switch to AUTO_LAND", landing, COM_OF_LOSS_T_S + 3.0)
    t_fs = failsafes(await truth(stub))[0]["t_s"]
    # both times are the stub's, rounded to 0.01 s: 4.56 - 3.56 is 0.9999999999999996
    waited_s = round(t_fs - last_alive["sim_time_s"], 2)
    assert COM_OF_LOSS_T_S <= waited_s <= COM_OF_LOSS_T_S + 1.5

    async def down() -> bool:
        rec = await truth(stub)
        return not rec["armed"] and rec["outcome"] == "touchdown_pad"

    await wait_until("touchdown on the pad and auto-disarm", down, 15.0, period_s=0.25)


@pytest.mark.timeout(60)
async def test_params_round_trip_float_and_int_with_px4_encoding(stub_factory: Any) -> None:
    stub = stub_factory()
    async with connect(stub) as d:
        assert await d.param.get_param_float("MPC_LAND_SPEED") == pytest.approx(0.7)
        await d.param.set_param_float("MPC_LAND_SPEED", 0.5)
        assert await d.param.get_param_float("MPC_LAND_SPEED") == pytest.approx(0.5)

        assert await d.param.get_param_int("COM_OBL_RC_ACT") == 0
        await d.param.set_param_int("COM_OBL_RC_ACT", 4)
        assert await d.param.get_param_int("COM_OBL_RC_ACT") == 4
        assert await d.param.get_param_int("COM_DL_LOSS_T") == 10

        everything = await d.param.get_all_params()
        ints = {p.name: p.value for p in everything.int_params}
        floats = {p.name: p.value for p in everything.float_params}
        assert ints["NAV_DLL_ACT"] == 0 and ints["COM_OBL_RC_ACT"] == 4
        assert floats["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)

        with pytest.raises(ParamError) as unknown:
            await d.param.get_param_float("NO_SUCH_PARAM")
        assert unknown.value.result == ParamResult.TIMEOUT
    params = (await truth(stub))["autopilot"]["params"]
    assert params["MPC_LAND_SPEED"] == pytest.approx(0.5) and params["COM_OBL_RC_ACT"] == 4


@pytest.mark.timeout(60)
async def test_pilot_mode_switch_is_reported_at_once(stub_factory: Any) -> None:
    stub = stub_factory(sets={"faults": "[{at_s: 3.0, kind: pilot_mode, mode: POSCTL}]"})
    async with connect(stub) as d:
        await wait_mode(d, FlightMode.HOLD, 3.0)
        await wait_mode(d, FlightMode.POSCTL, 5.0)
        sim_t = (await truth(stub))["sim_time_s"]
        # The HEARTBEAT goes out on the change, not at the next 1 Hz beat.
        assert sim_t - 3.0 < 0.5, sim_t


@pytest.mark.timeout(60)
async def test_telemetry_rate_follows_set_message_interval(stub_factory: Any) -> None:
    stub = stub_factory()
    async with connect(stub) as d:

        async def count(seconds: float) -> int:
            n = 0
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(seconds):
                    async for _ in d.tel.subscribe_position():
                        n += 1
            return n

        assert 15 <= await count(1.0) <= 25  # the 20 Hz default
        await d.tel.set_rate_position(2.0)
        await asyncio.sleep(0.6)
        assert 3 <= await count(2.0) <= 5
        assert math.isfinite((await d.tel.position()).latitude_deg)
