"""The landing task's configuration and the two stand-ins the environment is built from: the
detector's error model (fast mode) and the detector (pixels mode). See ``env.py``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from flightapp.defaults import CAMERA_HEIGHT_PX, CAMERA_HFOV_DEG, CAMERA_WIDTH_PX, CONTROL_PERIOD_S
from flightapp.policy.observation import get_layout
from flightapp.policy.reward import RewardKind
from flightapp.vision.detection import Detection


class ErrorModel(Protocol):
    """What the fast mode needs of ``flightapp.vision.error_model.DetectorErrorModel``."""

    @property
    def latency_s(self) -> float: ...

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


class Detector(Protocol):
    def detect(self, image: NDArray[np.uint8]) -> Detection | None: ...


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines the task. Defaults: the paper's protocol on our world."""

    mode: str = "fast"
    """"fast" (error model) or "pixels" (render + the real detector)."""
    layout: str = "v1"
    """Observation layout version (observation.LAYOUTS)."""
    max_speed_m_s: float = 0.25
    """Action scale per axis (the paper: 0.25 m/s)."""
    max_delta: float = 0.0
    """0: absolute actions (the paper); > 0: incremental (observation.ActionScaling)."""
    descent_m_s: float = 0.3
    """Constant descent rate (the mission's default)."""
    control_period_s: float = CONTROL_PERIOD_S
    max_substep_s: float = 0.02
    start_altitude_m: float = 10.0
    """Start height above the water (the mission's search altitude)."""
    boat_range_m: float = 4.0
    """Phase 2: boat within ±this north and east of the vehicle (the paper: 4 m)."""
    phase: int = 2
    fixed_boat_ne_m: tuple[float, float] = (2.5, -2.0)
    fixed_boat_heading_deg: float = 30.0
    max_steps: int = 1000
    reward: str = "paper"
    reward_on_truth: bool = False
    """Compute the reward's d from the true boat position instead of the detection (a training
    aid: the per-frame detector noise is as large as one step's progress; rewards are not needed
    in flight). False: the paper's d, from the detector."""
    lost_after_s: float = 0.5
    """The boat is lost after this long without a detection (0: at the first miss, as in the
    paper; the measured detector misses a few % of single frames, so 0 would end most episodes)."""
    blind_below_m: float = 1.5
    """Final approach: below this height (rangefinder) a missing detection does not lose the
    boat; the last offsets are held down to the deck (ArduPilot's PLND_ALT_MIN idea)."""
    boat_speed_m_s: tuple[float, float] = (0.0, 0.0)
    """Boat speed, uniform in this range per episode (straight course; 0 = static); with
    ``boat_speed_change_s`` the range the speed changes in during the episode."""
    boat_speed_change_s: float = 0.0
    """0: the boat holds its speed. > 0: the evaluation's placements give the boat a speed
    profile (``sitl_stub.boat.speed_profile``) whose target changes every this many seconds
    within ``boat_speed_m_s``, followed at ``boat_accel_m_s2`` at most. (The training env's
    own draw ignores it.)"""
    boat_accel_m_s2: float = 0.0
    """The speed profile's acceleration limit (m/s²)."""
    boat_heading_deg: float | None = None
    """Phase 2 and the evaluation's placements: None, a uniform random heading; otherwise this
    heading (degrees clockwise from north) in every episode."""
    boat_turn_radius_m: float = 0.0
    """0: the boat holds its course; otherwise it sails a circle of this radius at its speed
    (turn rate speed/radius), to starboard (clockwise seen from above) if > 0, to port if < 0."""
    sea_state: tuple[int, int] = (1, 1)
    """Douglas sea state, uniform integer in this range per episode."""
    wind_speed_m_s: tuple[float, float] = (0.0, 0.0)
    gust_sigma_m_s: float = 0.0
    extra_latency_s: float = 0.0
    """Added to the detector's processing time (frame age, transport) as command delay."""
    descent_range_m_s: tuple[float, float] | None = None
    """Domain randomisation in training: each episode's descent rate uniform in this range
    (drawn by ``LandingEnv.draw_placement``, after every other draw); None: ``descent_m_s``.
    A test's placement (the evaluation's) keeps ``descent_m_s``."""
    extra_latency_range_s: tuple[float, float] | None = None
    """Likewise for ``extra_latency_s`` (s); None: ``extra_latency_s``."""
    image_w_px: int = CAMERA_WIDTH_PX
    image_h_px: int = CAMERA_HEIGHT_PX
    hfov_deg: float = CAMERA_HFOV_DEG
    camera_fps: float = 20.0
    """Pixels mode: frames per second the detector sees (it needs consecutive frames close in
    time: its flicker test fails on frames 0.1 s apart); the observation uses the newest."""
    render_noise: bool = True
    """Pixels mode: sensor noise, glints and lighting (False: RenderParams.clean())."""

    def __post_init__(self) -> None:
        if self.mode not in ("fast", "pixels"):
            raise ValueError(f"EnvConfig.mode: {self.mode!r}, expected 'fast' or 'pixels'")
        get_layout(self.layout)
        RewardKind(self.reward)
        if self.phase not in (1, 2):
            raise ValueError(f"EnvConfig.phase: {self.phase!r}, expected 1 or 2")
        for name in ("control_period_s", "max_substep_s", "descent_m_s", "start_altitude_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"EnvConfig.{name}: {getattr(self, name)!r} must be > 0")
        if self.boat_speed_change_s < 0 or (
            self.boat_speed_change_s > 0 and not self.boat_accel_m_s2 > 0
        ):
            raise ValueError(
                f"EnvConfig.boat_speed_change_s: {self.boat_speed_change_s!r} must be ≥ 0, and "
                f"> 0 needs boat_accel_m_s2 > 0 (got {self.boat_accel_m_s2!r})"
            )
        _check_range("descent_range_m_s", self.descent_range_m_s, 0.0, 1.5, low_open=True)
        _check_range("extra_latency_range_s", self.extra_latency_range_s, 0.0, 2.0)
        if not math.isfinite(self.boat_turn_radius_m):
            raise ValueError(
                f"EnvConfig.boat_turn_radius_m: {self.boat_turn_radius_m!r} must be finite "
                "(0 for a straight course)"
            )

    @property
    def frames_per_step(self) -> int:
        return max(1, math.ceil(self.control_period_s * self.camera_fps - 1e-9))

    @property
    def max_missed(self) -> int:
        return round(self.lost_after_s / self.control_period_s)


@dataclass
class Placement:
    """One test's initial condition (drawn by ``reset`` or given in its options)."""

    boat_ne_m: tuple[float, float]
    boat_heading_rad: float
    boat_speed_m_s: float
    world_seed: int
    sea_state: int = 1
    wind_speed_m_s: float = 0.0
    wind_from_deg: float = 0.0
    boat_speed_profile: tuple[tuple[float, float], ...] = ()
    """``BoatParams.speed_profile`` (empty: the boat holds ``boat_speed_m_s``); its acceleration
    limit is ``EnvConfig.boat_accel_m_s2``."""
    descent_m_s: float | None = None
    """This episode's descent rate (None: ``EnvConfig.descent_m_s``)."""
    extra_latency_s: float | None = None
    """This episode's extra command latency (None: ``EnvConfig.extra_latency_s``)."""
    extra: dict[str, Any] = field(default_factory=dict)


def _check_range(
    name: str, value: tuple[float, float] | None, lo: float, hi: float, low_open: bool = False
) -> None:
    """A (low, high) range within [lo, hi] (or (lo, hi] when ``low_open``), low <= high."""
    if value is None:
        return
    bad = len(value) != 2 or not all(isinstance(v, int | float) and math.isfinite(v) for v in value)
    if not bad:
        a, b = value
        bad = not (a <= b <= hi and (a > lo if low_open else a >= lo))
    if bad:
        opening = "(" if low_open else "["
        raise ValueError(
            f"EnvConfig.{name}: {value!r}, expected (low, high) with low <= high within "
            f"{opening}{lo:g}, {hi:g}]"
        )


def default_detector() -> Detector:
    """The product's detector (pixels mode); imported only when pixels mode is used."""
    from flightapp.vision.detector import BoatDetector, DetectorParams

    return BoatDetector(DetectorParams())
