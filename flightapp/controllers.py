"""The controller the config asks for, behind the one ``Controller`` interface."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

from flightapp.config import AppConfig, ControllerKind
from flightapp.errors import ModelError
from flightapp.estimation.measurement import CameraGeometry
from flightapp.policy.baseline import PController, PGains
from flightapp.policy.interface import Controller
from flightapp.policy.observation import ActionScaling
from flightapp.policy.residual import (
    ResidualTracker,
    actor_policy,
    recorded_floor_m,
    recorded_gains,
)
from flightapp.policy.track import TargetTracker, TrackGains

if TYPE_CHECKING:
    from flightapp.policy.actor import OnnxActor


def track_gains(cfg: AppConfig) -> TrackGains:
    """The tracking law's gains: descending at the mission's rate, committing below the safety
    config's final-descent height."""
    return TrackGains(
        descent_m_s=cfg.mission.descent_rate_m_s,
        commit_below_m=cfg.safety_config().final_descent_height_m,
    )


def make_tracker(cfg: AppConfig) -> TargetTracker:
    """``controller.kind: track``: the estimator and the tracking law for this camera."""
    cam = cfg.camera
    return TargetTracker(
        CameraGeometry(cam.width_px, cam.height_px, cam.hfov_deg), track_gains(cfg)
    )


def make_residual(cfg: AppConfig, actor: OnnxActor) -> ResidualTracker:
    """A v3 model: the tracker of ``make_tracker`` plus the model's residual (``residual.py``)."""
    if actor.decimation != 1:
        raise ModelError(
            f"{actor.path.name}: a residual model decides every tick; it was trained at "
            f"{actor.meta.control_period_s} s, the loop runs at {1 / cfg.mission.control_rate_hz} s"
        )
    cam, flown = cfg.camera, track_gains(cfg)
    # The law the residual was trained on, at the mission's descent rate and final height.
    gains = dataclasses.replace(
        recorded_gains(actor.meta.raw),
        descent_m_s=flown.descent_m_s,
        commit_below_m=flown.commit_below_m,
    )
    tracker = ResidualTracker(
        CameraGeometry(cam.width_px, cam.height_px, cam.hfov_deg),
        actor_policy(actor),
        actor.scaling.max_speed_m_s,
        gains,
        name=f"{actor.name} on track",
        residual_above_m=recorded_floor_m(actor.meta.raw),
    )
    tracker.policy_actor = actor
    return tracker


def make_controller(cfg: AppConfig) -> Controller | TargetTracker:
    """The ONNX actor (its metadata checked against this camera and rate), the P-controller, or
    the tracker (``track``: it steers on the estimate in NED, not on the pixel offset). An actor
    with observation v3 is a residual on the tracker and is flown as one (``ResidualTracker``).

    Raises ``ModelError`` for a missing, corrupt or mismatched model.
    """
    cam, period_s = cfg.camera, 1.0 / cfg.mission.control_rate_hz
    c = cfg.controller
    if c.kind in (ControllerKind.TRACK, ControllerKind.LANDING_TARGET):
        return make_tracker(cfg)  # landing_target: the same estimator, flown by the autopilot
    if c.kind == ControllerKind.ACTOR:
        from flightapp.policy.actor import OnnxActor

        actor = OnnxActor.load(
            c.model,
            image_size=(cam.width_px, cam.height_px),
            hfov_deg=cam.hfov_deg,
            control_period_s=period_s,
        )
        return make_residual(cfg, actor) if actor.residual else actor
    return make_p_controller(cfg)


def make_p_controller(cfg: AppConfig) -> PController:
    """The P-controller as ``land`` flies it (whatever ``controller.kind`` says): the config's
    gain and limit, at the mission's control rate. ``flightapp evaluate`` flies this one too."""
    cam, period_s = cfg.camera, 1.0 / cfg.mission.control_rate_hz
    c = cfg.controller
    # Each detection is given once; ticks without a new one are bridged (the last command
    # held) for as long as a detection may be steered on (safety.max_frame_age_s).
    max_missed = max(1, math.ceil(cfg.safety_config().max_frame_age_s / period_s))
    return PController(
        PGains(kp_per_s=c.p_gain_per_s),
        ActionScaling(c.max_speed_m_s),
        image_w_px=cam.width_px,
        image_h_px=cam.height_px,
        hfov_deg=cam.hfov_deg,
        period_s=period_s,
        max_missed=max_missed,
    )
