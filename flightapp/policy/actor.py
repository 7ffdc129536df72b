"""The learned actor at run time: an ONNX model on onnxruntime, no torch.

A model is two files side by side: ``actor.onnx`` (observation → horizontal velocity in m/s; the
action scale is inside the graph) and ``actor.json`` (its metadata: observation layout and version,
action scale, image size, control period, training config and seed, evaluation figures, and the
sha256 of the ONNX file). :meth:`OnnxActor.load` refuses, with a :class:`ModelError` that says why,
a model whose files are missing or corrupt, whose checksum does not match, whose layout this
runtime does not build, whose graph has the wrong shapes, or whose image size, field of view or
control period does not fit what the caller flies with (a model trained at a multiple of the
loop's period decides every that many ticks: ``OnnxActor.decimation``). At every step it checks
the input and the output are finite and the output within the action scale (else
:class:`ModelOutputError`).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
from numpy.typing import NDArray

from flightapp.errors import ModelError, ModelOutputError
from flightapp.policy.interface import HorizontalVelocity
from flightapp.policy.observation import (
    ActionScaling,
    ObservationBuilder,
    ObservationLayout,
    get_layout,
)
from flightapp.vision.detection import Detection

METADATA_FORMAT = "flightapp-actor/1"
INPUT_NAME = "obs"
OUTPUT_NAME = "velocity_m_s"


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def metadata_path(model_path: Path) -> Path:
    return model_path.with_suffix(".json")


@dataclass(frozen=True)
class ModelMetadata:
    """What the runtime needs from ``actor.json`` (the file holds more: training, evaluation)."""

    layout: ObservationLayout
    max_missed: int
    blind_below_m: float
    scaling: ActionScaling
    image_w_px: int
    image_h_px: int
    hfov_deg: float
    control_period_s: float
    sha256: str
    raw: dict[str, Any]

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelMetadata:
        if d.get("format") != METADATA_FORMAT:
            raise ModelError(f"metadata format {d.get('format')!r}, expected {METADATA_FORMAT!r}")
        try:
            obs, act, img = d["observation"], d["action"], d["image"]
            layout = get_layout(str(obs["version"]))
            if tuple(obs["fields"]) != layout.fields:
                raise ModelError(
                    f"observation layout {layout.version} of the model has fields "
                    f"{obs['fields']}, this runtime builds {list(layout.fields)}"
                )
            meta = cls(
                layout=layout,
                max_missed=int(obs["max_missed"]),
                blind_below_m=float(obs["blind_below_m"]),
                scaling=ActionScaling(float(act["max_speed_m_s"]), float(act["max_delta"])),
                image_w_px=int(img["width_px"]),
                image_h_px=int(img["height_px"]),
                hfov_deg=float(img["hfov_deg"]),
                control_period_s=float(d["control_period_s"]),
                sha256=str(d["sha256"]),
                raw=d,
            )
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, ModelError):
                raise
            raise ModelError(f"metadata is incomplete or invalid: {type(e).__name__}: {e}") from e
        return meta


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9)


def decimation_for(model_period_s: float, loop_period_s: float) -> int:
    """How many loop ticks one decision of the model lasts: its control period must be a whole
    number of the loop's (its observation carries the last action, and its dropout bridge counts
    its own steps), else ``ModelError``."""
    if not (math.isfinite(loop_period_s) and loop_period_s > 0):
        raise ModelError(f"control period {loop_period_s!r} s must be > 0")
    k = model_period_s / loop_period_s
    if round(k) < 1 or not _close(k, round(k)):
        raise ModelError(
            f"model trained at a {model_period_s} s control period, and the loop's "
            f"{loop_period_s} s is not a whole fraction of it (its observation carries the "
            "last action)"
        )
    return round(k)


class OnnxActor:
    """``Controller`` implementation running the exported DDPG actor."""

    def __init__(self, session: ort.InferenceSession, meta: ModelMetadata, path: Path) -> None:
        self.session, self.meta, self.path = session, meta, path
        self.scaling = meta.scaling
        self.residual = meta.layout.version == "v3"
        """A v3 model is a residual on ``track`` (``flightapp.policy.residual``): it is flown
        by ``ResidualTracker`` through ``predict``, not by ``act``."""
        self.builder = ObservationBuilder(
            get_layout("v1") if self.residual else meta.layout,
            meta.image_w_px,
            meta.image_h_px,
            meta.max_missed,
            meta.blind_below_m,
        )
        algo = str(meta.raw.get("training", {}).get("algo", "ddpg"))
        kind = "residual" if self.residual else "actor"
        self.name = f"{algo}-{kind} {meta.layout.version} ({path.name}, {meta.sha256[:8]})"
        self.decimation = 1
        """Loop ticks per decision (``load`` sets it from the caller's control period): on the
        ticks between, ``act`` repeats the last command and keeps the newest detection for the
        next decision, so the model sees its own period's steps."""
        self._tick = 0
        self._pending: Detection | None = None
        self._last = HorizontalVelocity(0.0, 0.0)

    @classmethod
    def load(
        cls,
        model_path: Path,
        *,
        image_size: tuple[int, int] | None = None,
        hfov_deg: float | None = None,
        control_period_s: float | None = None,
    ) -> OnnxActor:
        """Load and check a model; the keyword arguments are what the caller flies with."""
        model_path = Path(model_path)
        meta_file = metadata_path(model_path)
        for f in (model_path, meta_file):
            if not f.is_file():
                raise ModelError(f"model file missing: {f}")
        try:
            raw = json.loads(meta_file.read_text())
        except (OSError, ValueError) as e:
            raise ModelError(f"cannot read model metadata {meta_file}: {e}") from e
        if not isinstance(raw, dict):
            raise ModelError(f"model metadata {meta_file}: expected a JSON object")
        meta = ModelMetadata.from_dict(raw)
        digest = sha256_of(model_path)
        if digest != meta.sha256:
            raise ModelError(
                f"{model_path}: sha256 {digest[:12]}… does not match its metadata "
                f"({meta.sha256[:12]}…): the model is corrupt or not the one described"
            )
        if image_size is not None and image_size != (meta.image_w_px, meta.image_h_px):
            raise ModelError(
                f"model trained on {meta.image_w_px}x{meta.image_h_px} images, "
                f"camera gives {image_size[0]}x{image_size[1]}"
            )
        if hfov_deg is not None and not _close(hfov_deg, meta.hfov_deg):
            raise ModelError(f"model trained with a {meta.hfov_deg}° camera, not {hfov_deg}°")
        decimation = 1
        if control_period_s is not None:
            decimation = decimation_for(meta.control_period_s, control_period_s)
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        try:
            session = ort.InferenceSession(
                str(model_path), options, providers=["CPUExecutionProvider"]
            )
        except Exception as e:  # onnxruntime raises its own exception types
            raise ModelError(f"onnxruntime cannot load {model_path}: {e}") from e
        cls._check_graph(session, meta, model_path)
        actor = cls(session, meta, model_path)
        actor.decimation = decimation
        return actor

    @staticmethod
    def _check_graph(session: ort.InferenceSession, meta: ModelMetadata, path: Path) -> None:
        ins, outs = session.get_inputs(), session.get_outputs()
        if len(ins) != 1 or len(outs) != 1:
            raise ModelError(f"{path}: expected one input and one output")
        i, o = ins[0], outs[0]
        if i.name != INPUT_NAME or o.name != OUTPUT_NAME:
            raise ModelError(f"{path}: names {i.name!r} -> {o.name!r}, expected obs -> velocity")
        if len(i.shape) != 2 or i.shape[1] != meta.layout.dim:
            raise ModelError(
                f"{path}: input shape {i.shape}, layout {meta.layout.version} needs "
                f"[N, {meta.layout.dim}]"
            )
        if len(o.shape) != 2 or o.shape[1] != 2:
            raise ModelError(f"{path}: output shape {o.shape}, expected [N, 2]")

    # -- Controller ------------------------------------------------------------------------
    def reset(self) -> None:
        self.builder.reset()
        self._tick, self._pending = 0, None
        self._last = HorizontalVelocity(0.0, 0.0)

    def act(self, detection: Detection | None, height_m: float | None) -> HorizontalVelocity:
        if self.residual:
            raise ModelError(
                f"{self.path.name}: a v3 model is a residual on the tracking controller; "
                "fly it with flightapp.policy.residual.ResidualTracker"
            )
        if detection is not None:
            self._pending = detection
        due = self._tick % self.decimation == 0
        self._tick += 1
        if not due:
            return self._last
        detection, self._pending = self._pending, None
        self._last = self._decide(detection, height_m)
        return self._last

    def _decide(self, detection: Detection | None, height_m: float | None) -> HorizontalVelocity:
        obs = self.builder.observe(detection, height_m)
        if obs is None:  # lost: stop (the mission decides what comes next)
            self.builder.record_action(np.zeros(2))
            return HorizontalVelocity(0.0, 0.0)
        if not self.builder.fresh:  # a dropout: hold the last command
            return self.scaling.to_velocity(self.builder.held_action())
        v = self.predict(obs[None, :])[0]
        velocity = HorizontalVelocity(float(v[0]), float(v[1]))
        self.builder.record_action(self.scaling.to_command(velocity))
        return velocity

    def predict(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """Velocities (m/s) for a batch of observations, shape (N, dim) -> (N, 2), checked."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.meta.layout.dim:
            raise ValueError(f"observation shape {obs.shape}, expected (N, {self.meta.layout.dim})")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation is not finite")
        out = self.session.run(None, {INPUT_NAME: obs})[0]
        v = np.asarray(out, dtype=np.float32)
        limit = self.scaling.max_speed_m_s * (1 + 1e-5)
        if v.shape != (obs.shape[0], 2) or not np.all(np.isfinite(v)) or np.any(np.abs(v) > limit):
            raise ModelOutputError(
                f"{self.path.name}: output {v.reshape(-1)[:4]}… of shape {v.shape} is not a "
                f"finite velocity within ±{self.scaling.max_speed_m_s} m/s"
            )
        return v
