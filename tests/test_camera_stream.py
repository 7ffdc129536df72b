"""The stub's camera stream: MJPEG over HTTP with capture stamps, ground truth and faults."""

from __future__ import annotations

import asyncio
import json
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from flightapp.vision.frames import Frame
from flightapp.vision.mjpeg import StreamError, mjpeg_frames
from sitl_stub.camera_server import CameraService
from sitl_stub.scenario import Fault, FaultKind, Scenario, build_world, load_scenario
from sitl_stub.world import World

FPS = 20.0


class Ticker:
    """Steps a world in real time on a thread, as the stub's loop does, and feeds the camera."""

    def __init__(self, world: World, camera: CameraService, lock: threading.Lock) -> None:
        self.world, self.camera, self.lock = world, camera, lock
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            with self.lock:
                self.world.step(0.01, np.zeros(3), None, False)
                self.camera.on_tick(self.world)
            time.sleep(0.01)

    def __enter__(self) -> Ticker:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


@pytest.fixture
def scenario() -> Scenario:
    # Vehicle hovering 10 m above a boat 2 m north: the boat is in view.
    return load_scenario(
        None,
        {
            "camera.fps": FPS,
            "camera.width_px": 320,
            "camera.height_px": 240,
            "boat.north_m": 2.0,
            "boat.east_m": 0.0,
            "pad.height_m": 10.0,
        },
    )


@pytest.fixture
def service(scenario: Scenario, tmp_path: Path) -> Iterator[tuple[CameraService, Ticker]]:
    world = build_world(scenario)
    lock = threading.Lock()
    cam = CameraService(scenario, world, "127.0.0.1", 0, tmp_path / "rec.mp4", world_lock=lock)
    cam.start()
    try:
        with Ticker(world, cam, lock) as ticker:
            yield cam, ticker
    finally:
        cam.stop()


async def take(url: str, n: int, timeout_s: float = 5.0) -> list[Frame]:
    frames: list[Frame] = []
    async for f in mjpeg_frames(url, timeout_s=timeout_s):
        frames.append(f)
        if len(frames) == n:
            break
    return frames


def test_stream_carries_images_sequence_numbers_stamps_and_truth(
    service: tuple[CameraService, Ticker],
) -> None:
    cam, _ = service
    frames = asyncio.run(take(cam.url, 6))
    assert all(f.image.shape == (240, 320, 3) for f in frames)
    seqs = [f.seq for f in frames]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    now = time.monotonic()
    assert all(0.0 <= now - f.capture_monotonic_s < 2.0 for f in frames)
    stamps = [f.capture_monotonic_s for f in frames]
    assert np.all(np.diff(stamps) > 0)
    truth = frames[-1].truth
    assert truth is not None and truth["in_view"]
    # The boat is 2 m north of the vehicle: above the image centre, not to the side.
    assert truth["dy"] < -10 and abs(truth["dx"]) < 2
    sims = [f.sim_time_s for f in frames]
    assert all(s is not None for s in sims)


def test_opencv_opens_the_stream_as_plain_mjpeg(service: tuple[CameraService, Ticker]) -> None:
    cam, _ = service
    cap = cv2.VideoCapture(cam.url, cv2.CAP_FFMPEG, [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, 10_000])
    try:
        assert cap.isOpened()
        ok, image = cap.read()
        assert ok and image.shape == (240, 320, 3)
    finally:
        cap.release()


def test_single_frame_and_truth_endpoints(service: tuple[CameraService, Ticker]) -> None:
    cam, _ = service
    base = cam.url.removesuffix("/stream")
    asyncio.run(take(cam.url, 1))
    with urllib.request.urlopen(base + "/frame.jpg", timeout=5) as r:
        assert r.headers["Content-Type"] == "image/jpeg"
        assert int(r.headers["X-Frame-Seq"]) >= 0
        image = cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (240, 320, 3)
    with urllib.request.urlopen(base + "/truth", timeout=5) as r:
        assert json.load(r)["in_view"] is True


def test_blackout_stalls_the_stream_and_it_resumes(service: tuple[CameraService, Ticker]) -> None:
    cam, _ = service

    async def run() -> tuple[float, int]:
        gen = mjpeg_frames(cam.url, timeout_s=5.0)
        first = await anext(gen)
        cam.apply_fault(Fault(at_s=0, kind=FaultKind.CAMERA_BLACKOUT, duration_s=1.0))
        t0 = time.monotonic()
        nxt = await anext(gen)
        while nxt.capture_monotonic_s < t0:  # a frame already in flight may still arrive
            nxt = await anext(gen)
        await gen.aclose()
        return time.monotonic() - t0, nxt.seq - first.seq

    gap_s, seq_jump = asyncio.run(run())
    assert gap_s >= 0.9, "no frame is served during the blackout"
    # the ticker may run slow on a loaded machine: half the frames of the gap is the bar
    assert seq_jump > FPS * 0.5, "frames captured during the blackout are lost, not queued"


def test_frame_delay_serves_old_frames_with_their_true_stamps(
    service: tuple[CameraService, Ticker],
) -> None:
    cam, _ = service
    cam.apply_fault(Fault(at_s=0, kind=FaultKind.FRAME_DELAY, value=0.4))
    time.sleep(0.6)
    frames = asyncio.run(take(cam.url, 4))
    ages = [time.monotonic() - f.capture_monotonic_s for f in frames]
    assert min(ages) >= 0.35


def test_a_stalled_stream_raises_a_named_error(service: tuple[CameraService, Ticker]) -> None:
    cam, _ = service
    cam.apply_fault(Fault(at_s=0, kind=FaultKind.CAMERA_BLACKOUT, duration_s=5.0))
    with pytest.raises(StreamError, match="no frame"):
        asyncio.run(take(cam.url, 50, timeout_s=0.5))


def test_fault_endpoint_validates_and_forwards(service: tuple[CameraService, Ticker]) -> None:
    cam, _ = service
    got: list[Fault] = []
    cam.on_fault_request = got.append
    base = cam.url.removesuffix("/stream")
    body = json.dumps({"at_s": 0, "kind": "wind_gust", "value": 5.0}).encode()
    with urllib.request.urlopen(urllib.request.Request(base + "/fault", data=body), timeout=5):
        pass
    assert got and got[0].kind == FaultKind.WIND_GUST
    for bad in ({"at_s": 0, "kind": "meteor"}, {"at_s": 0, "kind": "pilot_mode", "mode": "WARP"}):
        body = json.dumps(bad).encode()
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(urllib.request.Request(base + "/fault", data=body), timeout=5)
        assert e.value.code == 400
        e.value.close()
    assert len(got) == 1, "a rejected fault is not forwarded"


def test_recording_writes_a_readable_video(scenario: Scenario, tmp_path: Path) -> None:
    world = build_world(scenario)
    lock = threading.Lock()
    cam = CameraService(scenario, world, "127.0.0.1", 0, tmp_path / "rec.mp4", world_lock=lock)
    cam.start()
    with Ticker(world, cam, lock):
        asyncio.run(take(cam.url, 5))
    cam.stop()
    cap = cv2.VideoCapture(str(tmp_path / "rec.mp4"))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    assert n >= 5


def test_the_stubs_camera_renders_the_scenarios_appearance(
    scenario: Scenario, tmp_path: Path
) -> None:
    """``appearance:`` keys reach the served frames (not only the world's boat size)."""

    def one_frame(s: Scenario) -> np.ndarray:
        world = build_world(s)
        lock = threading.Lock()
        cam = CameraService(s, world, "127.0.0.1", 0, None, world_lock=lock)
        cam.start()
        try:
            with Ticker(world, cam, lock):
                frames = asyncio.run(take(cam.url, 3))
        finally:
            cam.stop()
        return frames[-1].image.astype(np.float64)

    styled = scenario.model_copy(
        update={"appearance": scenario.appearance.model_copy(update={"randomise": True})}
    )
    assert np.abs(one_frame(styled) - one_frame(scenario)).mean() > 5.0
