"""Export a trained SB3 actor to ONNX with its action scale inside, plus the metadata file.

SB3's ``predict`` clips and unscales actions outside the network; an ONNX export of the bare
network drops that step (SB3's export guide warns about it). Here the exported graph is the
deterministic actor (tanh output in [-1, 1]) times ``max_speed_m_s``: it speaks m/s. The export
ends with the torch-vs-onnxruntime parity check on random observations.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import platform
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from torch import nn

from flightapp.policy.actor import (
    INPUT_NAME,
    METADATA_FORMAT,
    OUTPUT_NAME,
    metadata_path,
    sha256_of,
)
from flightapp.policy.env import EnvConfig
from flightapp.policy.observation import get_layout
from flightapp.policy.train_config import TrainConfig
from flightapp.vision import error_model as error_model_module

OPSET = 17


class ScaledActor(nn.Module):
    """The deterministic actor in m/s: the command (the ``tanh`` output, or with incremental
    actions the last command plus ``max_delta`` times it, clipped) times the action scale."""

    def __init__(self, net: nn.Module, max_speed_m_s: float, max_delta: float = 0.0) -> None:
        super().__init__()
        self.net = net
        self.max_delta = float(max_delta)
        self.register_buffer("scale", torch.tensor(float(max_speed_m_s), dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        command = self.net(obs)
        if self.max_delta > 0:  # observation fields 2:4 are the last command (every layout)
            command = torch.clamp(obs[:, 2:4] + self.max_delta * command, -1.0, 1.0)
        out: torch.Tensor = command * self.scale
        return out


def deterministic_actor(model: BaseAlgorithm) -> nn.Module:
    """The network that maps an observation to the action in [-1, 1] (no noise, no sampling)."""
    actor: Any = model.policy.actor
    if isinstance(model, SAC):
        return nn.Sequential(actor.latent_pi, actor.mu, nn.Tanh())
    net: nn.Module = actor.mu  # DDPG/TD3: Linear-ReLU-...-Tanh; features are a Flatten
    return net


def scaled_actor(model: BaseAlgorithm, env: EnvConfig) -> ScaledActor:
    net = deterministic_actor(model)
    return ScaledActor(net, env.max_speed_m_s, env.max_delta).eval().cpu()


def export_onnx(module: nn.Module, obs_dim: int, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    example = torch.zeros(1, obs_dim, dtype=torch.float32)
    with warnings.catch_warnings():
        # torch >= 2.9 prefers the dynamo exporter (it needs onnxscript, not a dependency here);
        # the TorchScript exporter handles this plain MLP exactly and says it is deprecated.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            module,
            (example,),
            str(path),
            dynamo=False,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
            opset_version=OPSET,
        )


def parity_max_abs_diff(
    module: nn.Module, path: Path, obs_low: np.ndarray, obs_high: np.ndarray, n: int, seed: int
) -> float:
    """Largest |torch - onnxruntime| over ``n`` random observations within the bounds."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(obs_low, obs_high, size=(n, len(obs_low))).astype(np.float32)
    with torch.no_grad():
        want = module(torch.from_numpy(obs)).numpy()
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, {INPUT_NAME: obs})[0]
    return float(np.max(np.abs(want - got)))


def build_metadata(
    env: EnvConfig, path: Path, training: dict[str, Any], extra: dict[str, Any]
) -> dict[str, Any]:
    layout = get_layout(env.layout)
    return {
        "format": METADATA_FORMAT,
        "model_file": path.name,
        "sha256": sha256_of(path),
        "observation": {
            "version": layout.version,
            "fields": list(layout.fields),
            "dim": layout.dim,
            "max_missed": env.max_missed,
            "blind_below_m": env.blind_below_m,
        },
        "action": {
            "fields": ["forward_m_s", "right_m_s"],
            "max_speed_m_s": env.max_speed_m_s,
            "max_delta": env.max_delta,
            "output": "m/s (the scale is inside the graph)",
        },
        "image": {
            "width_px": env.image_w_px,
            "height_px": env.image_h_px,
            "hfov_deg": env.hfov_deg,
        },
        "control_period_s": env.control_period_s,
        "descent_m_s": env.descent_m_s,
        "training": training,
        "evaluation": {},
        **extra,
    }


def write_metadata(model_path: Path, meta: dict[str, Any]) -> Path:
    out = metadata_path(model_path)
    out.write_text(json.dumps(meta, indent=1) + "\n")
    return out


def update_evaluation(model_path: Path, figures: dict[str, Any]) -> None:
    """Add evaluation figures to the metadata (the ONNX file and its checksum are untouched)."""
    meta = json.loads(metadata_path(model_path).read_text())
    meta["evaluation"].update(figures)
    write_metadata(model_path, meta)


def error_model_digest() -> str:
    """sha256 of the detector error model file that ``LandingEnv`` loads by default, read now:
    call it when the training environment is built."""
    return hashlib.sha256(error_model_module.DEFAULT_PATH.read_bytes()).hexdigest()


def export_model(
    model: BaseAlgorithm,
    cfg: TrainConfig,
    path: Path,
    train_s: float,
    timesteps: int,
    error_model_sha256: str | None = None,
) -> Path:
    """Write ``path`` (ONNX) and its metadata; fail if torch and onnxruntime disagree.
    ``error_model_sha256``: of the detector error model file the training environment loaded
    (``error_model_digest`` when it was built), or None if not known."""
    module = scaled_actor(model, cfg.env)
    layout = get_layout(cfg.env.layout)
    export_onnx(module, layout.dim, path)
    low, high = layout.bounds(cfg.env.image_w_px, cfg.env.image_h_px)
    diff = parity_max_abs_diff(module, path, low, high, 10_000, seed=cfg.seed)
    if diff > 1e-5:
        raise RuntimeError(f"ONNX export disagrees with torch by {diff:.2e} (> 1e-5)")
    training = {
        "algo": cfg.algo,
        "seed": cfg.seed,
        "timesteps": timesteps,
        "train_s": round(train_s, 1),
        "config": cfg.to_dict(),
    }
    # The detector error model the environment loaded (fast mode's detector, and in both modes
    # its latency in the command delay); the 2026-12-25 refit changed what a residual learns.
    # None: not known (a checkpoint exported after its run).
    training["error_model_sha256"] = error_model_sha256
    extra = {
        "parity_max_abs_diff": diff,
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "versions": {
            "torch": torch.__version__,
            "onnxruntime": ort.__version__,
            "python": platform.python_version(),
        },
    }
    if cfg.residual:
        from flightapp.policy.residual_env import residual_gains

        extra["residual"] = {
            "on": "track",
            "gains": dataclasses.asdict(residual_gains(cfg.env)),
            "above_m": cfg.residual_above_m,
            "note": "the output is a correction (m/s) added to track's command",
        }
    write_metadata(path, build_metadata(cfg.env, path, training, extra))
    return path


def export_checkpoint(
    checkpoint: Path, cfg: TrainConfig, path: Path, error_model_sha256: str | None = None
) -> Path:
    """``flightapp export``: an SB3 checkpoint (.zip) of ``cfg.algo`` to ONNX + metadata (the
    error model's digest only when the caller knows it: the run that wrote the checkpoint)."""
    from flightapp.policy.train import _with_actor_lr

    algo = {"ddpg": "DDPG", "td3": "TD3", "sac": "SAC"}[cfg.algo]
    import stable_baselines3

    cls = _with_actor_lr(getattr(stable_baselines3, algo))
    model = cls.load(str(checkpoint), device="cpu")
    return export_model(
        model, cfg, path, 0.0, int(model.num_timesteps), error_model_sha256=error_model_sha256
    )
