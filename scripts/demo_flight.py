"""The README's main job until ``flightapp land`` exists: a scripted landing against the stub.

It starts ``python -m sitl_stub`` (camera recorded to video), connects with MAVSDK, takes off,
and then, in offboard, steers on the boat's pixel offset read from the stub's camera stream and
descends at a constant rate until it touches down. Then it prints a summary judged on the stub's
ground truth and writes a plot.

HONEST LIMIT: the offset it steers on is the stub's *ground truth* (the ``X-Truth`` header), not
the detector (the detector and the learned policy are later work). It shows the test bed, the
MAVLink link and the camera stream working together; it is not the product's landing.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from mavsdk import log_subscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityBodyYawspeed
from mavsdk.asyncio.plugins.telemetry import LandedState, TelemetryAsync

from flightapp.plots import plot_flight
from flightapp.vision.frames import Frame
from flightapp.vision.geometry import level_offset
from flightapp.vision.mjpeg import mjpeg_frames

SEARCH_ALT_M = 10.0
DESCENT_M_S = 0.5
KP_PER_S = 0.6
"""Horizontal speed per metre of offset (m/s per m)."""
MAX_SPEED_M_S = 1.0
CONE_M_PER_M = 0.15
"""Descend only while the boat is within this horizontal offset per metre of height."""
FOCAL_PX = 320.0
"""640 px wide with a 90 degree field of view: the stub's default camera."""
TICK_S = 0.05


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_stub(out: Path, port: int, extra: list[str]) -> tuple[subprocess.Popen[str], str]:
    cmd = [
        sys.executable,
        "-m",
        "sitl_stub",
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--camera-port",
        "0",
        "--record",
        str(out / "camera.mp4"),
        "--outcome",
        str(out / "outcome.json"),
        *extra,
    ]
    log = (out / "stub.log").open("w")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True)
    assert proc.stdout is not None
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if line.startswith("sitl_stub ready"):
            fields = dict(f.split("=", 1) for f in line.split()[2:] if "=" in f)
            return proc, fields["camera"]
    proc.kill()
    raise RuntimeError(f"sitl_stub did not start; see {out / 'stub.log'}")


async def wait_for(what: str, check: Any, timeout_s: float, period_s: float = 0.2) -> None:
    deadline = time.monotonic() + timeout_s
    while not await check():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(period_s)


async def fly(mavlink_port: int, camera_url: str, errors: list[tuple[float, float]]) -> str:
    log_subscribe(lambda *a: True)
    async with Mavsdk(
        Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
    ) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{mavlink_port}")
        drone = await m.first_autopilot(timeout_s=15.0)
        if drone is None:
            raise TimeoutError("no autopilot")
        action, offboard, tel = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)

        async def healthy() -> bool:
            h = await tel.health()
            return bool(h.is_armable and h.is_global_position_ok and h.is_home_position_ok)

        await wait_for("vehicle health", healthy, 30.0)
        await action.set_takeoff_altitude(SEARCH_ALT_M)
        await action.arm()
        await action.takeoff()
        print(f"armed, taking off to {SEARCH_ALT_M} m")

        async def at_altitude() -> bool:
            return (await tel.position()).relative_altitude_m > SEARCH_ALT_M - 0.5

        await wait_for("take-off altitude", at_altitude, 30.0)
        latest: dict[str, Frame] = {}

        async def camera() -> None:
            async for frame in mjpeg_frames(camera_url):
                latest["frame"] = frame

        cam_task = asyncio.create_task(camera())
        try:
            await offboard.set_velocity_body(VelocityBodyYawspeed(0, 0, 0, 0))
            await offboard.start()
            print("offboard: tracking the boat")
            return await track(offboard, tel, action, latest, errors)
        finally:
            cam_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await cam_task


async def track(
    offboard: OffboardAsync,
    tel: TelemetryAsync,
    action: ActionAsync,
    latest: dict[str, Frame],
    errors: list[tuple[float, float]],
) -> str:
    t0 = time.monotonic()
    while time.monotonic() - t0 < 180.0:
        await asyncio.sleep(TICK_S)
        if await tel.landed_state() == LandedState.ON_GROUND:
            await offboard.set_velocity_body(VelocityBodyYawspeed(0, 0, 0, 0))
            await action.disarm()
            return "touched down"
        frame = latest.get("frame")
        truth = frame.truth if frame else None
        fresh = frame is not None and time.monotonic() - frame.capture_monotonic_s < 0.5
        if not (fresh and truth and truth["in_view"]):
            # Lost: stop and climb to widen the view (the paper's active-perception step).
            await offboard.set_velocity_body(VelocityBodyYawspeed(0, 0, -0.5, 0))
            continue
        dx, dy, h = truth["dx"], truth["dy"], max(truth["h"], 0.3)
        errors.append((time.monotonic() - t0, math.hypot(dx, dy)))
        att = await tel.attitude_euler()
        # Undo the camera's tilt: accelerating tilts the vehicle and moves the boat in the image.
        fwd, right = level_offset(
            dx, dy, FOCAL_PX, math.radians(att.roll_deg), math.radians(att.pitch_deg)
        )
        fwd, right = fwd * h, right * h
        speed = KP_PER_S * math.hypot(fwd, right)
        scale = min(1.0, MAX_SPEED_M_S / speed) if speed > 0 else 0.0
        down = DESCENT_M_S if math.hypot(fwd, right) < CONE_M_PER_M * h else 0.0
        await offboard.set_velocity_body(
            VelocityBodyYawspeed(KP_PER_S * fwd * scale, KP_PER_S * right * scale, down, 0.0)
        )
    await offboard.stop()
    await action.return_to_launch()

    async def disarmed() -> bool:
        return not await tel.armed()

    await wait_for("the return to launch to end", disarmed, 120.0)
    return "gave up after 180 s: returned to launch"


def stop_stub(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def summarise(out: Path, result: str, errors: list[tuple[float, float]]) -> dict[str, Any]:
    outcome = json.loads((out / "outcome.json").read_text())
    td = outcome.get("final_touchdown") or {}
    summary = {
        "result": result,
        "outcome": outcome["outcome"],
        "touchdown_error_m": td.get("error_m"),
        "impact_speed_m_s": td.get("impact_speed_m_s"),
        "sim_time_s": outcome["sim_time_s"],
        "max_tilt_deg": outcome["max_tilt_deg"],
        "armed_at_end": outcome["armed"],
        "steering_input": "stub ground truth (not the detector yet)",
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot_flight(
        outcome["track"],
        errors,
        out / "flight.png",
        title=f"scripted landing: {outcome['outcome']}",
    )
    return summary


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/demo"))
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override passed to the stub (repeatable)",
    )
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    port = free_udp_port()
    extra = [a for kv in args.set for a in ("--set", kv)]
    proc, camera_url = start_stub(args.out, port, extra)
    print(f"stub running; watch the camera at {camera_url.removesuffix('/stream')}/")
    errors: list[tuple[float, float]] = []
    try:
        result = asyncio.run(fly(port, camera_url, errors))
    finally:
        stop_stub(proc)
    summary = summarise(args.out, result, errors)
    for k, v in summary.items():
        print(f"{k:>18}: {v}")
    print(f"plot: {args.out / 'flight.png'}  video: {args.out / 'camera.mp4'}")
    return 0 if summary["outcome"] == "touchdown_deck" and not summary["armed_at_end"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
