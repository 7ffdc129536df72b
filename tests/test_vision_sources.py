"""Camera sources: files, the stub's stream, stalls and reconnects, and bad source names."""

from __future__ import annotations

import asyncio
import re
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_camera_stream import Ticker

from flightapp.errors import CameraError
from flightapp.vision.capture import has_gstreamer
from flightapp.vision.sources import (
    FrameSource,
    SourceEnded,
    SourceOpenError,
    SourceOptions,
    SourceStalled,
    SourceState,
    guess_kind,
    open_source,
)
from sitl_stub.camera_server import CameraService
from sitl_stub.scenario import Fault, FaultKind, build_world, load_scenario

N_FRAMES = 12


@pytest.fixture
def video(tmp_path: Path) -> Path:
    """A short video whose frames carry their index as brightness."""
    path = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 30.0, (160, 120))
    assert writer.isOpened()
    for i in range(N_FRAMES):
        writer.write(np.full((120, 160, 3), 10 + 15 * i, np.uint8))
    writer.release()
    return path


FAST = SourceOptions(realtime=False, stall_timeout_s=2.0)


async def read_all(source: FrameSource, limit: int = 1000, seq: int = -1) -> list[int]:
    seqs = []
    while len(seqs) < limit:
        try:
            frame = await source.wait_newer(seq, 5.0)
        except SourceEnded:
            break
        seq = frame.seq
        seqs.append(seq)
    return seqs


async def test_a_video_file_is_read_to_its_end_with_rising_sequence_numbers(video: Path) -> None:
    async with open_source(str(video), options=FAST) as cam:
        frame = await cam.wait_newer(-1, 5.0)
        assert frame.image.shape == (120, 160, 3)
        seqs = [frame.seq, *await read_all(cam, seq=frame.seq)]
        assert cam.state is SourceState.ENDED
    assert seqs == sorted(set(seqs)) and seqs[-1] <= N_FRAMES - 1
    assert cam.state is SourceState.CLOSED


async def test_the_end_of_a_file_never_replaces_its_last_unread_frame(video: Path) -> None:
    """The reader can read the whole clip and its end before the loop runs once (a loaded
    machine; here the loop is blocked on purpose): the newest frame still arrives, then the
    end. Before, the end replaced the unread frame and the source ended with no frame."""
    async with open_source(str(video), options=FAST) as cam:
        time.sleep(1.0)  # noqa: ASYNC251  (blocks the loop: the reader posts every frame, the end)
        frame = await cam.wait_newer(-1, 5.0)
        assert frame.seq == N_FRAMES - 1
        with pytest.raises(SourceEnded):
            await cam.wait_newer(frame.seq, 5.0)


async def test_a_looping_file_keeps_delivering_past_its_end(video: Path) -> None:
    opts = SourceOptions(realtime=False, loop=True)
    async with open_source(str(video), "file", opts) as cam:
        seqs = await read_all(cam, limit=3 * N_FRAMES)
        assert cam.state is SourceState.STREAMING
    assert len(seqs) == 3 * N_FRAMES and seqs == sorted(seqs)


async def test_a_slow_consumer_gets_the_newest_frame_not_a_backlog(video: Path) -> None:
    opts = SourceOptions(realtime=False, loop=True)
    async with open_source(str(video), "file", opts) as cam:
        first = await cam.wait_newer(-1, 5.0)
        # Poll the reader's counter (an Event would need a hook in the source for the test).
        while cam.stats.frames < first.seq + 3 * N_FRAMES:  # noqa: ASYNC110
            await asyncio.sleep(0.01)
        newest = cam.latest()
        assert newest is not None and newest.seq > first.seq + N_FRAMES
        assert cam.stats.dropped > N_FRAMES, "unread frames were replaced, not queued"


@pytest.mark.parametrize(
    ("spec", "kind", "says"),
    [
        ("/nonexistent/clip.mp4", None, "no such file"),
        ("/dev/video99", None, "no such device"),
        ("rtsp://cam", "thermal", "unknown camera kind"),
        ("ftp://cam", "stub", "needs an http:// URL"),
        ("", "file", "empty"),
    ],
)
def test_a_bad_source_is_refused_with_its_name(spec: str, kind: str | None, says: str) -> None:
    with pytest.raises(SourceOpenError, match=says) as e:
        open_source(spec, kind)
    assert spec in str(e.value) or not spec
    assert isinstance(e.value, CameraError)


async def test_a_file_opencv_cannot_decode_fails_on_entry_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mp4"
    bad.write_text("not a video")
    with pytest.raises(SourceOpenError, match=re.escape("notes.mp4")):
        async with open_source(str(bad), options=FAST):
            pass


@pytest.mark.skipif(has_gstreamer(), reason="this OpenCV has GStreamer")
def test_a_gstreamer_pipeline_without_gstreamer_says_so() -> None:
    with pytest.raises(SourceOpenError, match="without GStreamer"):
        open_source("videotestsrc ! videoconvert ! appsink", "gstreamer")


def test_source_kinds_are_guessed_from_the_string() -> None:
    assert guess_kind("0") == "device" and guess_kind("/dev/video2") == "device"
    assert guess_kind("http://127.0.0.1:8554/stream") == "mjpeg"
    assert guess_kind("rtsp://10.0.0.2/live") == "url"
    assert guess_kind("v4l2src ! videoconvert ! appsink") == "gstreamer"
    assert guess_kind("flight.mp4") == "file"


# -- the stub's stream ------------------------------------------------------------------------
@pytest.fixture
def stub_camera() -> Iterator[CameraService]:
    scenario = load_scenario(
        None,
        {
            "camera.fps": 20.0,
            "camera.width_px": 320,
            "camera.height_px": 240,
            "boat.north_m": 2.0,
            "boat.east_m": 0.0,
            "pad.height_m": 10.0,
        },
    )
    world = build_world(scenario)
    lock = threading.Lock()
    cam = CameraService(scenario, world, "127.0.0.1", 0, world_lock=lock)
    cam.start()
    try:
        with Ticker(world, cam, lock):
            yield cam
    finally:
        cam.stop()


async def test_the_stub_stream_keeps_its_stamps_and_truth(stub_camera: CameraService) -> None:
    async with open_source(stub_camera.url, "stub") as cam:
        a = await cam.wait_newer(-1, 5.0)
        b = await cam.wait_newer(a.seq, 5.0)
    assert b.seq > a.seq and b.capture_monotonic_s > a.capture_monotonic_s
    assert b.truth is not None and b.truth["in_view"] and b.sim_time_s is not None
    assert b.image.shape == (240, 320, 3)


async def test_a_blackout_is_detected_reported_and_the_stream_reconnects(
    stub_camera: CameraService,
) -> None:
    opts = SourceOptions(stall_timeout_s=0.3, reconnect_initial_s=0.1, reconnect_max_s=0.4)
    async with open_source(stub_camera.url, "stub", opts) as cam:
        before = await cam.wait_newer(-1, 5.0)
        stub_camera.apply_fault(Fault(at_s=0, kind=FaultKind.CAMERA_BLACKOUT, duration_s=1.5))
        with pytest.raises(SourceStalled, match="no new frame"):
            newest = cam.latest()
            assert newest is not None
            while True:  # a frame in flight may still come; then nothing
                newest = await cam.wait_newer(newest.seq, 0.5)
        states = set()
        while cam.state is not SourceState.STREAMING or cam.stats.stalls == 0:
            states.add(cam.state)
            await asyncio.sleep(0.02)
        after = await cam.wait_newer(before.seq, 5.0)
    assert cam.stats.stalls >= 1 and cam.stats.reconnects >= 1
    assert states & {SourceState.STALLED, SourceState.RECONNECTING}
    assert after.seq > before.seq + 10, "frames captured during the blackout were not queued"


async def test_a_dead_url_retries_with_backoff_after_a_good_start(
    stub_camera: CameraService,
) -> None:
    opts = SourceOptions(stall_timeout_s=0.3, reconnect_initial_s=0.05, reconnect_max_s=0.2)
    async with open_source(stub_camera.url, "stub", opts) as cam:
        await cam.wait_newer(-1, 5.0)
        stub_camera.stop()  # the server goes away for good
        while cam.stats.reconnects < 3:  # noqa: ASYNC110 (polling the reader's counter)
            await asyncio.sleep(0.05)
        assert cam.state in (SourceState.RECONNECTING, SourceState.STALLED)
        assert "connect" in cam.stats.last_error or "closed" in cam.stats.last_error


async def test_a_refused_connection_fails_on_entry() -> None:
    with pytest.raises(SourceOpenError, match=re.escape("127.0.0.1:9")):
        async with open_source("http://127.0.0.1:9/stream", "stub"):
            pass


async def test_a_url_is_read_through_opencvs_ffmpeg(stub_camera: CameraService) -> None:
    async with open_source(stub_camera.url, "url", SourceOptions(open_timeout_s=10.0)) as cam:
        a = await cam.wait_newer(-1, 10.0)
        b = await cam.wait_newer(a.seq, 10.0)
    assert b.seq > a.seq and b.image.shape == (240, 320, 3)
    assert a.truth is None, "OpenCV does not see the stub's headers"
