"""Render the example frames shown in docs/SIMULATION.md into docs/images/. Run::

    .venv/bin/python benchmarks/render_gallery.py

Each picture is one frame of ``sitl_stub.render`` with the default look (noise, glints, exposure
drift), except ``render_glint_flow.jpg``: a crop of two frames 1/30 s apart, enlarged twice, with
the Lucas-Kanade tracks of the glints (green, drawn 10x longer) on the second: what the paper's
detector keys on.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from sitl_stub.boat import BoatMotion, BoatParams, initial_boat
from sitl_stub.render import Renderer, RenderParams, frame_inputs
from sitl_stub.vehicle import initial_vehicle
from sitl_stub.wind import WindParams
from sitl_stub.world import World, WorldParams

OUT = Path(__file__).resolve().parent.parent / "docs" / "images"
JPEG = [cv2.IMWRITE_JPEG_QUALITY, 85]


def scene(
    height_m: float,
    boat_ne_m: tuple[float, float],
    *,
    heading_deg: float = 30.0,
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
    speed_m_s: float = 0.0,
    sea_state: int = 1,
    wind_m_s: float = 4.0,
) -> World:
    motion = BoatMotion.STRAIGHT if speed_m_s > 0 else BoatMotion.STATIC
    boat = BoatParams(sea_state=sea_state, motion=motion, speed_m_s=speed_m_s)
    params = WorldParams(boat=boat, wind=WindParams(speed_m_s=wind_m_s), seed=5)
    vehicle = initial_vehicle((0.0, 0.0, -(boat.deck_height_m + height_m)))
    vehicle = replace(
        vehicle,
        roll_rad=np.asarray(math.radians(roll_deg)),
        pitch_rad=np.asarray(math.radians(pitch_deg)),
    )
    state = initial_boat(boat, boat_ne_m[0], boat_ne_m[1], math.radians(heading_deg))
    return World(params, vehicle, state)


def render(world: World, params: RenderParams | None = None) -> np.ndarray:
    renderer = Renderer(world.params.camera, world.params.boat, params or RenderParams(), seed=5)
    return renderer.render(frame_inputs(world))


def glint_flow() -> np.ndarray:
    world = scene(10.0, (300.0, 0.0), sea_state=2, wind_m_s=6.0)
    renderer = Renderer(world.params.camera, world.params.boat, RenderParams(), seed=5)
    a = renderer.render(frame_inputs(world))
    b = renderer.render(replace(frame_inputs(world), t_s=1 / 30))
    ga, gb = (cv2.cvtColor(x, cv2.COLOR_BGR2GRAY) for x in (a, b))
    corners = cv2.goodFeaturesToTrack(ga, maxCorners=300, qualityLevel=0.05, minDistance=5)
    moved, status, _ = cv2.calcOpticalFlowPyrLK(ga, gb, corners, None)
    out = b.copy()
    for p, q, ok in zip(corners[:, 0], moved[:, 0], status[:, 0], strict=True):
        if ok:
            end = p + 10.0 * (q - p)  # motion drawn 10x longer
            cv2.line(out, tuple(int(x) for x in p), tuple(int(x) for x in end), (0, 255, 0), 1)
            cv2.circle(out, tuple(int(x) for x in p), 1, (0, 0, 255), -1)
    crop = (slice(180, 420), slice(220, 540))  # the glitter pattern, shown twice as large
    pair = [
        cv2.resize(x[crop], None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST) for x in (a, out)
    ]
    return np.hstack(pair)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    pictures = {
        "render_3m.jpg": render(scene(3.0, (0.3, 0.2), heading_deg=80.0)),
        "render_8m_tilted_wake.jpg": render(
            scene(8.0, (2.0, -1.0), roll_deg=15.0, pitch_deg=-8.0, speed_m_s=4.0, sea_state=2)
        ),
        "render_15m_sea3.jpg": render(
            scene(15.0, (-2.0, -3.0), heading_deg=-40.0, sea_state=3, wind_m_s=9.0)
        ),
        "render_half_out.jpg": render(scene(10.0, (1.0, 8.0), heading_deg=100.0)),
        "render_glint_flow.jpg": glint_flow(),
    }
    for name, img in pictures.items():
        cv2.imwrite(str(OUT / name), img, JPEG)
        print(OUT / name, f"{(OUT / name).stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
