"""Gymnasium environment for the residual actor: ``LandingEnv`` flown by ``ResidualTracker``.

The world, the camera, the detector (pixels) or its error model (fast), the latency and the
episode's end are ``LandingEnv``'s; the tracker is fed every pose and every frame's detection of
a step (``residual.feed_tracker``, as the mission feeds it), and the observation is v3
(``observation.estimate_observation``) at the step's end. An action in [-1, 1]² is the residual
(forward, right) in units of ``EnvConfig.max_speed_m_s`` (for this environment: the residual's
scale, m/s per axis), added to ``track``'s command of the same instant (``ResidualTracker.apply``)
and flown through ``LandingEnv.step_velocity``. With action 0 every episode is exactly
``track``'s.

Rewards (``reward``):

- ``"paper"``: ``LandingEnv``'s, i.e. the paper's equation (5) on the pixel distance
  (``flightapp.policy.reward``), for reference;
- ``"residual"`` (shaped): per step ``-OFFSET_WEIGHT · e`` with e the true horizontal distance
  (m) from the camera to the deck centre, ``-ACTION_WEIGHT · |a|²`` on the residual flown
  (``action_weight``, ``TrainConfig.residual_action_weight``; stay with ``track`` unless a
  correction pays; since 2026-12-25 an action not flown, with no estimate or below the floor,
  is not charged), ``-TIME_WEIGHT`` (land sooner: the descent only runs inside the cone);
  ``+LANDING_REWARD`` for a touchdown on the deck, ``FAIL_REWARD`` for any other end (the boat
  lost, a touchdown on the hull or the water). Truncation (``max_steps``) scores 0 on its step.
- ``"precise"`` (shaped, for touchdown error): ``"residual"``'s, with the landing's reward less
  ``PRECISION_WEIGHT`` per metre between the feet and the deck centre at touchdown (a landing
  0.5 m off earns 175 instead of 250).

The episode's descent rate (``LandingEnv.descent_m_s``: ``EnvConfig.descent_range_m_s`` draws
one per episode) is the tracking law's too: ``reset`` rebuilds the law at it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from flightapp.estimation.measurement import CameraGeometry
from flightapp.policy.env import LandingEnv
from flightapp.policy.env_config import EnvConfig
from flightapp.policy.observation import LAYOUTS
from flightapp.policy.residual import Observed, ResidualTracker, feed_tracker
from flightapp.policy.track import TrackController, TrackGains
from sitl_stub.boat import BoatParams

REWARDS = ("paper", "residual", "precise")
LANDING_REWARD = 250.0
FAIL_REWARD = -50.0
OFFSET_WEIGHT = 0.02
ACTION_WEIGHT = 0.01
TIME_WEIGHT = 0.01
PRECISION_WEIGHT = 150.0


def check_action_weight(w: object, name: str) -> None:
    """The residual's cost per step: a finite number >= 0 (not a bool), else ValueError naming
    ``name`` (the environment's argument or the training config's key)."""
    if isinstance(w, bool) or not (isinstance(w, (int, float)) and math.isfinite(w) and w >= 0):
        raise ValueError(f"{name}: {w!r} must be a number >= 0")


def residual_gains(cfg: EnvConfig) -> TrackGains:
    """The tracking controller the residual is trained on (and flown on: the metadata says so):
    ``track``'s defaults at the task's descent rate, committing below ``blind_below_m``."""
    return TrackGains(descent_m_s=cfg.descent_m_s, commit_below_m=cfg.blind_below_m)


class ResidualLandingEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's convention

    def __init__(
        self,
        config: EnvConfig,
        reward: str = "residual",
        inner: LandingEnv | None = None,
        residual_above_m: float = 0.0,
        action_weight: float = ACTION_WEIGHT,
    ) -> None:
        if config.layout != "v3":
            raise ValueError(f"ResidualLandingEnv: layout {config.layout!r}, it builds v3")
        if reward not in REWARDS:
            raise ValueError(f"ResidualLandingEnv: reward {reward!r}, expected one of {REWARDS}")
        check_action_weight(action_weight, "ResidualLandingEnv: action_weight")
        self.config, self.reward_kind, self.action_weight = config, reward, action_weight
        # The inner environment's own observation is not used; it still judges "lost".
        self.inner = inner or LandingEnv(dataclasses.replace(config, layout="v1"))
        camera = CameraGeometry(config.image_w_px, config.image_h_px, config.hfov_deg)
        self.tracker = ResidualTracker(
            camera,
            None,
            config.max_speed_m_s,
            residual_gains(config),
            deck_down_m=-BoatParams().deck_height_m,
            residual_above_m=residual_above_m,
        )
        low, high = LAYOUTS["v3"].bounds(config.image_w_px, config.image_h_px)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._observed: Observed | None = None
        self._info: dict[str, Any] = {}

    @property
    def phase(self) -> int:
        return self.inner.phase

    @phase.setter
    def phase(self, value: int) -> None:
        self.inner.phase = value

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        _, info = self.inner.reset(seed=seed, options=options)
        gains = self.tracker.controller.gains
        if gains.descent_m_s != self.inner.descent_m_s:  # this episode's rate (a random one)
            gains = dataclasses.replace(gains, descent_m_s=self.inner.descent_m_s)
            self.tracker.controller = TrackController(gains)
        self.tracker.reset()
        return self._observe(info), info

    def _observe(self, info: dict[str, Any]) -> NDArray[np.float32]:
        feed_tracker(self.tracker, info)
        self._observed = self.tracker.observe(float(info["t_s"]))
        self._info = info
        return self._observed.obs

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        assert self._observed is not None, "call reset() first"
        a = np.clip(np.asarray(action, np.float64).reshape(2), -1.0, 1.0)
        cmd = self.tracker.apply(self._observed, a)
        _, paper_r, terminated, truncated, info = self.inner.step_velocity(cmd.ned)
        info["track_command"] = cmd
        obs = self._observe(info)
        if self.reward_kind == "paper":
            return obs, paper_r, terminated, truncated, info
        flown = self.tracker.last_action  # 0 where no residual was flown (no estimate, floor)
        r = -self.action_weight * float(flown @ flown) - TIME_WEIGHT
        if terminated and info["is_success"]:
            r += LANDING_REWARD
            if self.reward_kind == "precise":
                r -= PRECISION_WEIGHT * float(info["touchdown_error_m"])
        elif terminated:
            r += FAIL_REWARD
        else:
            r -= OFFSET_WEIGHT * self.true_offset_m()
        return obs, float(r), terminated, truncated, info

    def true_offset_m(self) -> float:
        """Horizontal distance from the vehicle to the deck centre (the world's truth)."""
        w = self.inner.world
        assert w is not None
        b = w.boat_pose()
        return math.hypot(
            b.north_m - float(w.vehicle.pos_m[0]), b.east_m - float(w.vehicle.pos_m[1])
        )
