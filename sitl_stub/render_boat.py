"""The boat (and the launch pad) seen from above: polygons projected through the pinhole camera.

Every solid is a vertical prism (an outline in the boat frame between two heights), drawn with the
painter's algorithm: sides, then the top. Seen from above that is exact for the convex hull, the
deck on it and the cabin on the deck. Polygons are clipped against a near plane in front of the
camera before projection, so vertices behind a tilted, low camera cannot fold a polygon over the
image; the image borders are left to ``cv2.fillPoly``, which clips exactly.

Pixel convention (as ``camera_model``): pixel column i spans u in [i, i + 1), so its centre is
u = i + 0.5 and ``cx = W/2`` is the middle of the image. OpenCV puts pixel centres on integers, so
everything is drawn at u - 0.5, with 4 bits of sub-pixel precision.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from sitl_stub.boat import (
    BoatParams,
    BoatPose,
    boat_to_ned,
    cabin_outline,
    deck_outline,
    hull_outline,
)
from sitl_stub.camera_model import CameraParams, CameraPose
from sitl_stub.render_water import sun_direction_ned

if TYPE_CHECKING:
    from sitl_stub.render import RenderParams
    from sitl_stub.world import PadParams

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Colour = tuple[float, float, float]

NEAR_M = 0.05
"""Near clipping plane: keeps projected coordinates bounded (f·x/z) for fillPoly's fixed point."""
SHIFT = 4
KELVIN_HALF_ANGLE_RAD = np.arcsin(1 / 3)
"""A ship's wake in deep water spreads at 19.47 degrees either side, whatever its speed."""

HULL_TOP: Colour = (212, 214, 214)
HULL_SIDE: Colour = (150, 152, 152)
DECK: Colour = (60, 150, 225)
"""Amber non-slip landing deck (BGR)."""
DECK_MARK: Colour = (245, 245, 245)
CABIN_TOP: Colour = (130, 95, 60)
CABIN_SIDE: Colour = (95, 75, 55)
PAD_TOP: Colour = (128, 128, 124)
PAD_MARK: Colour = (30, 200, 235)


def to_camera(pose: CameraPose, points_ned_m: F64) -> F64:
    """NED points in the camera frame (x right, y down, z along the optical axis)."""
    out: F64 = (np.asarray(points_ned_m, np.float64) - pose.pos_m) @ pose.cam_to_ned
    return out


def clip_near(points_cam: F64, z_near: float = NEAR_M) -> F64:
    """Sutherland-Hodgman clip of a polygon (N, 3) in camera coordinates to z >= z_near."""
    z = points_cam[:, 2]
    if np.all(z >= z_near):
        return points_cam
    out = []
    n = len(points_cam)
    for i in range(n):
        a, b = points_cam[i], points_cam[(i + 1) % n]
        a_in, b_in = a[2] >= z_near, b[2] >= z_near
        if a_in:
            out.append(a)
        if a_in != b_in:
            out.append(a + (b - a) * (z_near - a[2]) / (b[2] - a[2]))
    return np.array(out) if out else np.zeros((0, 3))


def polygon_px(camera: CameraParams, pose: CameraPose, points_ned_m: F64) -> F64:
    """Image polygon (M, 2) of a planar NED polygon after near clipping (M = 0: all behind)."""
    pc = clip_near(to_camera(pose, points_ned_m))
    if len(pc) < 3:
        return np.zeros((0, 2))
    f = camera.focal_px
    return np.stack([camera.cx + f * pc[:, 0] / pc[:, 2], camera.cy + f * pc[:, 1] / pc[:, 2]], -1)


def polygons_px(camera: CameraParams, pose: CameraPose, polys_ned_m: list[F64]) -> list[F64]:
    """``polygon_px`` for many polygons with one transform (the common case: all in front)."""
    if not polys_ned_m:
        return []
    pc = to_camera(pose, np.concatenate(polys_ned_m))
    f, out, start = camera.focal_px, [], 0
    for poly in polys_ned_m:
        part = pc[start : start + len(poly)]
        start += len(poly)
        part = clip_near(part)
        if len(part) < 3:
            out.append(np.zeros((0, 2)))
            continue
        out.append(
            np.stack(
                [camera.cx + f * part[:, 0] / part[:, 2], camera.cy + f * part[:, 1] / part[:, 2]],
                -1,
            )
        )
    return out


def fill(
    img: NDArray[np.uint8] | F32,
    poly_px: F64,
    colour: Colour | float,
    scale: float = 1.0,
    antialias: bool = False,
) -> None:
    if len(poly_px) < 3:
        return
    pts = np.round((poly_px * scale - 0.5) * (1 << SHIFT)).astype(np.int32)
    line = cv2.LINE_AA if antialias else cv2.LINE_8
    cv2.fillPoly(img, [pts], colour, lineType=line, shift=SHIFT)


def clip_to_rect(poly: F64, width: float, height: float) -> F64:
    """Sutherland-Hodgman clip of a 2D polygon to [0, width] x [0, height]."""
    for axis, bound, keep_above in (
        (0, 0.0, True),
        (0, width, False),
        (1, 0.0, True),
        (1, height, False),
    ):
        if len(poly) == 0:
            break
        out = []
        for i in range(len(poly)):
            a, b = poly[i], poly[(i + 1) % len(poly)]
            a_in = (a[axis] >= bound) == keep_above
            b_in = (b[axis] >= bound) == keep_above
            if a_in:
                out.append(a)
            if a_in != b_in:
                out.append(a + (b - a) * (bound - a[axis]) / (b[axis] - a[axis]))
        poly = np.array(out) if out else np.zeros((0, 2))
    return poly


def polygon_area(poly: F64) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def scale_colour(colour: Colour, k: float) -> Colour:
    return (min(255.0, colour[0] * k), min(255.0, colour[1] * k), min(255.0, colour[2] * k))


def h_marking(deck_length_m: float, deck_width_m: float) -> list[F64]:
    """An 'H' centred on the deck, legs along the boat: three rectangles in the boat frame."""
    leg_l, leg_w, gap = 0.6 * deck_length_m, 0.12 * deck_width_m, 0.25 * deck_width_m
    legs = [
        np.array(
            [[-leg_l / 2, y0], [leg_l / 2, y0], [leg_l / 2, y0 + leg_w], [-leg_l / 2, y0 + leg_w]]
        )
        for y0 in (-gap - leg_w, gap)
    ]
    bar = np.array([[-leg_w / 2, -gap], [leg_w / 2, -gap], [leg_w / 2, gap], [-leg_w / 2, gap]])
    return [*legs, bar]


class BoatPainter:
    """Draws the boat, its shadow and its wake for one camera and boat geometry."""

    def __init__(self, camera: CameraParams, boat: BoatParams, params: RenderParams) -> None:
        self.camera, self.boat, self.params = camera, boat, params
        self.sun = sun_direction_ned(params.sun_azimuth_deg, params.sun_elevation_deg)
        self.hull, self.deck, self.cabin = (
            hull_outline(boat),
            deck_outline(boat),
            cabin_outline(boat),
        )
        self.marks = h_marking(boat.deck_length_m, boat.deck_width_m)

    def _prism(
        self, bpose: BoatPose, outline: F64, z0: float, z1: float, side: Colour, top: Colour
    ) -> list[tuple[F64, Colour]]:
        """Faces of a vertical prism (NED polygons) with their colours, in drawing order."""
        bottom, upper = boat_to_ned(bpose, outline, z0), boat_to_ned(bpose, outline, z1)
        nxt = np.roll(np.arange(len(outline)), -1)
        quads = np.stack([bottom, bottom[nxt], upper[nxt], upper], axis=1)
        return [*((q, side) for q in quads), (upper, top)]

    def draw(self, img: NDArray[np.uint8], pose: CameraPose, bpose: BoatPose, light: float) -> None:
        """Hull, deck with its marking, cabin; ``light`` scales the colours (exposure, cloud)."""
        b = self.boat
        deck_h, cabin_top = b.deck_height_m, b.deck_height_m + b.cabin_height_m
        faces = self._prism(bpose, self.hull, 0.0, deck_h, HULL_SIDE, HULL_TOP)
        faces.append((boat_to_ned(bpose, self.deck, deck_h), DECK))
        faces += [(boat_to_ned(bpose, mark, deck_h), DECK_MARK) for mark in self.marks]
        faces += self._prism(bpose, self.cabin, deck_h, cabin_top, CABIN_SIDE, CABIN_TOP)
        polys = polygons_px(self.camera, pose, [f for f, _ in faces])
        for poly, (_, colour) in zip(polys, faces, strict=True):
            fill(img, poly, scale_colour(colour, light), antialias=True)

    def draw_pad(
        self, img: NDArray[np.uint8], pose: CameraPose, pad: PadParams, light: float
    ) -> None:
        half = pad.size_m / 2
        top = np.array(
            [
                [pad.north_m + dn * half, pad.east_m + de * half, -pad.height_m]
                for dn, de in ((-1, -1), (1, -1), (1, 1), (-1, 1))
            ]
        )
        fill(img, polygon_px(self.camera, pose, top), scale_colour(PAD_TOP, light), antialias=True)
        for dn, de in ((0.08, 0.4), (0.4, 0.08)):
            cross = top.copy()
            cross[:, 0] = pad.north_m + np.sign(top[:, 0] - pad.north_m) * dn * half
            cross[:, 1] = pad.east_m + np.sign(top[:, 1] - pad.east_m) * de * half
            fill(
                img,
                polygon_px(self.camera, pose, cross),
                scale_colour(PAD_MARK, light),
                antialias=True,
            )

    # -- on the water, at the low resolution ------------------------------------------------
    def shadow_mask(
        self, pose: CameraPose, bpose: BoatPose, size: tuple[int, int], scale: float
    ) -> F32 | None:
        """1 where the boat shades the water from the sun, drawn at ``size`` (w, h)."""
        if self.sun[2] > -0.05:
            return None
        b = self.boat
        mask = np.zeros((size[1], size[0]), np.float32)
        for outline, z0, z1 in (
            (self.hull, 0.0, b.deck_height_m),
            (self.cabin, b.deck_height_m, b.deck_height_m + b.cabin_height_m),
        ):
            pts = np.concatenate([boat_to_ned(bpose, outline, z0), boat_to_ned(bpose, outline, z1)])
            on_water = pts - (pts[:, 2:3] / self.sun[2]) * self.sun  # along the sun's rays to z=0
            hull = cv2.convexHull(on_water[:, :2].astype(np.float32))[:, 0, :].astype(np.float64)
            ground = np.column_stack([hull, np.zeros(len(hull))])
            fill(mask, polygon_px(self.camera, pose, ground), 1.0, scale)
        return mask

    def wake_mask(
        self, pose: CameraPose, bpose: BoatPose, size: tuple[int, int], scale: float
    ) -> F32 | None:
        """Foam opacity (0..1) of the wake behind a moving boat, or None when it is (nearly) still.

        The wake is drawn straight behind the current heading (the boat's track is not kept), as a
        turbulent band widening from the stern plus the two Kelvin arms from the bow."""
        speed = float(np.hypot(bpose.vel_ned_m_s[0], bpose.vel_ned_m_s[1]))
        if speed < 0.3:
            return None
        b = self.boat
        length = min(40.0, 6.0 * speed)
        strength = min(1.0, speed / 3.0)
        bow, stern = b.hull_length_m / 2 - 0.3, -b.hull_length_m / 2
        sin_k, cos_k = np.sin(KELVIN_HALF_ANGLE_RAD), np.cos(KELVIN_HALF_ANGLE_RAD)
        outlines, values = [], []
        segments = 6
        for i in range(segments):
            d0, d1 = length * i / segments, length * (i + 1) / segments
            fade = strength * (1 - i / segments)
            for side in (-1.0, 1.0):  # Kelvin arms: thin, faint
                a = np.array([bow - d0 * cos_k, side * d0 * sin_k])
                c = np.array([bow - d1 * cos_k, side * d1 * sin_k])
                n0, n1 = np.array([0.0, 0.1 + 0.015 * d0]), np.array([0.0, 0.1 + 0.015 * d1])
                outlines.append(np.array([a - n0, c - n1, c + n1, a + n0]))
                values.append(0.25 * fade)
            w0, w1 = 0.35 * b.hull_width_m + 0.12 * d0, 0.35 * b.hull_width_m + 0.12 * d1
            outlines.append(
                np.array([[stern - d0, -w0], [stern - d1, -w1], [stern - d1, w1], [stern - d0, w0]])
            )
            values.append(0.9 * fade)
        pts = boat_to_ned(bpose, np.concatenate(outlines), 0.0)
        pts[:, 2] = 0.0  # foam lies on the water, not on the heaving hull
        mask = np.zeros((size[1], size[0]), np.float32)
        polys = polygons_px(self.camera, pose, np.split(pts, len(outlines)))
        for poly, value in zip(polys, values, strict=True):
            fill(mask, poly, value, scale)
        return cast(F32, cv2.GaussianBlur(mask, (0, 0), 1.0))
