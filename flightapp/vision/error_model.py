"""A statistical stand-in for the boat detector, for the training environment.

Rendering and detecting every training step costs ~15 ms; this model costs microseconds. It is
measured in pixels-mode flights (``benchmarks/measure_error_model.py``; version 1 files came
from the scored benchmark, ``benchmarks/bench_detector.py --write-error-model``) and shipped as
``flightapp/vision/data/detector_error_model.json``. Given the true offset of the boat from the
image centre, ``simulate`` answers what the detector would report in one frame, on its own::

    model = DetectorErrorModel.load()
    seen = model.simulate(dx_px, dy_px, visible_fraction, height_m, 640, 480, rng)
    if seen is None: ...  # the detector saw nothing this frame

Per frame (the marginals; ``simulate`` draws them independently):

- dropouts: the probability of a detection by image region of the true centre (``centre``,
  ``edge``, ``corner``, ``outside``), height bin and visible-fraction bin;
- centre noise: Gaussian, per axis, sigma by height and visible-fraction bin, plus a bias that is
  a fraction of the true offset (``radial_bias``: negative pulls detections towards the image
  centre, as a partly visible boat does);
- outliers: with ``outlier_prob`` by height, the detector picks something else (uniform in the
  image);
- false positives: with the boat out of view, ``false_positive_rate`` per frame, uniform in the
  image;
- ``latency_s``: the detector's processing time per frame (median), to delay observations by.

Version 2 adds the detector's *coarse* mode: the hybrid detector reports either the painted
deck (within a few px) or, when it falls back to the water model, the hull's region, whose
centre is about a metre from the deck centre (``coarse_offset_m`` at deck level; in flight, in
one direction for a whole straight course). ``simulate`` draws the mode at its stationary
rate and the direction anew each frame. From one frame to the next (``flightapp.vision.
error_trace`` simulates an episode with these, the marginals above unchanged), per height bin:
dropouts are a two-state Markov chain (``miss_after_hit``, ``miss_after_miss``), so is the mode
(``coarse_after_fine``, ``coarse_after_coarse``), the fine noise is AR(1) per axis
(``error_rho``, the lag-one correlation at ``frame_period_s``) and outliers persist
(``outlier_after_outlier``). Version 1 files have none of these: their errors are independent
from frame to frame.

Pixel figures are for ``image_w_px`` wide frames; other sizes are scaled by width.
"""

from __future__ import annotations

import bisect
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightapp.defaults import CAMERA_HFOV_DEG, CAMERA_WIDTH_PX

DEFAULT_PATH = Path(__file__).resolve().parent / "data" / "detector_error_model.json"
REGIONS = ("centre", "edge", "corner", "outside")
"""Where the true centre is: ``edge``/``corner`` within ``edge_margin`` (fraction of the image
size) of one/two borders; ``outside`` beyond the border (the boat can still be partly seen)."""

Table = tuple[tuple[float, ...], ...]


def bin_index(edges: tuple[float, ...], x: float) -> int:
    """Index of the right-open bin of ``edges`` holding ``x``; outside: the first or last."""
    i = bisect.bisect_right(edges, x) - 1
    return min(max(i, 0), len(edges) - 2)


def image_region(dx_px: float, dy_px: float, w_px: int, h_px: int, edge_margin: float = 0.1) -> str:
    """``centre``, ``edge`` (within ``edge_margin`` of the image size from one border),
    ``corner`` (two borders) or ``outside`` for a point (dx, dy) from the image centre."""
    ax, ay = abs(dx_px) / (w_px / 2), abs(dy_px) / (h_px / 2)
    if ax >= 1.0 or ay >= 1.0:
        return "outside"
    near = 1.0 - 2.0 * edge_margin
    return ("centre", "edge", "corner")[int(ax >= near) + int(ay >= near)]


def _tup2(rows: Any) -> Table:
    return tuple(tuple(float(x) for x in row) for row in rows)


@dataclass(frozen=True)
class DetectorErrorModel:
    """Measured behaviour of ``BoatDetector`` (see the module docstring). Tables are indexed
    ``[height bin][visible-fraction bin]``; bins are right-open intervals between edges."""

    height_edges_m: tuple[float, ...]
    """Edges of the height bins (camera height above the deck), ascending; values outside the
    range use the first or last bin."""
    visible_edges: tuple[float, ...]
    """Edges of the visible-fraction bins, ascending (the last bin is "fully visible")."""
    detect_prob: dict[str, Table]
    """Per region: probability of a detection, [height bin][visible bin]."""
    sigma_px: Table
    """Per-axis standard deviation of the centre error of inlier detections, px."""
    radial_bias: tuple[float, ...]
    """Per height bin: mean error as a fraction of the true offset (dx, dy)."""
    outlier_prob: tuple[float, ...]
    """Per height bin: probability that a detection is elsewhere (uniform in the image)."""
    false_positive_rate: float
    """Probability of a (spurious) detection in a frame with no boat in view."""
    latency_s: float
    """The detector's processing time per frame, median, on the benchmark machine."""
    edge_margin: float = 0.1
    image_w_px: int = CAMERA_WIDTH_PX
    """Image width the pixel figures were measured at."""
    source: str = ""
    """How the numbers were made (command, date, frames)."""
    version: int = 1
    """1: independent from frame to frame; 2: with the correlation terms below."""
    frame_period_s: float = 0.05
    """The camera frame period the correlation terms were measured at (20 fps)."""
    miss_after_hit: tuple[float, ...] = ()
    """Version 2, per height bin: P(no detection on the boat | one on it the frame before)."""
    miss_after_miss: tuple[float, ...] = ()
    """Version 2, per height bin: P(no detection on the boat | none the frame before)."""
    error_rho: tuple[tuple[float, float], ...] = ()
    """Version 2, per height bin: the lag-one correlation (x, y) of the centre noise, 0..1."""
    outlier_after_outlier: tuple[float, ...] = ()
    """Version 2, per height bin: P(an outlier | an outlier the frame before)."""
    coarse_after_fine: tuple[float, ...] = ()
    """Version 2, per height bin: P(coarse | fine the frame before), both inliers."""
    coarse_after_coarse: tuple[float, ...] = ()
    """Version 2, per height bin: P(coarse | coarse the frame before)."""
    coarse_offset_m: tuple[float, ...] = ()
    """Version 2, per height bin: the coarse mode's offset from the deck centre at deck level (m;
    ``hfov_deg`` turns it into px at the camera's height)."""
    hfov_deg: float = CAMERA_HFOV_DEG
    """The camera's horizontal field of view the traces were taken with."""
    validation: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    """What the benchmark measured, to check the model against: ``truth`` (a sample of held-out
    frames as [dx_px, dy_px, visible_fraction, height_m]), the real detector's
    ``detect_rate`` and ``median_err_px`` on them, and ``false_positive_rate``."""

    def __post_init__(self) -> None:
        nh, nv = len(self.height_edges_m) - 1, len(self.visible_edges) - 1
        if nh < 1 or nv < 1:
            raise ValueError("DetectorErrorModel: need at least one height and one visible bin")
        shapes = {
            "sigma_px": self.sigma_px,
            **{f"detect_prob.{r}": t for r, t in self.detect_prob.items()},
        }
        for name, table in shapes.items():
            if len(table) != nh or any(len(row) != nv for row in table):
                raise ValueError(f"DetectorErrorModel.{name}: expected {nh} x {nv} values")
        for name in ("radial_bias", "outlier_prob"):
            if len(getattr(self, name)) != nh:
                raise ValueError(f"DetectorErrorModel.{name}: expected {nh} values")
        missing = set(REGIONS) - set(self.detect_prob)
        if missing:
            raise ValueError(f"DetectorErrorModel.detect_prob: missing regions {sorted(missing)}")
        probs = [p for t in self.detect_prob.values() for row in t for p in row]
        probs += [*self.outlier_prob, self.false_positive_rate]
        if not all(0.0 <= p <= 1.0 for p in probs):
            raise ValueError("DetectorErrorModel: probabilities must be in 0..1")
        if not all(s >= 0 and math.isfinite(s) for row in self.sigma_px for s in row):
            raise ValueError("DetectorErrorModel.sigma_px: must be finite and >= 0")
        if not (self.latency_s >= 0 and math.isfinite(self.latency_s)):
            raise ValueError(f"DetectorErrorModel.latency_s: {self.latency_s!r} must be >= 0")
        self._check_correlation(nh)

    def _check_correlation(self, nh: int) -> None:
        if self.version not in (1, 2):
            raise ValueError(f"DetectorErrorModel.version: {self.version!r}, expected 1 or 2")
        if not (self.frame_period_s > 0 and math.isfinite(self.frame_period_s)):
            raise ValueError(
                f"DetectorErrorModel.frame_period_s: {self.frame_period_s!r} must be > 0"
            )
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f"DetectorErrorModel.hfov_deg: {self.hfov_deg!r}, expected 0..180")
        probabilities = {
            "miss_after_hit": self.miss_after_hit,
            "miss_after_miss": self.miss_after_miss,
            "outlier_after_outlier": self.outlier_after_outlier,
            "coarse_after_fine": self.coarse_after_fine,
            "coarse_after_coarse": self.coarse_after_coarse,
            "error_rho": tuple(r for pair in self.error_rho for r in pair),
        }
        n = nh if self.version == 2 else 0
        for name, values in (probabilities | {"coarse_offset_m": self.coarse_offset_m}).items():
            want = 2 * n if name == "error_rho" else n
            if len(values) != want:
                raise ValueError(
                    f"DetectorErrorModel.{name}: expected {want} values for version {self.version}"
                )
        for name, values in probabilities.items():
            if not all(0.0 <= v <= 1.0 for v in values):
                raise ValueError(f"DetectorErrorModel.{name}: values must be in 0..1")
        if not all(0.0 <= v < 100.0 for v in self.coarse_offset_m):
            raise ValueError("DetectorErrorModel.coarse_offset_m: values must be in 0..100 m")

    # -- persistence ---------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DetectorErrorModel:
        return cls(
            height_edges_m=tuple(float(x) for x in data["height_edges_m"]),
            visible_edges=tuple(float(x) for x in data["visible_edges"]),
            detect_prob={str(k): _tup2(v) for k, v in data["detect_prob"].items()},
            sigma_px=_tup2(data["sigma_px"]),
            radial_bias=tuple(float(x) for x in data["radial_bias"]),
            outlier_prob=tuple(float(x) for x in data["outlier_prob"]),
            false_positive_rate=float(data["false_positive_rate"]),
            latency_s=float(data["latency_s"]),
            edge_margin=float(data.get("edge_margin", 0.1)),
            image_w_px=int(data.get("image_w_px", CAMERA_WIDTH_PX)),
            source=str(data.get("source", "")),
            version=int(data.get("version", 1)),
            frame_period_s=float(data.get("frame_period_s", 0.05)),
            miss_after_hit=tuple(float(x) for x in data.get("miss_after_hit", ())),
            miss_after_miss=tuple(float(x) for x in data.get("miss_after_miss", ())),
            error_rho=tuple((float(x), float(y)) for x, y in data.get("error_rho", ())),
            outlier_after_outlier=tuple(float(x) for x in data.get("outlier_after_outlier", ())),
            coarse_after_fine=tuple(float(x) for x in data.get("coarse_after_fine", ())),
            coarse_after_coarse=tuple(float(x) for x in data.get("coarse_after_coarse", ())),
            coarse_offset_m=tuple(float(x) for x in data.get("coarse_offset_m", ())),
            hfov_deg=float(data.get("hfov_deg", CAMERA_HFOV_DEG)),
            validation=dict(data.get("validation", {})),
        )

    @classmethod
    def load(cls, path: Path | None = None) -> DetectorErrorModel:
        """Read a model written by the benchmark; the shipped one by default. A file without a
        ``version`` is version 1 (independent from frame to frame)."""
        path = DEFAULT_PATH if path is None else path
        try:
            data = json.loads(path.read_text())
            return cls.from_dict(data)
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"cannot load a detector error model from {path}: {e}") from e

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def save(self, path: Path) -> None:
        """Write as JSON, one key per line (tables stay readable in a diff)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        data = self.to_dict()
        data["detect_prob"] = dict(data["detect_prob"])
        lines = [f" {json.dumps(k)}: {json.dumps(v)}" for k, v in data.items()]
        path.write_text("{\n" + ",\n".join(lines) + "\n}\n")

    # -- lookup -----------------------------------------------------------------------------------
    def height_bin(self, height_m: float) -> int:
        return bin_index(self.height_edges_m, height_m)

    def visible_bin(self, visible_fraction: float) -> int:
        return bin_index(self.visible_edges, visible_fraction)

    def region(self, dx_px: float, dy_px: float, image_w_px: int, image_h_px: int) -> str:
        """Image region of a true centre at (dx, dy) from the image centre."""
        return image_region(dx_px, dy_px, image_w_px, image_h_px, self.edge_margin)

    def detection_prob(
        self,
        dx_px: float,
        dy_px: float,
        visible_fraction: float,
        height_m: float,
        image_w_px: int,
        image_h_px: int,
    ) -> float:
        """Probability that the detector reports the boat (0 when nothing of it is visible)."""
        if not visible_fraction > 0.0:
            return 0.0
        table = self.detect_prob[self.region(dx_px, dy_px, image_w_px, image_h_px)]
        return table[self.height_bin(height_m)][self.visible_bin(visible_fraction)]

    # -- the simulation -------------------------------------------------------------------------
    def simulate(
        self,
        dx_px: float,
        dy_px: float,
        visible_fraction: float,
        height_m: float,
        image_w_px: int,
        image_h_px: int,
        rng: np.random.Generator,
    ) -> tuple[float, float] | None:
        """What the detector would report for a boat whose true centre is (dx, dy) px from the
        image centre: the detected (dx, dy), or None when it would see nothing. With
        ``visible_fraction`` 0 (boat out of view) only a false positive can come back."""
        if not visible_fraction > 0.0:
            if rng.random() < self.false_positive_rate:
                return self.uniform_px(image_w_px, image_h_px, rng)
            return None
        p = self.detection_prob(dx_px, dy_px, visible_fraction, height_m, image_w_px, image_h_px)
        if rng.random() >= p:
            return None
        hb = self.height_bin(height_m)
        if rng.random() < self.outlier_prob[hb]:
            return self.uniform_px(image_w_px, image_h_px, rng)
        z = (float(rng.standard_normal()), float(rng.standard_normal()))
        x, y = dx_px, dy_px
        if self.version >= 2 and rng.random() < self.coarse_rate(hb):
            x, y = self.coarse(dx_px, dy_px, height_m, image_w_px, rng.uniform(0, 2 * math.pi))
        return self.offset(x, y, visible_fraction, height_m, image_w_px, image_h_px, z)

    def coarse_rate(self, hb: int) -> float:
        """Version 2: the stationary share of inliers in the coarse mode in height bin ``hb``."""
        cf, cc = self.coarse_after_fine[hb], self.coarse_after_coarse[hb]
        return cf / (1.0 - cc + cf) if cf > 0 else 0.0

    def coarse(
        self, dx_px: float, dy_px: float, height_m: float, image_w_px: int, direction_rad: float
    ) -> tuple[float, float]:
        """The coarse mode's centre: the true one moved by ``coarse_offset_m`` (at deck level,
        seen from ``height_m``) towards ``direction_rad`` in the image."""
        focal_px = image_w_px / 2 / math.tan(math.radians(self.hfov_deg) / 2)
        r = self.coarse_offset_m[self.height_bin(height_m)] * focal_px / max(height_m, 0.1)
        return dx_px + r * math.cos(direction_rad), dy_px + r * math.sin(direction_rad)

    def offset(
        self,
        dx_px: float,
        dy_px: float,
        visible_fraction: float,
        height_m: float,
        image_w_px: int,
        image_h_px: int,
        z: tuple[float, float],
    ) -> tuple[float, float]:
        """An inlier detection of the true centre (dx, dy) with noise ``z`` standard deviations
        per axis (biased, scaled to the image width, kept inside the image)."""
        hb = self.height_bin(height_m)
        scale = image_w_px / self.image_w_px
        sigma = self.sigma_px[hb][self.visible_bin(visible_fraction)] * scale
        gain = 1.0 + self.radial_bias[hb]
        x = gain * dx_px + sigma * z[0]
        y = gain * dy_px + sigma * z[1]
        half_w, half_h = image_w_px / 2, image_h_px / 2
        return min(max(x, -half_w), half_w - 1), min(max(y, -half_h), half_h - 1)

    @staticmethod
    def uniform_px(w: int, h: int, rng: np.random.Generator) -> tuple[float, float]:
        """A point drawn uniformly in a w x h image, from its centre."""
        return float(rng.uniform(-w / 2, w / 2)), float(rng.uniform(-h / 2, h / 2))
