"""Scenario files for the stub: the world, the initial state, autopilot parameters and faults.

A scenario is YAML validated by pydantic; unknown keys are errors, and every error names the key,
the bad value and what was expected. Command-line options override the file. Example::

    seed: 7
    boat: {north_m: 4.0, east_m: -2.0, heading_deg: 30, motion: straight, speed_m_s: 0.5}
    # or a boat that changes speed: from t = 10 s it aims at 3 m/s, from 30 s at 1 m/s
    # boat: {motion: straight, speed_m_s: 0.5, speed_profile: [[10, 3], [30, 1]], accel_m_s2: 0.3}
    sea: {state: 2}
    wind: {speed_m_s: 3.0, from_deg: 270, gust_sigma_m_s: 0.5}
    camera: {fps: 30, hfov_deg: 90}
    appearance: {randomise: true, family: rib}   # domain randomisation of the picture
    params: {MIS_TAKEOFF_ALT: 8.0, COM_OF_LOSS_T: 1.0}
    autopilot: px4                               # or ardupilot (ArduCopter's modes, params)
    faults:
      - {at_s: 40, kind: camera_blackout, duration_s: 3}
"""

from __future__ import annotations

import enum
import math
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from flightapp.defaults import CAMERA_HEIGHT_PX, CAMERA_HFOV_DEG, CAMERA_WIDTH_PX
from flightapp.yamlconfig import load_model
from sitl_stub.boat import BoatMotion, BoatParams, BoatState, initial_boat
from sitl_stub.camera_model import CameraParams
from sitl_stub.copter_modes import CopterMode
from sitl_stub.modes import FlightMode
from sitl_stub.render_appearance import (
    HULL_COLOURS,
    PAINTS,
    WATER_COLOURS,
    Appearance,
    Family,
    sample_appearance,
)
from sitl_stub.vehicle import VehicleParams, VehicleState, initial_vehicle
from sitl_stub.wind import WindParams
from sitl_stub.world import PadParams, World, WorldParams

NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Pos = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AutopilotKind(enum.StrEnum):
    """Which autopilot the stub speaks as (``--autopilot``, the scenario's ``autopilot``)."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


def check_pilot_mode(kind: AutopilotKind, name: str) -> None:
    """A PILOT_MODE fault's mode must name a mode of that autopilot (ValueError naming them)."""
    if kind == AutopilotKind.ARDUPILOT:
        CopterMode.from_name(name)
    else:
        FlightMode.from_name(name)


MAX_TURN_DEG_S = 30.0
"""The sharpest turn a boat's scenario or a ``boat_turn`` fault may ask for."""


class FaultKind(enum.StrEnum):
    CAMERA_BLACKOUT = "camera_blackout"
    """No frames are served for ``duration_s``."""
    FRAME_DELAY = "frame_delay"
    """Frames are served ``value`` seconds late (their capture timestamps stay true)."""
    LINK_LOSS = "link_loss"
    """Each MAVLink packet, either way, is dropped with probability ``value``."""
    LINK_LATENCY = "link_latency"
    """Each MAVLink packet, either way, is delayed by ``value`` seconds, plus a uniform draw in
    [0, ``jitter_s``) per packet (seeded; packets then reorder)."""
    LINK_CUT = "link_cut"
    """Nothing passes either way for ``duration_s``."""
    UPLINK_CUT = "uplink_cut"
    """Nothing reaches the vehicle for ``duration_s``; its telemetry still arrives (a one-way
    radio failure: the app's setpoints are lost, the app sees no gap)."""
    PILOT_MODE = "pilot_mode"
    """The pilot switches the flight mode to ``mode`` (e.g. POSCTL) as if from the RC."""
    BATTERY_DRAIN = "battery_drain"
    """The battery loses ``value`` (fraction of capacity) at once."""
    POSITION_LOSS = "position_loss"
    """The estimator reports no valid position for ``duration_s``."""
    WIND_GUST = "wind_gust"
    """A gust of ``value`` m/s from ``from_deg`` hits the vehicle and decays."""
    BOAT_TURN = "boat_turn"
    """The boat's helmsman turns at ``value`` deg/s (clockwise positive) for ``duration_s``."""


class Fault(_Strict):
    at_s: NonNeg
    kind: FaultKind
    duration_s: NonNeg = 0.0
    value: Finite = 0.0
    mode: str = ""
    from_deg: Finite = 0.0
    jitter_s: NonNeg = 0.0

    @model_validator(mode="after")
    def _check_kind_specific(self) -> Fault:
        """What the field types cannot say: checked for scenario files and HTTP requests alike."""
        if self.kind == FaultKind.PILOT_MODE:  # a mode of either autopilot (checked again
            try:  # against the scenario's own one in Scenario)
                FlightMode.from_name(self.mode)
            except ValueError:
                CopterMode.from_name(self.mode)  # raises ValueError naming the known modes
        if self.jitter_s and self.kind != FaultKind.LINK_LATENCY:
            raise ValueError(f"jitter_s: only for link_latency (got it for {self.kind.value})")
        if self.kind == FaultKind.BOAT_TURN and not (
            0.0 < abs(self.value) <= MAX_TURN_DEG_S and self.duration_s > 0
        ):
            raise ValueError(
                f"value, duration_s: a turn rate of 0 < |value| <= {MAX_TURN_DEG_S:g} deg/s "
                f"for duration_s > 0 (got {self.value!r} deg/s for {self.duration_s!r} s)"
            )
        if self.kind == FaultKind.LINK_LOSS and not 0.0 <= self.value <= 1.0:
            raise ValueError(f"value: a loss probability in 0..1 (got {self.value!r})")
        if (
            self.kind
            in (
                FaultKind.LINK_LATENCY,
                FaultKind.BATTERY_DRAIN,
                FaultKind.FRAME_DELAY,
                FaultKind.WIND_GUST,
            )
            and self.value < 0
        ):
            raise ValueError(f"value: must be >= 0 for {self.kind.value} (got {self.value!r})")
        return self


class BoatConfig(_Strict):
    north_m: Finite = 6.0
    east_m: Finite = 3.0
    heading_deg: Finite = 30.0
    motion: BoatMotion = BoatMotion.STATIC
    speed_m_s: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False)] = 0.0
    turn_rate_deg_s: Annotated[
        float, Field(ge=-MAX_TURN_DEG_S, le=MAX_TURN_DEG_S, allow_inf_nan=False)
    ] = 0.0
    hull_length_m: Pos = 7.0
    hull_width_m: Pos = 2.4
    deck_length_m: Pos = 2.6
    deck_width_m: Pos = 2.0
    deck_height_m: NonNeg = 0.8
    speed_profile: list[
        tuple[NonNeg, Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False)]]
    ] = Field(default_factory=list)
    """``[[from_t_s, speed_m_s], ...]`` in time order (simulated time): the boat's speed goes
    towards each target from its time on at ``accel_m_s2`` at most (``BoatParams.speed_profile``);
    empty: it holds ``speed_m_s``."""
    accel_m_s2: Annotated[float, Field(ge=0.0, le=5.0, allow_inf_nan=False)] = 0.0
    """The speed profile's acceleration limit (m/s²); > 0 with a profile."""

    @model_validator(mode="after")
    def _profile(self) -> BoatConfig:
        if self.speed_profile:
            if not self.accel_m_s2 > 0:
                raise ValueError(
                    f"accel_m_s2: must be > 0 with a speed_profile (got {self.accel_m_s2!r})"
                )
            times = [t for t, _ in self.speed_profile]
            if times != sorted(times):
                raise ValueError(f"speed_profile: the times must be in order (got {times!r})")
        return self


class SeaConfig(_Strict):
    state: Annotated[int, Field(ge=0, le=5)] = 1
    """Douglas sea state 0..5."""


class WindConfig(_Strict):
    speed_m_s: Annotated[float, Field(ge=0.0, le=25.0, allow_inf_nan=False)] = 0.0
    from_deg: Finite = 0.0
    gust_sigma_m_s: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False)] = 0.0


class CameraConfig(_Strict):
    width_px: Annotated[int, Field(ge=64, le=4096)] = CAMERA_WIDTH_PX
    height_px: Annotated[int, Field(ge=48, le=4096)] = CAMERA_HEIGHT_PX
    hfov_deg: Annotated[float, Field(gt=10.0, lt=170.0)] = CAMERA_HFOV_DEG
    fps: Annotated[float, Field(gt=0.0, le=120.0)] = 30.0
    enabled: bool = True
    jpeg_quality: Annotated[int, Field(ge=10, le=100)] = 85
    """Quality of the JPEG frames on the stream (the stream's own compression)."""
    noise_sigma: Annotated[float, Field(ge=0.0, le=50.0)] = 2.0


class VehicleConfig(_Strict):
    north_m: Finite = 0.0
    east_m: Finite = 0.0
    yaw_deg: Finite = 0.0
    tau_s: Annotated[float, Field(gt=0.01, le=5.0)] = 0.25
    battery_capacity_wh: Pos = 80.0


class PadConfig(_Strict):
    height_m: NonNeg = 1.0
    size_m: Pos = 2.0


class AppearanceConfig(_Strict):
    """Domain randomisation of the camera picture (docs/SIMULATION.md, "Randomised appearance").

    Everything unset and ``randomise: false`` (the default): the renderer's original look. With
    ``randomise: true`` every key left unset is drawn from ``seed``; keys that are set are kept.
    With ``randomise: false`` and some keys set, the others take the original boat's values."""

    randomise: bool = False
    seed: Annotated[int, Field(ge=0)] | None = None
    """Seed of the draw (default: the scenario's ``seed``)."""
    family: Family | None = None
    length_m: Annotated[float, Field(ge=3.0, le=15.0)] | None = None
    hull: str | None = None
    """white, light_grey, dark, red, blue."""
    deck: str | None = None
    """Deck paint (a ``PAINTS`` name: amber, orange, yellow, red, green, dark_green, blue, navy,
    steel_blue, teal, grey, white, black, tan, brown) or none (unpainted)."""
    deck_mark: bool | None = None
    cabin: str | None = None
    """A paint name or none."""
    canopy: str | None = None
    """A paint name or none."""
    gloss: Annotated[float, Field(ge=0.0, le=1.0)] | None = None
    water: str | None = None
    """original, ocean, teal, green, brown, grey."""
    water_grey: Annotated[float, Field(ge=10.0, le=200.0)] | None = None
    exposure: Annotated[float, Field(ge=0.5, le=2.0)] | None = None
    auto_exposure: Annotated[float, Field(ge=0.0, le=230.0)] | None = None
    """Target mean grey of the frame; 0 turns the automatic exposure off."""
    whitecaps: Annotated[float, Field(ge=0.0, le=0.3)] | None = None
    shoreline: bool | None = None
    dock: bool | None = None
    buoys: Annotated[int, Field(ge=0, le=12)] | None = None
    second_boat: bool | None = None
    second_boat_speed_m_s: Annotated[float, Field(ge=0.0, le=10.0)] | None = None
    motion_blur_px: Annotated[float, Field(ge=0.0, le=9.0)] | None = None
    motion_blur_deg: Finite | None = None
    distortion_k1: Annotated[float, Field(ge=-0.15, le=0.1)] | None = None

    @field_validator("hull", "deck", "cabin", "canopy", "water")
    @classmethod
    def _known_colour(cls, value: str | None, info: Any) -> str | None:
        table = {"hull": HULL_COLOURS, "water": WATER_COLOURS}.get(info.field_name, PAINTS)
        allowed = [*table, *([] if info.field_name in ("hull", "water") else ["none"])]
        if value is not None and value not in allowed:
            raise ValueError(f"one of {', '.join(allowed)} (got {value!r})")
        return value


class Scenario(_Strict):
    seed: Annotated[int, Field(ge=0)] = 0
    vehicle: VehicleConfig = VehicleConfig()
    boat: BoatConfig = BoatConfig()
    sea: SeaConfig = SeaConfig()
    wind: WindConfig = WindConfig()
    camera: CameraConfig = CameraConfig()
    pad: PadConfig = PadConfig()
    appearance: AppearanceConfig = AppearanceConfig()
    autopilot: AutopilotKind = AutopilotKind.PX4
    """px4, or ardupilot: ArduCopter's modes, parameters, streams and failsafes
    (docs/SIMULATION.md); ``params`` then take ArduCopter's names."""
    params: dict[str, float] = Field(default_factory=dict)
    """Autopilot parameter overrides by name (e.g. MIS_TAKEOFF_ALT, COM_OF_LOSS_T)."""
    faults: list[Fault] = Field(default_factory=list)
    time_limit_s: Annotated[float, Field(gt=0.0)] = 900.0
    """The stub writes its outcome and exits after this much simulated time."""

    @model_validator(mode="after")
    def _pilot_modes_of_this_autopilot(self) -> Scenario:
        for i, f in enumerate(self.faults):
            if f.kind == FaultKind.PILOT_MODE:
                try:
                    check_pilot_mode(self.autopilot, f.mode)
                except ValueError as e:
                    raise ValueError(f"faults.{i}.mode: {e}") from None
        return self


class ScenarioError(ValueError):
    """A scenario file or option is invalid; the message names the key and the value."""


def load_scenario(path: Path | None, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario; ``overrides`` are dotted CLI keys (``boat.north_m``)."""
    return load_model(Scenario, path, overrides, "scenario", ScenarioError)


def scenario_appearance(s: Scenario) -> Appearance | None:
    """The renderer's appearance for a scenario (``RenderParams.appearance``); None: the
    original look."""
    a = s.appearance
    keys = {k: v for k, v in a.model_dump(exclude={"randomise", "seed"}).items() if v is not None}
    if not a.randomise and not keys:
        return None
    if keys.get("auto_exposure") == 0.0:
        keys["auto_exposure"] = None
    return sample_appearance(s.seed if a.seed is None else a.seed, a.randomise, **keys)


def world_params(s: Scenario) -> WorldParams:
    b = s.boat
    boat = BoatParams(
        hull_length_m=b.hull_length_m,
        hull_width_m=b.hull_width_m,
        deck_length_m=b.deck_length_m,
        deck_width_m=b.deck_width_m,
        deck_height_m=b.deck_height_m,
        motion=b.motion,
        speed_m_s=b.speed_m_s,
        turn_rate_rad_s=math.radians(b.turn_rate_deg_s),
        sea_state=s.sea.state,
        speed_profile=tuple((float(t), float(v)) for t, v in b.speed_profile),
        accel_m_s2=b.accel_m_s2 if b.speed_profile else 0.0,
    )
    appearance = scenario_appearance(s)
    if appearance is not None:  # the boat's size follows its family (contact, landing)
        from sitl_stub.render_styled import appearance_boat_params  # OpenCV only when needed

        boat = appearance_boat_params(appearance, boat)
    return WorldParams(
        vehicle=VehicleParams(
            tau_s=s.vehicle.tau_s, battery_capacity_wh=s.vehicle.battery_capacity_wh
        ),
        boat=boat,
        wind=WindParams(
            speed_m_s=s.wind.speed_m_s,
            from_deg=s.wind.from_deg,
            gust_sigma_m_s=s.wind.gust_sigma_m_s,
        ),
        camera=CameraParams(
            width_px=s.camera.width_px, height_px=s.camera.height_px, hfov_deg=s.camera.hfov_deg
        ),
        pad=PadParams(
            north_m=s.vehicle.north_m,
            east_m=s.vehicle.east_m,
            height_m=s.pad.height_m,
            size_m=s.pad.size_m,
        ),
        seed=s.seed,
    )


def build_world(s: Scenario) -> World:
    """The world a scenario describes: the vehicle at rest on the launch pad, the boat placed."""
    params = world_params(s)
    vehicle: VehicleState = initial_vehicle(
        (s.vehicle.north_m, s.vehicle.east_m, -s.pad.height_m), math.radians(s.vehicle.yaw_deg)
    )
    boat: BoatState = initial_boat(
        params.boat, s.boat.north_m, s.boat.east_m, math.radians(s.boat.heading_deg)
    )
    return World(params, vehicle, boat)
