"""The stub's camera: renders what the downward camera sees, and the ground truth to score it by.

One frame, in order (see docs/SIMULATION.md, "Camera renderer"):

1. the sea at half resolution (``render_water``): diffuse colour with wave shading and sun glints;
2. the boat's shadow and wake on the water, still at half resolution (soft edges for free);
3. upscale to the camera's size, then the boat (and optionally the launch pad) as projected
   polygons at full resolution (``render_boat``);
4. the camera: slow exposure drift, optional blur, sensor noise, optional JPEG round trip.

With ``RenderParams.appearance`` set, steps 2-3 are ``render_styled``'s instead (domain
randomisation: boat families, shading, exposure, distractors, foam, lens); with it None (the
default) the frame is exactly the original look.

Everything except the sensor noise is a function of the inputs and the seed; the noise comes from a
generator seeded once, so the same seed and the same sequence of inputs give identical frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from sitl_stub.boat import BoatParams, BoatPose, boat_to_ned, hull_outline
from sitl_stub.camera_model import CameraParams, CameraPose, project
from sitl_stub.render_appearance import Appearance
from sitl_stub.render_boat import BoatPainter, clip_to_rect, polygon_area, polygon_px
from sitl_stub.render_styled import StyledScene, densify, distort_px, target_model
from sitl_stub.render_water import Water, WaterFrame
from sitl_stub.world import PadParams, World

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Colour = tuple[float, float, float]

NOISE_BANK = 3
NOISE_MARGIN_PX = 48
"""Sensor noise is cut at a random offset from a few pre-drawn fields: drawing 0.9 M normal
numbers per frame takes about 9 ms here, as long as the rest of the frame."""


@dataclass(frozen=True)
class RenderParams:
    """Look of the rendered camera. Colours are BGR grey levels (OpenCV order)."""

    noise: bool = True
    """Add sensor noise (``noise_sigma``)."""
    noise_sigma: float = 2.0
    """Standard deviation of the per-pixel sensor noise, grey levels."""
    blur_px: float = 0.0
    """Gaussian blur sigma in pixels (defocus); 0 turns it off."""
    jpeg_quality: int | None = None
    """Encode and decode each frame as JPEG at this quality (1-100) for compression artefacts."""
    glints: bool = True
    """Render sun glints (specular reflections on the waves)."""
    sun_azimuth_deg: float = 135.0
    """Direction of the sun, degrees clockwise from north."""
    sun_elevation_deg: float = 62.0
    """Height of the sun above the horizon. The glitter pattern is centred 90 - elevation degrees
    off the nadir on the sun's side, so 50-75 degrees puts it in a 90-degree field of view."""
    glint_tolerance: float = 0.02
    """Width (in slope) of the specular lobe: larger makes each glint bigger and more frequent.
    The sun's disc alone would give 0.005; the lobe also stands for sub-texel ripples."""
    glint_gain: float = 40.0
    """How far glints saturate: a pixel whose facets catch the sun over 1/gain of their area
    is already bright (the sun is thousands of times brighter than the sky it replaces)."""
    subpixel_spread: float = 0.5
    """Share of the slope variance finer than a pixel that widens the glint lobe. 1 keeps the
    mean brightness of a distant glitter pattern; less keeps more separate sparkles instead."""
    glint_strength: float = 1.0
    """Scale of the glint brightness (1: saturated glints reach ``glint_bgr``)."""
    glint_bgr: Colour = (235.0, 248.0, 255.0)
    slope_scale: float = 1.0
    """Multiplies the Cox-Munk mean-square wave slope 0.003 + 0.00512·U (U: wind speed, m/s)."""
    wave_shading: float = 0.5
    """Brightness change per unit of wave slope towards the sun (diffuse light and sky)."""
    water_bgr: Colour = (78.0, 70.0, 28.0)
    """Dark blue-green sea, before shading."""
    haze_bgr: Colour = (200.0, 190.0, 180.0)
    """Above the horizon (only with a strong tilt or a very wide lens)."""
    foam_bgr: Colour = (235.0, 240.0, 240.0)
    water_downsample: int = 2
    """The sea (and its glints) is computed at 1/2 resolution and upscaled."""
    lighting: bool = True
    """Slow lighting changes: exposure drift and, with ``cloud_cover`` > 0, cloud shadows."""
    exposure_drift: float = 0.06
    """Peak relative change of the exposure (two slow sines, periods 23 s and 7.3 s)."""
    cloud_cover: float = 0.0
    """Fraction of the sea under moving cloud shadow (0-1); no sun glints in the shadow."""
    cloud_speed_m_s: float = 3.0
    shadow_strength: float = 0.45
    """Diffuse light lost in the boat's shadow (the glints vanish there)."""
    show_pad: bool = False
    """Also draw the launch pad at home (off: the app never needs to see it)."""
    appearance: Appearance | None = None
    """Domain randomisation (``render_appearance.sample_appearance``); None: the original look.
    Pass the same one to ``ground_truth``."""

    def __post_init__(self) -> None:
        checks = {
            "noise_sigma": self.noise_sigma >= 0,
            "blur_px": self.blur_px >= 0,
            "glint_tolerance": self.glint_tolerance > 0,
            "glint_gain": self.glint_gain > 0,
            "slope_scale": self.slope_scale > 0,
            "water_downsample": self.water_downsample >= 1,
            "cloud_cover": 0 <= self.cloud_cover <= 1,
            "sun_elevation_deg": 0 < self.sun_elevation_deg <= 90,
            "jpeg_quality": self.jpeg_quality is None or 1 <= self.jpeg_quality <= 100,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not ok or (isinstance(value, float) and not np.isfinite(value)):
                raise ValueError(f"RenderParams.{name}: {value!r} is out of range")

    @classmethod
    def clean(cls, **overrides: object) -> RenderParams:
        """No noise, glints or lighting changes: flat colours for geometry tests."""
        base: dict[str, object] = {"noise": False, "glints": False, "lighting": False}
        return cls(**{**base, **overrides})  # type: ignore[arg-type]


@dataclass(frozen=True)
class FrameInputs:
    """Everything a frame depends on, taken from the world at one instant."""

    t_s: float
    camera_pose: CameraPose
    boat_pose: BoatPose
    wind_speed_m_s: float
    """Horizontal wind speed: drives the wave-slope spread (Cox-Munk)."""
    pad: PadParams = field(default_factory=PadParams)


def frame_inputs(world: World) -> FrameInputs:
    wind = world.wind_velocity()
    return FrameInputs(
        world.t_s,
        world.camera_pose(),
        world.boat_pose(),
        float(np.hypot(wind[0], wind[1])),
        world.params.pad,
    )


@dataclass(frozen=True)
class GroundTruth:
    """Where the boat really is in the image (camera_model's pixel convention)."""

    centre_px: tuple[float, float]
    """Projection (u, v) of the deck centre (the hull's reference point at deck height)."""
    in_front: bool
    """The deck centre is in front of the camera (else ``centre_px`` means nothing)."""
    dx_px: float
    """u - cx: + right of the image centre."""
    dy_px: float
    """v - cy: + below the image centre."""
    outline_px: F64
    """Projected hull outline at deck height, (N, 2), unclipped."""
    in_view: bool
    """The deck centre is in front of the camera and inside the image."""
    visible_fraction: float
    """Share of the hull outline's image area that lies inside the image, 0..1."""
    height_above_deck_m: float
    """Camera height above the deck centre."""


def ground_truth(
    camera: CameraParams,
    boat: BoatParams,
    inputs: FrameInputs,
    appearance: Appearance | None = None,
) -> GroundTruth:
    """With an appearance: the target's footprint and deck height, through the lens distortion
    (distractors are never the target)."""
    pose, bpose = inputs.camera_pose, inputs.boat_pose
    outline_m, deck_h, k1 = hull_outline(boat), boat.deck_height_m, 0.0
    if appearance is not None:
        model = target_model(appearance)
        outline_m, deck_h, k1 = model.footprint, model.deck_height_m, appearance.distortion_k1
    centre = boat_to_ned(bpose, np.zeros(2), deck_h)
    uv, front = project(camera, pose, centre)
    outline = boat_to_ned(bpose, outline_m, deck_h)
    outline_uv, _ = project(camera, pose, outline)
    poly = polygon_px(camera, pose, outline)
    if k1 != 0.0:
        uv, outline_uv = distort_px(camera, k1, uv), distort_px(camera, k1, outline_uv)
        poly = distort_px(camera, k1, densify(poly))
    total = polygon_area(poly)
    inside = polygon_area(clip_to_rect(poly, camera.width_px, camera.height_px))
    u, v = float(uv[0]), float(uv[1])
    in_view = bool(front) and 0 <= u < camera.width_px and 0 <= v < camera.height_px
    return GroundTruth(
        centre_px=(u, v),
        in_front=bool(front),
        dx_px=u - camera.cx,
        dy_px=v - camera.cy,
        outline_px=outline_uv,
        in_view=in_view,
        visible_fraction=min(1.0, inside / total) if total > 0 else 0.0,
        height_above_deck_m=float(centre[2] - pose.pos_m[2]),
    )


class Renderer:
    """Renders frames for one camera and boat. Not thread-safe (it owns a random generator)."""

    def __init__(
        self, camera: CameraParams, boat: BoatParams, params: RenderParams, seed: int
    ) -> None:
        self.camera, self.boat, self.params = camera, boat, params
        rng = np.random.default_rng(seed)
        self._water = Water(camera, params, boat.sea_state, rng)
        self._painter = BoatPainter(camera, boat, params)
        self._exposure_phase = rng.uniform(0, 2 * np.pi, 2)
        self._styled: StyledScene | None = None
        if params.appearance is not None:
            self._styled = StyledScene(camera, boat, params, params.appearance, self._water)
        self._rng = rng
        self._noise: list[tuple[NDArray[np.uint8], NDArray[np.uint8]]] = []
        if params.noise and params.noise_sigma > 0:
            shape = (camera.height_px + NOISE_MARGIN_PX, camera.width_px + NOISE_MARGIN_PX, 3)
            for _ in range(NOISE_BANK):
                n = np.round(rng.standard_normal(shape, np.float32) * params.noise_sigma)
                n = np.clip(n, -255, 255)  # a positive and a negative part, for uint8 add/sub
                self._noise.append(
                    (
                        np.where(n > 0, n, 0).astype(np.uint8),
                        np.where(n < 0, -n, 0).astype(np.uint8),
                    )
                )

    def exposure(self, t_s: float) -> float:
        """Relative exposure at ``t_s``: 1 with lighting changes off."""
        p = self.params
        if not p.lighting:
            return 1.0
        a, b = self._exposure_phase
        drift = 0.6 * np.sin(2 * np.pi * t_s / 23.0 + a) + 0.4 * np.sin(2 * np.pi * t_s / 7.3 + b)
        return float(1.0 + p.exposure_drift * drift)

    def render(self, inputs: FrameInputs) -> NDArray[np.uint8]:
        """One HxWx3 uint8 BGR frame."""
        p = self.params
        pose, bpose = inputs.camera_pose, inputs.boat_pose
        gain = self.exposure(inputs.t_s)
        boat_ne = np.array([bpose.north_m, bpose.east_m])
        water = self._water.render(pose, inputs.t_s, inputs.wind_speed_m_s, gain, boat_ne)
        if self._styled is not None:
            return self._camera_effects(self._styled.render(water, inputs, gain))
        img = self._compose(water, pose, bpose, gain)
        light = gain * water.sun
        if p.show_pad:
            self._painter.draw_pad(img, pose, inputs.pad, light)
        self._painter.draw(img, pose, bpose, light)
        return self._camera_effects(img)

    def _compose(
        self, water: WaterFrame, pose: CameraPose, bpose: BoatPose, gain: float
    ) -> NDArray[np.uint8]:
        """The sea with the boat's shadow and wake, in colour, upscaled to the camera's size."""
        p, cam = self.params, self.camera
        lo_size, scale = self._water.lo_size, 1.0 / p.water_downsample
        diffuse, glint = water.diffuse, water.glint
        shadow = self._painter.shadow_mask(pose, bpose, lo_size, scale)
        if shadow is not None:
            diffuse = diffuse * (1.0 - np.float32(p.shadow_strength) * shadow)
            glint = None if glint is None else glint * (1.0 - shadow)
        layers: list[F32] = [diffuse]
        colours = [p.water_bgr]
        if glint is not None:
            layers.append(glint)
            colours.append(p.glint_bgr)
        wake = self._painter.wake_mask(pose, bpose, lo_size, scale)
        if wake is not None:
            foam = cast(F32, np.clip(wake * (water.ripple() - np.float32(0.3)), 0.0, 1.0))
            layers = [layer * (np.float32(1.0) - foam) for layer in layers]
            layers.append(foam * np.float32(gain * water.sun))
            colours.append(p.foam_bgr)
        mix = np.array(colours, np.float32).T  # (3, layers): BGR = sum of layer * colour
        stack = layers[0][..., None] if len(layers) == 1 else cv2.merge(layers)
        bgr = cv2.transform(stack, mix)
        if water.sky is not None:
            sky = water.sky[..., None]
            bgr = bgr * (1.0 - sky) + np.asarray(p.haze_bgr, np.float32) * np.float32(gain) * sky
        small = cv2.convertScaleAbs(bgr)
        big = cv2.resize(small, (cam.width_px, cam.height_px), interpolation=cv2.INTER_LINEAR)
        return cast(NDArray[np.uint8], big)

    def _camera_effects(self, img: NDArray[np.uint8]) -> NDArray[np.uint8]:
        p = self.params
        if p.blur_px > 0:
            img = cast(NDArray[np.uint8], cv2.GaussianBlur(img, (0, 0), p.blur_px))
        if self._noise:
            h, w = img.shape[:2]
            k, dy, dx = self._rng.integers(0, [NOISE_BANK, NOISE_MARGIN_PX, NOISE_MARGIN_PX])
            up, down = (part[dy : dy + h, dx : dx + w] for part in self._noise[k])
            img = cast(NDArray[np.uint8], cv2.subtract(cv2.add(img, up), down))  # saturating
        if p.jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, p.jpeg_quality])
            if not ok:
                raise RuntimeError("JPEG encoding failed")
            img = cast(NDArray[np.uint8], cv2.imdecode(buf, cv2.IMREAD_COLOR))
        out: NDArray[np.uint8] = img
        return out
