"""Camera sources: one ``FrameSource`` interface over OpenCV devices, files, network URLs,
GStreamer pipelines and the stub's MJPEG stream.

A source is an async context manager that owns one reader task. The reader keeps only the
*newest* frame (the consumer never works through a backlog): ``latest()`` returns it at once,
``await wait_newer(seq, timeout_s)`` waits for one newer than ``seq``. Blocking OpenCV calls run
in a worker thread (``capture.py``); only the waiting is async. The shared machinery (reader
task, stall timing, reconnects) is ``stream.StreamSource``.

How a source fails, as a camera on a drone fails::

    OPENING --(first open fails)--> SourceOpenError raised from ``__aenter__`` (names the source)
       |
       v
    STREAMING --(no frame for stall_timeout_s)--> STALLED --> RECONNECTING --(open ok)--> STREAMING
       ^                                                         | (open fails: wait, backoff x2
       |                                                         v  up to reconnect_max_s, retry)
       +------------------------------------------------------ RECONNECTING
    STREAMING --(a file ends, loop off)--> ENDED          any --(context exit)--> CLOSED

``wait_newer`` raises ``SourceStalled`` (a ``CameraError``) when nothing newer comes in time and
``SourceEnded`` once a file has ended; ``state`` and ``stats`` say what the reader is doing.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, runtime_checkable

from flightapp.errors import CameraError
from flightapp.vision.frames import Frame

log = logging.getLogger("flightapp.camera")


class SourceOpenError(CameraError):
    """The source could not be opened; the message names it and says why."""


class SourceStalled(CameraError):
    """No new frame arrived within the wait's timeout."""


class SourceEnded(CameraError):
    """The source ended (a video file without looping)."""


class SourceState(enum.StrEnum):
    OPENING = "opening"
    STREAMING = "streaming"
    STALLED = "stalled"
    RECONNECTING = "reconnecting"
    ENDED = "ended"
    CLOSED = "closed"


@dataclass(frozen=True)
class SourceOptions:
    """How a source waits, notices a stall and reconnects."""

    stall_timeout_s: float = 2.0
    """No frame for this long: the stream is stalled, closed and reopened."""
    open_timeout_s: float = 5.0
    """Opening a network stream gives up after this (OpenCV's FFmpeg open timeout)."""
    reconnect_initial_s: float = 0.5
    """First wait before reopening; doubled after each failed attempt..."""
    reconnect_max_s: float = 5.0
    """...up to this."""
    loop: bool = False
    """Video files: start again at the end."""
    realtime: bool = True
    """Video files: deliver frames at the file's frame rate (else as fast as they decode)."""
    width_px: int | None = None
    """Devices: ask for this resolution (None: the device's default)."""
    height_px: int | None = None

    def __post_init__(self) -> None:
        for name in ("stall_timeout_s", "open_timeout_s", "reconnect_initial_s", "reconnect_max_s"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"SourceOptions.{name}: must be a positive number, got {v!r}")


@dataclass
class SourceStats:
    frames: int = 0
    """Frames received (including ones replaced before anyone read them)."""
    dropped: int = 0
    """Frames that were replaced by a newer one before ``latest``/``wait_newer`` saw them."""
    stalls: int = 0
    reconnects: int = 0
    last_error: str = ""


@runtime_checkable
class FrameSource(Protocol):
    """What the mission and the tools read frames from (see the module docstring)."""

    name: str

    @property
    def state(self) -> SourceState: ...

    def latest(self) -> Frame | None: ...

    async def wait_newer(self, seq: int, timeout_s: float) -> Frame: ...

    async def __aenter__(self) -> FrameSource: ...

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class SourceKind(enum.StrEnum):
    STUB = "stub"
    """The stub's MJPEG stream, read with its stamps (``mjpeg.py``)."""
    MJPEG = "mjpeg"
    """Any MJPEG-over-HTTP camera, read with ``mjpeg.py``."""
    DEVICE = "device"
    URL = "url"
    """RTSP/HTTP/anything FFmpeg reads, through OpenCV."""
    FILE = "file"
    GSTREAMER = "gstreamer"


class CameraSpec(Protocol):
    """What ``open_source`` needs from a configuration (``flightapp.config.CameraConfig``)."""

    @property
    def kind(self) -> str: ...

    @property
    def source(self) -> str: ...


def guess_kind(source: str) -> SourceKind:
    """The kind a bare source string most likely is."""
    s = source.strip()
    if s.isdigit() or s.startswith("/dev/video"):
        return SourceKind.DEVICE
    if s.startswith(("http://", "https://")):
        return SourceKind.MJPEG if s.startswith("http://") else SourceKind.URL
    if "://" in s:
        return SourceKind.URL
    if "!" in s:
        return SourceKind.GSTREAMER
    return SourceKind.FILE


def open_source(
    spec: CameraSpec | str,
    kind: str | None = None,
    options: SourceOptions | None = None,
) -> FrameSource:
    """The source a configuration (or a bare string) names, not yet started: use it as
    ``async with open_source(cfg.camera) as camera``. ``options`` default from the spec's
    ``stall_timeout_s``/``width_px``/``height_px`` where it has them. Raises
    ``SourceOpenError`` naming the source for an unknown kind or a missing file/device."""
    from flightapp.vision import capture  # capture imports this module

    if isinstance(spec, str):
        source, kind_text = spec, kind
    else:
        source, kind_text = str(spec.source), kind or str(spec.kind)
    if options is None:
        options = SourceOptions(
            stall_timeout_s=float(getattr(spec, "stall_timeout_s", 2.0)),
            width_px=getattr(spec, "width_px", None),
            height_px=getattr(spec, "height_px", None),
        )
    try:
        k = SourceKind(kind_text) if kind_text else guess_kind(source)
    except ValueError as e:
        known = ", ".join(k.value for k in SourceKind)
        raise SourceOpenError(f"{source}: unknown camera kind {kind_text!r} ({known})") from e
    if not source.strip():
        raise SourceOpenError(f"{k.value} camera: the source is empty")
    if k in (SourceKind.STUB, SourceKind.MJPEG):
        if not source.startswith("http://"):
            raise SourceOpenError(f"{source}: a {k.value} camera needs an http:// URL")
        return capture.MjpegSource(source, options)
    if k is SourceKind.DEVICE:
        return capture.device_source(source, options)
    if k is SourceKind.URL:
        return capture.url_source(source, options)
    if k is SourceKind.GSTREAMER:
        return capture.gstreamer_source(source, options)
    return capture.file_source(source, options)
