"""One episode of the detector's errors, correlated in time as the real detector's are.

``DetectorErrorModel.simulate`` draws every frame on its own. The real detector's errors persist
(measured in flight, docs/DETECTOR.md): below 1.5 m a miss is followed by a miss 98-99 % of
the time, and its water-model fallback reports a point a metre off the deck centre for many
frames in a row. A trace keeps the episode's state and draws each frame given the frames
before, with the model's version-2 terms (``flightapp.vision.error_model``)::

    errors = episode_errors(model)  # at the start of every episode
    seen = errors.simulate(dx_px, dy_px, visible_fraction, height_m, 640, 480, rng, t_s=t)

Per frame, with ``n`` camera frames (``frame_period_s``) since the previous call and the model's
per-frame probabilities (its tables) as the marginals:

- dropout: miss probability ``m`` from the tables; given the last frame's state ``s`` (1 missed,
  0 detected), ``P(miss) = m + lam**n * (s - m)`` with ``lam = miss_after_miss -
  miss_after_hit`` of the height bin (a two-state Markov chain whose stationary miss rate is the
  table's; ``n`` frames of it compose to ``lam**n``);
- mode: an inlier is *coarse* (``coarse_offset_m`` from the deck centre, in one direction
  drawn once an episode) or fine, a two-state chain over inliers like the dropouts'
  (``coarse_after_fine``, ``coarse_after_coarse``; stationary rate ``coarse_rate``);
- noise: ``z`` (per axis, in standard deviations) is AR(1), ``z = rho**n z + sqrt(1 - rho**2n) e``,
  and the detection is the table's bias plus ``sigma * z`` (``DetectorErrorModel.offset``) on
  top of the mode's centre;
- outliers: the rate ``q`` from the tables; after an outlier the next detection is one with
  ``q + lam_o**n (1 - q)``, ``lam_o = (outlier_after_outlier - q) / (1 - q)``, and lands where the
  last one did (the same wrong thing seen again); otherwise ``q (1 - lam_o**n)``, anywhere;
- out of view: false positives as the model's (independent); the chain counts a miss.

A version-1 model (or any stand-in with ``simulate``) gets its own per-frame ``simulate``, time
ignored: exactly the independent draws it always made.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from flightapp.vision.error_model import DetectorErrorModel


class FrameModel(Protocol):
    """Anything that simulates one frame on its own (the environment's ``ErrorModel``)."""

    def simulate(
        self,
        dx_px: float,
        dy_px: float,
        visible_fraction: float,
        height_m: float,
        image_w_px: int,
        image_h_px: int,
        rng: np.random.Generator,
    ) -> tuple[float, float] | None: ...


class EpisodeErrors(Protocol):
    """What the environment calls once per camera frame, ``t_s`` the frame's capture time."""

    def simulate(
        self,
        dx_px: float,
        dy_px: float,
        visible_fraction: float,
        height_m: float,
        image_w_px: int,
        image_h_px: int,
        rng: np.random.Generator,
        t_s: float,
    ) -> tuple[float, float] | None: ...


def episode_errors(model: FrameModel) -> EpisodeErrors:
    """A fresh episode: an ``ErrorTrace`` for a version-2 model, else the model's own frames."""
    if isinstance(model, DetectorErrorModel) and model.version >= 2:
        return ErrorTrace(model)
    return _Independent(model)


class _Independent:
    def __init__(self, model: FrameModel) -> None:
        self.model = model

    def simulate(
        self,
        dx_px: float,
        dy_px: float,
        visible_fraction: float,
        height_m: float,
        image_w_px: int,
        image_h_px: int,
        rng: np.random.Generator,
        t_s: float,
    ) -> tuple[float, float] | None:
        del t_s  # independent from frame to frame
        args = (dx_px, dy_px, visible_fraction, height_m, image_w_px, image_h_px)
        return self.model.simulate(*args, rng)


class ErrorTrace:
    """The state of one episode's errors (see the module docstring); one per episode."""

    def __init__(self, model: DetectorErrorModel) -> None:
        if model.version < 2:
            raise ValueError("ErrorTrace: the model has no correlation terms (version 1)")
        self.model = model
        self.last_t_s: float | None = None
        self.missed = False
        """The last frame had no detection."""
        self.outlier_px: tuple[float, float] | None = None
        """The last frame's outlier, if it was one."""
        self.z: tuple[float, float] | None = None
        self.z_t_s = 0.0
        self.coarse = False
        """The last inlier was in the coarse mode."""
        self.coarse_t_s: float | None = None
        self.direction_rad: float | None = None
        """The coarse offset's direction in the image, drawn once an episode (a straight
        course keeps the hull's axis where it is in the image)."""

    def frames_since(self, last_t_s: float | None, t_s: float) -> int | None:
        """Camera frames from ``last_t_s`` to ``t_s`` (at least 1); None: no earlier frame."""
        if last_t_s is None or t_s < last_t_s:
            return None
        return max(1, round((t_s - last_t_s) / self.model.frame_period_s))

    def simulate(
        self,
        dx_px: float,
        dy_px: float,
        visible_fraction: float,
        height_m: float,
        image_w_px: int,
        image_h_px: int,
        rng: np.random.Generator,
        t_s: float,
    ) -> tuple[float, float] | None:
        m = self.model
        n = self.frames_since(self.last_t_s, t_s)
        missed_before, last_outlier = self.missed, self.outlier_px
        self.last_t_s, self.missed, self.outlier_px = t_s, True, None
        if not visible_fraction > 0.0:
            if rng.random() < m.false_positive_rate:
                return m.uniform_px(image_w_px, image_h_px, rng)
            return None
        hb = m.height_bin(height_m)
        p = m.detection_prob(dx_px, dy_px, visible_fraction, height_m, image_w_px, image_h_px)
        if rng.random() < self._p_miss(1.0 - p, hb, n, missed_before):
            return None
        self.missed = False
        q = m.outlier_prob[hb]
        lam_o = (m.outlier_after_outlier[hb] - q) / (1.0 - q) if q < 1.0 else 0.0
        decay = max(lam_o, 0.0) ** n if n is not None else 0.0
        if last_outlier is not None:
            if rng.random() < q + decay * (1.0 - q):
                self.outlier_px = last_outlier
                return last_outlier
        elif rng.random() < q * (1.0 - decay):
            self.outlier_px = m.uniform_px(image_w_px, image_h_px, rng)
            return self.outlier_px
        z = self._noise(hb, t_s, rng)
        x, y = dx_px, dy_px
        if self._coarse_now(hb, t_s, rng):
            if self.direction_rad is None:
                self.direction_rad = float(rng.uniform(0.0, 2 * math.pi))
            x, y = m.coarse(dx_px, dy_px, height_m, image_w_px, self.direction_rad)
        return m.offset(x, y, visible_fraction, height_m, image_w_px, image_h_px, z)

    def _coarse_now(self, hb: int, t_s: float, rng: np.random.Generator) -> bool:
        """The mode of this inlier: a two-state chain over inliers, ``n`` frames since the last."""
        m = self.model
        rate = m.coarse_rate(hb)
        n = self.frames_since(self.coarse_t_s, t_s)
        self.coarse_t_s = t_s
        lam = min(max(m.coarse_after_coarse[hb] - m.coarse_after_fine[hb], 0.0), 1.0)
        p = rate if n is None else rate + lam**n * (float(self.coarse) - rate)
        self.coarse = bool(rng.random() < p)
        return self.coarse

    def _p_miss(self, miss: float, hb: int, n: int | None, missed_before: bool) -> float:
        if n is None:
            return miss
        m = self.model
        lam = min(max(m.miss_after_miss[hb] - m.miss_after_hit[hb], 0.0), 1.0)
        return min(max(miss + lam**n * (float(missed_before) - miss), 0.0), 1.0)

    def _noise(self, hb: int, t_s: float, rng: np.random.Generator) -> tuple[float, float]:
        e = (float(rng.standard_normal()), float(rng.standard_normal()))
        k = self.frames_since(self.z_t_s if self.z is not None else None, t_s)
        self.z_t_s = t_s
        if self.z is None or k is None:
            self.z = e
            return e
        rho = self.model.error_rho[hb]
        a = (rho[0] ** k, rho[1] ** k)
        self.z = (
            a[0] * self.z[0] + math.sqrt(1.0 - a[0] ** 2) * e[0],
            a[1] * self.z[1] + math.sqrt(1.0 - a[1] ** 2) * e[1],
        )
        return self.z
