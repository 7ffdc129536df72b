"""Actor inference time: the shipped ONNX actor on onnxruntime vs the same network in torch eager.

Both single-threaded, one observation per call (what the 20 Hz control loop does), in the same
run. The torch network is rebuilt from the ONNX file's weights, so both compute the same function
(checked before timing). Prints a table (median and p99, microseconds).

    .venv/bin/python benchmarks/bench_actor.py [--model models/actor.onnx] [--n 20000]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


def timings_us(fn: Callable[[], object], n: int, warmup: int = 500) -> np.ndarray:
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out


def torch_from_onnx(path: Path) -> object:
    """The MLP (Gemm/MatMul+Add, Relu, Tanh, Mul by the scale) as a torch module."""
    import onnx
    import torch
    from onnx import numpy_helper

    model = onnx.load(str(path))
    weights = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    layers: list[torch.nn.Module] = []
    scale = 1.0
    for node in model.graph.node:
        if node.op_type == "Gemm":
            w, b = weights[node.input[1]], weights[node.input[2]]
            trans_b = any(a.name == "transB" and a.i == 1 for a in node.attribute)
            w = w if trans_b else w.T
            lin = torch.nn.Linear(w.shape[1], w.shape[0])
            lin.weight.data = torch.from_numpy(w.copy())
            lin.bias.data = torch.from_numpy(b.copy())
            layers.append(lin)
        elif node.op_type == "Relu":
            layers.append(torch.nn.ReLU())
        elif node.op_type == "Tanh":
            layers.append(torch.nn.Tanh())
        elif node.op_type == "Mul":
            scale = float(next(weights[i] for i in node.input if i in weights))
        else:
            raise SystemExit(f"unexpected ONNX op {node.op_type}: update this benchmark")

    class Scaled(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = torch.nn.Sequential(*layers)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.net(x) * scale

    return Scaled().eval()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=Path("models/actor.onnx"))
    ap.add_argument("--n", type=int, default=20_000)
    args = ap.parse_args()

    import torch

    from flightapp.policy.actor import OnnxActor
    from flightapp.vision.detection import Detection

    torch.set_num_threads(1)
    actor = OnnxActor.load(args.model)
    dim = actor.meta.layout.dim
    obs = np.random.default_rng(0).uniform(-0.5, 0.5, (1, dim)).astype(np.float32)
    net = torch_from_onnx(args.model)
    x = torch.from_numpy(obs)
    with torch.no_grad():
        diff = float(np.abs(net(x).numpy() - actor.predict(obs)).max())  # type: ignore[operator]
    assert diff < 1e-5, f"torch rebuild differs from the ONNX model by {diff}"
    session = actor.session
    detection = Detection(40.0, -25.0, 1000.0, 1.0, actor.meta.image_w_px, actor.meta.image_h_px)

    def torch_eager() -> object:
        with torch.no_grad():
            return net(x)  # type: ignore[operator]

    rows = {
        "onnxruntime session.run (bare)": lambda: session.run(None, {"obs": obs}),
        "OnnxActor.predict (checks)": lambda: actor.predict(obs),
        "OnnxActor.act (observation + checks)": lambda: actor.act(detection, 6.0),
        "torch eager, no_grad": torch_eager,
    }
    print(
        f"actor {args.model} ({actor.meta.sha256[:12]}), {args.n} calls each, 1 thread, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
        f"torch {torch.__version__}"
    )
    print("| path | median µs | p99 µs |\n|---|---:|---:|")
    for name, fn in rows.items():
        t = timings_us(fn, args.n)
        print(f"| {name} | {np.median(t):.1f} | {np.percentile(t, 99):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
