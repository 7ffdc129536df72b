"""The mission's camera intake (flightapp/frame_intake.py): each frame is looked at once, a frozen
image under fresh stamps is not news, the detection keeps its capture time and frame number."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np

from flightapp.frame_intake import FrameIntake
from flightapp.vision.frames import Frame


class Camera:
    def __init__(self) -> None:
        self.frame: Frame | None = None

    def latest(self) -> Frame | None:
        return self.frame


class Detector:
    def __init__(self) -> None:
        self.calls = 0

    def detect(self, image: Any) -> Any:
        self.calls += 1
        return ("det", int(image[0, 0, 0]))


async def inline(fn: Any, *args: Any) -> Any:
    return fn(*args)


def frame(seq: int, t: float, value: int) -> Frame:
    return Frame(np.full((48, 64, 3), value, np.uint8), seq, t)


def test_each_frame_is_detected_once_and_a_frozen_image_is_not_news() -> None:
    camera, detector, events = Camera(), Detector(), []
    intake = FrameIntake(camera, detector, inline, lambda kind, **f: events.append((kind, f)))
    asyncio.run(intake.update())
    assert detector.calls == 0 and intake.frame_age(5.0) is None  # no camera frame yet

    camera.frame = frame(1, 10.0, 7)
    asyncio.run(intake.update())
    asyncio.run(intake.update())  # the same frame again: not looked at twice
    assert detector.calls == 1
    assert (intake.detection, intake.detection_t, intake.detection_seq) == (("det", 7), 10.0, 1)
    assert intake.detection_age(10.25) == 0.25

    for seq in (2, 3):  # new stamps, the same pixels: a frozen camera
        camera.frame = frame(seq, 10.0 + seq, 7)
        asyncio.run(intake.update())
    assert detector.calls == 1 and intake.detection_seq == 1
    assert intake.frame_age(13.0) == 3.0  # counted from the last frame that changed
    assert [k for k, _ in events] == ["warning"]  # said once, not on every frozen frame
    assert intake.seen_frame is camera.frame

    camera.frame = frame(4, 14.0, 9)  # the image moves again
    asyncio.run(intake.update())
    assert detector.calls == 2 and intake.detection == ("det", 9) and intake.frame_age(14.0) == 0.0
