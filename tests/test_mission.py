"""The mission flown end to end against the in-process vehicle (the stub's autopilot, world and
renderer on a virtual clock) with the real detector, controller and supervisor. Judged on the
world's ground truth. These are the fast mission tests; the MAVLink flights are in
test_flights.py."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from flightapp.app import build_parts
from flightapp.config import AppConfig, load_config
from flightapp.errors import CommandFailed
from flightapp.flightlog import FlightLog, read_jsonl
from flightapp.mission import Mission, MissionResult, Outcome
from flightapp.mission_io import MonotonicClock
from flightapp.safety.supervisor import Supervisor
from flightapp.safety.types import SafetyAction, VelocitySetpoint
from flightapp.telemetry import PositionNed, Stamped, TelemetryCache
from sitl_stub.inprocess import InProcessCamera, InProcessVehicle
from sitl_stub.outcome import classify
from sitl_stub.scenario import build_world, load_scenario
from sitl_stub.world import World

pytestmark = pytest.mark.timeout(240)


async def inline(fn: Callable[..., Any], *args: Any) -> Any:
    return fn(*args)


def fly(
    tmp_path: Path,
    scenario: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
    during: Callable[[InProcessVehicle, InProcessCamera, Mission], None] | None = None,
) -> tuple[MissionResult, World, InProcessVehicle, Path]:
    world = build_world(
        load_scenario(None, {"boat.north_m": 3.0, "boat.east_m": 2.0, **(scenario or {})})
    )
    vehicle = InProcessVehicle(world)
    camera = InProcessCamera(vehicle, fps=15.0)
    cfg: AppConfig = load_config(
        None,
        {
            "mission.takeoff_alt_m": 8.0,
            "mission.descent_rate_m_s": 0.5,
            "safety.search_altitude_m": 8.0,
            # the detector's nearest working height (DETECTOR.md)
            "safety.final_descent_height_m": 1.5,
            **(config or {}),
        },
    )
    controller, detector, safety = build_parts(cfg)
    flog = FlightLog(tmp_path / "flight")
    supervisor = Supervisor(safety, vehicle.clock.now)
    mission = Mission(
        cfg, vehicle, camera, detector, controller, supervisor, flog, vehicle.clock, offload=inline
    )

    async def main() -> MissionResult:
        task = asyncio.create_task(mission.run())
        if during is not None:
            during(vehicle, camera, mission)
        return await task

    with flog:
        result = asyncio.run(main())
    return result, world, vehicle, flog.directory


def test_static_boat_lands_on_the_deck_and_disarms(tmp_path: Path) -> None:
    result, world, vehicle, logdir = fly(tmp_path)
    assert result.outcome == Outcome.LANDED, result.reason
    assert classify(world) == "touchdown_deck"
    assert world.touchdowns[-1].error_m < 0.5
    assert not vehicle.autopilot.armed
    phases = result.phases
    assert phases.index("acquire") < phases.index("track") < phases.index("disarmed")
    ticks = read_jsonl(logdir / "ticks.jsonl")
    assert len(ticks) > 100 and {"t", "phase", "det", "action", "setpoint"} <= set(ticks[-1])


class _LinkDown:
    """A vehicle behind a dead link: every command times out (for ``_hand_over`` alone)."""

    def __init__(self, link_ok: bool, now: float) -> None:
        self.cache = TelemetryCache()
        self.cache.connected = Stamped(link_ok, now)
        self.cache.armed = Stamped(True, now)
        self.cache.position = Stamped(PositionNed(0, 0, -5, 0, 0, 0), now)
        self.calls: list[str] = []

    async def send_velocity(self, sp: VelocitySetpoint) -> None:
        self.calls.append("velocity")

    async def return_to_launch(self) -> None:
        self.calls.append("return")
        raise CommandFailed("return to launch: TIMEOUT")

    async def stop_offboard(self) -> None:
        self.calls.append("hold")


@pytest.mark.parametrize(
    ("link_ok", "calls"), [(True, ["velocity", "return", "hold"]), (False, ["velocity", "return"])]
)
def test_a_return_that_cannot_be_delivered_does_not_fall_back_to_hold(
    tmp_path: Path, link_ok: bool, calls: list[str]
) -> None:
    """A refused RETURN falls back to HOLD; an undelivered one (link lost) does not: that HOLD
    would arrive after the autopilot's own link-loss RTL and override it with a hover
    (test_flights.py::test_link_loss_mid_descent_ends_safe)."""
    cfg = load_config(None)
    controller, detector, safety = build_parts(cfg)
    clock = MonotonicClock()
    vehicle = _LinkDown(link_ok, clock.now())
    with FlightLog(tmp_path / "flight") as flog:
        supervisor = Supervisor(safety, clock.now)
        camera: Any = None  # not used by a handover
        mission = Mission(cfg, vehicle, camera, detector, controller, supervisor, flog, clock)
        asyncio.run(mission._hand_over(SafetyAction.RETURN))
    assert vehicle.calls == calls
