"""The application's configuration: YAML, validated once at start-up.

An error names the key, the bad value and what was expected; ``flightapp land`` then exits with
code 2 before anything is connected or armed. Unknown keys are errors (a typo must not silently
fall back to a default). ``configs/boat.yaml`` documents every key.

Numbers and flags are strict: ``true`` is not the whole number 1, ``"10"`` is not the number 10,
``1`` is not ``true``; NaN and infinity are refused everywhere. The ``detector`` and ``safety``
sections are checked here, against ``DetectorParams`` and ``SafetyConfig``, not when the flight
builds them. What the file reader refuses (size, binary, aliases, duplicate keys) is in
``flightapp.yamlconfig``.
"""

from __future__ import annotations

import difflib
import enum
import ipaddress
import re
from dataclasses import fields
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from flightapp import yamlconfig
from flightapp.defaults import CAMERA_HEIGHT_PX, CAMERA_HFOV_DEG, CAMERA_WIDTH_PX, CONTROL_RATE_HZ
from flightapp.errors import ConfigError
from flightapp.safety.config import SafetyConfig, SafetyConfigError
from flightapp.safety.types import SafetyAction
from flightapp.vision.detector_params import DetectorParams, DetectorParamsError
from flightapp.yamlconfig import key_error, load_model

Pos = Annotated[float, Field(strict=True, gt=0.0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(strict=True, ge=0.0, allow_inf_nan=False)]
SystemId = Annotated[int, Field(strict=True, ge=1, le=255)]
"""A MAVLink system or component id: a whole number 1..255 (``true`` is not 1)."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Autopilot(enum.StrEnum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


NET_SCHEMES = ("udpin", "udpout", "tcpin", "tcpout")
SERIAL_SCHEMES = ("serial", "serial_flowcontrol")
MAX_BAUD = 10_000_000
"""Fastest serial link accepted: 10 Mbaud, above any flight controller UART (921600 typical)."""
_URL_FORMS = (
    "udpin://IP:PORT, udpout://IP:PORT, tcpin://IP:PORT, tcpout://IP:PORT or serial://DEVICE[:BAUD]"
)


def check_vehicle_url(url: str) -> str:
    """A MAVSDK connection URL, parsed: ``udpin|udpout|tcpin|tcpout://IPv4:PORT`` (PORT 1..65535)
    or ``serial[_flowcontrol]://DEVICE[:BAUD]`` (DEVICE an absolute path or COMn, BAUD a whole
    number > 0). Raises ValueError saying what is wrong."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in NET_SCHEMES + SERIAL_SCHEMES:
        raise ValueError(f"expected {_URL_FORMS} (got {yamlconfig.short_repr(url)})")
    if scheme in NET_SCHEMES:
        host, colon, port = rest.rpartition(":")
        if not colon:
            raise ValueError(
                f"expected {scheme}://IP:PORT (no port in {yamlconfig.short_repr(url)})"
            )
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise ValueError(
                f"{yamlconfig.short_repr(host)} is not an IPv4 address such as 0.0.0.0 or "
                f"127.0.0.1 (in {yamlconfig.short_repr(url)})"
            ) from None
        if not (re.fullmatch(r"[0-9]{1,5}", port) and 1 <= int(port) <= 65535):
            raise ValueError(
                f"port {yamlconfig.short_repr(port)} is not a whole number in 1..65535 "
                f"(in {yamlconfig.short_repr(url)})"
            )
        return url
    device, colon, baud = rest.rpartition(":")
    if not colon:
        device, baud = rest, ""
    elif not re.fullmatch(r"[0-9]{1,8}", baud) or not 1 <= int(baud) <= MAX_BAUD:
        raise ValueError(
            f"baud rate {yamlconfig.short_repr(baud)} is not a whole number in 1..{MAX_BAUD} "
            f"(expected {scheme}://DEVICE[:BAUD], e.g. {scheme}:///dev/ttyAMA0:921600)"
        )
    if not (
        re.fullmatch(r"/[^\s\x00]*[^\s\x00/]", device) or re.fullmatch(r"COM[0-9]{1,3}", device)
    ):
        raise ValueError(
            f"device {yamlconfig.short_repr(device)} is not an absolute path such as /dev/ttyAMA0 "
            f"(or COM3) (expected {scheme}://DEVICE[:BAUD])"
        )
    return url


class VehicleConfig(_Section):
    url: str = "udpin://0.0.0.0:14540"
    """MAVSDK connection: udpin://IP:PORT (listen), udpout://IP:PORT, tcpin/tcpout://IP:PORT,
    serial:///dev/ttyAMA0:921600 (the baud rate is optional). IP is an IPv4 address, not a
    host name; PORT is 1..65535."""
    autopilot: Autopilot = Autopilot.PX4
    system_id: SystemId = 1
    """The app's own MAVLink system id (the one it sends as)."""
    component_id: SystemId = 195
    target_system_id: SystemId | None = None
    """The vehicle's MAVLink system id, 1..255; null (the default): the first autopilot seen,
    then locked to it for the flight."""
    connect_timeout_s: Pos = 30.0
    health_timeout_s: Pos = 60.0
    command_timeout_s: Pos = 5.0

    @field_validator("url")
    @classmethod
    def _url(cls, url: str) -> str:
        return check_vehicle_url(url)


class CameraKind(enum.StrEnum):
    STUB = "stub"
    """The stub's MJPEG stream (with capture stamps)."""
    MJPEG = "mjpeg"
    """Any MJPEG-over-HTTP camera."""
    DEVICE = "device"
    URL = "url"
    FILE = "file"
    GSTREAMER = "gstreamer"


URL_SCHEMES: dict[CameraKind, tuple[str, ...]] = {
    CameraKind.STUB: ("http",),
    CameraKind.MJPEG: ("http",),
    CameraKind.URL: ("http", "https", "rtsp"),
}
"""Schemes each network kind opens (MJPEG is read over plain HTTP; see vision/sources.py)."""


class CameraConfig(_Section):
    kind: CameraKind = CameraKind.STUB
    source: str = "http://127.0.0.1:8554/stream"
    """Device index or /dev/video* path, URL, file path or GStreamer pipeline, by ``kind``. For
    ``stub`` and ``mjpeg`` an http:// URL, for ``url`` an http(s):// or rtsp:// URL, with a
    host."""
    width_px: Annotated[int, Field(strict=True, ge=64, le=4096)] = CAMERA_WIDTH_PX
    height_px: Annotated[int, Field(strict=True, ge=48, le=4096)] = CAMERA_HEIGHT_PX
    """The resolution the camera delivers (the model's metadata must match it)."""
    hfov_deg: Annotated[float, Field(strict=True, gt=10.0, lt=170.0, allow_inf_nan=False)] = (
        CAMERA_HFOV_DEG
    )
    """Horizontal field of view: turns pixels into angles (f = (W/2)/tan(FOV/2))."""
    # Frame age and camera-dead limits are the supervisor's: safety.max_frame_age_s and
    # safety.camera_timeout_s (one key each, in one place).

    @field_validator("source", mode="before")
    @classmethod
    def _device_index(cls, value: object) -> object:
        """``source: 0`` (a device index, as configs/boat.yaml suggests) is the text "0"; a bool
        is not an index."""
        if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
            return str(value)
        return value

    @model_validator(mode="after")
    def _source(self) -> CameraConfig:
        src = self.source
        if not src.strip() or "\x00" in src:
            raise key_error("source", "expected a non-empty source without NUL characters", src)
        schemes = URL_SCHEMES.get(self.kind)
        if schemes is None:
            return self
        urls = " or ".join(f"{s}://" for s in schemes)
        expected = f"expected an {urls} URL with a host for kind {self.kind}"
        try:
            parts = urlsplit(src)
            port_ok = parts.port is None or parts.port > 0  # .port raises for a bad port
        except ValueError:
            port_ok, parts = False, None
        if parts is None or not port_ok or parts.scheme not in schemes or not parts.hostname:
            raise key_error("source", expected, src)
        return self


class ControllerKind(enum.StrEnum):
    ACTOR = "actor"
    """The trained DDPG actor (ONNX)."""
    P = "p"
    """The baseline P-controller."""
    TRACK = "track"
    """The landing-target estimator (a Kalman filter of the deck's position and velocity) with
    the tracking law: the deck's velocity fed forward, PD on the offset, descent in a cone
    (flightapp/policy/track.py, docs/ESTIMATION.md)."""
    LANDING_TARGET = "landing_target"
    """``track``'s estimator, but the descent flown by the autopilot's own precision landing
    (PX4 AUTO.PRECLAND, ArduCopter LAND with PLND_*), fed LANDING_TARGET from the estimate
    (flightapp/landing_target.py); the safety supervisor still watches and can take over."""


def _plain_path(path: Path) -> Path:
    if "\x00" in str(path):
        raise ValueError(f"expected a path without NUL characters (got {str(path)!r:.60})")
    return path


class ControllerConfig(_Section):
    kind: ControllerKind = ControllerKind.P
    model: Path = Path("models/actor.onnx")
    """Used by ``actor``; its metadata file sits beside it."""
    p_gain_per_s: Pos = 0.5
    """P-controller: horizontal speed per metre of offset."""
    max_speed_m_s: Pos = 0.25
    """P-controller speed limit (the paper's actor is scaled to ±0.25 m/s). ``track`` has its
    own limits (``TrackGains``); the supervisor's ``safety.max_horizontal_speed_m_s`` caps all."""

    @field_validator("model")
    @classmethod
    def _model(cls, path: Path) -> Path:
        return _plain_path(path)


class MissionConfig(_Section):
    takeoff_alt_m: Annotated[float, Field(strict=True, ge=1.0, le=120.0, allow_inf_nan=False)] = (
        10.0
    )
    descent_rate_m_s: Annotated[float, Field(strict=True, gt=0.0, le=1.5, allow_inf_nan=False)] = (
        0.3
    )
    """Constant descent while the boat is centred (the paper: constant vz). The search height,
    climb speed, descent cone and search timeout are the supervisor's (safety.*)."""
    search_speed_m_s: Annotated[float, Field(strict=True, gt=0.0, le=5.0, allow_inf_nan=False)] = (
        1.0
    )
    """Speed along the expanding-square search when the boat is not in view after take-off."""
    search_leg_m: Annotated[float, Field(strict=True, gt=0.0, le=50.0, allow_inf_nan=False)] = 4.0
    """First leg of the expanding square; at most the camera footprint's width."""
    control_rate_hz: Annotated[
        float, Field(strict=True, ge=CONTROL_RATE_HZ, le=100.0, allow_inf_nan=False)
    ] = CONTROL_RATE_HZ
    """At least 20 Hz: PX4 needs > 2 Hz; the design asks for 20."""
    tick_on_frame: Annotated[bool, Field(strict=True)] = True
    """``track`` and ``landing_target``: a control tick as soon as a new frame arrives (at most
    twice ``control_rate_hz``, never less often than it), instead of waiting for the next timer
    tick. The pixel controllers (``p``, ``actor``, a residual model) keep the fixed rate they
    were trained at, whatever this says."""
    flight_timeout_s: Pos = 600.0
    """The whole landing must finish within this; then the vehicle returns."""


class LogConfig(_Section):
    dir: Path = Path("out/flights")
    """Created at start-up (before anything is connected); a file there, or a directory that
    cannot be created or written, is a configuration error."""
    plots: Annotated[bool, Field(strict=True)] = True

    @field_validator("dir")
    @classmethod
    def _dir(cls, path: Path) -> Path:
        _plain_path(path)
        for p in (path, *path.parents):  # the nearest part that exists must be a directory
            try:
                if not p.exists():
                    continue
                is_dir = p.is_dir()
            except OSError as e:  # permission denied, name too long
                shown = yamlconfig.short_repr(str(path))
                raise ValueError(f"cannot use {shown} for the flight logs: {e.strerror}") from None
            if not is_dir:
                where = "" if p == path else f" (inside {p})"
                raise ValueError(f"{path}{where}: a file is in the way; expected a directory")
            break
        return path


MAX_VIDEO_FPS = 10.0
"""The operator's video is a view, not a sensor: at most 10 frames a second are drawn and encoded
(a background thread, but the companion computer's cores are the control loop's too)."""


class OperatorConfig(_Section):
    video_port: Annotated[int, Field(strict=True, ge=1, le=65535)] | None = None
    """The annotated video for the operator's browser (MJPEG over HTTP, flightapp/video_stream.py)
    on this TCP port; null (the default): off. A port already in use is refused at start-up."""
    video_bind: str = "127.0.0.1"
    """The IPv4 address it listens on: 127.0.0.1 (this machine only, the default); 0.0.0.0 (every
    interface, e.g. the telemetry radio's network) only when chosen here."""
    video_fps: Annotated[
        float, Field(strict=True, gt=0.0, le=MAX_VIDEO_FPS, allow_inf_nan=False)
    ] = 5.0
    """Frames a second drawn and sent, at most 10."""

    @field_validator("video_bind")
    @classmethod
    def _bind(cls, bind: str) -> str:
        try:
            ipaddress.IPv4Address(bind)
        except ValueError:
            raise ValueError(
                f"expected an IPv4 address such as 127.0.0.1 (this machine only) or 0.0.0.0 "
                f"(every interface) (got {yamlconfig.short_repr(bind)})"
            ) from None
        return bind


def _unknown(key: object, value: object, known: list[str]) -> ValueError:
    close = difflib.get_close_matches(str(key), known, n=1)
    hint = f"did you mean {close[0]}?" if close else f"known: {', '.join(known)}"
    return key_error(str(key), f"unknown key ({hint})", value)


def detector_params_from(values: dict[str, Any]) -> DetectorParams:
    """``DetectorParams`` with these overrides; a ``pydantic.ValidationError`` located at the
    bad key otherwise (raised inside the ``detector`` field's validator: ``detector.KEY``)."""
    known = [f.name for f in fields(DetectorParams)]
    for key in values:
        if key not in known:
            raise _unknown(key, values[key], known)
    try:
        return DetectorParams(**values)
    except DetectorParamsError as e:
        raise key_error(e.field, f"expected {e.expected}", e.value) from None


HANDOVERS = (SafetyAction.HOLD.value, SafetyAction.RETURN.value)


def safety_config_from(values: dict[str, Any]) -> SafetyConfig:
    """``SafetyConfig`` with these overrides (``hold``/``return`` text for the handover actions);
    a ``pydantic.ValidationError`` located at the bad key otherwise (``safety.KEY``)."""
    checks = {f.name: f.metadata["check"] for f in fields(SafetyConfig)}
    converted: dict[str, Any] = {}
    for key, value in values.items():
        if key not in checks:
            raise _unknown(key, value, list(checks))
        if checks[key] == "handover":
            if not isinstance(value, str) or value not in HANDOVERS:
                raise key_error(key, f"expected {' or '.join(HANDOVERS)}", value)
            value = SafetyAction(value)
        elif isinstance(value, int) and not isinstance(value, bool):
            try:
                float(value)
            except OverflowError:  # SafetyConfig's isfinite() would raise it
                raise key_error(key, "expected a finite number", value) from None
        converted[key] = value
    try:
        return SafetyConfig(**converted)
    except SafetyConfigError as e:
        raise key_error(e.field, f"expected {e.expected}", e.value) from None


class AppConfig(_Section):
    vehicle: VehicleConfig = VehicleConfig()
    camera: CameraConfig = CameraConfig()
    controller: ControllerConfig = ControllerConfig()
    mission: MissionConfig = MissionConfig()
    detector: dict[str, Any] = Field(default_factory=dict)
    """Overrides of the detector's parameters (names as in DetectorParams), checked at load."""
    safety: dict[str, Any] = Field(default_factory=dict)
    """Overrides of the safety supervisor's thresholds (names as in SafetyConfig), checked at
    load; ``hold``/``return`` for the actions."""
    log: LogConfig = LogConfig()
    operator: OperatorConfig = OperatorConfig()
    """What the operator sees besides STATUSTEXT and the terminal line: the annotated video."""

    @field_validator("detector")
    @classmethod
    def _detector(cls, values: dict[str, Any]) -> dict[str, Any]:
        params = detector_params_from(values)
        return {key: getattr(params, key) for key in values}  # normalised (tuples, floats)

    @field_validator("safety")
    @classmethod
    def _safety(cls, values: dict[str, Any]) -> dict[str, Any]:
        config = safety_config_from(values)
        return {key: getattr(config, key) for key in values}  # SafetyAction, not text

    def detector_params(self) -> DetectorParams:
        return DetectorParams(**self.detector)

    def safety_config(self) -> SafetyConfig:
        return SafetyConfig(**self.safety)


def load_config(path: Path | None, overrides: dict[str, Any] | None = None) -> AppConfig:
    """Read and validate; ``overrides`` are dotted keys (``vehicle.url``) from the command line.
    Every failure is a ``ConfigError`` naming the file or the key."""
    return load_model(AppConfig, path, overrides, "config", ConfigError)


def parse_set(items: list[str]) -> dict[str, Any]:
    """``["vehicle.url=udpin://0.0.0.0:14550", "mission.takeoff_alt_m=8"]`` → overrides."""
    return yamlconfig.parse_set(items, ConfigError)
