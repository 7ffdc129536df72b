"""The one simulation world: vehicle, boat, waves, wind, surfaces and the touchdown record.

Both the MAVLink stub and the training/evaluation environment step this world; there is no second
copy of the physics. The pure step functions live in ``vehicle``, ``boat`` and ``wind``; this
module composes them, resolves contact with the three surfaces (the launch pad at home, the boat,
the water) and keeps the ground truth that tests and evaluation score against.

Contact, as a state machine per step::

        AIR --(feet reach pad)----> PAD   --(climb command, motors on)--> AIR
        AIR --(feet reach boat)---> BOAT  --(climb command, motors on)--> AIR
        AIR --(feet reach water)--> WATER (final: a ditching; motors stop)

Heights are metres up from the mean water level; the vehicle position is its lowest point (feet).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from sitl_stub import boat as boat_mod
from sitl_stub import wind as wind_mod
from sitl_stub.boat import BoatParams, BoatPose, BoatState
from sitl_stub.camera_model import CameraParams, CameraPose, camera_pose
from sitl_stub.vehicle import VehicleParams, VehicleState, hold_on_surface, step_vehicle
from sitl_stub.wind import WindParams, WindState

FloatArray = NDArray[np.float64]

LIFTOFF_CLIMB_M_S = 0.2
"""A climb command faster than this lifts a resting vehicle off its surface."""


class Contact(enum.StrEnum):
    AIR = "air"
    PAD = "pad"
    BOAT = "boat"
    WATER = "water"


@dataclass(frozen=True)
class PadParams:
    """The launch pad at home (a pier or a mother ship's deck): solid, square, out of the water."""

    north_m: float = 0.0
    east_m: float = 0.0
    height_m: float = 1.0
    size_m: float = 2.0


@dataclass(frozen=True)
class WorldParams:
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    boat: BoatParams = field(default_factory=BoatParams)
    wind: WindParams = field(default_factory=WindParams)
    camera: CameraParams = field(default_factory=CameraParams)
    pad: PadParams = field(default_factory=PadParams)
    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_m: float = 488.0
    """Geodetic origin of the local NED frame (mean water level below it)."""
    seed: int = 0


@dataclass(frozen=True)
class Touchdown:
    t_s: float
    surface: Contact
    deck_x_m: float
    """Boat-frame position of the feet at touchdown (x fwd, y stbd), from the deck centre."""
    deck_y_m: float
    on_deck: bool
    impact_speed_m_s: float
    """Vertical speed relative to the surface at contact."""
    deck_tilt_deg: float

    @property
    def error_m(self) -> float:
        return float(np.hypot(self.deck_x_m, self.deck_y_m))


@dataclass
class TrackPoint:
    t_s: float
    vehicle_ned_m: tuple[float, float, float]
    boat_ne_m: tuple[float, float]
    boat_heading_deg: float


class World:
    """Stateful shell over the pure step functions: one world, one seed, one clock."""

    def __init__(
        self,
        params: WorldParams,
        vehicle: VehicleState,
        boat: BoatState,
        track_period_s: float = 0.1,
    ) -> None:
        self.params = params
        self.rng = np.random.default_rng(params.seed)
        self.waves = boat_mod.make_wave_motion(params.boat.sea_state, self.rng)
        self.t_s = 0.0
        self.vehicle = vehicle
        self.boat = boat
        self.wind: WindState = wind_mod.initial_wind()
        self.contact = self._initial_contact()
        self.touchdowns: list[Touchdown] = []
        self.ditched = False
        self.max_tilt_rad = 0.0
        self.track: list[TrackPoint] = []
        self._track_period_s = track_period_s
        self._next_track_s = 0.0
        self._contact_offset: FloatArray | None = None
        self._turn: tuple[float, float, float] | None = None
        """A helmsman's turn (``turn_boat``): its rate, its end (world time), the rate before."""
        self._record_track()

    # -- queries ---------------------------------------------------------------------------
    def boat_pose(self) -> BoatPose:
        return boat_mod.boat_pose(self.boat, self.waves, self.t_s)

    def camera_pose(self) -> CameraPose:
        v = self.vehicle
        return camera_pose(v.pos_m, float(v.roll_rad), float(v.pitch_rad), float(v.yaw_rad))

    def wind_velocity(self) -> FloatArray:
        return wind_mod.wind_velocity(self.params.wind, self.wind)

    def altitude_m(self) -> float:
        """Height of the feet above the mean water level."""
        return float(-self.vehicle.pos_m[2])

    def surface_below(self) -> tuple[Contact, float]:
        """What is under the vehicle and its height (m above mean water level)."""
        n, e = float(self.vehicle.pos_m[0]), float(self.vehicle.pos_m[1])
        pad = self.params.pad
        if abs(n - pad.north_m) <= pad.size_m / 2 and abs(e - pad.east_m) <= pad.size_m / 2:
            return Contact.PAD, pad.height_m
        pose = self.boat_pose()
        x, y = (float(c) for c in boat_mod.ned_to_boat(pose, n, e))
        bp = self.params.boat
        if boat_mod.on_hull(bp, x, y):
            h = boat_mod.deck_height_at(bp, pose, x, y)
            cab = boat_mod.cabin_outline(bp)
            if cab[0, 0] <= x <= cab[1, 0] and abs(y) <= bp.cabin_width_m / 2:
                h += bp.cabin_height_m
            return Contact.BOAT, h
        return Contact.WATER, self.water_height_m(pose)

    def water_height_m(self, pose: BoatPose | None = None) -> float:
        """The water's height (m above mean water level): the boat's heave, since the boat floats
        on it. One level for all the water, no wave shape; it keeps the deck ``deck_height_m``
        above the water beside the hull in any sea state. With flat water the stub's deck sank
        below the water in sea state 5 (heave amplitude 1 m against a 0.8 m freeboard), and a
        rangefinder saw the deck fall smoothly into the water (flightapp/deck_check.py)."""
        return float((pose or self.boat_pose()).heave_m)

    def height_above_surface_m(self) -> float:
        """What a downward rangefinder reads (ignoring tilt)."""
        return self.altitude_m() - self.surface_below()[1]

    # -- stepping ----------------------------------------------------------------------------
    def step(
        self, dt_s: float, vel_cmd_ned_m_s: FloatArray, yaw_cmd_rad: float | None, motors_on: bool
    ) -> None:
        """Advance the world by ``dt_s`` with the vehicle's controller following a velocity."""
        p = self.params
        boat_params = p.boat
        if self._turn is not None:
            rate, until_s, before = self._turn
            if self.t_s >= until_s - 1e-9:
                rate, self._turn = before, None
            else:  # the helmsman's rate, whatever the motion: no wander, no circle's own rate
                boat_params = replace(p.boat, motion=boat_mod.BoatMotion.STRAIGHT)
            self.boat = replace(self.boat, turn_rate_rad_s=rate)
        self.boat = boat_mod.step_boat(boat_params, self.boat, dt_s, self.rng, self.t_s)
        self.wind = wind_mod.step_wind(p.wind, self.wind, dt_s, self.rng)
        self.t_s += dt_s
        cmd = np.asarray(vel_cmd_ned_m_s, dtype=np.float64)
        if self.contact == Contact.WATER:
            motors_on = False
        resting = self.contact in (Contact.PAD, Contact.BOAT)
        if resting and not (motors_on and cmd[2] < -LIFTOFF_CLIMB_M_S):
            self._ride_surface()
        else:
            if resting:
                self.contact = Contact.AIR
            if self.contact == Contact.AIR:
                self.vehicle = step_vehicle(
                    p.vehicle,
                    self.vehicle,
                    cmd,
                    yaw_cmd_rad,
                    self.wind_velocity(),
                    dt_s,
                    motors_on=motors_on,
                )
                self._resolve_contact()
            elif self.contact == Contact.WATER:  # a ditched vehicle floats on the heaving water
                h = self.water_height_m()
                self.vehicle = hold_on_surface(self.vehicle, self._feet_at(h), np.zeros(3))
        tilt = float(np.arccos(np.cos(self.vehicle.roll_rad) * np.cos(self.vehicle.pitch_rad)))
        self.max_tilt_rad = max(self.max_tilt_rad, tilt)
        if self.t_s + 1e-9 >= self._next_track_s:
            self._record_track()

    def _initial_contact(self) -> Contact:
        surface, h = self.surface_below()
        if self.altitude_m() <= h + 1e-6:
            self.vehicle = hold_on_surface(self.vehicle, self._feet_at(h), np.zeros(3))
            return surface
        return Contact.AIR

    def _feet_at(self, height_m: float) -> FloatArray:
        return np.array([self.vehicle.pos_m[0], self.vehicle.pos_m[1], -height_m])

    def _resolve_contact(self) -> None:
        surface, h = self.surface_below()
        if self.altitude_m() > h:
            return
        pose = self.boat_pose()
        surface_vel = pose.vel_ned_m_s if surface == Contact.BOAT else np.zeros(3)
        impact = float(self.vehicle.vel_m_s[2] - surface_vel[2])
        x, y = (float(c) for c in boat_mod.ned_to_boat(pose, *self.vehicle.pos_m[:2]))
        tilt = float(np.rad2deg(np.hypot(pose.roll_rad, pose.pitch_rad)))
        on_deck = surface == Contact.BOAT and boat_mod.on_deck(self.params.boat, x, y)
        self.touchdowns.append(Touchdown(self.t_s, surface, x, y, on_deck, impact, tilt))
        self.contact = surface
        if surface == Contact.WATER:
            self.ditched = True
            self.vehicle = hold_on_surface(self.vehicle, self._feet_at(h), np.zeros(3))
            return
        self.vehicle = hold_on_surface(self.vehicle, self._feet_at(h), surface_vel)
        self._contact_offset = np.array([x, y]) if surface == Contact.BOAT else None

    def _ride_surface(self) -> None:
        """A resting vehicle stays where it touched down on the (moving, heaving) surface."""
        vel = np.zeros(3)
        if self.contact == Contact.BOAT and self._contact_offset is not None:
            pose = self.boat_pose()
            ne = boat_mod.boat_to_ned(pose, self._contact_offset, 0.0)
            self.vehicle = replace(
                self.vehicle, pos_m=np.array([ne[0], ne[1], self.vehicle.pos_m[2]])
            )
            vel = pose.vel_ned_m_s
        _, h = self.surface_below()
        self.vehicle = hold_on_surface(self.vehicle, self._feet_at(h), vel)

    def _record_track(self) -> None:
        v = self.vehicle.pos_m
        self.track.append(
            TrackPoint(
                round(self.t_s, 3),
                (float(v[0]), float(v[1]), float(v[2])),
                (self.boat.north_m, self.boat.east_m),
                float(np.rad2deg(self.boat.heading_rad)),
            )
        )
        self._next_track_s = self.t_s + self._track_period_s

    # -- camera ------------------------------------------------------------------------------
    @property
    def camera(self) -> CameraParams:
        return self.params.camera

    def inject_gust(self, north_m_s: float, east_m_s: float) -> None:
        self.wind = wind_mod.inject_gust(self.wind, north_m_s, east_m_s)

    def turn_boat(self, rate_rad_s: float, duration_s: float) -> None:
        """The helmsman turns at ``rate_rad_s`` (clockwise positive) for ``duration_s`` of world
        time, at the boat's speed (a speed profile goes on; a static boat turns where it lies),
        whatever its motion; then the boat's own turn rate comes back: straight on for a
        straight course, the circle's rate for a circling boat, and for a wandering one the
        rate it had before the turn, from which it wanders on. A turn during a turn replaces
        it."""
        before = self._turn[2] if self._turn is not None else self.boat.turn_rate_rad_s
        self._turn = (float(rate_rad_s), self.t_s + float(duration_s), before)
