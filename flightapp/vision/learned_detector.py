"""The learned boat detector: a small convolutional network, trained on the stub's randomised
renders (``benchmarks/train_boatnet.py``), run by onnxruntime (no torch in flight).

The network sees the whole frame resized to ``INPUT_HW`` (area average; a frame of another aspect
is stretched to it) as BGR in 0..1 and gives, on a grid of one cell per ``STRIDE_PX`` full-frame
pixels at 640×480:

- ``heat``: the log-odds that the deck centre lies in the cell (a CenterNet-style heat map);
- ``offset``: where in the cell, 0..1 across and down;
- ``mask``: the log-odds that the cell is on the hull (only for the outline and the area).

The detection is the hottest cell if its probability is at least ``min_confidence``: the centre
is that cell plus its offset, the confidence the probability, the outline the hull mask's
connected region around it. A model is two files side by side, ``boatnet.onnx`` and
``boatnet.json`` (format, sha256, input size, grid, how it was trained); the packaged model is
``flightapp/vision/data/boatnet.onnx``. ``LearnedDetector.load`` refuses a model whose file does
not match its sha256 or whose graph does not match its metadata (``ModelError``).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

from flightapp.errors import ModelError
from flightapp.vision.detection import Detection
from flightapp.vision.detector import DetectorTrace
from flightapp.vision.stages import U8, checked_frame

__all__ = [
    "FORMAT",
    "INPUT_HW",
    "LEARNED_STAGES",
    "PACKAGED_MODEL",
    "STRIDE_PX",
    "LearnedDetector",
    "decode",
]

FORMAT = "flightapp-boatnet/1"
INPUT_HW = (120, 160)
"""The network's input, rows × columns."""
STRIDE_PX = 16
"""Full-frame pixels (at 640×480) per output cell: the grid is 30 × 40."""
PACKAGED_MODEL = Path(__file__).resolve().parent / "data" / "boatnet.onnx"
LEARNED_STAGES = ("resize", "network", "decode")


_SHARED: LearnedDetector | None = None


@dataclass(frozen=True)
class NetOutput:
    """The decoded answer on the grid (before the threshold)."""

    prob: float
    """Probability of the hottest cell."""
    u_px: float
    """Its centre, full-frame pixels."""
    v_px: float
    cell: tuple[int, int]
    """(row, column) of the hottest cell."""


def _sigmoid(x: np.ndarray | float) -> Any:
    return 1.0 / (1.0 + np.exp(-np.asarray(x, np.float64)))


def decode(heat: np.ndarray, offset: np.ndarray, frame_w: int, frame_h: int) -> NetOutput:
    """The hottest cell of ``heat`` (rows × cols, log-odds) with its ``offset`` (2 × rows × cols,
    0..1 after the sigmoid inside the graph), in pixels of a ``frame_w`` × ``frame_h`` frame."""
    rows, cols = heat.shape
    k = int(np.argmax(heat))
    r, c = divmod(k, cols)
    ox, oy = float(offset[0, r, c]), float(offset[1, r, c])
    return NetOutput(
        prob=float(_sigmoid(heat[r, c])),
        u_px=(c + ox) * frame_w / cols,
        v_px=(r + oy) * frame_h / rows,
        cell=(r, c),
    )


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class LearnedDetector:
    """``detect``, ``reset`` and ``last_trace`` like the other detectors. One frame at a time
    (``reset`` has nothing to forget). Not thread-safe."""

    def __init__(
        self, session: Any, meta: dict[str, Any], path: Path, min_confidence: float
    ) -> None:
        self.session = session
        self.meta = meta
        self.path = path
        self.min_confidence = min_confidence
        self._input = session.get_inputs()[0].name
        self.last_trace = DetectorTrace()
        self.last_output: NetOutput | None = None

    @classmethod
    def load(
        cls, path: Path | str | None = None, min_confidence: float | None = None
    ) -> LearnedDetector:
        """The model at ``path`` (default: the packaged one) and its ``.json`` beside it."""
        import onnxruntime as ort

        model = Path(path) if path is not None else PACKAGED_MODEL
        meta_path = model.with_suffix(".json")
        for p in (model, meta_path):
            if not p.is_file():
                raise ModelError(f"detector model: {p} not found")
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ModelError(f"detector model: {meta_path} is not valid JSON: {e}") from e
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ModelError(f"detector model: {meta_path} is not {FORMAT} metadata")
        if meta.get("sha256") != _sha256(model):
            raise ModelError(f"detector model: {model} does not match the sha256 in {meta_path}")
        if tuple(meta.get("input_hw", ())) != INPUT_HW or meta.get("stride_px") != STRIDE_PX:
            raise ModelError(
                f"detector model: {meta_path} is for input {meta.get('input_hw')} and stride "
                f"{meta.get('stride_px')}, this app runs {list(INPUT_HW)} and {STRIDE_PX}"
            )
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        try:
            session = ort.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise ModelError(f"detector model: onnxruntime cannot load {model}: {e}") from e
        names = [o.name for o in session.get_outputs()]
        if names != ["heat", "offset", "mask"]:
            raise ModelError(f"detector model: {model} gives {names}, not heat, offset, mask")
        threshold = meta.get("min_confidence") if min_confidence is None else min_confidence
        if not isinstance(threshold, int | float) or not 0.0 < float(threshold) < 1.0:
            raise ModelError(
                f"detector model: {meta_path}: min_confidence must be in (0, 1), got {threshold!r}"
            )
        detector = cls(session, meta, model, float(threshold))
        try:  # one frame now, so that a graph that does not fit fails here, not in the air
            heat, offset, mask = detector.infer(np.zeros((*INPUT_HW, 3), np.uint8))
        except Exception as e:  # onnxruntime raises its own exception types
            raise ModelError(f"detector model: {model} does not run on a frame: {e}") from e
        grid = tuple(meta.get("grid_hw", ()))
        shapes = (heat.shape, offset.shape, mask.shape)
        if shapes != (grid, (2, *grid), grid) or grid != (480 // STRIDE_PX, 640 // STRIDE_PX):
            raise ModelError(f"detector model: {model} gives {shapes}, not the grid {grid}")
        return detector

    @classmethod
    def shared(cls) -> LearnedDetector:
        """One loaded packaged model for the whole process (benchmarks make a detector per
        frame; the network keeps no state between frames)."""
        global _SHARED
        if _SHARED is None:
            _SHARED = cls.load()
        return _SHARED

    def reset(self) -> None:
        """Nothing to forget: the network sees one frame at a time."""

    def infer(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The network's raw outputs for one frame: heat (rows × cols), offset (2 × rows × cols)
        and mask (rows × cols). ``BadFrame`` for a non-image."""
        _, x = _network_input(_checked(image))
        heat, offset, mask = self.session.run(None, {self._input: x})
        return heat[0, 0], offset[0], mask[0, 0]

    def detect(self, image: np.ndarray) -> Detection | None:
        """The boat in ``image`` (H×W×3 BGR uint8; grey is repeated to three channels)."""
        tr = DetectorTrace()
        self.last_trace = tr
        clock = time.perf_counter
        t0 = clock()
        img = _checked(image)
        full_h, full_w = img.shape[:2]
        small, x = _network_input(img)
        t1 = clock()
        heat, offset, mask = self.session.run(None, {self._input: x})
        t2 = clock()
        out = decode(heat[0, 0], offset[0], full_w, full_h)
        self.last_output = out
        tr.scale = full_w / INPUT_HW[1]
        tr.grey = cast(U8, cv2.cvtColor(small, cv2.COLOR_BGR2GRAY))
        hull = (mask[0, 0] > 0).astype(np.uint8)
        tr.mask = hull * np.uint8(255)
        det = None
        if not np.isfinite([out.prob, out.u_px, out.v_px]).all():
            tr.reason = "the network gave a non-finite answer"
        elif out.prob < self.min_confidence:
            tr.reason = f"no boat (best cell {out.prob:.2f} < {self.min_confidence:.2f})"
        else:
            outline, area = _outline(hull, out.cell, full_w, full_h)
            tr.centre_work_px = (out.u_px * INPUT_HW[1] / full_w, out.v_px * INPUT_HW[0] / full_h)
            det = Detection(
                dx_px=out.u_px - full_w / 2,
                dy_px=out.v_px - full_h / 2,
                area_px=area,
                confidence=out.prob,
                image_w_px=full_w,
                image_h_px=full_h,
                outline_px=outline,
            )
        tr.times_s = dict(zip(LEARNED_STAGES, (t1 - t0, t2 - t1, clock() - t2), strict=True))
        return det


def _outline(
    hull: np.ndarray, cell: tuple[int, int], full_w: int, full_h: int
) -> tuple[np.ndarray, float]:
    """The hull mask's region that holds ``cell`` (or the cell itself), as a contour in
    full-frame pixels, and its area."""
    rows, cols = hull.shape
    sx, sy = full_w / cols, full_h / rows
    n, labels = cv2.connectedComponents(hull, connectivity=8)
    lab = labels[cell]
    if n > 1 and lab > 0:
        region = (labels == lab).astype(np.uint8)
    else:
        region = np.zeros_like(hull)
        region[cell] = 1
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    c = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    outline = np.round((c + 0.5) * (sx, sy)).astype(np.int32)
    return outline, float(region.sum()) * sx * sy


def _network_input(img: U8) -> tuple[U8, np.ndarray]:
    """The frame resized to ``INPUT_HW`` and as the network's input (1 × 3 × H × W, 0..1)."""
    h, w = INPUT_HW
    small = cast(U8, cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA))
    return small, (small.astype(np.float32) * (1.0 / 255.0)).transpose(2, 0, 1)[None]


def _checked(image: object) -> U8:
    """The frame as H×W×3 BGR (grey repeated, BGRA's alpha dropped); ``BadFrame`` otherwise."""
    img = checked_frame(image)
    if img.ndim == 2:
        return cast(U8, cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    if img.shape[2] == 4:
        return cast(U8, cv2.cvtColor(img, cv2.COLOR_BGRA2BGR))
    return img
