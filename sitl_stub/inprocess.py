"""The stub without MAVLink: the same world, autopilot and renderer in the caller's process, on a
virtual clock, so the mission can be flown in tests much faster than real time.

``InProcessVehicle`` offers what ``flightapp.vehicle.MavsdkVehicle`` offers (the mission's
``VehicleLike``) and fills the same ``TelemetryCache``; ``autopilot="ardupilot"`` puts the
ArduCopter flavour behind it, reached the way MAVSDK 4.1 reaches ArduPilot (docs/FACTS.md §2:
``arm()`` from LAND/RTL/AUTO goes through BRAKE, ``takeoff()`` selects GUIDED, ``hold()`` and
``stop_offboard()`` are BRAKE, offboard is GUIDED, named OFFBOARD). ``InProcessCamera`` serves
rendered frames stamped with the virtual clock; ``VirtualClock.sleep`` advances the world
instead of waiting. The MAVLink contract itself is tested separately against the real process.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import math
from collections.abc import Callable

import numpy as np

from flightapp.errors import CommandFailed, WaitTimeout
from flightapp.safety.types import VelocitySetpoint
from flightapp.telemetry import Attitude, Battery, Health, PositionNed, Stamped, TelemetryCache
from flightapp.vision.frames import Frame
from sitl_stub.arducopter import ArduCopter
from sitl_stub.autopilot import Autopilot, Verdict
from sitl_stub.copter_modes import MAVSDK_NAMES, CopterMode
from sitl_stub.flightcontroller import make_params
from sitl_stub.guidance import OffboardTarget
from sitl_stub.inprocess_precland import PrecisionLandingMixin
from sitl_stub.modes import FlightMode
from sitl_stub.params import ParamTable
from sitl_stub.render import Renderer, RenderParams, frame_inputs, ground_truth
from sitl_stub.scenario import AutopilotKind
from sitl_stub.world import World

SIM_DT_S = 0.01
MAVSDK_MODE_NAMES = {
    FlightMode.AUTO_LOITER: "HOLD",
    FlightMode.AUTO_LAND: "LAND",
    FlightMode.AUTO_RTL: "RETURN_TO_LAUNCH",
    FlightMode.AUTO_TAKEOFF: "TAKEOFF",
    FlightMode.AUTO_READY: "READY",
    FlightMode.AUTO_MISSION: "MISSION",
    FlightMode.AUTO_PRECLAND: "UNKNOWN",  # MAVSDK 4.1.0 has no name for it (docs/FACTS.md §10)
}
LANDED_NAMES = {0: "UNKNOWN", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKING_OFF", 4: "LANDING"}
APP_SYSID, MAV_TYPE_ONBOARD_CONTROLLER = 1, 18
"""The app's heartbeat as the autopilot hears it (a companion with system id 1)."""
BRAKE_FIRST = frozenset({CopterMode.LAND, CopterMode.RTL, CopterMode.AUTO})
"""MAVSDK 4.1's arm() on ArduPilot switches to BRAKE first from these (docs/FACTS.md §2)."""
FAILSAFE_PARAMS = {
    AutopilotKind.PX4: ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RCL_EXCEPT", "NAV_DLL_ACT"),
    AutopilotKind.ARDUPILOT: ("FS_GCS_ENABLE", "GUID_TIMEOUT"),
}


class VirtualClock:
    """Time that moves only when every task is asleep on it: sleeping steps the world."""

    def __init__(self, step: Callable[[float], None], t0_s: float = 0.0) -> None:
        self._t = self._world_t = t0_s
        self._step = step
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []
        self._ids = itertools.count()
        self._driver: asyncio.Task[None] | None = None

    def now(self) -> float:
        return self._t

    async def sleep(self, seconds: float) -> None:
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (self._t + max(0.0, seconds), next(self._ids), fut))
        if self._driver is None or self._driver.done():
            self._driver = asyncio.create_task(self._drive())
        await fut

    async def _drive(self) -> None:
        while self._sleepers:
            await asyncio.sleep(0.0005)  # let tasks and worker threads reach their next sleep
            wake, _, fut = heapq.heappop(self._sleepers)
            # The world steps on its own grid: a sleep that ends between two steps moves the
            # clock but not the world, and the next sleep steps from where the world is (the
            # world is never more than one step behind the clock, however short the sleeps).
            while self._world_t + SIM_DT_S <= wake + 1e-9:
                self._world_t += SIM_DT_S
                self._t = max(self._t, self._world_t)  # the step's state is of this instant
                self._step(SIM_DT_S)
            self._t = max(self._t, wake)
            if not fut.done():
                fut.set_result(None)


class InProcessVehicle(PrecisionLandingMixin):
    """The stub's autopilot (PX4-like, or ArduCopter with ``autopilot="ardupilot"``) on the
    shared world, behind the mission's vehicle API."""

    def __init__(
        self,
        world: World,
        params: ParamTable | None = None,
        warmup_s: float = 0.2,
        autopilot: AutopilotKind | str = AutopilotKind.PX4,
    ) -> None:
        self.world = world
        self.kind = AutopilotKind(autopilot)
        table = params or make_params(self.kind)
        self.autopilot: Autopilot | ArduCopter
        if self.kind == AutopilotKind.ARDUPILOT:
            self.autopilot = ArduCopter(world, table, warmup_s=warmup_s)
        else:
            self.autopilot = Autopilot(world, table, warmup_s=warmup_s)
        self.cache = TelemetryCache()
        self.clock = VirtualClock(self.step)
        self.camera: InProcessCamera | None = None
        self.commands: list[str] = []
        self.landing_targets: list[float] = []
        """When (sim time) each LANDING_TARGET reached the autopilot (``landing_target``)."""

    def step(self, dt_s: float) -> None:
        self.autopilot.on_heartbeat(APP_SYSID, MAV_TYPE_ONBOARD_CONTROLLER)
        self.autopilot.step(dt_s)
        for ev in self.autopilot.take_events():  # as MAVSDK's status_text: "TYPE: text"
            self.cache.status_texts.append(Stamped(f"{ev.severity.name}: {ev.text}", ev.t_s))
        self._fill_cache()
        if self.camera is not None:
            self.camera.on_tick(self.world)

    def _fill_cache(self) -> None:
        # Stamped with the world's time, as the camera's frames are: the instant this state is
        # of (the clock may be up to a step ahead after a sleep that ended between steps).
        ap, w, c = self.autopilot, self.world, self.cache
        t = w.t_s
        v = w.vehicle
        home = ap.home_ned_m
        pos = v.pos_m - home
        c.position = Stamped(PositionNed(*map(float, pos), *map(float, v.vel_m_s)), t)
        c.relative_alt_m = Stamped(ap.relative_altitude_m(), t)
        c.rangefinder_m = Stamped(w.height_above_surface_m(), t)
        c.attitude = Stamped(
            Attitude(*np.degrees([float(v.roll_rad), float(v.pitch_rad), float(v.yaw_rad)])), t
        )
        c.landed_state = Stamped(LANDED_NAMES[int(ap.landed_state())], t)
        c.in_air = Stamped(c.landed_state.value != "ON_GROUND", t)  # as MAVSDK derives it
        c.armed = Stamped(ap.armed, t)
        c.flight_mode = Stamped(self._mode_name(), t)
        ok = ap.position_ok()
        c.health = Stamped(Health(ap.prearm_ok() or ap.armed, ok, ok, True), t)
        c.battery = Stamped(Battery(float(v.battery_frac), None), t)
        c.connected = Stamped(True, t)

    def _mode_name(self) -> str:
        """The name MAVSDK gives the mode (docs/FACTS.md §3)."""
        ap = self.autopilot
        if isinstance(ap, ArduCopter):
            return MAVSDK_NAMES.get(ap.mode, ap.mode.name)
        return MAVSDK_MODE_NAMES.get(ap.mode, ap.mode.name)

    def _check(self, what: str, verdict: Verdict) -> None:
        self.commands.append(what)
        if not verdict.ok:
            raise CommandFailed(f"{what}: COMMAND_DENIED ({verdict.reason})")

    async def prepare_to_arm(self) -> None:
        """As ``flightapp.vehicle.MavsdkVehicle`` does it: ArduCopter to GUIDED before arming
        (its own DO_SET_MODE: MAVSDK's arm() would go through BRAKE, docs/FACTS.md §7)."""
        ap = self.autopilot
        if isinstance(ap, ArduCopter) and ap.mode != CopterMode.GUIDED and not ap.armed:
            self._check("select GUIDED", ap.request_mode(CopterMode.GUIDED))
            await self.wait_until(
                "GUIDED", lambda c: bool(c.flight_mode and c.flight_mode.value == "OFFBOARD"), 3.0
            )

    async def arm(self) -> None:
        ap = self.autopilot
        if isinstance(ap, ArduCopter) and ap.mode in BRAKE_FIRST:
            self._check("arm", ap.request_mode(CopterMode.BRAKE))
        self._check("arm", ap.request_arm())

    async def disarm(self) -> None:
        self._check("disarm", self.autopilot.request_disarm())

    async def takeoff(self, altitude_m: float) -> None:
        ap = self.autopilot
        if isinstance(ap, ArduCopter):  # MAVSDK: GUIDED first, then NAV_TAKEOFF p7 (§2)
            self._check("takeoff", ap.request_mode(CopterMode.GUIDED))
            self._check("takeoff", ap.request_takeoff(altitude_m))
            return
        ap.params.set("MIS_TAKEOFF_ALT", altitude_m)
        self._check("takeoff", ap.request_takeoff())

    async def hold(self) -> None:
        ap = self.autopilot
        if isinstance(ap, ArduCopter):
            self._check("hold", ap.request_mode(CopterMode.BRAKE))
        else:
            self._check("hold", ap.request_mode(FlightMode.AUTO_LOITER))

    async def return_to_launch(self) -> None:
        ap = self.autopilot
        if isinstance(ap, ArduCopter):
            self._check("return to launch", ap.request_mode(CopterMode.RTL))
        else:
            self._check("return to launch", ap.request_mode(FlightMode.AUTO_RTL))

    async def land(self) -> None:
        self._check("land", self.autopilot.request_land())

    async def send_velocity(self, sp: VelocitySetpoint) -> None:
        if not sp.is_finite():
            raise ValueError(f"refusing a non-finite velocity setpoint {sp}")
        yaw = None if sp.yaw_deg is None else math.radians(sp.yaw_deg)
        self.autopilot.offboard_setpoint(
            OffboardTarget(
                None, (sp.north_m_s, sp.east_m_s, sp.down_m_s), yaw, None, body_frame=False
            )
        )

    async def start_offboard(self) -> None:
        await self.send_velocity(VelocitySetpoint.zero())
        await self.clock.sleep(0.1)
        ap = self.autopilot
        if isinstance(ap, ArduCopter):
            self._check("start offboard", ap.request_mode(CopterMode.GUIDED))
            await self.send_velocity(VelocitySetpoint.zero())  # MAVSDK keeps streaming it
        else:
            self._check("start offboard", ap.request_mode(FlightMode.OFFBOARD))
        await self.wait_until(
            "offboard mode",
            lambda c: bool(c.flight_mode and c.flight_mode.value == "OFFBOARD"),
            3.0,
        )

    async def stop_offboard(self) -> None:
        await self.hold()

    async def autopilot_ids(self) -> list[int]:
        return [1]

    async def set_param_int(self, name: str, value: int) -> None:
        self.commands.append(f"set {name}")
        self.autopilot.params.set(name, value)

    async def read_failsafe_params(self) -> dict[str, float | int | None]:
        p = self.autopilot.params
        return {n: p.get(n) for n in FAILSAFE_PARAMS[self.kind]}

    async def wait_until(
        self,
        what: str,
        check: Callable[[TelemetryCache], bool],
        timeout_s: float,
        period_s: float = 0.02,
    ) -> None:
        deadline = self.clock.now() + timeout_s
        while not check(self.cache):
            if self.clock.now() >= deadline:
                raise WaitTimeout(f"{what}: not within {timeout_s:g} s")
            await self.clock.sleep(period_s)


class InProcessCamera:
    """Frames rendered from the world at ``fps`` of virtual time, with ground truth."""

    def __init__(
        self,
        vehicle: InProcessVehicle,
        fps: float = 15.0,
        seed: int = 0,
        params: RenderParams | None = None,
    ) -> None:
        w = vehicle.world
        self._renderer = Renderer(w.params.camera, w.params.boat, params or RenderParams(), seed)
        self._period_s, self._next_s, self._seq = 1.0 / fps, 0.0, 0
        self._latest: Frame | None = None
        self.blackout_until_s = -1.0
        vehicle.camera = self

    def on_tick(self, world: World) -> None:
        if world.t_s + 1e-9 < self._next_s or world.t_s < self.blackout_until_s:
            return
        self._next_s = world.t_s + self._period_s
        inputs = frame_inputs(world)
        image = self._renderer.render(inputs)
        truth = ground_truth(world.params.camera, world.params.boat, inputs)
        self._latest = Frame(
            image,
            self._seq,
            world.t_s,
            {"dx": truth.dx_px, "dy": truth.dy_px, "in_view": truth.in_view},
            world.t_s,
        )
        self._seq += 1

    def latest(self) -> Frame | None:
        return self._latest
