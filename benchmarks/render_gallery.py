"""Render the example frames shown in docs/SIMULATION.md into docs/images/. Run::

    .venv/bin/python benchmarks/render_gallery.py

Each picture is one frame of ``sitl_stub.render`` with the default look (noise, glints, exposure
drift), except ``render_glint_flow.jpg``: a crop of two frames 1/30 s apart, enlarged twice, with
the Lucas-Kanade tracks of the glints (green, drawn 10x longer) on the second: what the paper's
detector keys on. ``gallery_randomised.png`` is a grid of scenes with the renderer's domain
randomisation, one row per boat family, drawn as ``bench_detector.py --randomise`` draws them
(``detector_dataset.randomised_scenes``, seeds from 700000; scored frames, with their noise and
JPEG), as a 256-colour PNG.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from detector_dataset import randomised_scenes, render_scene
from PIL import Image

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


GALLERY_SEED = 700_000
TILE = (176, 132)


def randomised_grid(per_family: int = 5) -> np.ndarray:
    """One row per boat family (its name in the first tile), ``per_family`` scenes each."""
    rows: list[list[np.ndarray]] = []
    for k, scene in enumerate(randomised_scenes(GALLERY_SEED, per_family, 0)):
        if k % per_family == 0:
            rows.append([])
        tile = cv2.resize(render_scene(scene).frames[-1], TILE, interpolation=cv2.INTER_AREA)
        if k % per_family == 0 and scene.appearance is not None:
            name = scene.appearance.target.family.value
            cv2.putText(tile, name, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3)
            cv2.putText(tile, name, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
        rows[-1].append(tile)
    grid = np.vstack([np.hstack(r) for r in rows])
    grid[:, TILE[0] :: TILE[0]] = 0  # thin separators
    grid[TILE[1] :: TILE[1], :] = 0
    return grid


def write_png(path: Path, img: np.ndarray) -> None:
    """A 256-colour PNG (the grid's photographs would be over 1 MB in true colour)."""
    rgb = Image.fromarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    rgb.quantize(256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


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
    grid = OUT / "gallery_randomised.png"
    write_png(grid, randomised_grid())
    print(grid, f"{grid.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
