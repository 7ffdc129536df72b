"""Frame-driven control ticks (``mission.tick_on_frame``, flightapp/mission_loop.py): with the
tracker, a tick begins as soon as a new frame arrives instead of on the next 20 Hz timer tick; the
pixel controllers keep the fixed rate they were trained at. Flown in-process on the virtual
clock, so the tick times are the simulation's, not the machine's."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import pytest
from test_mission import fly

from flightapp.flightlog import read_jsonl
from flightapp.vision.frames import Frame
from flightapp.vision.sources import FrameSource, SourceStalled, SourceState
from sitl_stub.inprocess import SIM_DT_S, InProcessCamera, InProcessVehicle
from sitl_stub.outcome import classify

pytestmark = pytest.mark.timeout(300)

FPS = 30.0


class VirtualStream:
    """The in-process camera as a ``FrameSource``: ``wait_newer`` waits on the virtual clock."""

    name = "in-process"
    state = SourceState.STREAMING

    def __init__(self, camera: InProcessCamera, vehicle: InProcessVehicle) -> None:
        self.camera, self.clock = camera, vehicle.clock
        self.waits = 0

    def latest(self) -> Frame | None:
        return self.camera.latest()

    async def wait_newer(self, seq: int, timeout_s: float) -> Frame:
        self.waits += 1
        deadline = self.clock.now() + timeout_s
        while True:
            frame = self.camera.latest()
            if frame is not None and frame.seq > seq:
                return frame
            if self.clock.now() >= deadline:
                raise SourceStalled(f"no new frame for {timeout_s:.3f} s")
            await self.clock.sleep(SIM_DT_S)

    async def __aenter__(self) -> VirtualStream:
        return self

    async def __aexit__(self, *exc: Any) -> None:
        return None


def tracking_ticks(logdir: Path) -> list[dict[str, Any]]:
    ticks = read_jsonl(logdir / "ticks.jsonl")
    return [t for t in ticks if t["phase"] == "track" and t["height_m"] and t["height_m"] > 2.0]


def test_track_ticks_on_each_frame_and_lands(tmp_path: Path) -> None:
    streams: list[VirtualStream] = []

    def wrap(camera: InProcessCamera, vehicle: InProcessVehicle) -> VirtualStream:
        streams.append(VirtualStream(camera, vehicle))
        assert isinstance(streams[-1], FrameSource)  # what the mission checks for
        return streams[-1]

    config = {"controller.kind": "track"}
    result, world, _, logdir = fly(tmp_path / "frames", config=config, fps=FPS, camera_wrap=wrap)
    assert result.outcome == "landed", result.reason
    assert classify(world) == "touchdown_deck"
    assert streams[0].waits > 100
    ticks = tracking_ticks(logdir)
    span = ticks[-1]["loop_t"] - ticks[0]["loop_t"]
    # The in-process camera renders on 10 ms simulation steps: a 30 fps camera gives a frame
    # every 40 ms (25 Hz), above the timer's 20 Hz; each tick begins on the step its frame came.
    assert len(ticks) / span > 23.0
    assert statistics.median(t["det_age_s"] for t in ticks) <= SIM_DT_S + 1e-6
    on_frames_age = statistics.mean(t["det_age_s"] for t in ticks)

    # The same flight on the timer: 20 Hz, and the detection waits for the tick.
    timer = {**config, "mission.tick_on_frame": False}
    result, _, _, logdir = fly(tmp_path / "timer", config=timer, fps=FPS, camera_wrap=VirtualStream)
    assert result.outcome == "landed", result.reason
    ticks = tracking_ticks(logdir)
    span = ticks[-1]["loop_t"] - ticks[0]["loop_t"]
    assert 19.0 < len(ticks) / span < 21.0
    # 20 Hz ticks on 25 Hz frames: ages of 0-40 ms by turns (10 ms steps), 15-20 ms on average
    # (the median sits on a step, where the flight's length decides it); measured 2026-12-24:
    # 15.0 ms on the timer against 2.5 ms on frames
    timer_age = statistics.mean(t["det_age_s"] for t in ticks)
    assert timer_age > on_frames_age + SIM_DT_S / 2


def test_the_p_controller_keeps_its_fixed_rate_with_a_frame_source(tmp_path: Path) -> None:
    """Its observation is per step (trained at ``control_period_s``): never ticked on frames."""
    streams: list[VirtualStream] = []

    def wrap(camera: InProcessCamera, vehicle: InProcessVehicle) -> VirtualStream:
        streams.append(VirtualStream(camera, vehicle))
        return streams[-1]

    result, _, _, logdir = fly(tmp_path, fps=FPS, camera_wrap=wrap)
    assert result.outcome == "landed", result.reason
    assert streams[0].waits == 0
    ticks = tracking_ticks(logdir)
    assert 19.0 < len(ticks) / (ticks[-1]["loop_t"] - ticks[0]["loop_t"]) < 21.0


def test_the_virtual_clock_keeps_the_world_within_one_step_whatever_the_sleeps() -> None:
    """Sleeps that end between two simulation steps (a frame wait's polls, half a control
    period) must not let the clock run ahead of the world: frames would then carry capture
    times that fall further and further behind the mission's clock."""
    import asyncio

    from sitl_stub.inprocess import VirtualClock

    world_t = [0.0]

    def step(dt: float) -> None:
        world_t[0] += dt

    clock = VirtualClock(step)

    async def sleeper() -> None:
        for i in range(2000):
            await clock.sleep(0.004 if i % 3 else 0.025)

    asyncio.run(sleeper())
    assert clock.now() > 20.0
    assert 0.0 <= clock.now() - world_t[0] < SIM_DT_S + 1e-9
