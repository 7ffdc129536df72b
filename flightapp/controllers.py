"""The controller the config asks for, behind the one ``Controller`` interface."""

from __future__ import annotations

from flightapp.config import AppConfig, ControllerKind
from flightapp.policy.baseline import PController, PGains
from flightapp.policy.interface import Controller
from flightapp.policy.observation import ActionScaling


def make_controller(cfg: AppConfig) -> Controller:
    """The ONNX actor (its metadata checked against this camera and rate) or the P-controller.

    Raises ``ModelError`` for a missing, corrupt or mismatched model.
    """
    cam, period_s = cfg.camera, 1.0 / cfg.mission.control_rate_hz
    c = cfg.controller
    if c.kind == ControllerKind.ACTOR:
        from flightapp.policy.actor import OnnxActor

        return OnnxActor.load(
            c.model,
            image_size=(cam.width_px, cam.height_px),
            hfov_deg=cam.hfov_deg,
            control_period_s=period_s,
        )
    return PController(
        PGains(kp_per_s=c.p_gain_per_s),
        ActionScaling(c.max_speed_m_s),
        image_w_px=cam.width_px,
        image_h_px=cam.height_px,
        hfov_deg=cam.hfov_deg,
        period_s=period_s,
    )
