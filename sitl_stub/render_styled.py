"""The styled frame: what ``Renderer`` draws when ``RenderParams.appearance`` is set.

Same sea as the original look (``render_water``: slopes, shading, glints, clouds), then:

1. at the sea's low resolution: the water in the appearance's colour; the shadows of the target
   and of every distractor; foam from the wakes (the target's and a moving second boat's) and
   from whitecaps; the shoreline's bands;
2. the exposure: fixed (``Appearance.exposure``) or automatic, set per frame so that the frame's
   mean grey meets ``auto_exposure`` (clamped to x0.5-x2). The meter is exact for the sea (its
   colour is linear in its layers, so the mean comes from the layers' means) and adds the shore
   and the target by their projected areas. Everything is multiplied by it and clips at 255, so
   a white hull saturates while the water stays below; glints clip at any exposure;
3. at full resolution: the dock, moored boats, buoys and the second boat, then the target
   (``render_painter``: sun shading, highlights, cabin shadows on the deck);
4. the lens: linear motion blur, radial distortion (precomputed remap maps).

Per scene (at construction or at the first frame): the boat models, their top-view brightness for
the meter, the whitecap tile, the distractors' placement, the blur kernel and the distortion maps.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from sitl_stub.boat import BoatParams, BoatPose
from sitl_stub.camera_model import CameraParams, CameraPose, ground_homography
from sitl_stub.render_appearance import Appearance, Colour, luminance
from sitl_stub.render_boat import BoatPainter, polygon_area
from sitl_stub.render_boats import BoatModel, build_model, model_boat_params
from sitl_stub.render_foam import Whitecaps, whitecap_coverage
from sitl_stub.render_painter import StyledBoat, clip_box, footprint_px
from sitl_stub.render_scenery import Placed, Scenery
from sitl_stub.render_water import Water, WaterFrame, sun_direction_ned

if TYPE_CHECKING:
    from sitl_stub.render import FrameInputs, RenderParams

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]


@lru_cache(maxsize=64)
def target_model(appearance: Appearance) -> BoatModel:
    return build_model(appearance.target)


def appearance_boat_params(appearance: Appearance, base: BoatParams) -> BoatParams:
    """``base`` with the target's size (deck, hull, freeboard): use it for the world."""
    return model_boat_params(target_model(appearance), base)


# -- lens distortion ----------------------------------------------------------------------------
def _zoom(camera: CameraParams, k1: float) -> float:
    """Scale that maps the pinhole image's corner onto the distorted image's corner."""
    r2 = (camera.cx**2 + camera.cy**2) / camera.focal_px**2
    return 1.0 / (1.0 + k1 * r2)


def distort_px(camera: CameraParams, k1: float, uv: F64) -> F64:
    """Pinhole pixels (..., 2) to distorted ones: x_d = zoom * x_p * (1 + k1 |x_p|^2)."""
    c = np.array([camera.cx, camera.cy])
    x = (np.asarray(uv, np.float64) - c) / camera.focal_px
    r2 = np.sum(x * x, axis=-1, keepdims=True)
    out: F64 = c + camera.focal_px * _zoom(camera, k1) * x * (1.0 + k1 * r2)
    return out


def distortion_maps(
    camera: CameraParams, k1: float
) -> tuple[NDArray[np.int16], NDArray[np.uint16]]:
    """remap maps: for each distorted pixel, where it is in the pinhole image (Newton on r)."""
    f, z = camera.focal_px, _zoom(camera, k1)
    u, v = np.meshgrid(np.arange(camera.width_px) + 0.5, np.arange(camera.height_px) + 0.5)
    xd, yd = (u - camera.cx) / (f * z), (v - camera.cy) / (f * z)
    rho = np.hypot(xd, yd)
    r = rho.copy()
    for _ in range(8):
        r -= (r + k1 * r**3 - rho) / (1.0 + 3.0 * k1 * r**2)
    k = np.where(rho > 1e-12, r / np.maximum(rho, 1e-12), 1.0)
    mx = (camera.cx + f * xd * k - 0.5).astype(np.float32)
    my = (camera.cy + f * yd * k - 0.5).astype(np.float32)
    m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
    return m1, m2


def densify(poly: F64, n: int = 8) -> F64:
    """Each edge split in ``n``: so that a distorted outline bends as the image does."""
    if len(poly) < 2:
        return poly
    nxt = np.roll(poly, -1, axis=0)
    t = (np.arange(n) / n)[None, :, None]
    out: F64 = (poly[:, None, :] + (nxt - poly)[:, None, :] * t).reshape(-1, 2)
    return out


def motion_kernel(length_px: float, angle_deg: float) -> F32:
    size = 2 * int(np.ceil(length_px / 2)) + 1
    k = np.zeros((size, size), np.float32)
    c = (size - 1) / 2
    d = np.array([np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg))]) * length_px / 2
    for s in np.linspace(-1.0, 1.0, 4 * size):
        x, y = c + s * d
        k[round(float(y)), round(float(x))] += 1.0
    return cast(F32, k / k.sum())


def top_luminance(model: BoatModel, metres_per_px: float = 0.05) -> float:
    """Mean luminance (albedo) of the boat seen from straight above."""
    lo = model.footprint.min(axis=0) - 0.2
    size = np.ceil((model.footprint.max(axis=0) + 0.2 - lo) / metres_per_px).astype(int)
    img = np.zeros((size[1], size[0]), np.float32)
    mask = np.zeros_like(img)
    for part in model.parts:
        pts = np.round((part.outline - lo) / metres_per_px).astype(np.int32)
        cv2.fillPoly(img, [pts], luminance(part.bgr))
        cv2.fillPoly(mask, [pts], 1.0)
    return float(img.sum() / max(mask.sum(), 1.0))


class StyledScene:
    """Everything precomputed for one renderer with an appearance."""

    def __init__(
        self,
        camera: CameraParams,
        boat: BoatParams,
        params: RenderParams,
        appearance: Appearance,
        water: Water,
    ) -> None:
        self.camera, self.params, self.app = camera, params, appearance
        self.water = water
        self.sun = sun_direction_ned(params.sun_azimuth_deg, params.sun_elevation_deg)
        self.model = target_model(appearance)
        self.boat = model_boat_params(self.model, boat)
        self.target = StyledBoat(camera, self.model, self.sun)
        self.wake = BoatPainter(camera, self.boat, params)
        self.scenery = Scenery(camera, params, appearance, self.model, boat, self.sun)
        self.top_luma = top_luminance(self.model)
        cover = appearance.whitecaps
        cover = whitecap_coverage(boat.sea_state) if cover is None else cover
        self.foam: Whitecaps | None = None
        if cover > 0:
            k = water.long.k_ne[water.long.wind_part].sum(axis=0)
            rng = np.random.default_rng([appearance.seed, 2])
            streaks = boat.sea_state >= 5 or cover >= 0.04
            self.foam = Whitecaps(cover, streaks, float(np.arctan2(k[1], k[0])), rng)
        self.kernel = None
        if appearance.motion_blur_px >= 1.0:
            self.kernel = motion_kernel(appearance.motion_blur_px, appearance.motion_blur_deg)
        self.maps = None
        if appearance.distortion_k1 != 0.0:
            self.maps = distortion_maps(camera, appearance.distortion_k1)

    def render(self, water: WaterFrame, inputs: FrameInputs, gain: float) -> U8:
        pose, bpose, t = inputs.camera_pose, inputs.boat_pose, inputs.t_s
        if not self.scenery.anchored:
            self.scenery.anchor(np.array([bpose.north_m, bpose.east_m]), t)
        others = [(o, o.pose(t - self.scenery.t0_s)) for o in self.scenery.objects]
        small, exposure = self._sea(water, pose, bpose, others, t, gain)
        cam = self.camera
        img = cast(
            U8, cv2.resize(small, (cam.width_px, cam.height_px), interpolation=cv2.INTER_LINEAR)
        )
        scale = gain * water.sun * exposure
        if self.params.show_pad:
            self.wake.draw_pad(img, pose, inputs.pad, scale)
        for obj, opose in others:
            obj.boat.draw(img, pose, opose, scale, water.sun)
        self.target.draw(img, pose, bpose, scale, water.sun)
        if self.kernel is not None:
            img = cast(U8, cv2.filter2D(img, -1, self.kernel))
        if self.maps is not None:
            img = cast(
                U8, cv2.remap(img, *self.maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            )
        return img

    def _sea(
        self,
        water: WaterFrame,
        pose: CameraPose,
        bpose: BoatPose,
        others: list[tuple[Placed, BoatPose]],
        t_s: float,
        gain: float,
    ) -> tuple[U8, float]:
        p, app = self.params, self.app
        w, h = self.water.lo_size
        scale = 1.0 / p.water_downsample
        shadow = np.zeros((h, w), np.float32)
        self.target.shadow_on_water(shadow, pose, bpose, scale)
        for obj, opose in others:
            obj.boat.shadow_on_water(shadow, pose, opose, scale)
        diffuse = water.diffuse * (1.0 - np.float32(p.shadow_strength) * shadow)
        layers: list[F32] = [diffuse]
        colours = [np.asarray(app.water_bgr, np.float32)]
        glint_colour = np.asarray(p.glint_bgr, np.float32)
        if water.glint is not None:
            layers.append(water.glint * (1.0 - shadow))
            colours.append(glint_colour)
        foam = self._foam(water, pose, bpose, others, t_s)
        if foam is not None:
            layers = [layer * (np.float32(1.0) - foam) for layer in layers]
            layers.append(foam * np.float32(gain * water.sun))
            colours.append(np.asarray(p.foam_bgr, np.float32))
        light = gain * water.sun
        shore = self.scenery.shore_px(pose)
        exposure = self._exposure(layers, colours, shore, pose, bpose, light)
        if water.glint is not None:
            colours[1] = glint_colour * np.float32(max(1.0, 1.0 / exposure))  # glints clip anyway
        mix = (np.array(colours, np.float32) * np.float32(exposure)).T
        stack = layers[0][..., None] if len(layers) == 1 else cv2.merge(layers)
        bgr = cast(F32, cv2.transform(stack, mix))
        if water.sky is not None:
            sky = water.sky[..., None]
            haze = np.asarray(p.haze_bgr, np.float32) * np.float32(gain * exposure)
            bgr = cast(F32, bgr * (1.0 - sky) + haze * sky)
        self.scenery.draw_shore(bgr, shore, scale, light * exposure)
        return cast(U8, cv2.convertScaleAbs(bgr)), exposure

    def _foam(
        self,
        water: WaterFrame,
        pose: CameraPose,
        bpose: BoatPose,
        others: list[tuple[Placed, BoatPose]],
        t_s: float,
    ) -> F32 | None:
        w, h = self.water.lo_size
        scale = 1.0 / self.params.water_downsample
        wakes = [self.wake.wake_mask(pose, bpose, (w, h), scale)]
        wakes += [
            o.wake.wake_mask(pose, op, (w, h), scale) for o, op in others if o.wake is not None
        ]
        foam: F32 | None = None
        masks = [m for m in wakes if m is not None]
        if masks:
            wake = masks[0] if len(masks) == 1 else cast(F32, np.maximum.reduce(masks))
            foam = cast(F32, np.clip(wake * (water.ripple() - np.float32(0.3)), 0.0, 1.0))
        if self.foam is not None and pose.pos_m[2] < -0.5:
            to_ground = cast(
                F64,
                np.linalg.inv(ground_homography(self.camera, pose))
                @ np.linalg.inv(self.water.lowres_from_full),
            )
            caps = self.foam.render(to_ground, pose.pos_m[:2], t_s, (w, h))
            foam = caps if foam is None else cast(F32, np.maximum(foam, caps))
        return foam

    def _exposure(
        self,
        layers: list[F32],
        colours: list[F32],
        shore: list[tuple[F64, Colour, float]],
        pose: CameraPose,
        bpose: BoatPose,
        light: float,
    ) -> float:
        app = self.app
        if app.auto_exposure is None:
            return app.exposure
        sea = sum(
            cv2.mean(layer)[0] * luminance(tuple(c))
            for layer, c in zip(layers, colours, strict=True)
        )
        cam = self.camera
        area = float(cam.width_px * cam.height_px)
        land, covered = 0.0, 0.0
        for poly, colour, alpha in shore:
            a = polygon_area(poly) / area * alpha  # already cut to the image
            land, covered = land + a * luminance(colour) * light, covered + a
        boat = footprint_px(cam, pose, bpose, self.model)
        f_boat = polygon_area(clip_box(boat, 0, 0, cam.width_px, cam.height_px)) / area
        top, _ = self.target.top_light(bpose)
        meter = (
            (1.0 - min(1.0, covered + f_boat)) * sea + land + f_boat * self.top_luma * top * light
        )
        return float(np.clip(app.auto_exposure / max(meter, 1.0), 0.5, 2.0))
