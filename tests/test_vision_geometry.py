"""Undoing the camera tilt recovers where the target really is."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightapp.vision.geometry import level_offset
from sitl_stub.camera_model import CameraParams, camera_pose, project


@pytest.mark.parametrize("roll_deg", [0.0, 12.0, -20.0])
@pytest.mark.parametrize("pitch_deg", [0.0, -15.0, 25.0])
@pytest.mark.parametrize("yaw_deg", [0.0, 70.0])
def test_level_offset_inverts_the_tilted_projection(
    roll_deg: float, pitch_deg: float, yaw_deg: float
) -> None:
    cam = CameraParams()
    h = 8.0
    yaw = math.radians(yaw_deg)
    pose = camera_pose(
        np.array([0.0, 0.0, -h]), math.radians(roll_deg), math.radians(pitch_deg), yaw
    )
    fwd_m, right_m = 1.5, -2.0
    target = np.array(
        [
            fwd_m * math.cos(yaw) - right_m * math.sin(yaw),
            fwd_m * math.sin(yaw) + right_m * math.cos(yaw),
            0.0,
        ]
    )
    (u, v), front = project(cam, pose, target)
    assert front
    f, r = level_offset(
        u - cam.cx, v - cam.cy, cam.focal_px, math.radians(roll_deg), math.radians(pitch_deg)
    )
    assert (f * h, r * h) == pytest.approx((fwd_m, right_m), abs=1e-9)


def test_a_ray_above_the_horizon_is_refused() -> None:
    with pytest.raises(ValueError, match="horizon"):
        level_offset(0.0, -10.0, 320.0, 0.0, math.radians(-95))
