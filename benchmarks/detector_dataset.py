"""Labelled frames for the detector, made by the stub's renderer with its ground truth.

A ``Scene`` fixes everything one sample depends on (height, where the boat appears, heading, sea,
wind, sun, camera tilt and motion, noise, compression, exposure jump, or no boat at all), and
``render_scene`` renders a short burst of frames 1/30 s apart (the detector's optical flow needs
the previous frame) with the ground truth of the last one. ``sample_scenes`` draws scenes over
the benchmark's conditions from a seed: the tuning set and the held-out report set use disjoint
seeds (``TUNE_SEED``, ``REPORT_SEED``). ``randomised_scenes`` draws scenes with the renderer's
domain randomisation (``sitl_stub.render_appearance``: boat families, colours, exposure,
distractors) from ``RANDOMISED_SEED`` on; the default scenes do not use it.

Used by ``benchmarks/bench_detector.py`` and by the rendered-frames test of the detector.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from sitl_stub.boat import (
    BoatMotion,
    BoatParams,
    boat_pose,
    initial_boat,
    make_wave_motion,
    step_boat,
)
from sitl_stub.camera_model import CameraParams, camera_pose, pixel_rays_ned
from sitl_stub.render import FrameInputs, GroundTruth, Renderer, RenderParams, ground_truth
from sitl_stub.render_appearance import Appearance, Family, sample_appearance
from sitl_stub.render_styled import appearance_boat_params, target_model

TUNE_SEED = 1_000
"""Scenes for tuning the detector's parameters."""
REPORT_SEED = 90_000
"""Held-out scenes for the scored report (never used for tuning)."""
RANDOMISED_SEED = 500_000
"""Scenes with a randomised appearance (``randomised_scenes``)."""
FRAME_DT_S = 1.0 / 30.0
BURST = 2
"""Frames per sample: the scored one and the one before it (the detectors' change stage)."""


@dataclass(frozen=True)
class Scene:
    seed: int
    height_m: float
    """Camera height above the deck (level camera; the tilt is on top)."""
    u_frac: float = 0.5
    """Where the deck centre appears, as a fraction of the image width (may be outside 0..1)."""
    v_frac: float = 0.5
    boat: bool = True
    """False: open water (the boat is placed 1 km away)."""
    heading_deg: float = 30.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    sea_state: int = 1
    wind_m_s: float = 4.0
    sun_azimuth_deg: float = 135.0
    sun_elevation_deg: float = 62.0
    noise_sigma: float = 2.0
    jpeg_quality: int | None = 85
    blur_px: float = 0.0
    boat_speed_m_s: float = 0.0
    vehicle_vel_m_s: tuple[float, float, float] = (0.0, 0.0, 0.5)
    """NED velocity of the camera between the frames of the burst (descending by default)."""
    exposure_jump: float = 1.0
    """Brightness factor applied to the scored frame only (an auto-exposure step)."""
    cloud_cover: float = 0.0
    t0_s: float = 10.0
    appearance: Appearance | None = None
    """The renderer's domain randomisation (None: the original look)."""


@dataclass(frozen=True)
class Sample:
    scene: Scene
    frames: list[NDArray[np.uint8]]
    """The burst, oldest first; the last one is scored."""
    truth: GroundTruth


_NOISE: dict[float, tuple[NDArray[np.uint8], NDArray[np.uint8]]] = {}
NOISE_MARGIN_PX = 48


def render_params(s: Scene) -> RenderParams:
    """The renderer's look for a scene. Sensor noise and JPEG are applied by ``camera_effects``
    (the same models as the renderer's): the renderer draws a new noise bank per instance,
    which costs 0.1 s, longer than rendering the burst."""
    return RenderParams(
        noise=False,
        blur_px=s.blur_px,
        sun_azimuth_deg=s.sun_azimuth_deg,
        sun_elevation_deg=s.sun_elevation_deg,
        cloud_cover=s.cloud_cover,
        appearance=s.appearance,
    )


def _burst(s: Scene, cam: CameraParams, rng: np.random.Generator) -> Iterator[FrameInputs]:
    """The inputs of the burst's frames, oldest first (the boat steps between them)."""
    moving = s.boat_speed_m_s > 0.3
    bp = scene_boat(s)
    waves = make_wave_motion(s.sea_state, rng)
    roll, pitch, yaw = (math.radians(a) for a in (s.roll_deg, s.pitch_deg, s.yaw_deg))
    cam_pos = np.array([0.0, 0.0, -(bp.deck_height_m + s.height_m)])
    pose = camera_pose(cam_pos, roll, pitch, yaw)
    if s.boat:
        ray = pixel_rays_ned(
            cam, pose, np.array(s.u_frac * cam.width_px), np.array(s.v_frac * cam.height_px)
        )
        depth = s.height_m / max(float(ray[2]), 1e-3)
        north, east = (cam_pos[:2] + depth * ray[:2]).tolist()
    else:
        north, east = 1000.0, 0.0
    state = initial_boat(bp, north, east, math.radians(s.heading_deg))
    # Back the boat up so that it reaches the placed position at the scored frame.
    n_prev = BURST - 1
    if moving:
        back = s.boat_speed_m_s * FRAME_DT_S * n_prev
        h = math.radians(s.heading_deg)
        state = replace(state, north_m=north - back * math.cos(h), east_m=east - back * math.sin(h))
    vel = np.asarray(s.vehicle_vel_m_s, np.float64)
    for k in range(BURST):
        t = s.t0_s + (k - n_prev) * FRAME_DT_S
        pos = cam_pos + vel * (k - n_prev) * FRAME_DT_S
        yield FrameInputs(
            t, camera_pose(pos, roll, pitch, yaw), boat_pose(state, waves, t), s.wind_m_s
        )
        state = step_boat(bp, state, FRAME_DT_S, rng)


def scene_boat(s: Scene) -> BoatParams:
    moving = s.boat_speed_m_s > 0.3
    bp = BoatParams(
        sea_state=s.sea_state,
        motion=BoatMotion.STRAIGHT if moving else BoatMotion.STATIC,
        speed_m_s=s.boat_speed_m_s,
    )
    return bp if s.appearance is None else appearance_boat_params(s.appearance, bp)


def scene_truth(s: Scene, camera: CameraParams | None = None) -> GroundTruth:
    """The scored frame's ground truth, without rendering."""
    cam = camera or CameraParams()
    *_, last = _burst(s, cam, np.random.default_rng(s.seed))
    return ground_truth(cam, scene_boat(s), last, s.appearance)


def render_scene(s: Scene, camera: CameraParams | None = None) -> Sample:
    cam = camera or CameraParams()
    rng = np.random.default_rng(s.seed)
    renderer = Renderer(cam, scene_boat(s), render_params(s), seed=s.seed)
    frames: list[NDArray[np.uint8]] = []
    inputs: FrameInputs | None = None
    for k, inputs in enumerate(_burst(s, cam, rng)):
        frame = renderer.render(inputs)
        if k == BURST - 1 and s.exposure_jump != 1.0:
            frame = cv2.convertScaleAbs(frame, alpha=s.exposure_jump)
        frames.append(camera_effects(frame, s.noise_sigma, s.jpeg_quality, rng))
    assert inputs is not None
    return Sample(s, frames, ground_truth(cam, scene_boat(s), inputs, s.appearance))


def _noise_bank(
    sigma: float, shape: tuple[int, ...]
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    key = (sigma, *shape)
    if key not in _NOISE:
        rng = np.random.default_rng(12345)
        big = (shape[0] + NOISE_MARGIN_PX, shape[1] + NOISE_MARGIN_PX, 3)
        n = np.clip(np.round(rng.standard_normal(big, np.float32) * sigma), -255, 255)
        _NOISE[key] = (
            np.where(n > 0, n, 0).astype(np.uint8),
            np.where(n < 0, -n, 0).astype(np.uint8),
        )
    return _NOISE[key]


def camera_effects(
    img: NDArray[np.uint8], noise_sigma: float, jpeg_quality: int | None, rng: np.random.Generator
) -> NDArray[np.uint8]:
    """Sensor noise (a pre-drawn Gaussian field cut at a random offset, as the renderer does),
    then a JPEG round trip."""
    if noise_sigma > 0:
        up, down = _noise_bank(noise_sigma, img.shape[:2])
        h, w = img.shape[:2]
        dy, dx = (int(x) for x in rng.integers(0, NOISE_MARGIN_PX, 2))
        img = cv2.subtract(
            cv2.add(img, up[dy : dy + h, dx : dx + w]), down[dy : dy + h, dx : dx + w]
        )
    if jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return np.asarray(img, np.uint8)


def _position(rng: np.random.Generator) -> tuple[float, float]:
    """Where the deck centre appears: across the whole image, with extra weight on the edges and
    corners, and some partly or mostly outside."""
    kind = rng.choice(4, p=[0.45, 0.25, 0.15, 0.15])
    if kind == 0:  # anywhere inside
        return float(rng.uniform(0.05, 0.95)), float(rng.uniform(0.05, 0.95))
    if kind == 1:  # near one border
        a, b = float(rng.uniform(0.0, 0.12)), float(rng.uniform(0.05, 0.95))
        a = a if rng.random() < 0.5 else 1 - a
        return (a, b) if rng.random() < 0.5 else (b, a)
    if kind == 2:  # near a corner
        u, v = (float(rng.uniform(0.0, 0.12)) for _ in range(2))
        return (u if rng.random() < 0.5 else 1 - u), (v if rng.random() < 0.5 else 1 - v)
    u, v = float(rng.uniform(-0.15, 0.05)), float(rng.uniform(0.0, 1.0))  # centre outside
    u = u if rng.random() < 0.5 else 1 - u
    return (u, v) if rng.random() < 0.5 else (v, u)


def _in_view(rng: np.random.Generator, height_m: float) -> tuple[float, float]:
    """A position where the whole hull fits in the image (if it can at this height)."""
    margin = 320.0 * 3.8 / height_m + 8.0  # hull half-length 3.5 m at f = 320 px, plus slack
    mu, mv = min(margin / 640, 0.5), min(margin / 480, 0.5)
    return float(rng.uniform(mu, 1 - mu)), float(rng.uniform(mv, 1 - mv))


def random_scene(rng: np.random.Generator, seed: int, boat: bool = True) -> Scene:
    """One scene over the benchmark's conditions. Half the boat scenes are placed with the hull
    fully in view at 4.5-20 m (the targets' condition), the others anywhere (1-20 m, edges,
    corners, partly outside)."""
    if rng.random() < 0.5:
        height = float(np.exp(rng.uniform(np.log(4.5), np.log(20.0))))
        u, v = _in_view(rng, height)
    else:
        height = float(np.exp(rng.uniform(np.log(1.0), np.log(20.0))))
        u, v = _position(rng)
    tilt = rng.random() < 0.5
    speed = float(rng.uniform(1.0, 5.0)) if rng.random() < 0.3 else 0.0
    return Scene(
        seed=seed,
        height_m=height,
        u_frac=u,
        v_frac=v,
        boat=boat,
        heading_deg=float(rng.uniform(-180, 180)),
        roll_deg=float(rng.uniform(-20, 20)) if tilt else 0.0,
        pitch_deg=float(rng.uniform(-20, 20)) if tilt else 0.0,
        yaw_deg=float(rng.uniform(-180, 180)),
        sea_state=int(rng.integers(0, 5)),
        wind_m_s=float(rng.uniform(0.0, 12.0)),
        sun_azimuth_deg=float(rng.uniform(0, 360)),
        sun_elevation_deg=float(rng.uniform(35, 88)),
        noise_sigma=float(rng.choice([0.0, 2.0, 2.0, 4.0, 6.0])),
        jpeg_quality=[None, 85, 85, 60, 40][int(rng.integers(0, 5))],
        blur_px=float(rng.choice([0.0, 0.0, 0.0, 1.0])),
        boat_speed_m_s=speed,
        vehicle_vel_m_s=(
            float(rng.uniform(-0.5, 0.5)),
            float(rng.uniform(-0.5, 0.5)),
            float(rng.uniform(0.0, 1.0)),
        ),
        exposure_jump=float(rng.choice([0.75, 1.3])) if rng.random() < 0.08 else 1.0,
        cloud_cover=float(rng.uniform(0.2, 0.6)) if rng.random() < 0.1 else 0.0,
        t0_s=float(rng.uniform(0, 200)),
    )


def sample_scenes(base_seed: int, n_boat: int, n_water: int) -> list[Scene]:
    """``n_boat`` scenes with the boat somewhere near the image and ``n_water`` of open water,
    all drawn from ``base_seed`` (each scene gets its own render seed)."""
    rng = np.random.default_rng(base_seed)
    scenes = [random_scene(rng, base_seed + i) for i in range(n_boat)]
    scenes += [random_scene(rng, base_seed + n_boat + i, boat=False) for i in range(n_water)]
    return scenes


# -- randomised appearance (``--randomise``) -------------------------------------------------------
def _fits(s: Scene) -> bool:
    t = scene_truth(s)
    return t.visible_fraction >= 0.999 and 2.0 <= t.height_above_deck_m <= 20.0


def randomised_scene(
    rng: np.random.Generator, seed: int, family: Family | None, boat: bool = True
) -> Scene:
    """A ``random_scene`` (sea state 0-5) with a randomised appearance. With a boat of
    ``family``: its hull fully in view at 2-20 m. Without: distractors on at least 0.5 % of the
    frame (the boat 1 km away)."""
    base = replace(random_scene(rng, seed, boat), sea_state=int(rng.integers(0, 6)))
    f = CameraParams().focal_px
    if not boat:
        keys = {
            "shoreline": bool(rng.random() < 0.5),
            "dock": bool(rng.random() < 0.4),
            "buoys": int(rng.integers(1, 7)) if rng.random() < 0.6 else 0,
            "second_boat": bool(rng.random() < 0.5),
        }
        keys["second_boat"] = keys["second_boat"] or not any(keys.values())
        for _ in range(40):  # until they cover at least 0.5 % of the frame
            height = float(np.exp(rng.uniform(np.log(4.0), np.log(20.0))))
            anchor = rng.uniform(-0.4, 0.4, 2) * height
            app = replace(  # a skiff (never drawn) keeps the smallest circle clear
                sample_appearance(seed, family="skiff", **keys),
                anchor_ne_m=(anchor[0], anchor[1]),
                seed=int(rng.integers(0, 2**31)),
            )
            s = replace(base, height_m=height, appearance=app)
            if distractor_mask(s).mean() > 0.005:
                return s
        raise RuntimeError(f"scene {seed}: no distractor in view")
    app = sample_appearance(seed, family=None if family is None else family.value)
    radius = float(np.max(np.linalg.norm(target_model(app).footprint, axis=1)))
    h_min = max(2.0, 1.6 * radius)
    for attempt in range(60):
        height = float(np.exp(rng.uniform(np.log(h_min), np.log(20.0))))
        margin = f * radius / height + 8.0
        mu, mv = margin / 640, margin / 480
        if mv >= 0.5:
            continue
        s = replace(
            base,
            height_m=height,
            u_frac=float(rng.uniform(mu, 1 - mu)),
            v_frac=float(rng.uniform(mv, 1 - mv)),
            appearance=app,
        )
        if attempt >= 30:  # a tilt can push a long hull out: level the camera
            s = replace(s, roll_deg=0.0, pitch_deg=0.0)
        if _fits(s):
            return s
    raise RuntimeError(f"scene {seed}: no placement with the whole hull in view")


def randomised_scenes(base_seed: int, n_per_family: int, n_free: int) -> list[Scene]:
    """``n_per_family`` scenes of each boat family, then ``n_free`` boat-free ones."""
    rng = np.random.default_rng(base_seed)
    scenes = []
    for i, family in enumerate(Family):
        for k in range(n_per_family):
            scenes.append(randomised_scene(rng, base_seed + i * n_per_family + k, family))
    first_free = base_seed + len(Family) * n_per_family
    scenes += [randomised_scene(rng, first_free + k, None, boat=False) for k in range(n_free)]
    return scenes


def distractor_mask(s: Scene) -> NDArray[np.bool_]:
    """Pixels of the scored frame that the distractors change (flat renders with and without
    them), dilated by 2 px; all False without distractors."""
    a = s.appearance
    if a is None or not (a.shoreline or a.dock or a.buoys or a.second_boat is not None):
        return np.zeros((480, 640), bool)
    a = replace(a, auto_exposure=None)
    flat = replace(s, noise_sigma=0.0, jpeg_quality=None, exposure_jump=1.0, appearance=a)
    bare = replace(a, shoreline=False, dock=False, buoys=0, second_boat=None)
    with_d = render_scene(flat).frames[-1].astype(np.int16)
    without = render_scene(replace(flat, appearance=bare)).frames[-1].astype(np.int16)
    diff = (np.abs(with_d - without).max(axis=-1) > 10).astype(np.uint8)
    return np.asarray(cv2.dilate(diff, np.ones((5, 5), np.uint8)), bool)
