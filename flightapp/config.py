"""The application's configuration: YAML, validated once at start-up.

An error names the key, the bad value and what was expected; ``flightapp land`` then exits with
code 2 before anything is armed. Unknown keys are errors (a typo must not silently fall back to a
default). ``configs/boat.yaml`` documents every key.
"""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from flightapp import yamlconfig
from flightapp.errors import ConfigError
from flightapp.yamlconfig import load_model

Pos = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Autopilot(enum.StrEnum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class VehicleConfig(_Section):
    url: str = "udpin://0.0.0.0:14540"
    """MAVSDK connection: udpin://IP:PORT (listen), udpout://IP:PORT, serial:///dev/ttyAMA0:921600."""
    autopilot: Autopilot = Autopilot.PX4
    system_id: Annotated[int, Field(ge=1, le=255)] = 1
    component_id: Annotated[int, Field(ge=1, le=255)] = 195
    connect_timeout_s: Pos = 30.0
    health_timeout_s: Pos = 60.0
    command_timeout_s: Pos = 5.0

    @field_validator("url")
    @classmethod
    def _scheme(cls, url: str) -> str:
        schemes = (
            "udpin://",
            "udpout://",
            "tcpin://",
            "tcpout://",
            "serial://",
            "serial_flowcontrol://",
        )
        if not url.startswith(schemes):
            raise ValueError(f"expected a URL starting {', '.join(schemes)} (got {url!r})")
        return url


class CameraKind(enum.StrEnum):
    STUB = "stub"
    """The stub's MJPEG stream (with capture stamps)."""
    MJPEG = "mjpeg"
    """Any MJPEG-over-HTTP camera."""
    DEVICE = "device"
    URL = "url"
    FILE = "file"
    GSTREAMER = "gstreamer"


class CameraConfig(_Section):
    kind: CameraKind = CameraKind.STUB
    source: str = "http://127.0.0.1:8554/stream"
    """Device index or /dev/video* path, URL, file path or GStreamer pipeline, by ``kind``."""
    width_px: Annotated[int, Field(ge=64, le=4096)] = 640
    height_px: Annotated[int, Field(ge=48, le=4096)] = 480
    """The resolution the camera delivers (the model's metadata must match it)."""
    hfov_deg: Annotated[float, Field(gt=10.0, lt=170.0)] = 90.0
    """Horizontal field of view: turns pixels into angles (f = (W/2)/tan(FOV/2))."""
    # Frame age and camera-dead limits are the supervisor's: safety.max_frame_age_s and
    # safety.camera_timeout_s (one key each, in one place).


class ControllerKind(enum.StrEnum):
    ACTOR = "actor"
    """The trained DDPG actor (ONNX)."""
    P = "p"
    """The baseline P-controller."""


class ControllerConfig(_Section):
    kind: ControllerKind = ControllerKind.P
    model: Path = Path("models/actor.onnx")
    """Used by ``actor``; its metadata file sits beside it."""
    p_gain_per_s: Pos = 0.5
    """P-controller: horizontal speed per metre of offset."""
    max_speed_m_s: Pos = 0.25
    """P-controller speed limit (the paper's actor is scaled to ±0.25 m/s)."""


class MissionConfig(_Section):
    takeoff_alt_m: Annotated[float, Field(ge=1.0, le=120.0)] = 10.0
    descent_rate_m_s: Annotated[float, Field(gt=0.0, le=1.5)] = 0.3
    """Constant descent while the boat is centred (the paper: constant vz). The search height,
    climb speed, descent cone and search timeout are the supervisor's (safety.*)."""
    search_speed_m_s: Annotated[float, Field(gt=0.0, le=5.0)] = 1.0
    """Speed along the expanding-square search when the boat is not in view after take-off."""
    search_leg_m: Annotated[float, Field(gt=0.0, le=50.0)] = 4.0
    """First leg of the expanding square; at most the camera footprint's width."""
    control_rate_hz: Annotated[float, Field(ge=20.0, le=100.0)] = 20.0
    """At least 20 Hz: PX4 needs > 2 Hz; the design asks for 20."""
    flight_timeout_s: Pos = 600.0
    """The whole landing must finish within this; then the vehicle returns."""


class LogConfig(_Section):
    dir: Path = Path("out/flights")
    plots: bool = True


class AppConfig(_Section):
    vehicle: VehicleConfig = VehicleConfig()
    camera: CameraConfig = CameraConfig()
    controller: ControllerConfig = ControllerConfig()
    mission: MissionConfig = MissionConfig()
    detector: dict[str, Any] = Field(default_factory=dict)
    """Overrides of the detector's parameters (names as in DetectorParams)."""
    safety: dict[str, Any] = Field(default_factory=dict)
    """Overrides of the safety supervisor's thresholds (names as in SafetyConfig)."""
    log: LogConfig = LogConfig()


def load_config(path: Path | None, overrides: dict[str, Any] | None = None) -> AppConfig:
    """Read and validate; ``overrides`` are dotted keys (``vehicle.url``) from the command line."""
    return load_model(AppConfig, path, overrides, "config", ConfigError)


def parse_set(items: list[str]) -> dict[str, Any]:
    """``["vehicle.url=udpin://0.0.0.0:14550", "mission.takeoff_alt_m=8"]`` → overrides."""
    return yamlconfig.parse_set(items, ConfigError)
