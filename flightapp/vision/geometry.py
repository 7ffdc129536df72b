"""From a pixel offset in the body-fixed downward camera to a ground offset in a level frame.

The camera tilts with the vehicle: a vehicle pitching nose-down to accelerate sees the scene slide
up the image although nothing moved. Undoing the tilt (roll, pitch from the autopilot's attitude)
before steering removes that false motion, which otherwise feeds back into the controller.

Conventions as in the stub's camera model: +dx right, +dy down in the image; the image top is the
vehicle's nose. Results are in the yaw-aligned level frame: forward and right, in metres per metre
of height below the camera.
"""

from __future__ import annotations

import math


def level_offset(
    dx_px: float, dy_px: float, focal_px: float, roll_rad: float, pitch_rad: float
) -> tuple[float, float]:
    """Forward and right offset of the target over its depth below the camera (tan-angles)."""
    # The ray in body axes (x fwd, y right, z down): image right = body y, image down = body -x.
    bx, by, bz = -dy_px / focal_px, dx_px / focal_px, 1.0
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    # Body -> level (yaw-free) rotation, R = Ry(pitch) Rx(roll).
    fwd = cp * bx + sp * sr * by + sp * cr * bz
    right = cr * by - sr * bz
    down = -sp * bx + cp * sr * by + cp * cr * bz
    if down <= 1e-6:
        raise ValueError("the pixel's ray does not point below the horizon")
    return fwd / down, right / down
