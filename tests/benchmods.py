"""The benchmark scripts' modules (``benchmarks/*.py``, not a package) for tests that use their
scene generators and labels."""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import replace
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from sitl_stub.render_appearance import sample_appearance

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def bench_module(name: str) -> ModuleType:
    """``benchmarks/<name>.py``, loaded once per process (kept in ``sys.modules``, so that the
    benchmarks' own ``from detector_dataset import ...`` find the same module)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def boat_free_scenes(ds: ModuleType, base_seed: int, n: int) -> list[Any]:
    """``n`` boat-free scenes from ``detector_dataset`` (``ds``) with randomised water (colour,
    brightness, exposure, sea state 0-5, glitter, whitecaps) and no distractors."""
    rng = np.random.default_rng(base_seed)
    scenes = []
    for k in range(n):
        look = sample_appearance(
            base_seed + k, shoreline=False, dock=False, buoys=0, second_boat=False
        )
        scene = ds.random_scene(rng, base_seed + k, boat=False)
        scenes.append(replace(scene, appearance=look, sea_state=int(rng.integers(0, 6))))
    return scenes
