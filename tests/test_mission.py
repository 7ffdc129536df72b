"""The mission flown end to end against the in-process vehicle (the stub's autopilot, world and
renderer on a virtual clock) with the real detector, controller and supervisor. Judged on the
world's ground truth. These are the fast mission tests; the MAVLink flights are in
test_flights.py."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from flightapp.app import build_parts
from flightapp.config import AppConfig, load_config
from flightapp.errors import CommandFailed
from flightapp.flightlog import FlightLog, read_jsonl
from flightapp.handover import LINK_GONE_S, RESEND_MAX, Handover
from flightapp.mission import Mission, MissionResult, Outcome
from flightapp.mission_io import MonotonicClock
from flightapp.policy.track import TargetTracker
from flightapp.safety.config import SafetyConfig
from flightapp.safety.supervisor import Supervisor
from flightapp.safety.types import SafetyAction, VelocitySetpoint
from flightapp.takeoff_watch import WATCH_MIN_HEIGHT_M
from flightapp.telemetry import Health, PositionNed, Stamped, TelemetryCache
from sitl_stub.copter_modes import MAVSDK_NAMES, CopterMode
from sitl_stub.inprocess import InProcessCamera, InProcessVehicle
from sitl_stub.modes import FlightMode
from sitl_stub.outcome import classify
from sitl_stub.params import ParamTable
from sitl_stub.scenario import build_world, load_scenario
from sitl_stub.world import World

pytestmark = pytest.mark.timeout(240)


async def inline(fn: Callable[..., Any], *args: Any) -> Any:
    return fn(*args)


SAFE_PARAMS = {"COM_OBL_RC_ACT": 5}
"""The vehicle as ``flightapp check --fix`` leaves it (PX4's default 0 is refused)."""


def fly(
    tmp_path: Path,
    scenario: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
    during: Callable[[InProcessVehicle, InProcessCamera, Mission], None] | None = None,
    params: dict[str, float] | None = None,
    vehicle: InProcessVehicle | None = None,
    controller: Any = None,
    fix_params: bool = False,
    fps: float = 15.0,
    camera_wrap: Callable[[InProcessCamera, InProcessVehicle], Any] | None = None,
    detector_wrap: Callable[[Any, InProcessVehicle], Any] | None = None,
) -> tuple[MissionResult, World, InProcessVehicle, Path]:
    """An in-process landing on the vehicle's virtual clock; ``camera_wrap`` gives the mission
    another view of the camera (the camera itself still goes to ``during``), ``detector_wrap``
    another detector around the configured one."""
    if vehicle is None:
        world = build_world(
            load_scenario(None, {"boat.north_m": 3.0, "boat.east_m": 2.0, **(scenario or {})})
        )
        table = ParamTable()
        table.apply_overrides(SAFE_PARAMS if params is None else params)
        vehicle = InProcessVehicle(world, table)
    world = vehicle.world
    camera = InProcessCamera(vehicle, fps=fps)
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
    built, detector, safety = build_parts(cfg)
    if detector_wrap is not None:
        detector = detector_wrap(detector, vehicle)
    flog = FlightLog(tmp_path / "flight")
    supervisor = Supervisor(safety, vehicle.clock.now, cfg.vehicle.autopilot.value)
    mission = Mission(
        cfg,
        vehicle,
        camera if camera_wrap is None else camera_wrap(camera, vehicle),
        detector,
        controller or built,
        supervisor,
        flog,
        vehicle.clock,
        offload=inline,
    )
    mission.fix_params = fix_params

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


@contextlib.contextmanager
def _handover_to(vehicle: Any, logdir: Path) -> Iterator[Handover]:
    """A mission's handover to ``vehicle``, logging to ``logdir`` (no camera: a handover does
    not look)."""
    cfg = load_config(None)
    controller, detector, safety = build_parts(cfg)
    clock = MonotonicClock()
    with FlightLog(logdir) as flog:
        supervisor = Supervisor(safety, clock.now)
        camera: Any = None
        yield Mission(cfg, vehicle, camera, detector, controller, supervisor, flog, clock).handover


@pytest.mark.parametrize(
    ("link_ok", "calls"), [(True, ["velocity", "return", "hold"]), (False, ["velocity", "return"])]
)
def test_a_return_that_cannot_be_delivered_does_not_fall_back_to_hold(
    tmp_path: Path, link_ok: bool, calls: list[str]
) -> None:
    """A refused RETURN falls back to HOLD; an undelivered one (link lost) does not: that HOLD
    would arrive after the autopilot's own link-loss RTL and override it with a hover
    (test_flights.py::test_link_loss_mid_descent_ends_safe)."""
    vehicle = _LinkDown(link_ok, time.monotonic())
    with _handover_to(vehicle, tmp_path / "flight") as h:
        asyncio.run(h.give(SafetyAction.RETURN, "test", time.monotonic()))
    assert vehicle.calls == calls


def _handover_calls(tmp_path: Path, mode: str, action: SafetyAction) -> list[str]:
    """The commands a handover sends to a vehicle that shows ``mode`` (RETURN times out)."""
    vehicle = _LinkDown(True, time.monotonic())
    vehicle.cache.flight_mode = Stamped(mode, time.monotonic())
    with _handover_to(vehicle, tmp_path / "flight") as h:
        asyncio.run(h.give(action, "test", time.monotonic()))
        assert h.action == action
    return vehicle.calls


def _give_hold(vehicle: Any, logdir: Path, raises: bool) -> list[str]:
    """A HOLD handover to ``vehicle`` that raises its command's error or not: the events."""
    with _handover_to(vehicle, logdir) as h:
        give = h.give(SafetyAction.HOLD, "test", time.monotonic())
        if raises:
            with pytest.raises(CommandFailed):
                asyncio.run(give)
        else:
            asyncio.run(give)
    return [e["kind"] for e in read_jsonl(logdir / "events.jsonl")]


class _HoldUnanswered(_LinkDown):
    """A cut uplink: the HOLD command finds no answer either."""

    async def stop_offboard(self) -> None:
        self.calls.append("hold")
        raise CommandFailed("stop offboard: TIMEOUT")


def test_an_unanswered_hold_the_vehicle_already_shows_does_not_end_the_mission(
    tmp_path: Path,
) -> None:
    """Fault campaign 2026-12-25 (``uplink_cut``, flight 16 of ``--seed 2501``): PX4's failsafe
    held and said so; our HOLD, its handover, found no answer over the cut uplink, and the
    error ended the mission with the vehicle hovering. The vehicle shows HOLD already: the
    command is still sent (PX4's fallback leaves OFFBOARD the intended mode), its timeout is
    logged, and the mission goes on to escalate. Not in HOLD, the error still ends it. No zero
    setpoint goes first in HOLD: it would put PX4 back in OFFBOARD (its intended mode)."""
    for mode, raises in (("HOLD", False), ("OFFBOARD", True)):
        vehicle = _HoldUnanswered(True, time.monotonic())
        vehicle.cache.flight_mode = Stamped(mode, time.monotonic())
        kinds = _give_hold(vehicle, tmp_path / mode, raises)
        assert vehicle.calls == (["velocity", "hold"] if raises else ["hold"])
        assert ("handover_unanswered" in kinds) == (not raises), kinds


def test_an_unanswered_return_does_not_fall_back_to_a_hold_the_failsafe_already_has(
    tmp_path: Path,
) -> None:
    """The escalation RETURN times out with the vehicle in the failsafe's HOLD: a HOLD fallback
    adds nothing (and would weaken a RETURN of its own). (Sending the RETURN again is the
    supervisor's ``handover_undelivered``, tests/test_safety_pilot.py.)"""
    assert _handover_calls(tmp_path, "HOLD", SafetyAction.RETURN) == ["return"]
    assert _handover_calls(tmp_path / "2", "OFFBOARD", SafetyAction.RETURN) == [
        "velocity",
        "return",
        "hold",
    ]


class _Refusing(_LinkDown):
    """A working link to an autopilot that refuses LAND (ACK DENIED)."""

    async def land(self) -> None:
        self.calls.append("land")
        raise CommandFailed("land: COMMAND_DENIED")


def test_an_undelivered_handover_is_resent_every_few_seconds_and_then_left(
    tmp_path: Path,
) -> None:
    """The autopilot's failsafe held while our LAND was lost (safety/pilot.py): the mission
    sends it again every ``RESEND_S``, and after ``RESEND_MAX`` tries leaves the autopilot's
    own mode standing (each refused LAND falls back to a HOLD the vehicle is already in)."""
    vehicle = _Refusing(True, time.monotonic())
    with _handover_to(vehicle, tmp_path / "flight") as h:

        async def go() -> None:
            t0 = time.monotonic()
            await h.give(SafetyAction.LAND, "test", t0)
            for i in range(1, 40):  # 20 s of ticks, every 0.5 s
                await h.resend("HOLD", t0 + 0.5 * i)

        asyncio.run(go())
    lands = vehicle.calls.count("land")
    assert lands == 1 + RESEND_MAX, vehicle.calls
    events = read_jsonl(tmp_path / "flight" / "events.jsonl")
    resent = [e for e in events if e["kind"] == "handover_resent"]
    assert len(resent) == RESEND_MAX and all(e["mode"] == "HOLD" for e in resent)
    assert [e["kind"] for e in events].count("handover_resend_gave_up") == 1


def test_a_link_lost_for_good_after_a_handover_ends_the_watch(tmp_path: Path) -> None:
    """Fault campaign 2026-12-25 flight 15 (``--kinds <link kinds> --seed 2601 --only 15``): a
    permanent cut at 1.3 m, our LAND lost in it; the app watched on, blind, until the runner
    called it hung. After ``LINK_GONE_S`` of lost link since the handover the watch ends; a link
    back before that starts the count again."""
    vehicle = _LinkDown(False, time.monotonic())
    with _handover_to(vehicle, tmp_path / "flight") as h:
        t0 = time.monotonic()
        assert not h.link_gone(t0), "nothing handed over yet"
        asyncio.run(h.give(SafetyAction.HOLD, "test", t0))
        assert not h.link_gone(t0 + 1.0)
        assert not h.link_gone(t0 + LINK_GONE_S)
        assert h.link_gone(t0 + 1.0 + LINK_GONE_S)
        vehicle.cache.connected = Stamped(True, time.monotonic())  # back for a moment
        assert not h.link_gone(t0 + 2.0 + LINK_GONE_S)
        vehicle.cache.connected = Stamped(False, time.monotonic())  # and lost again
        assert not h.link_gone(t0 + 3.0 + LINK_GONE_S)
        assert h.link_gone(t0 + 3.0 + 2 * LINK_GONE_S)


class _HoldDenied(_LinkDown):
    """An autopilot that refuses HOLD (PX4 without a position estimate)."""

    async def stop_offboard(self) -> None:
        self.calls.append("hold")
        raise CommandFailed("stop offboard: COMMAND_DENIED")


def test_a_hold_refused_in_px4s_blind_descent_does_not_end_the_mission(tmp_path: Path) -> None:
    """PX4 refuses Hold without a position estimate (docs/FACTS.md §7). Refused while the
    vehicle shows the autopilot's own LAND, or while the position is reported lost, it is logged
    and the mission goes on; with neither, the error still ends it."""
    cases = (("LAND", True, False), ("OFFBOARD", False, False), ("OFFBOARD", True, True))
    for i, (mode, position_ok, raises) in enumerate(cases):
        vehicle = _HoldDenied(True, time.monotonic())
        vehicle.cache.flight_mode = Stamped(mode, time.monotonic())
        health = Health(True, position_ok, position_ok, True)
        vehicle.cache.health = Stamped(health, time.monotonic())
        kinds = _give_hold(vehicle, tmp_path / str(i), raises)
        assert ("handover_refused" in kinds) == (not raises), (mode, kinds)


class _Ignoring(_LinkDown):
    """An autopilot that ACKs LAND and stays where it is."""

    async def land(self) -> None:
        self.calls.append("land")


def test_a_handover_given_up_in_offboard_stops_mavsdks_stream(tmp_path: Path) -> None:
    """The vehicle back in OFFBOARD on MAVSDK's stream of our zero setpoint (safety/pilot.py,
    ``offboard_again``), and no LAND takes effect: after the last try the stream is stopped
    (HOLD), so the vehicle is not left in OFFBOARD with nothing steering it. (A LAND that fails
    falls back to HOLD at once: tests above.)"""
    vehicle = _Ignoring(True, time.monotonic())
    vehicle.cache.flight_mode = Stamped("OFFBOARD", time.monotonic())
    with _handover_to(vehicle, tmp_path / "flight") as h:

        async def go() -> None:
            t0 = time.monotonic()
            await h.give(SafetyAction.LAND, "test", t0)
            for i in range(1, 40):
                await h.resend("OFFBOARD", t0 + 0.5 * i)

        asyncio.run(go())
    assert vehicle.calls == ["velocity", "land"] * (1 + RESEND_MAX) + ["hold"], vehicle.calls


# -- preflight on a vehicle as real PX4 leaves it (docs/FACTS.md §7) ---------------------------


def test_px4s_default_offboard_loss_action_is_refused_before_arming(tmp_path: Path) -> None:
    """COM_OBL_RC_ACT 0 (Position) without RC is a blind descent over the water if the app
    dies: refused, nothing armed, the reason names the parameter and the safe values."""
    result, _, vehicle, _ = fly(tmp_path, params={})
    assert result.outcome == Outcome.REFUSED
    assert "COM_OBL_RC_ACT = 0" in result.reason and "5 (Hold)" in result.reason
    assert "arm" not in vehicle.commands and not vehicle.autopilot.armed


def test_fix_sets_the_recommended_failsafe_and_then_flies(tmp_path: Path) -> None:
    result, _, vehicle, logdir = fly(tmp_path, params={}, fix_params=True)
    assert vehicle.autopilot.params.get("COM_OBL_RC_ACT") == 5
    assert result.outcome == Outcome.LANDED, result.reason
    events = read_jsonl(logdir / "events.jsonl")
    assert any(e.get("kind") == "failsafe_fix" for e in events), events[:5]


def test_after_landing_the_vehicle_is_left_armable_for_the_next_flight(tmp_path: Path) -> None:
    """PX4 stays in OFFBOARD after a disarm there and cannot arm until the mode changes; the
    app switches it to HOLD after the landing, so the vehicle can arm again."""
    first, _, vehicle, _ = fly(tmp_path / "1")
    assert first.outcome == Outcome.LANDED, first.reason
    assert vehicle.autopilot.mode != FlightMode.OFFBOARD
    assert vehicle.autopilot.arm_refusal() is None


def test_a_vehicle_left_disarmed_in_offboard_is_switched_to_hold_before_arming(
    tmp_path: Path,
) -> None:
    world = build_world(load_scenario(None, {"boat.north_m": 3.0, "boat.east_m": 2.0}))
    table = ParamTable()
    table.apply_overrides(SAFE_PARAMS)
    vehicle = InProcessVehicle(world, table)
    vehicle.autopilot.mode = FlightMode.OFFBOARD  # as PX4 is after a landing in offboard
    result, _, _, logdir = fly(tmp_path, vehicle=vehicle)
    assert result.outcome == Outcome.LANDED, result.reason
    kinds = [e.get("kind") for e in read_jsonl(logdir / "events.jsonl")]
    assert "leave_offboard" in kinds
    assert vehicle.commands.index("hold") < vehicle.commands.index("arm")


# -- ArduCopter (docs/FACTS.md §7): arming after a landing, a refused arm -------------------------
ARDUPILOT = {"vehicle.autopilot": "ardupilot"}


def ardu_vehicle() -> InProcessVehicle:
    """The in-process ArduCopter with its GCS failsafe on (the preflight refuses 0)."""
    world = build_world(load_scenario(None, {"boat.north_m": 3.0, "boat.east_m": 2.0}))
    vehicle = InProcessVehicle(world, autopilot="ardupilot")
    vehicle.autopilot.params.set("FS_GCS_ENABLE", 1)
    return vehicle


@pytest.mark.parametrize("left_in", [CopterMode.LAND, CopterMode.RTL, CopterMode.BRAKE])
def test_arducopter_left_by_a_landing_in_any_mode_is_armed_through_guided(
    tmp_path: Path, left_in: CopterMode
) -> None:
    """After a LAND or RTL landing (every handover, every ArduCopter failsafe) MAVSDK's arm goes
    through BRAKE, where ArduCopter refuses; the app selects GUIDED first and flies."""
    vehicle = ardu_vehicle()
    vehicle.autopilot.mode = left_in
    asyncio.run(vehicle.clock.sleep(0.5))  # past the estimator's warm-up
    assert vehicle.autopilot.arm_refusal() == f"Arm: {left_in.name} mode not armable"
    result, world, _, logdir = fly(tmp_path, vehicle=vehicle, config=ARDUPILOT)
    assert result.outcome == Outcome.LANDED, result.reason
    assert classify(world) == "touchdown_deck"
    assert vehicle.commands.index("select GUIDED") < vehicle.commands.index("arm")
    moved = [e for e in read_jsonl(logdir / "events.jsonl") if e.get("kind") == "arming_mode"]
    assert [(e["frm"], e["to"]) for e in moved] == [(MAVSDK_NAMES[left_in], "OFFBOARD")]
    # our own landing leaves it in GUIDED (no BRAKE after it): the next flight arms as it is
    assert vehicle.autopilot.mode == CopterMode.GUIDED and not vehicle.autopilot.armed
    assert vehicle.autopilot.arm_refusal() is None


class _NoGuided(InProcessVehicle):
    """An ArduCopter that will not take GUIDED (as without a position estimate)."""

    async def prepare_to_arm(self) -> None:
        self.commands.append("select GUIDED")
        raise CommandFailed("select GUIDED: FAILED")


def test_a_copter_that_cannot_take_its_arming_mode_is_refused_before_arming(
    tmp_path: Path,
) -> None:
    """The preflight (``check`` and ``land`` alike) selects the mode the copter will arm in, so
    a copter that could not arm is refused there: exit 4, naming why, nothing armed."""
    world = build_world(load_scenario(None, {"boat.north_m": 3.0, "boat.east_m": 2.0}))
    vehicle = _NoGuided(world, autopilot="ardupilot")
    vehicle.autopilot.params.set("FS_GCS_ENABLE", 1)
    result, _, _, _ = fly(tmp_path, vehicle=vehicle, config=ARDUPILOT)
    assert result.outcome == Outcome.REFUSED, result.reason
    assert result.reason.startswith("cannot arm: select GUIDED: FAILED; nothing was armed")
    assert vehicle.commands == ["select GUIDED"] and not vehicle.autopilot.armed


def test_an_armed_copter_is_refused_and_its_mode_left_alone(tmp_path: Path) -> None:
    vehicle = ardu_vehicle()
    asyncio.run(vehicle.clock.sleep(0.5))
    vehicle.autopilot.mode = CopterMode.LOITER
    assert vehicle.autopilot.request_arm().ok
    result, _, _, _ = fly(tmp_path, vehicle=vehicle, config=ARDUPILOT)
    assert result.outcome == Outcome.REFUSED, result.reason
    assert "already armed" in result.reason
    assert vehicle.autopilot.mode == CopterMode.LOITER and "select GUIDED" not in vehicle.commands


class _ArmRefused(InProcessVehicle):
    """The autopilot says no to the arm itself (MAVSDK: ``FAILED``), as in BRAKE."""

    async def arm(self) -> None:
        self.commands.append("arm")
        raise CommandFailed("arm: FAILED; origin: arm()")


def test_a_refused_arm_is_a_refusal_with_nothing_armed_not_a_handover(tmp_path: Path) -> None:
    world = build_world(load_scenario(None, {"boat.north_m": 3.0, "boat.east_m": 2.0}))
    table = ParamTable()
    table.apply_overrides(SAFE_PARAMS)
    vehicle = _ArmRefused(world, table)
    result, _, _, logdir = fly(tmp_path, vehicle=vehicle)
    assert result.outcome == Outcome.REFUSED, result.reason
    assert result.reason.startswith("arming refused (arm: FAILED")
    assert "nothing was armed" in result.reason
    assert not vehicle.autopilot.armed
    kinds = [e.get("kind") for e in read_jsonl(logdir / "events.jsonl")]
    assert "safe_state" not in kinds and "handover" not in kinds
    assert vehicle.commands == ["arm"], "nothing after the refusal: no hold, no return"


class _Broken:
    """A controller that breaks after ``after`` calls, with ``error``."""

    name = "broken"

    def __init__(self, error: Exception, after: int = 20) -> None:
        self.error, self.after, self.calls = error, after, 0

    def reset(self) -> None:
        pass

    def act(self, detection: Any, height_m: float | None) -> Any:
        from flightapp.policy.interface import HorizontalVelocity

        self.calls += 1
        if self.calls > self.after:
            raise self.error
        return HorizontalVelocity(0.0, 0.0)


def test_an_exception_in_a_tick_ends_in_the_safe_state_not_a_crash(tmp_path: Path) -> None:
    result, world, vehicle, logdir = fly(tmp_path, controller=_Broken(TypeError("abc")))
    assert result.outcome == Outcome.ABORTED, result.reason
    assert "TypeError" in result.reason
    assert vehicle.autopilot.mode in (FlightMode.AUTO_RTL, FlightMode.AUTO_LAND)
    ticks = read_jsonl(logdir / "ticks.jsonl")
    assert any(t["rule"] == "fault" for t in ticks)
    assert classify(world) != "ditched"


def test_a_nan_from_the_model_reaches_the_nan_guard(tmp_path: Path) -> None:
    from flightapp.errors import ModelOutputError

    result, world, _, logdir = fly(
        tmp_path,
        controller=_Broken(ModelOutputError("output [nan nan]")),
        config={"mission.flight_timeout_s": 40.0},
    )
    ticks = read_jsonl(logdir / "ticks.jsonl")
    guarded = [t for t in ticks if t["rule"] == "nan_guard"]
    assert guarded and guarded[0]["action"] == "stop", "a NaN this tick: stop"
    assert any(t["action"] == "hold" for t in guarded), "repeated NaNs: hold"
    # The HOLD of a broken policy returns after give_up_hold_s (safety/guard.py), long before
    # the flight timer would (it used to hover until that timer: fault campaign nan_model).
    hold_t = next(t["t"] for t in guarded if t["action"] == "hold")
    back = next(t for t in guarded if t["action"] == "return")
    assert back["t"] - hold_t >= SafetyConfig().give_up_hold_s
    assert not any(t["rule"] == "timeout" for t in ticks)
    assert result.outcome == Outcome.ABORTED, result.reason
    assert classify(world) == "touchdown_pad"


class _Counting:
    """The flying controller, counting its resets."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.name, self.resets = inner, inner.name, 0

    def reset(self) -> None:
        self.resets += 1
        self.inner.reset()

    def act(self, detection: Any, height_m: float | None) -> Any:
        return self.inner.act(detection, height_m)


def test_the_controller_is_reset_when_each_landing_attempt_begins(tmp_path: Path) -> None:
    cfg = load_config(None, {"controller.kind": "p"})  # a Controller (``act``), not the tracker
    built, _, _ = build_parts(cfg)
    spy = _Counting(built)
    result, _, _, logdir = fly(tmp_path, controller=spy)
    assert result.outcome == Outcome.LANDED, result.reason
    events = read_jsonl(logdir / "events.jsonl")
    attempts = [e for e in events if e.get("kind") == "attempt"]
    assert attempts and spy.resets == len(attempts) == result.attempts
    assert not {"takeoff_watch", "search_datum"} & {e["kind"] for e in events}, "no estimator"


@pytest.mark.parametrize("speed_m_s", [0.0, 0.5, 1.0])
def test_the_tracker_lands_on_the_deck_of_a_static_and_a_moving_boat(
    tmp_path: Path, speed_m_s: float
) -> None:
    """``controller.kind: track``: the estimator's deck velocity fed forward. The P-controller
    at its shipped limits (0.25 m/s per axis) cannot keep up with a boat at 0.5 m/s. At 1 m/s
    the boat sails ~30 m during the landing: with the default 30 m fence and 2 m/s speed cap
    the fence stopped the vehicle and the boat left; with the fence and cap a moving boat
    needs (docs/SAFETY.md) it lands."""
    moving = {"safety.fence_radius_m": 120.0, "safety.max_horizontal_speed_m_s": 5.0}
    result, world, _, logdir = fly(
        tmp_path,
        scenario={"boat.motion": "straight", "boat.speed_m_s": speed_m_s},
        config={"controller.kind": "track", **(moving if speed_m_s >= 1.0 else {})},
    )
    assert result.outcome == Outcome.LANDED, result.reason
    assert classify(world) == "touchdown_deck"
    assert world.touchdowns[-1].error_m < 0.6
    ticks = read_jsonl(logdir / "ticks.jsonl")
    moving = [t for t in ticks if t["phase"] == "track" and t["setpoint"]]
    estimates = [t["est"] for t in moving if t["est"] is not None]
    assert len(estimates) > len(moving) / 2, "the filter's estimate is logged per tick"
    assert {"ne", "v_ne", "sigma_m", "sigma_v", "innov", "nis", "lost"} <= set(estimates[-1])
    assert math.hypot(*estimates[-1]["v_ne"]) == pytest.approx(speed_m_s, abs=0.4)
    if speed_m_s > 0:
        fast = [t for t in moving if math.hypot(t["setpoint"][0], t["setpoint"][1]) > 0.4]
        assert fast, "the vehicle rode along with the boat (feed-forward)"


def test_a_boat_seen_in_the_climb_is_searched_for_where_it_sailed(tmp_path: Path) -> None:
    """A boat at 2 m/s sails ~11 m during the 5.6 s take-off, out of the view. With ``track``
    the estimator follows it in the climb (only from 3 m up: lower, the take-off pad looks like
    a deck), the search starts around where it went, drifting with it, and the vehicle lands
    on it. Before (no take-off watch, the search around home) this flight gave up (2026-12-23).
    The pixel controllers have no estimator: nothing is watched (the resets test below)."""
    heights: list[float] = []
    feed = TargetTracker.on_detection

    def spy(self: TargetTracker, det: Any, t: float, h: float | None = None) -> Any:
        heights.append(math.nan if h is None else h)
        return feed(self, det, t, h)

    moving = {"safety.fence_radius_m": 120.0, "safety.max_horizontal_speed_m_s": 5.0}
    scenario = {"boat.motion": "straight", "boat.speed_m_s": 2.0, "boat.heading_deg": 270.0}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(TargetTracker, "on_detection", spy)
        result, world, _, logdir = fly(
            tmp_path / "track", scenario=scenario, config={"controller.kind": "track", **moving}
        )
    assert result.outcome == Outcome.LANDED, result.reason
    assert classify(world) == "touchdown_deck"
    events = read_jsonl(logdir / "events.jsonl")
    (watch,) = [e for e in events if e["kind"] == "takeoff_watch"]
    assert watch["detections_used"] >= 10
    assert min(heights[: watch["detections_used"]]) >= WATCH_MIN_HEIGHT_M
    datum = next(e for e in events if e["kind"] == "search_datum")
    assert datum["after"] == "take-off"
    assert datum["v_ne"][1] < -0.3, "the datum drifts west with the boat"


class _Feeds(_Counting):
    """...and recording what each call was given."""

    def __init__(self, inner: Any) -> None:
        super().__init__(inner)
        self.given: list[Any] = []

    def act(self, detection: Any, height_m: float | None) -> Any:
        self.given.append(detection)
        return self.inner.act(detection, height_m)


def test_each_detection_reaches_the_controller_once_as_in_training(tmp_path: Path) -> None:
    """Training gives the policy one detection per step; the mission used to give it the same
    detection on every tick while it was fresh (so it never saw a dropout)."""
    cfg = load_config(None, {"controller.kind": "p"})  # a Controller (``act``), not the tracker
    built, _, _ = build_parts(cfg)
    spy = _Feeds(built)
    result, _, _, _ = fly(tmp_path, controller=spy)
    assert result.outcome == Outcome.LANDED, result.reason
    given = [d for d in spy.given if d is not None]
    assert len({id(d) for d in given}) == len(given), "no detection given twice"
    assert None in spy.given, "ticks without a new frame are dropouts for the controller"


def test_a_frozen_camera_with_fresh_stamps_is_not_flown_on(tmp_path: Path) -> None:
    """A camera (or relay) repeating its last image under new sequence numbers and stamps: the
    mission counts the camera's age from the last frame that changed, so the supervisor's
    camera rule climbs instead of descending on a picture of the past."""
    freeze_at_s = 9.0

    def during(vehicle: InProcessVehicle, camera: InProcessCamera, mission: Mission) -> None:
        render = camera._renderer.render
        frozen: list[Any] = []

        def maybe_frozen(inputs: Any) -> Any:
            if vehicle.world.t_s < freeze_at_s:
                return render(inputs)
            if not frozen:
                frozen.append(render(inputs))
            return frozen[0]

        camera._renderer.render = maybe_frozen  # type: ignore[method-assign]

    _, world, _, logdir = fly(tmp_path, during=during, config={"mission.flight_timeout_s": 60.0})
    ticks = read_jsonl(logdir / "ticks.jsonl")
    late = [t for t in ticks if t["t"] > freeze_at_s + 3.0 and t["setpoint"]]
    assert late and all(t["setpoint"][2] <= 0.0 for t in late), "no descent on a frozen image"
    assert any(t["rule"] == "camera" for t in ticks), "the camera rule saw the freeze"
    events = read_jsonl(logdir / "events.jsonl")
    assert any("frozen" in str(e.get("text", "")) for e in events)
    assert classify(world) != "ditched"


class _JumpsNearTheDeck:
    """The detector, except that below ``below_m`` (true height) it answers on every frame
    with its last answer from above moved 250 px to the side: the learned detector's run of
    false answers at 1 m, where the deck fills the frame (docs/SAFETY.md, "The final descent's
    jump gate")."""

    def __init__(self, inner: Any, vehicle: InProcessVehicle, below_m: float = 1.2) -> None:
        self.inner, self.vehicle, self.below_m = inner, vehicle, below_m
        self.moved = 0
        self._last: Any = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def detect(self, image: Any) -> Any:
        det = self.inner.detect(image)
        if self.vehicle.world.height_above_surface_m() > self.below_m:
            self._last = det or self._last
            return det
        if self._last is None:
            return None
        self.moved += 1
        return dataclasses.replace(self._last, dx_px=self._last.dx_px + 250.0)


@pytest.mark.parametrize(("limit_m", "gated"), [(0.3, True), (1000.0, False)])
def test_a_false_jump_in_the_final_descent_is_not_flown(
    tmp_path: Path, limit_m: float, gated: bool
) -> None:
    """With the gate (0.3 m, the default) the run of false answers is rejected and the vehicle
    lands on the deck's centre; without it (a limit no jump reaches) it is flown off-centre."""
    wraps: list[_JumpsNearTheDeck] = []

    def wrap(det: Any, vehicle: InProcessVehicle) -> _JumpsNearTheDeck:
        wraps.append(_JumpsNearTheDeck(det, vehicle))
        return wraps[-1]

    config = {"controller.kind": "p", "safety.final_jump_max_m": limit_m}
    result, world, _, log_dir = fly(tmp_path, config=config, detector_wrap=wrap)
    assert wraps[0].moved > 10, "no run of false answers below 1.2 m"
    td = world.touchdowns[-1]
    events = list(read_jsonl(log_dir / "events.jsonl"))
    rejected = [e for e in events if e["kind"] == "detection_rejected"]
    if gated:
        assert result.outcome == Outcome.LANDED, result.reason
        assert td.on_deck and td.error_m < 0.15, td
        assert rejected and all(e["jump_m"] > 0.3 for e in rejected)
    else:
        assert not rejected
        assert td.error_m > 0.2, td


class _LosesPositionBelow:
    """The detector, except that the first frame below ``below_m`` (true height) also takes
    the vehicle's position estimate away for ``for_s`` (the stub's fault)."""

    def __init__(self, inner: Any, vehicle: InProcessVehicle, below_m: float, for_s: float):
        self.inner, self.vehicle, self.below_m, self.for_s = inner, vehicle, below_m, for_s
        self.lost_at_s: float | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def detect(self, image: Any) -> Any:
        world = self.vehicle.world
        if self.lost_at_s is None and world.height_above_surface_m() < self.below_m:
            self.lost_at_s = world.t_s
            self.vehicle.autopilot.lose_position(self.for_s)
        return self.inner.detect(image)


def test_arducopters_announced_ekf_failsafe_is_the_autopilots_not_a_pilots(
    tmp_path: Path,
) -> None:
    """ArduCopter's EKF failsafe ("EKF Failsafe: changed to LAND Mode", docs/FACTS.md §7) in
    the descent: taken for the autopilot's handover (before, its LAND was released as a
    pilot's), and nothing of ours takes the vehicle off the deck it lands on."""
    wraps: list[_LosesPositionBelow] = []

    def wrap(det: Any, vehicle: InProcessVehicle) -> _LosesPositionBelow:
        wraps.append(_LosesPositionBelow(det, vehicle, below_m=4.0, for_s=3.0))
        return wraps[-1]

    result, world, vehicle, logdir = fly(
        tmp_path, vehicle=ardu_vehicle(), config=ARDUPILOT, detector_wrap=wrap
    )
    assert wraps and wraps[0].lost_at_s is not None
    assert "pilot override" not in result.reason, result.reason
    events = read_jsonl(logdir / "events.jsonl")
    handovers = [e for e in events if e.get("kind") == "handover"]
    assert handovers and "the autopilot's failsafe (announced" in handovers[0]["reason"], events
    assert classify(world) != "ditched"
    assert not vehicle.autopilot.armed
