"""The sea seen by the downward camera: wave slopes, diffuse shading, sun glints, cloud shadows.

The water is the plane z = 0 (mean level; the waves' height is ignored, only their slopes count).
Its slope field has three parts, all tied to world coordinates and all functions of time:

- a few long waves (swell from the sea state, wind waves 3-12 m) evaluated analytically on a
  coarse grid (1/8 of the image) and upscaled; they give the slow light and dark bands;
- two periodic patches of short waves (centimetres to metres) made with an FFT each frame from a
  seeded spectrum and the capillary-gravity dispersion relation (Tessendorf's method), warped into
  the image with a homography. The two patches have incommensurate sizes and are rotated, so their
  sum does not visibly repeat. They give the ripple texture and the glints;
- the slope spread follows Cox and Munk: the mean-square slope (both axes) is
  ``0.003 + 0.00512·U`` for a wind speed U in m/s.

A facet glints when its normal bisects the directions to the sun and to the camera; at each pixel
that fixes a required slope. The glint term is a narrow Gaussian lobe (``glint_tolerance``) around
it; slope detail finer than the pixel grid is removed from the FFT and its variance is added to
the lobe, so a distant, sub-pixel glitter pattern keeps its average brightness. Sun glints are far
brighter than the water, so the lobe goes through a saturating tone curve ``1 - exp(-gain·E)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from sitl_stub.boat import SIGNIFICANT_WAVE_HEIGHT_M
from sitl_stub.camera_model import CameraParams, CameraPose, ground_homography, pixel_rays_ned

if TYPE_CHECKING:
    from sitl_stub.render import RenderParams

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

GRAVITY_M_S2 = 9.80665
SURFACE_TENSION_M3_S2 = 7.28e-5
"""Surface tension over density of sea water: capillary waves (cm) run faster than gravity waves."""
MIN_HEIGHT_M = 0.05
"""The sea is drawn as if the camera were at least this high (a ditched vehicle sits on it)."""
COARSE_DOWNSAMPLE = 8
"""The smooth fields (required slope, long waves, clouds) are computed on a grid 8x coarser."""


def cox_munk_mss(wind_speed_m_s: float) -> float:
    """Mean-square wave slope (upwind + crosswind) for a wind speed (Cox and Munk, 1954)."""
    return 0.003 + 0.00512 * max(0.0, float(wind_speed_m_s))


def sun_direction_ned(azimuth_deg: float, elevation_deg: float) -> F64:
    """Unit vector from the scene towards the sun, NED."""
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])


class RippleTile:
    """A periodic square of short waves whose slopes are synthesised by an inverse FFT.

    The patch is ``size_m`` on a side with ``n`` samples; its axes are the world's rotated by
    ``rotation_rad``. Heights follow a Phillips-like k^-4 spectrum between two wavelengths (equal
    slope variance per octave), spread around ``wind_to_rad``, normalised to unit mean-square slope.
    """

    def __init__(
        self,
        size_m: float,
        n: int,
        band_m: tuple[float, float],
        rotation_rad: float,
        wind_to_rad: float,
        rng: np.random.Generator,
    ) -> None:
        self.size_m, self.n = size_m, n
        c, s = np.cos(rotation_rad), np.sin(rotation_rad)
        self.rot = np.array([[c, s], [-s, c]])  # world (north, east) -> tile axes
        m = np.fft.fftfreq(n, 1.0 / n)
        k0, k1 = np.meshgrid(2 * np.pi * m / size_m, 2 * np.pi * m / size_m, indexing="ij")
        kn = self.rot[0, 0] * k0 + self.rot[1, 0] * k1  # world components: k_world = R^T k_tile
        ke = self.rot[0, 1] * k0 + self.rot[1, 1] * k1
        k = np.hypot(kn, ke)
        k_safe = np.maximum(k, 1e-9)
        k_lo, k_hi = 2 * np.pi / band_m[1], 2 * np.pi / band_m[0]
        power = k_safe**-4 * np.exp(-((k_lo / k_safe) ** 2) - (k_safe / k_hi) ** 2)
        cos_dir = (kn * np.cos(wind_to_rad) + ke * np.sin(wind_to_rad)) / k_safe
        power *= 0.15 + np.maximum(cos_dir, 0.0) ** 2  # mostly downwind, some cross and upwind
        nyquist = (np.abs(m) == n // 2)[:, None] | (np.abs(m) == n // 2)[None, :]
        power[(k == 0) | nyquist] = 0.0
        h0 = (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))) * np.sqrt(power / 2)
        h0_neg = np.conj(np.roll(np.flip(h0, (0, 1)), 1, axis=(0, 1)))  # conj(h0(-k))
        slope_power = k**2 * (np.abs(h0) ** 2 + np.abs(h0_neg) ** 2)
        norm = np.sqrt(slope_power.sum())
        self.h0, self.h0_neg = (
            (h0 / norm).astype(np.complex64),
            (h0_neg / norm).astype(np.complex64),
        )
        self.slope_power = (slope_power / slope_power.sum()).astype(np.float32)
        self.coef = (1j * kn - ke).astype(np.complex64)  # slope_n + i*slope_e from heights
        self.k = k.astype(np.float32)
        self.omega = np.sqrt(GRAVITY_M_S2 * k + SURFACE_TENSION_M3_S2 * k**3)
        # Low-frequency sub-grids in FFT order: an M x M inverse FFT of the modes below M/2.
        self._crops = {
            2**j: np.ix_(*[np.fft.fftfreq(2**j, 1.0 / 2**j).astype(int) % n] * 2)
            for j in range(4, int(np.log2(n)) + 1)
        }

    def slopes(self, t_s: float, k_cut: float, amp: float) -> tuple[F32, float, float]:
        """Slopes (M, M, 2) (north, east) band-limited below ``k_cut`` rad/m and scaled by ``amp``,
        the sample spacing in metres, and the fraction of the slope variance removed."""
        m_needed = 1.6 * k_cut * self.size_m / (2 * np.pi)
        size = next((s for s in sorted(self._crops) if s // 2 - 1 >= m_needed), self.n)
        ix = self._crops[size]
        k = self.k[ix]
        window = np.exp(-((k / np.float32(k_cut)) ** 4))
        phase = np.mod(self.omega[ix] * t_s, 2 * np.pi).astype(np.float32)
        rot = np.empty(phase.shape, np.complex64)
        rot.real, rot.imag = np.cos(phase), np.sin(phase)
        h = self.h0[ix] * rot + self.h0_neg[ix] * np.conj(rot)
        spec = self.coef[ix] * h * (window * np.float32(amp))
        field = np.fft.ifft2(spec, norm="forward").astype(np.complex64)
        lost = 1.0 - float(np.sum(self.slope_power[ix] * window**2))
        return field.view(np.float32).reshape(size, size, 2), self.size_m / size, max(lost, 0.0)

    def texel_map(self, world_to_lowres_inv: F64, camera_ne_m: F64, texel_m: float) -> F64:
        """Homography from low-resolution pixels to this tile's texels (col, row), re-centred on a
        whole number of periods near the camera so that the coordinates stay small."""
        offset = self.size_m * np.round(self.rot @ camera_ne_m / self.size_m)
        tile = np.eye(3)
        tile[:2, :2], tile[:2, 2] = self.rot, -offset
        swap = np.array([[0.0, 1.0 / texel_m, 0.0], [1.0 / texel_m, 0.0, 0.0], [0.0, 0.0, 1.0]])
        return swap @ tile @ world_to_lowres_inv


@dataclass(frozen=True)
class LongWaves:
    """Analytic long waves: amplitudes (m), wavevectors (rad/m, NED), angular rates, phases."""

    amp_m: F64
    k_ne: F64
    omega: F64
    phase: F64
    wind_part: NDArray[np.bool_]
    """Components whose amplitude scales with the wind (the rest is swell from the sea state)."""


def make_long_waves(sea_state: int, wind_to_rad: float, rng: np.random.Generator) -> LongWaves:
    wind_len = np.array([1.9, 3.0, 4.5, 7.0, 11.0])
    swell_len = np.array([18.0, 27.0, 41.0])
    lengths = np.concatenate([wind_len, swell_len])
    dirs = wind_to_rad + rng.normal(0.0, 0.35, lengths.size)
    k = 2 * np.pi / lengths
    hs = SIGNIFICANT_WAVE_HEIGHT_M[min(max(sea_state, 0), len(SIGNIFICANT_WAVE_HEIGHT_M) - 1)]
    # Wind components get unit slope variance in total (scaled per frame); swell gets Hs/4 height.
    wind_amp = np.sqrt(2.0 / wind_len.size) / k[: wind_len.size]
    swell_amp = hs / 4 * np.array([0.6, 0.3, 0.1]) * np.sqrt(2)
    return LongWaves(
        amp_m=np.concatenate([wind_amp, swell_amp]),
        k_ne=np.stack([k * np.cos(dirs), k * np.sin(dirs)], axis=-1),
        omega=np.sqrt(GRAVITY_M_S2 * k),
        phase=rng.uniform(0, 2 * np.pi, lengths.size),
        wind_part=np.arange(lengths.size) < wind_len.size,
    )


def long_wave_slopes(
    waves: LongWaves, ne_m: F64, t_s: float, wind_scale: float, gsd_m: float
) -> tuple[F64, float]:
    """Slopes (..., 2) at ground points and the slope variance (per axis) filtered out because
    the coarse grid (ground sample ``gsd_m``) cannot show it."""
    amp = np.where(waves.wind_part, waves.amp_m * wind_scale, waves.amp_m)
    wavelength = 2 * np.pi / np.linalg.norm(waves.k_ne, axis=-1)
    keep = np.clip(wavelength / (4.0 * gsd_m) - 1.0, 0.0, 1.0)
    arg = ne_m @ waves.k_ne.T - waves.omega * t_s + waves.phase
    grad = (np.cos(arg) * (amp * keep)) @ waves.k_ne
    lost = float(np.sum((amp * np.linalg.norm(waves.k_ne, axis=-1)) ** 2 / 4 * (1 - keep**2)))
    return grad, lost


@dataclass(frozen=True)
class Clouds:
    k_ne: F64
    phase: F64
    drift_ne_m_s: F64


def make_clouds(rng: np.random.Generator, speed_m_s: float) -> Clouds:
    lengths = rng.uniform(60.0, 160.0, 4)
    dirs = rng.uniform(0, 2 * np.pi, 4)
    k = 2 * np.pi / lengths
    drift_dir = rng.uniform(0, 2 * np.pi)
    return Clouds(
        np.stack([k * np.cos(dirs), k * np.sin(dirs)], axis=-1),
        rng.uniform(0, 2 * np.pi, 4),
        speed_m_s * np.array([np.cos(drift_dir), np.sin(drift_dir)]),
    )


def cloud_shadow(clouds: Clouds, ne_m: F64, t_s: float, cover: float) -> F64:
    """0 in sunlight, 1 in full cloud shadow; ``cover`` is the shaded fraction of the sea."""
    if cover <= 0.0:
        return np.zeros(ne_m.shape[:-1])
    field = np.sin((ne_m - clouds.drift_ne_m_s * t_s) @ clouds.k_ne.T + clouds.phase).sum(-1) / 2
    threshold = np.sqrt(2) * 0.5 * float(np.interp(cover, [0, 0.5, 1], [2.5, 0.0, -2.5]))
    return np.clip((field - threshold) / 0.25 + 0.5, 0.0, 1.0)


@dataclass(frozen=True)
class WaterFrame:
    """The sea at the low resolution as scalar layers; ``compose`` turns them into colour."""

    diffuse: F32
    """Brightness of the water colour (1 = ``water_bgr``), exposure included, shape (h, w)."""
    glint: F32 | None
    """Brightness of the glints (1 = ``glint_bgr``), (h, w); None with glints off."""
    fine_slope: F32
    """Short-wave slopes (h, w, 2): a world-locked, moving texture (the wake's foam uses it)."""
    slope_rms: float
    sky: F32 | None
    """1 above the horizon (rare: a strong tilt or a very wide lens), else None."""
    sun: float
    """Sunlight on the boat's area (1 clear, less under a cloud): scales the boat's colours."""

    def ripple(self) -> F32:
        """Slope magnitude over its RMS: about 0..3, mean near 0.9."""
        mag = cast(F32, cv2.magnitude(self.fine_slope[..., 0], self.fine_slope[..., 1]))
        return mag * np.float32(1.0 / self.slope_rms)


class Water:
    """Renders the sea for one camera; all randomness is drawn at construction from ``rng``."""

    def __init__(
        self, camera: CameraParams, params: RenderParams, sea_state: int, rng: np.random.Generator
    ) -> None:
        self.camera, self.params = camera, params
        self.ds = params.water_downsample
        self.lo_size = (camera.width_px // self.ds, camera.height_px // self.ds)
        wind_to = rng.uniform(0, 2 * np.pi)
        self.tiles = [
            RippleTile(9.7, 128, (0.3, 1.5), rng.uniform(0, np.pi), wind_to, rng),
            RippleTile(3.2, 128, (0.05, 0.35), rng.uniform(0, np.pi), wind_to, rng),
        ]
        self.tile_share = (0.35, 0.4)
        """Fractions of the Cox-Munk mean-square slope carried by each tile; the rest is long."""
        self.long = make_long_waves(sea_state, wind_to, rng)
        self.clouds = make_clouds(rng, params.cloud_speed_m_s)
        cw, ch = camera.width_px // COARSE_DOWNSAMPLE, camera.height_px // COARSE_DOWNSAMPLE
        self.coarse_size = (cw, ch)
        u, v = np.meshgrid(
            (np.arange(cw) + 0.5) * camera.width_px / cw,
            (np.arange(ch) + 0.5) * camera.height_px / ch,
        )
        self.coarse_uv = (u, v)
        self.sun = sun_direction_ned(params.sun_azimuth_deg, params.sun_elevation_deg)
        self.lowres_from_full = np.array(
            [[1 / self.ds, 0, -0.5], [0, 1 / self.ds, -0.5], [0, 0, 1.0]]
        )

    def render(
        self, pose: CameraPose, t_s: float, wind_speed_m_s: float, gain: float, boat_ne_m: F64
    ) -> WaterFrame:
        p = self.params
        if pose.pos_m[2] > -MIN_HEIGHT_M:
            pos = np.array([pose.pos_m[0], pose.pos_m[1], -MIN_HEIGHT_M])
            pose = CameraPose(pos, pose.cam_to_ned)
        mss = cox_munk_mss(wind_speed_m_s) * p.slope_scale
        rays = pixel_rays_ned(self.camera, pose, *self.coarse_uv)
        down = np.maximum(rays[..., 2], 1e-3)
        ne = pose.pos_m[:2] + rays[..., :2] * (-pose.pos_m[2] / down)[..., None]
        axis = pose.cam_to_ned[:, 2]
        gsd_lo = -pose.pos_m[2] / max(axis[2], 0.05) / (self.camera.focal_px / self.ds)

        long_share = 1.0 - sum(self.tile_share)
        long_slope, lost_var = long_wave_slopes(
            self.long, ne, t_s, np.sqrt(long_share * mss), gsd_lo * COARSE_DOWNSAMPLE / self.ds
        )
        half = self.sun[None, None, :] - rays
        required = half[..., :2] / half[..., 2:3]  # facet slope (d height/d north, /d east)
        sun_h = self.sun[:2] / max(float(np.linalg.norm(self.sun[:2])), 1e-9)
        shade = 1.0 + p.wave_shading * -(long_slope @ sun_h)
        cover = p.cloud_cover if p.lighting else 0.0
        cloudy = cover > 0
        target = self._upscale(required - long_slope)
        if cloudy:
            fields = self._upscale(np.stack([shade, cloud_shadow(self.clouds, ne, t_s, cover)], -1))
            shade_lo, cloud_lo = fields[..., 0], fields[..., 1]
        else:
            shade_lo = self._upscale(shade)

        h_inv = np.linalg.inv(ground_homography(self.camera, pose)) @ np.linalg.inv(
            self.lowres_from_full
        )
        k_cut = 0.8 * np.pi / gsd_lo
        fine: F32 | None = None
        for tile, share in zip(self.tiles, self.tile_share, strict=True):
            tex, texel_m, lost = tile.slopes(t_s, k_cut, np.sqrt(share * mss))
            lost_var += 0.5 * share * mss * lost
            if lost > 0.97 and fine is not None:
                continue  # this tile's ripples are all finer than a pixel: only their variance
            m = tile.texel_map(cast(F64, h_inv), np.asarray(pose.pos_m[:2], np.float64), texel_m)
            warped = cv2.warpPerspective(
                tex,
                m,
                self.lo_size,
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_WRAP,
            )
            fine = cast(F32, warped if fine is None else cv2.add(fine, warped))
        assert fine is not None

        sun_h32 = sun_h.astype(np.float32) * np.float32(p.wave_shading)
        diffuse = shade_lo - fine[..., 0] * sun_h32[0] - fine[..., 1] * sun_h32[1]
        glint = self._glint(fine, target, lost_var) if p.glints else None
        if cloudy:
            diffuse *= 1.0 - np.float32(0.45) * cloud_lo
            if glint is not None:
                glint *= 1.0 - cloud_lo
        sky: F32 | None = None
        if np.any(down < 0.02):
            sky = cast(F32, cv2.resize((down < 0.02).astype(np.float32), self.lo_size))
        boat_shadow = cloud_shadow(self.clouds, boat_ne_m[None, :], t_s, cover)
        return WaterFrame(
            diffuse * np.float32(gain),
            None if glint is None else glint * np.float32(gain),
            fine,
            float(np.sqrt(mss)),
            sky,
            float(1.0 - 0.45 * boat_shadow[0]),
        )

    def _upscale(self, coarse: F64) -> F32:
        out = cv2.resize(coarse.astype(np.float32), self.lo_size, interpolation=cv2.INTER_LINEAR)
        return cast(F32, out)

    def _glint(self, fine: F32, target: F32, lost_var: float) -> F32:
        """Saturated specular lobe: probability that a facet in the pixel points the sun at us."""
        p = self.params
        var = p.glint_tolerance**2 + p.subpixel_spread * lost_var
        diff = cv2.subtract(fine, target)
        d2 = cv2.transform(cv2.multiply(diff, diff), np.array([[1.0, 1.0]], np.float32))
        lobe = cv2.exp(d2 * np.float32(-0.5 / var))
        dark = cv2.exp(lobe * np.float32(-p.glint_gain * p.glint_tolerance**2 / var))
        out: F32 = (1.0 - dark) * np.float32(p.glint_strength)
        return out
