"""Whitecaps and wind streaks: breaking-wave foam on a rough sea (sea state 4 and up).

A periodic 40 m tile (256 x 256 texels, 16 cm each) is made once per scene from seeded noise:
channel 0 is the foam patches (smoothed noise above a quantile set by the coverage, with soft
edges and some texture), channel 1 a smooth phase field, channel 2 streaks along the wind (noise
blurred along it; only at sea state 5). Each frame the tile is warped into half of the sea's
low-resolution grid (then upscaled) through the ground homography (world-locked, drifting
slowly downwind, as ``render_water`` does with its ripple tiles) and every patch goes through a
breaking cycle: it flashes white and decays over ``CYCLE_S`` with its own phase, so whitecaps
appear and fade.
"""

from __future__ import annotations

from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

TILE_M = 40.0
TILE_N = 256
CYCLE_S = 6.0
DRIFT_M_S = 0.6


def periodic_blur(x: F32, sigma_row: float, sigma_col: float) -> F32:
    """Gaussian blur of a periodic tile (sigmas in texels along rows and columns), by FFT."""
    fr = np.fft.fftfreq(x.shape[0])[:, None]
    fc = np.fft.fftfreq(x.shape[1])[None, :]
    g = np.exp(-2 * np.pi**2 * ((fr * sigma_row) ** 2 + (fc * sigma_col) ** 2))
    return np.real(np.fft.ifft2(np.fft.fft2(x) * g)).astype(np.float32)


def _unit_std(x: F32) -> F32:
    out: F32 = x / np.float32(max(float(x.std()), 1e-9))
    return out


def whitecap_coverage(sea_state: int) -> float:
    """Share of the sea under whitecaps by Douglas sea state (a few per cent when rough)."""
    return {4: 0.02, 5: 0.05}.get(int(sea_state), 0.0)


class Whitecaps:
    def __init__(
        self, coverage: float, streaks: bool, wind_to_rad: float, rng: np.random.Generator
    ) -> None:
        n = TILE_N
        fine = rng.standard_normal((n, n)).astype(np.float32)
        mid = rng.standard_normal((n, n)).astype(np.float32)
        field = periodic_blur(fine, 1.5, 1.5)
        field = field / field.std() + 1.6 * _unit_std(periodic_blur(mid, 6.0, 6.0))
        # A patch fades over its cycle: 4x the coverage in patches gives a mean opacity (and
        # about twice the area more than half white) of the coverage.
        thr = float(np.quantile(field, 1.0 - min(0.6, 4.0 * coverage)))
        patch = np.clip((field - thr) / 0.5, 0.0, 1.0) ** 0.7
        phase = _unit_std(periodic_blur(rng.standard_normal((n, n)).astype(np.float32), 20.0, 20.0))
        phase = (np.argsort(np.argsort(phase.ravel())).reshape(n, n) / phase.size).astype(
            np.float32
        )
        streak = np.zeros((n, n), np.float32)
        if streaks:
            line = _unit_std(
                periodic_blur(rng.standard_normal((n, n)).astype(np.float32), 12.0, 0.7)
            )
            broken = _unit_std(
                periodic_blur(rng.standard_normal((n, n)).astype(np.float32), 10.0, 10.0)
            )
            streak = np.clip((line - 1.7) / 0.6, 0.0, 1.0) * np.clip(broken, 0.0, 1.0) * 0.4
        self.tile = cv2.merge([patch.astype(np.float32), phase, streak.astype(np.float32)])
        c, s = np.cos(wind_to_rad), np.sin(wind_to_rad)
        self.rot = np.array([[c, s], [-s, c]])  # world (north, east) -> tile axes (x downwind)

    def render(
        self, lowres_to_ground: F64, camera_ne_m: F64, t_s: float, size: tuple[int, int]
    ) -> F32:
        """Foam opacity (h, w) at the low resolution; ``lowres_to_ground`` maps low-resolution
        pixels to ground (north, east, 1)."""
        shift = self.rot @ np.asarray(camera_ne_m, np.float64) + np.array([-DRIFT_M_S * t_s, 0.0])
        offset = TILE_M * np.round(shift / TILE_M)
        tile = np.eye(3)
        tile[:2, :2] = self.rot
        tile[:2, 2] = -offset - np.array([DRIFT_M_S * t_s, 0.0])
        texel = TILE_N / TILE_M
        to_texel = np.array([[0.0, texel, 0.0], [texel, 0.0, 0.0], [0.0, 0.0, 1.0]])
        half = np.array([[2.0, 0.0, 0.5], [0.0, 2.0, 0.5], [0.0, 0.0, 1.0]])  # half the grid
        m = to_texel @ tile @ lowres_to_ground @ half
        small = (size[0] // 2, size[1] // 2)
        warped = cv2.warpPerspective(
            self.tile,
            m,
            small,
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_WRAP,
        )
        patch, phase, streak = cv2.split(warped)
        age = np.mod(np.float32(t_s / CYCLE_S) + phase, np.float32(1.0))
        foam = np.clip(patch * cv2.exp(age * np.float32(-3.0)) + streak, 0.0, 1.0)
        return cast(F32, cv2.resize(foam, size, interpolation=cv2.INTER_LINEAR))
