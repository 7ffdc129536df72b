"""The residual actor in the evaluation protocol, side by side with ``track`` (its starting point).

``ResidualAgent`` is a ``NedController`` (``flightapp.policy.evaluation``): fed like
``TrackAgent`` (every pose, every frame's detection at its capture time), it flies
``ResidualTracker``'s command. With ``actor=None`` the residual is 0 and the agent is ``track``
with the gains the model was trained on: the comparison the training is judged by.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from flightapp.estimation.measurement import CameraGeometry
from flightapp.policy.actor import OnnxActor
from flightapp.policy.env_config import EnvConfig
from flightapp.policy.residual import (
    ResidualTracker,
    actor_policy,
    feed_tracker,
    recorded_floor_m,
    recorded_gains,
)
from flightapp.policy.residual_env import residual_gains
from flightapp.policy.track import TrackCommand, TrackGains
from sitl_stub.boat import BoatParams


class ResidualAgent:
    """``ResidualTracker`` as an evaluation agent (``NedController``)."""

    def __init__(
        self,
        cfg: EnvConfig,
        actor: OnnxActor | None,
        scale_m_s: float = 1.0,
        gains: TrackGains | None = None,
    ) -> None:
        """``gains``: the tracking law under the residual; default, for a model, the gains it
        was trained on (its metadata) at this scenario's descent rate and blind height, else
        ``residual_gains(cfg)``."""
        camera = CameraGeometry(cfg.image_w_px, cfg.image_h_px, cfg.hfov_deg)
        policy = None if actor is None else actor_policy(actor)
        scale = scale_m_s if actor is None else actor.scaling.max_speed_m_s
        if gains is None:
            gains = residual_gains(cfg)
            if actor is not None:
                gains = dataclasses.replace(
                    recorded_gains(actor.meta.raw),
                    descent_m_s=gains.descent_m_s,
                    commit_below_m=gains.commit_below_m,
                )
        floor = 0.0 if actor is None else recorded_floor_m(actor.meta.raw)
        self.tracker = ResidualTracker(
            camera,
            policy,
            scale,
            gains,
            deck_down_m=-BoatParams().deck_height_m,
            residual_above_m=floor,
        )
        self.name = actor.name if actor is not None else f"{self.tracker.controller.name} (r=0)"
        self.last: TrackCommand | None = None

    def reset(self) -> None:
        self.tracker.reset()
        self.last = None

    def act_ned(self, info: dict[str, Any]) -> tuple[float, float, float]:
        feed_tracker(self.tracker, info)
        self.last = self.tracker.command(float(info["t_s"]))
        return self.last.ned


DETECTION_SCALE_M_S = 1.5
"""The action scale of the detection-based controllers (the P-controller) in an evaluation
built from a residual model: the v1 actor's (configs/train.yaml), as in every other one."""


def evaluation_env(cfg: EnvConfig) -> EnvConfig:
    """The ``LandingEnv`` config the agents fly in, from a residual model's training config: its
    own observation v1 (unused by the residual) and the P-controller's action scale."""
    return dataclasses.replace(cfg, layout="v1", max_speed_m_s=DETECTION_SCALE_M_S)


def load_residual_agent(cfg: EnvConfig, model: Path) -> ResidualAgent:
    """A picklable factory for ``flightapp evaluate``'s worker processes."""
    return ResidualAgent(cfg, OnnxActor.load(model, control_period_s=cfg.control_period_s))


QUICK_SCENARIOS = {"paper": 0.0, "boat 2 m/s": 2.0, "boat 4 m/s": 4.0}
"""Boat speeds of the quick check (the moving ones with the moving scenarios' sea and wind)."""


def quick_residual_evaluation(
    onnx_path: Path, env: EnvConfig, tests: int, seed: int, attempts: int = 3
) -> dict[str, Any]:
    """Fast mode, the residual and its starting point (``track`` with the gains it was trained
    on, residual 0) on the same placements and seeds."""
    from flightapp.policy.evaluation import run_protocol, scenario_env, summarise

    actor = OnnxActor.load(onnx_path)
    figures: dict[str, Any] = {}
    for name, speed in QUICK_SCENARIOS.items():
        base = scenario_env(env, "paper" if speed == 0 else "boat 2 m/s", "fast")
        cfg = evaluation_env(dataclasses.replace(base, boat_speed_m_s=(speed, speed)))
        residual = ResidualAgent(cfg, actor)
        start = ResidualAgent(cfg, None, gains=residual.tracker.controller.gains)
        for who, agent in (("residual", residual), ("track", start)):
            s = summarise(run_protocol(agent, cfg, tests=tests, attempts=attempts, seed=seed))
            figures[f"fast {name}, {attempts} attempts, {who}"] = {
                k: s[k] for k in ("tests", "success_pct", "first_attempt_pct", "time_median_s")
            }
            print(f"[eval] {name} {who}: {figures[f'fast {name}, {attempts} attempts, {who}']}")
    return figures
