"""Pinhole model of the downward camera fixed to the vehicle body.

Mounting: the optical axis is the body's +z (down); the image's right is the body's right (+y) and
the image's top is the vehicle's nose (+x), so image "down" (+v) is body -x. Pixel offsets
``(dx_px, dy_px)`` are measured from the image centre, +dx right, +dy down: a boat ahead of and to
the right of the vehicle appears up and right of centre (dx > 0, dy < 0).

Focal length ``f = (W/2)/tan(FOV/2)`` (the pinhole model, docs/SIMULATION.md "Projection"), the same
for both axes (square pixels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flightapp.defaults import CAMERA_HEIGHT_PX, CAMERA_HFOV_DEG, CAMERA_WIDTH_PX
from sitl_stub.vehicle import body_to_ned

FloatArray = NDArray[np.float64]

# Camera axes expressed in the body frame: columns are camera x (image right), y (image down),
# z (optical axis).
CAM_TO_BODY = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraParams:
    width_px: int = CAMERA_WIDTH_PX
    height_px: int = CAMERA_HEIGHT_PX
    hfov_deg: float = CAMERA_HFOV_DEG
    """AirSim's default (the paper's simulator); companion cameras are typically 60-90 degrees."""

    @property
    def focal_px(self) -> float:
        return (self.width_px / 2) / np.tan(np.deg2rad(self.hfov_deg) / 2)

    @property
    def cx(self) -> float:
        return self.width_px / 2

    @property
    def cy(self) -> float:
        return self.height_px / 2

    def intrinsics(self) -> FloatArray:
        f = self.focal_px
        return np.array([[f, 0.0, self.cx], [0.0, f, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraPose:
    """Where the camera is: its optical centre in NED and the rotation camera -> NED."""

    pos_m: FloatArray
    cam_to_ned: FloatArray


def camera_pose(pos_m: FloatArray, roll_rad: float, pitch_rad: float, yaw_rad: float) -> CameraPose:
    """The camera sits at the vehicle's centre of mass (its offset is small against altitude)."""
    r = body_to_ned(float(roll_rad), float(pitch_rad), float(yaw_rad)) @ CAM_TO_BODY
    return CameraPose(np.asarray(pos_m, dtype=np.float64), r)


def project(
    cam: CameraParams, pose: CameraPose, points_ned_m: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Pixel coordinates (u, v) of NED points, shape (..., 2), and whether each is in front."""
    rel = np.asarray(points_ned_m, dtype=np.float64) - pose.pos_m
    pc = rel @ pose.cam_to_ned  # NED -> camera: R^T applied to row vectors
    z = pc[..., 2]
    front = z > 1e-3
    zs = np.where(front, z, 1e-3)
    u = cam.cx + cam.focal_px * pc[..., 0] / zs
    v = cam.cy + cam.focal_px * pc[..., 1] / zs
    return np.stack([u, v], axis=-1), front


def in_image(cam: CameraParams, uv: FloatArray, margin_px: float = 0.0) -> NDArray[np.bool_]:
    u, v = uv[..., 0], uv[..., 1]
    return (
        (u >= -margin_px)
        & (u < cam.width_px + margin_px)
        & (v >= -margin_px)
        & (v < cam.height_px + margin_px)
    )


def pixel_rays_ned(cam: CameraParams, pose: CameraPose, u: FloatArray, v: FloatArray) -> FloatArray:
    """Unit direction in NED of the ray through each pixel (u, v), shape (..., 3)."""
    d = np.stack(
        [
            (np.asarray(u) - cam.cx) / cam.focal_px,
            (np.asarray(v) - cam.cy) / cam.focal_px,
            np.ones_like(np.asarray(u, dtype=np.float64)),
        ],
        axis=-1,
    )
    d = d @ pose.cam_to_ned.T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def ground_homography(cam: CameraParams, pose: CameraPose, plane_down_m: float = 0.0) -> FloatArray:
    """3x3 homography from horizontal-plane coordinates (north, east, 1) at depth
    ``plane_down_m`` to homogeneous pixels. Valid while the plane is below the camera."""
    r_t = pose.cam_to_ned.T
    t = -r_t @ pose.pos_m
    # A point (n, e, d0) maps to K (R^T [n e d0]^T + t) = K [r1 r2 (r3 d0 + t)] [n e 1]^T.
    m = np.column_stack([r_t[:, 0], r_t[:, 1], r_t[:, 2] * plane_down_m + t])
    return cam.intrinsics() @ m


def footprint_half_width_m(cam: CameraParams, height_m: float) -> float:
    """Half the width of the ground seen from ``height_m`` with the camera level."""
    return height_m * cam.width_px / 2 / cam.focal_px
