"""Time the stub's camera renderer on one core over a realistic approach.

A vehicle follows a boat under way (sea state 1 and 3, 5 m/s wind with gusts) and descends from
20 m to about 2 m above its deck while weaving, so the camera tilts (up to the 35-degree limit) and
the boat drifts in and out of the middle of the view; every frame of the approach is rendered at
640x480 and timed. Only ``Renderer.render`` is timed, not the world's step. Run::

    .venv/bin/python benchmarks/bench_render.py [--frames N] [--randomise]

Prints median and p99 milliseconds per frame and the frame rate those give, for clean frames,
the defaults (sensor noise, glints, exposure drift) and the defaults plus JPEG artefacts.
``--randomise`` adds the renderer's domain randomisation: randomised appearances (seeds 0-3,
a quarter of the frames each: whatever they draw) and one with everything on (shore, dock with
moored boats, six buoys, a moving second boat, whitecaps, auto-exposure, motion blur and lens
distortion).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core for numpy's BLAS too; set before numpy is imported

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from sitl_stub.boat import BoatMotion, BoatParams, initial_boat  # noqa: E402
from sitl_stub.render import Renderer, RenderParams, frame_inputs  # noqa: E402
from sitl_stub.render_appearance import sample_appearance  # noqa: E402
from sitl_stub.vehicle import initial_vehicle  # noqa: E402
from sitl_stub.wind import WindParams  # noqa: E402
from sitl_stub.world import World, WorldParams  # noqa: E402

FPS = 30.0
CONFIGS = {
    "clean": [RenderParams.clean()],
    "default": [RenderParams()],
    "jpeg q80": [RenderParams(jpeg_quality=80)],
}
EVERYTHING = {
    "shoreline": True,
    "dock": True,
    "buoys": 6,
    "second_boat": True,
    "second_boat_speed_m_s": 3.0,
    "whitecaps": 0.05,
    "auto_exposure": 115.0,
    "motion_blur_px": 6.0,
    "distortion_k1": -0.1,
}
RANDOMISED = {
    "randomised": [RenderParams(appearance=sample_appearance(seed)) for seed in range(4)],
    "all on": [RenderParams(appearance=sample_appearance(0, **EVERYTHING))],
}


def approach(sea_state: int, seed: int) -> World:
    boat = BoatParams(sea_state=sea_state, motion=BoatMotion.RANDOM, speed_m_s=2.0)
    params = WorldParams(boat=boat, wind=WindParams(speed_m_s=5.0, gust_sigma_m_s=1.0), seed=seed)
    start = (0.0, 0.0, -(boat.deck_height_m + 20.0))
    return World(params, initial_vehicle(start), initial_boat(boat, 3.0, -2.0, 0.4))


def time_sequence(params: RenderParams, sea_state: int, frames: int) -> list[float]:
    world = approach(sea_state, seed=sea_state)
    renderer = Renderer(world.params.camera, world.params.boat, params, seed=1)
    descent_m_s = min(1.5, 18.0 / (frames / FPS))  # 20 m down to about 2 m above the deck
    out = []
    for k in range(frames):
        t = k / FPS
        # Follow the boat and weave around it: the accelerations tilt the camera.
        bpose = world.boat_pose()
        to_boat = np.array([bpose.north_m, bpose.east_m]) - world.vehicle.pos_m[:2]
        weave = 3.0 * np.array([np.sin(0.9 * t), np.cos(0.7 * t)])
        horizontal = bpose.vel_ned_m_s[:2] + 0.5 * to_boat + weave
        cmd = np.array([horizontal[0], horizontal[1], descent_m_s])
        world.step(1.0 / FPS, cmd, 0.3 * np.sin(0.2 * t), True)
        inputs = frame_inputs(world)
        start = time.perf_counter()
        renderer.render(inputs)
        out.append(time.perf_counter() - start)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=400, help="frames per sea state")
    parser.add_argument("--randomise", action="store_true", help="also randomised appearances")
    args = parser.parse_args()
    configs = {**CONFIGS, **(RANDOMISED if args.randomise else {})}
    cv2.setNumThreads(1)
    print(f"python {platform.python_version()}, numpy {np.__version__}, opencv {cv2.__version__}")
    print(f"640x480, {args.frames} frames per sea state (1 and 3), one thread\n")
    print(f"{'config':<10} {'median ms':>10} {'p99 ms':>8} {'fps (median)':>13} {'fps (p99)':>10}")
    for name, variants in configs.items():
        times = []
        for sea_state in (1, 3):
            for params in variants:
                time_sequence(params, sea_state, 10)  # warm-up: caches, first-call costs
                times += time_sequence(params, sea_state, args.frames // len(variants))
        ms = np.array(times) * 1000.0
        med, p99 = float(np.median(ms)), float(np.percentile(ms, 99))
        print(f"{name:<10} {med:>10.2f} {p99:>8.2f} {1000 / med:>13.0f} {1000 / p99:>10.0f}")


if __name__ == "__main__":
    main()
