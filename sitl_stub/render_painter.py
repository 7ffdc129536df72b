"""Draws a ``BoatModel`` lit by the sun: Lambert shading of every face, a specular highlight on
glossy tops, the shadows of cabins and canopies on the parts below, and the boat's shadow on the
water (at the water's low resolution).

Light on a face with unit normal n: ``AMBIENT + DIRECT * max(0, n . sun)`` (sky plus sun; a
horizontal top under a 62-degree sun gets 0.97, a side facing away from the sun 0.42). A top's
normal follows the boat's roll and pitch, so the shading flickers with the waves. The specular
highlight of a top is a Gaussian blob centred where that plane mirrors the sun into the camera,
``SPECULAR_SIGMA_RAD`` wide as seen from the camera, clipped to the face. Shadows on the deck are
the casters' prisms projected along the sun onto each lower top (the boat's roll and pitch are
ignored there), cached while the heading stays within 0.25 degrees.
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
from numpy.typing import NDArray

from sitl_stub.boat import BoatPose, boat_to_ned
from sitl_stub.camera_model import CameraParams, CameraPose
from sitl_stub.render_boat import NEAR_M, fill, polygon_px, polygons_px, scale_colour
from sitl_stub.render_boats import BoatModel, Part

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Colour = tuple[float, float, float]

AMBIENT = 0.42
DIRECT = 0.62
SPECULAR_SIGMA_RAD = 0.09
LOD_PX = 12.0
SPECULAR_PEAK = 220.0
"""Grey levels a fully glossy top adds at the centre of its highlight, at exposure 1."""


def clip_convex(subject: F64, clip: F64) -> F64:
    """Sutherland-Hodgman: the part of polygon ``subject`` inside convex polygon ``clip``."""
    area = np.sum(clip[:, 0] * np.roll(clip[:, 1], -1) - np.roll(clip[:, 0], -1) * clip[:, 1])
    sign = 1.0 if area > 0 else -1.0
    out = subject
    for a, b in zip(clip, np.roll(clip, -1, axis=0), strict=True):
        if len(out) == 0:
            break
        edge = b - a
        side = sign * (edge[0] * (out[:, 1] - a[1]) - edge[1] * (out[:, 0] - a[0]))
        nxt = np.roll(np.arange(len(out)), -1)
        pts = []
        for i, j in zip(range(len(out)), nxt, strict=True):
            if side[i] >= 0:
                pts.append(out[i])
            if (side[i] >= 0) != (side[j] >= 0):
                pts.append(out[i] + (out[j] - out[i]) * side[i] / (side[i] - side[j]))
        out = np.array(pts) if pts else np.zeros((0, 2))
    return out


def clip_box(poly: F64, x0: float, y0: float, x1: float, y1: float) -> F64:
    """Sutherland-Hodgman clip of a polygon (N, 2) to a rectangle, vectorised per side."""
    for axis, bound, below in ((0, x0, False), (0, x1, True), (1, y0, False), (1, y1, True)):
        if len(poly) < 3:
            return np.zeros((0, 2))
        d = (bound - poly[:, axis]) if below else (poly[:, axis] - bound)
        d_next = np.roll(d, -1)
        nxt = np.roll(poly, -1, axis=0)
        inside, cross = d >= 0, (d >= 0) != (d_next >= 0)
        t = np.where(cross, d / np.where(cross, d - d_next, 1.0), 0.0)[:, None]
        both = np.stack([poly, poly + (nxt - poly) * t], axis=1).reshape(-1, 2)
        poly = both[np.stack([inside, cross], axis=1).reshape(-1)]
    return poly


def _normals(outline: F64) -> F64:
    """Outward unit normals (N, 2) of the edges i -> i+1 of a convex outline."""
    edge = np.roll(outline, -1, axis=0) - outline
    n = np.column_stack([edge[:, 1], -edge[:, 0]])
    mid = outline + edge / 2 - outline.mean(axis=0)
    n *= np.where(np.sum(n * mid, axis=1) < 0, -1.0, 1.0)[:, None]
    out: F64 = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return out


class StyledBoat:
    """One boat model for one camera and sun."""

    def __init__(
        self, camera: CameraParams, model: BoatModel, sun_ned: F64, detailed_shadow: bool = True
    ) -> None:
        self.camera, self.model, self.sun = camera, model, sun_ned
        self.detailed_shadow = detailed_shadow
        """False: the shadow on the water is one convex hull (distractors)."""
        parts = model.parts
        self.outline = np.concatenate([p.outline for p in parts])
        self.z0 = np.concatenate([np.full(len(p.outline), p.z0) for p in parts])
        self.z1 = np.concatenate([np.full(len(p.outline), p.z1) for p in parts])
        self.normals = np.concatenate([_normals(p.outline) for p in parts])
        m = len(self.outline)
        starts = np.cumsum([0] + [len(p.outline) for p in parts])
        self.spans = [(int(a), int(b)) for a, b in itertools.pairwise(starts)]
        nxt = np.concatenate([np.roll(np.arange(a, b), -1) for a, b in self.spans])
        self.quads = np.stack([np.arange(m), nxt, m + nxt, m + np.arange(m)], axis=1)
        self.has_sides = np.concatenate([np.full(len(p.outline), p.sides) for p in parts])
        self.radius = float(np.max(np.linalg.norm(self.outline, axis=1)))
        self.height = float(self.z1.max())
        self._shadow_key: float | None = None
        self._shadows: list[list[F64]] = []
        sigma = SPECULAR_SIGMA_RAD * camera.focal_px
        r = int(3 * sigma)
        g = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2).astype(np.float32)
        self._blob = np.outer(g, g)

    def apparent_px(self, pose: CameraPose, bpose: BoatPose, margin_m: float = 0.0) -> float:
        """Radius in pixels of a sphere around the boat (plus ``margin_m``) if it can touch the
        image (inf when the camera is inside it), else 0."""
        centre = boat_to_ned(bpose, np.zeros(2), 0.5 * self.height)
        pc = (centre - pose.pos_m) @ pose.cam_to_ned
        r = self.radius + self.height + margin_m
        if pc[2] < -r:
            return 0.0
        if pc[2] <= r:
            return float("inf")
        cam, f = self.camera, self.camera.focal_px
        reach = f * r / (pc[2] - r)
        u, v = cam.cx + f * pc[0] / pc[2], cam.cy + f * pc[1] / pc[2]
        inside = -reach < u < cam.width_px + reach and -reach < v < cam.height_px + reach
        return float(reach) if inside else 0.0

    # -- shading ---------------------------------------------------------------------------
    def _rotate(self, bpose: BoatPose, v: F64) -> F64:
        c, s = np.cos(bpose.heading_rad), np.sin(bpose.heading_rad)
        return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]])

    def top_light(self, bpose: BoatPose) -> tuple[float, F64]:
        """Lambert light on the tops and their unit normal (NED), tilted with roll and pitch."""
        tilt = self._rotate(bpose, np.array([[np.sin(bpose.pitch_rad), -np.sin(bpose.roll_rad)]]))
        n = np.array([tilt[0, 0], tilt[0, 1], -1.0])
        n /= np.linalg.norm(n)
        return AMBIENT + DIRECT * max(0.0, float(n @ self.sun)), n

    def _deck_shadows(self, bpose: BoatPose) -> list[list[F64]]:
        """Per part, the boat-frame polygons of the casters' shadows on its top."""
        key = round(float(bpose.heading_rad) / np.deg2rad(0.25))
        if key == self._shadow_key:
            return self._shadows
        parts = self.model.parts
        up = -self.sun[2]
        out: list[list[F64]] = [[] for _ in parts]
        if up > 0.05:
            c, s = np.cos(bpose.heading_rad), np.sin(bpose.heading_rad)
            sn, se = self.sun[0], self.sun[1]
            step = np.array([c * sn + s * se, -s * sn + c * se]) / up  # the sun, boat frame
            for j, caster in enumerate(parts):
                if not caster.casts:
                    continue
                for i, recv in enumerate(parts[:j]):
                    if recv.z1 >= caster.z1 - 0.05:
                        continue
                    base = max(caster.z0, recv.z1)
                    pts = np.concatenate(
                        [
                            caster.outline - (caster.z1 - recv.z1) * step,
                            caster.outline - (base - recv.z1) * step,
                        ]
                    )
                    hull = cv2.convexHull(pts.astype(np.float32))[:, 0, :].astype(np.float64)
                    piece = clip_convex(recv.outline, hull)
                    if len(piece) >= 3:
                        out[i].append(piece)
        self._shadow_key, self._shadows = key, out
        return out

    # -- drawing ---------------------------------------------------------------------------
    def draw(
        self, img: NDArray[np.uint8], pose: CameraPose, bpose: BoatPose, scale: float, sun: float
    ) -> None:
        """``scale``: exposure times the light level; ``sun``: 1 in sunshine, less under a cloud
        (the direct term and the highlights scale with it). A boat under ``LOD_PX`` pixels
        across is drawn without its sides and highlights."""
        size = self.apparent_px(pose, bpose)
        if size <= 0.0:
            return
        detailed = size >= LOD_PX
        top, n_top = self.top_light(bpose)
        top_k = AMBIENT + (top - AMBIENT) * sun
        shadows = self._deck_shadows(bpose)
        m = len(self.outline)
        both = np.concatenate([self.outline, self.outline])
        pts = boat_to_ned(bpose, both, np.concatenate([self.z0, self.z1]))
        nw = self._rotate(bpose, self.normals)
        mid = (pts[self.quads[:, 2]] + pts[self.quads[:, 3]]) / 2
        facing = self.has_sides & (np.sum((pose.pos_m[:2] - mid[:, :2]) * nw, axis=1) > 0)
        facing &= detailed
        light = AMBIENT + DIRECT * sun * np.maximum(0.0, nw @ self.sun[:2])
        pieces = [(i, piece) for i, lst in enumerate(shadows) for piece in lst]
        extra = [boat_to_ned(bpose, piece, self.model.parts[i].z1) for i, piece in pieces]
        allpts = np.concatenate([pts, *extra]) if extra else pts
        pc = (allpts - pose.pos_m) @ pose.cam_to_ned
        fast = bool(np.all(pc[:, 2] >= NEAR_M))
        src = allpts
        if fast:
            f, cam = self.camera.focal_px, self.camera
            src = np.column_stack(
                [cam.cx + f * pc[:, 0] / pc[:, 2], cam.cy + f * pc[:, 1] / pc[:, 2]]
            )
        polys: list[F64] = []
        colours: list[Colour] = []
        tops: list[tuple[int, Part]] = []
        starts = np.cumsum([2 * m] + [len(e) for e in extra])
        by_part: dict[int, list[int]] = {}
        for k, (i, _) in enumerate(pieces):
            by_part.setdefault(i, []).append(k)
        for i, (part, (a, b)) in enumerate(zip(self.model.parts, self.spans, strict=True)):
            for q in np.nonzero(facing[a:b])[0] + a:
                polys.append(src[self.quads[q]])
                colours.append(scale_colour(part.bgr, float(light[q]) * scale))
            polys.append(src[m + a : m + b])
            colours.append(scale_colour(part.bgr, top_k * scale))
            if part.gloss > 0 and detailed:
                tops.append((len(polys) - 1, part))
            for k in by_part.get(i, []):
                polys.append(src[starts[k] : starts[k] + len(extra[k])])
                colours.append(scale_colour(part.bgr, AMBIENT * scale))
        px = polys if fast else polygons_px(self.camera, pose, polys)
        for poly, colour in zip(px, colours, strict=True):
            if len(poly) >= 3:
                pts_i = np.round((poly - 0.5) * 16.0).astype(np.int32)
                cv2.fillPoly(img, [pts_i], colour, lineType=cv2.LINE_AA, shift=4)
        if sun > 0.05 and tops:
            d = self.sun - 2.0 * float(self.sun @ n_top) * n_top  # camera -> surface -> sun
            if d[2] > 0.05:
                for idx, part in tops:
                    strength = part.gloss * sun * scale
                    self._highlight(img, pose, bpose.heave_m + part.z1, px[idx], d, strength)

    def _highlight(
        self,
        img: NDArray[np.uint8],
        pose: CameraPose,
        height_m: float,
        poly: F64,
        d: F64,
        strength: float,
    ) -> None:
        """Adds the highlight of a top at ``height_m`` whose mirror direction is ``d``."""
        if len(poly) < 3 or strength <= 0.01:
            return
        t = (-height_m - pose.pos_m[2]) / d[2]
        pc = t * d @ pose.cam_to_ned
        if pc[2] <= NEAR_M:
            return
        f, cam = self.camera.focal_px, self.camera
        r = self._blob.shape[0] // 2
        u, v = round(cam.cx + f * pc[0] / pc[2]), round(cam.cy + f * pc[1] / pc[2])
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        x0, y0 = max(u - r, int(lo[0]) - 1, 0), max(v - r, int(lo[1]) - 1, 0)
        x1, y1 = (
            min(u + r + 1, int(hi[0]) + 2, img.shape[1]),
            min(v + r + 1, int(hi[1]) + 2, img.shape[0]),
        )
        if x1 <= x0 or y1 <= y0:
            return
        mask = np.zeros((y1 - y0, x1 - x0), np.float32)
        fill(mask, poly - [x0, y0], 1.0, antialias=True)
        blob = self._blob[y0 - v + r : y1 - v + r, x0 - u + r : x1 - u + r]
        add = (mask * blob * np.float32(SPECULAR_PEAK * strength))[..., None]
        roi = img[y0:y1, x0:x1]
        roi[:] = np.clip(roi + add, 0, 255).astype(np.uint8)

    # -- on the water ----------------------------------------------------------------------
    def shadow_on_water(self, mask: F32, pose: CameraPose, bpose: BoatPose, scale: float) -> None:
        """Adds the boat's shadow (1) to ``mask``, a low-resolution image at ``scale``."""
        if self.sun[2] > -0.05:
            return
        reach = self.height * np.hypot(self.sun[0], self.sun[1]) / -self.sun[2]
        if self.apparent_px(pose, bpose, reach) <= 0.0:
            return
        both = np.concatenate([self.outline, self.outline])
        pts = boat_to_ned(bpose, both, np.concatenate([self.z0, self.z1]))
        flat = (pts - (pts[:, 2:3] / self.sun[2]) * self.sun)[:, :2].astype(np.float32)
        m = len(self.outline)
        groups = [
            np.r_[a:b, m + a : m + b]
            for (a, b), p in zip(self.spans, self.model.parts, strict=True)
            if p.sides
        ]
        if not self.detailed_shadow:
            groups = [np.concatenate(groups)] if groups else []
        for idx in groups:
            hull = cv2.convexHull(flat[idx])[:, 0, :].astype(np.float64)
            ground = np.column_stack([hull, np.zeros(len(hull))])
            fill(mask, polygon_px(self.camera, pose, ground), 1.0, scale)


def footprint_px(camera: CameraParams, pose: CameraPose, bpose: BoatPose, model: BoatModel) -> F64:
    """The model's footprint outline at deck height, projected and near-clipped."""
    return polygon_px(camera, pose, boat_to_ned(bpose, model.footprint, model.deck_height_m))
