"""From one detection to a deck position in local NED, with its covariance.

The camera is fixed to the body, looking down (``sitl_stub/camera_model.py``): image right is the
body's right, the image top is the nose, so +dx (right) is starboard and +dy (down) is *behind*
the vehicle. ``flightapp.vision.geometry.level_offset`` undoes roll and pitch and gives the
target's forward and right offset over its depth below the camera (tan-angles in the yaw-aligned
level frame); times the camera's height above the deck that is metres, and the yaw turns it into
north and east::

    (f, r) = level_offset(dx, dy, focal, roll, pitch)        # per metre of height
    rel_n  = h · (cos ψ · f − sin ψ · r)
    rel_e  = h · (sin ψ · f + cos ψ · r)
    deck   = vehicle (north, east) + (rel_n, rel_e)

``h`` is the *camera's* height above the deck plane (not above the water: over the water a
rangefinder reads the deck's freeboard more; the caller subtracts it). The vehicle's position is
the camera's: its offset from the centre of mass is small against the height, as in the stub.

Near the image border the boat is likely cut off and the detected centre pulled inwards: within
``edge_band_px`` of a border the pixel noise on that axis is ``edge_sigma_px``, and within
``edge_reject_px`` the detection is refused.

Covariance: the input errors (pixel noise per axis, roll/pitch and yaw error, height error) are
propagated through the same function by a numerical Jacobian, ``R = J Σ Jᵀ``, plus a floor per
axis for what the inputs do not cover (the detector's centre is a contour's, not the deck's; the
boat rolls). So R grows with height (pixel and attitude noise scale with ``h``), with the offset
from the image centre (``1 + tan²`` of the angle) and with the height error times the offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flightapp.defaults import CAMERA_HEIGHT_PX, CAMERA_HFOV_DEG, CAMERA_WIDTH_PX
from flightapp.estimation.pose_buffer import PoseSample
from flightapp.vision.detection import Detection
from flightapp.vision.geometry import level_offset

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CameraGeometry:
    """The pinhole camera as the detector's frames have it (as ``sitl_stub.camera_model``)."""

    width_px: int = CAMERA_WIDTH_PX
    height_px: int = CAMERA_HEIGHT_PX
    hfov_deg: float = CAMERA_HFOV_DEG

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"CameraGeometry: bad image size {self.width_px}x{self.height_px}")
        if not 0 < self.hfov_deg < 180:
            raise ValueError(f"CameraGeometry.hfov_deg: {self.hfov_deg!r} must be in (0, 180)")

    @property
    def focal_px(self) -> float:
        """f = (W/2) / tan(HFOV/2), square pixels."""
        return (self.width_px / 2) / math.tan(math.radians(self.hfov_deg) / 2)


@dataclass(frozen=True)
class MeasurementNoise:
    """1-sigma errors of the inputs of one measurement (independent, Gaussian)."""

    pixel_sigma_px: float = 4.0
    """Detector centre noise per image axis. The measured error model
    (``vision/data/detector_error_model.json``) has 1–3 px for a fully visible boat, 5–20 px
    when it is partly out of the frame."""
    tilt_sigma_deg: float = 1.0
    """Roll and pitch, each: the EKF's attitude error, the camera mount's misalignment and the
    pose's time error (capture stamp vs. telemetry) at typical roll rates."""
    yaw_sigma_deg: float = 2.0
    height_sigma_m: float = 0.1
    """Height error independent of the height (rangefinder resolution, the deck's heave)."""
    height_sigma_frac: float = 0.03
    """Height error proportional to the height (the rangefinder's scale error)."""
    floor_sigma_m: float = 0.1
    """Added per axis: what the inputs leave out (the contour's centre vs. the deck's centre,
    the deck moving with the boat's roll and pitch)."""
    edge_band_px: float = 48.0
    """A detection this close to an image border (per axis) is probably of a boat partly out
    of the frame, whose visible contour's centre is pulled inwards: its pixel sigma on that
    axis is ``edge_sigma_px`` instead."""
    edge_sigma_px: float = 30.0
    edge_reject_px: float = 4.0
    """Closer than this to a border the detection is refused (``deck_measurement`` gives
    None): the boat is cut off there (the detector's error model clamps such detections to the
    border, whatever the true centre)."""

    def __post_init__(self) -> None:
        for name in (
            "pixel_sigma_px",
            "tilt_sigma_deg",
            "yaw_sigma_deg",
            "height_sigma_m",
            "height_sigma_frac",
            "floor_sigma_m",
            "edge_band_px",
            "edge_sigma_px",
            "edge_reject_px",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"MeasurementNoise.{name}: {v!r} must be finite and >= 0")


@dataclass(frozen=True)
class DeckMeasurement:
    """Where one detection puts the deck centre, at the frame's capture time."""

    t_s: float
    """Capture time of the frame."""
    north_m: float
    east_m: float
    cov_ne_m2: tuple[tuple[float, float], tuple[float, float]]
    """Covariance of (north, east), m²."""
    rel_north_m: float
    """The deck relative to the vehicle (camera) at capture, NED north, m."""
    rel_east_m: float
    height_m: float
    """The camera's height above the deck used for it."""

    @property
    def position(self) -> FloatArray:
        return np.array([self.north_m, self.east_m])

    @property
    def covariance(self) -> FloatArray:
        return np.array(self.cov_ne_m2, dtype=np.float64)

    @property
    def sigma_m(self) -> float:
        """Square root of the larger eigenvalue of the covariance."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.covariance))))


def relative_ne(
    dx_px: float,
    dy_px: float,
    focal_px: float,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    height_m: float,
) -> tuple[float, float]:
    """The target's (north, east) from the camera, m; ``ValueError`` above the horizon."""
    f, r = level_offset(dx_px, dy_px, focal_px, roll_rad, pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return height_m * (cy * f - sy * r), height_m * (sy * f + cy * r)


# Central-difference steps for the Jacobian over (dx px, dy px, roll, pitch, yaw rad, height m).
_STEPS = (0.25, 0.25, 1e-4, 1e-4, 1e-4, 1e-3)


def deck_measurement(
    dx_px: float,
    dy_px: float,
    pose: PoseSample,
    height_above_deck_m: float,
    camera: CameraGeometry,
    noise: MeasurementNoise | None = None,
) -> DeckMeasurement | None:
    """The deck's position in local NED from a pixel offset (from the image centre, +dx right,
    +dy down), the pose at capture and the camera's height above the deck; see the module
    docstring. None when it cannot be computed (a non-finite input, no positive height, a ray
    at or above the horizon) or should not be trusted (within ``edge_reject_px`` of the image
    border)."""
    n = noise or MeasurementNoise()
    h = height_above_deck_m
    if not (all(math.isfinite(v) for v in (dx_px, dy_px, h)) and pose.is_finite() and h > 0):
        return None
    to_border_x = camera.width_px / 2 - abs(dx_px)
    to_border_y = camera.height_px / 2 - abs(dy_px)
    if min(to_border_x, to_border_y) < n.edge_reject_px:
        return None
    sx = (
        max(n.pixel_sigma_px, n.edge_sigma_px) if to_border_x < n.edge_band_px else n.pixel_sigma_px
    )
    sy = (
        max(n.pixel_sigma_px, n.edge_sigma_px) if to_border_y < n.edge_band_px else n.pixel_sigma_px
    )
    f = camera.focal_px
    x0 = np.array(
        [
            dx_px,
            dy_px,
            math.radians(pose.roll_deg),
            math.radians(pose.pitch_deg),
            math.radians(pose.yaw_deg),
            h,
        ]
    )

    def g(x: FloatArray) -> FloatArray:
        return np.array(relative_ne(x[0], x[1], f, x[2], x[3], x[4], x[5]))

    try:
        rel = g(x0)
        jac = np.empty((2, 6))
        for k, step in enumerate(_STEPS):
            e = np.zeros(6)
            e[k] = step
            jac[:, k] = (g(x0 + e) - g(x0 - e)) / (2 * step)
    except ValueError:
        return None
    tilt, yaw = math.radians(n.tilt_sigma_deg), math.radians(n.yaw_sigma_deg)
    sigma_h = math.hypot(n.height_sigma_m, n.height_sigma_frac * h)
    sigmas = np.array([sx, sy, tilt, tilt, yaw, sigma_h])
    cov = jac @ np.diag(sigmas**2) @ jac.T + n.floor_sigma_m**2 * np.eye(2)
    cov = 0.5 * (cov + cov.T)
    return DeckMeasurement(
        t_s=pose.t_s,
        north_m=pose.north_m + float(rel[0]),
        east_m=pose.east_m + float(rel[1]),
        cov_ne_m2=(
            (float(cov[0, 0]), float(cov[0, 1])),
            (float(cov[1, 0]), float(cov[1, 1])),
        ),
        rel_north_m=float(rel[0]),
        rel_east_m=float(rel[1]),
        height_m=h,
    )


def measurement_from_detection(
    detection: Detection,
    pose: PoseSample,
    height_above_deck_m: float,
    hfov_deg: float,
    noise: MeasurementNoise | None = None,
) -> DeckMeasurement | None:
    """:func:`deck_measurement` for a :class:`Detection` (its frame size, the camera's HFOV)."""
    cam = CameraGeometry(detection.image_w_px, detection.image_h_px, hfov_deg)
    return deck_measurement(detection.dx_px, detection.dy_px, pose, height_above_deck_m, cam, noise)
