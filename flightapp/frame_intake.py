"""The mission's camera intake: each new frame once, a frozen image refused, the detector run off
the event loop, and the newest detection kept with its capture time and frame number."""

from __future__ import annotations

import math
from collections.abc import Awaitable, Callable
from typing import Any

from flightapp.errors import CameraError
from flightapp.mission_io import CameraLike, Clock, DetectorLike
from flightapp.mission_preflight import EventLog
from flightapp.vision.detection import Detection
from flightapp.vision.frames import Frame
from flightapp.vision.sources import FrameSource

FINGERPRINT_STEP = 8
"""Every 8th pixel each way (4,800 of 640×480) tells a repeated frame from a new one."""

Offload = Callable[..., Awaitable[Any]]
"""Runs the detector off the event loop (``asyncio.to_thread``; inline in virtual-clock tests)."""


class FrameIntake:
    def __init__(
        self, camera: CameraLike, detector: DetectorLike, offload: Offload, event: EventLog
    ) -> None:
        self.camera, self.detector = camera, detector
        self._offload, self._event = offload, event
        self.seen_frame: Frame | None = None
        """The frame the detector last looked at (the video draws its trace on it)."""
        self.detection: Detection | None = None
        self.detection_t: float | None = None
        """Capture time (monotonic) of the frame ``detection`` came from."""
        self.detection_seq: int | None = None
        """Frame number of ``detection``: the controllers are given each detection once."""
        self.changed_t = -math.inf
        """Capture time of the newest frame whose pixels differed from the one before."""
        self._last_seq = -1
        self._fingerprint: int | None = None
        self._frozen_logged = False

    @property
    def last_seq(self) -> int:
        """The newest frame looked at (-1: none yet)."""
        return self._last_seq

    def detection_age(self, now: float) -> float | None:
        return None if self.detection_t is None else now - self.detection_t

    def frame_age(self, now: float) -> float | None:
        """Age of the camera's view: counted from the last frame that changed (a freeze ages)."""
        return None if self.camera.latest() is None else now - self.changed_t

    async def update(self) -> None:
        """Look at the camera's newest frame if it is new; run the detector on it."""
        frame = self.camera.latest()
        if frame is None or frame.seq == self._last_seq:
            return
        self._last_seq, self.seen_frame = frame.seq, frame
        # A frozen camera (or a relay repeating its last image under fresh stamps) sends the same
        # pixels again: that frame is not news. A real sensor's noise changes every frame. The
        # camera's age is then counted from the last frame that changed, so the supervisor's
        # camera and lost-target rules see the freeze (fault campaign: a frozen image with fresh
        # stamps was flown on for 3.8 m of descent, 0.9 m off the deck; docs/RELIABILITY.md).
        fingerprint = hash(frame.image[::FINGERPRINT_STEP, ::FINGERPRINT_STEP].tobytes())
        if fingerprint == self._fingerprint:
            if not self._frozen_logged:
                self._frozen_logged = True
                self._event("warning", text="camera frames identical: frozen? not steering on them")
            return
        self._fingerprint, self._frozen_logged = fingerprint, False
        self.changed_t = frame.capture_monotonic_s
        # The detector is plain synchronous code; a worker thread keeps the loop responsive.
        det = await self._offload(self.detector.detect, frame.image)
        if det is not None:
            self.detection, self.detection_t = det, frame.capture_monotonic_s
            self.detection_seq = frame.seq


async def next_frame(
    clock: Clock, camera: FrameSource, last_seq: int, tick_t: float, period: float
) -> None:
    """Frame-driven ticks (``mission.tick_on_frame``): the next tick begins when a frame newer
    than ``last_seq`` (the last one looked at) arrives, but not before half a period has passed
    since this tick began at ``tick_t`` and not after a whole period (the timer's rate is the
    floor)."""
    earliest, deadline = tick_t + period / 2, tick_t + period
    await clock.sleep(max(0.0, earliest - clock.now()))
    remaining = deadline - clock.now()
    if remaining <= 0:
        return
    try:
        await camera.wait_newer(last_seq, remaining)
    except CameraError:  # no new frame in time (or the camera ended): the timer's tick
        await clock.sleep(max(0.0, deadline - clock.now()))
