"""Export and the ONNX runtime: parity with torch, metadata, and refusing bad models."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightapp.errors import ModelError
from flightapp.policy.actor import ModelOutputError, OnnxActor, metadata_path, sha256_of
from flightapp.policy.env import EnvConfig
from flightapp.policy.observation import get_layout
from flightapp.vision.detection import Detection

torch = pytest.importorskip("torch")
from flightapp.policy.export import (  # noqa: E402
    build_metadata,
    export_onnx,
    parity_max_abs_diff,
    scaled_actor,
    write_metadata,
)
from flightapp.policy.train import make_model  # noqa: E402
from flightapp.policy.train_config import TrainConfig  # noqa: E402

ENV = EnvConfig(max_speed_m_s=2.0)


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, torch.nn.Module]:
    """An untrained (random-weight) DDPG actor with the paper's network, exported."""
    from flightapp.policy.env import LandingEnv

    cfg = TrainConfig(env=ENV, learning_starts=10)
    model = make_model(cfg, LandingEnv(ENV))
    module = scaled_actor(model, ENV)
    path = tmp_path_factory.mktemp("model") / "actor.onnx"
    export_onnx(module, 4, path)
    write_metadata(path, build_metadata(ENV, path, {"config": cfg.to_dict()}, {}))
    return path, module


def copy_model(src: Path, dst_dir: Path) -> Path:
    dst = dst_dir / "actor.onnx"
    shutil.copy(src, dst)
    shutil.copy(metadata_path(src), metadata_path(dst))
    return dst


def edit_metadata(path: Path, **changes: object) -> None:
    meta = json.loads(metadata_path(path).read_text())
    for dotted, value in changes.items():
        node = meta
        *parents, leaf = dotted.split("__")
        for p in parents:
            node = node[p]
        node[leaf] = value
    metadata_path(path).write_text(json.dumps(meta))


def test_the_actor_has_the_papers_network_of_about_60k_parameters(exported: tuple) -> None:
    _, module = exported
    sizes = [m.out_features for m in module.modules() if isinstance(m, torch.nn.Linear)]
    assert sizes == [300, 200, 2]
    assert 55_000 < sum(p.numel() for p in module.parameters()) < 65_000


def test_torch_and_onnxruntime_agree_on_10000_random_observations(exported: tuple) -> None:
    path, module = exported
    low, high = get_layout("v1").bounds(640, 480)
    assert parity_max_abs_diff(module, path, low * 1.5, high * 1.5, 10_000, seed=0) < 1e-5


def test_an_incremental_actor_exports_its_rate_limit_and_matches_torch(tmp_path: Path) -> None:
    from flightapp.policy.env import LandingEnv

    env = dataclasses.replace(ENV, max_delta=0.1)
    model = make_model(TrainConfig(env=env), LandingEnv(env))
    module = scaled_actor(model, env)
    path = tmp_path / "actor.onnx"
    export_onnx(module, 4, path)
    write_metadata(path, build_metadata(env, path, {}, {}))
    low, high = get_layout("v1").bounds(640, 480)
    assert parity_max_abs_diff(module, path, low, high, 10_000, seed=1) < 1e-5
    actor = OnnxActor.load(path)
    last = np.array([[0.0, 0.0, 0.5, -0.2]], np.float32)
    v = actor.predict(last)[0] / 2.0  # back to a normalised command
    assert np.all(np.abs(v - last[0, 2:4]) <= 0.1 + 1e-6), "at most max_delta from the last"


def test_the_runtime_outputs_metres_per_second_within_the_scale(exported: tuple) -> None:
    path, module = exported
    actor = OnnxActor.load(path, image_size=(640, 480), hfov_deg=90.0, control_period_s=0.05)
    obs = np.random.default_rng(1).uniform(-1, 1, (64, 4)).astype(np.float32)
    v = actor.predict(obs)
    with torch.no_grad():
        np.testing.assert_allclose(v, module(torch.from_numpy(obs)).numpy(), atol=1e-5)
    assert np.all(np.abs(v) <= 2.0)
    cmd = actor.act(Detection(50.0, -20.0, 1.0, 1.0, 640, 480), 8.0)
    np.testing.assert_allclose(
        actor.builder.last_action, np.array([cmd.forward_m_s, cmd.right_m_s]) / 2.0, atol=1e-6
    )


def test_a_lost_boat_gives_a_stop(exported: tuple) -> None:
    actor = OnnxActor.load(exported[0])
    v = actor.act(None, 5.0)
    assert (v.forward_m_s, v.right_m_s) == (0.0, 0.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"observation__version": "v7"}, "unknown observation layout 'v7'"),
        ({"observation__fields": ["dx", "dy", "a", "b"]}, "this runtime builds"),
        ({"format": "other/2"}, "metadata format"),
        ({"sha256": "0" * 64}, "does not match its metadata"),
        ({"image__width_px": "wide"}, "metadata is incomplete or invalid"),
    ],
)
def test_a_model_whose_metadata_does_not_match_is_refused(
    exported: tuple, tmp_path: Path, change: dict[str, object], message: str
) -> None:
    path = copy_model(exported[0], tmp_path)
    edit_metadata(path, **change)
    with pytest.raises(ModelError, match=message):
        OnnxActor.load(path)


def test_a_corrupt_model_file_is_refused_by_its_checksum(exported: tuple, tmp_path: Path) -> None:
    path = copy_model(exported[0], tmp_path)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="corrupt"):
        OnnxActor.load(path)


def test_a_truncated_model_that_onnxruntime_cannot_read_is_refused(
    exported: tuple, tmp_path: Path
) -> None:
    path = copy_model(exported[0], tmp_path)
    path.write_bytes(path.read_bytes()[:200])
    edit_metadata(path, sha256=sha256_of(path))
    with pytest.raises(ModelError, match="onnxruntime cannot load"):
        OnnxActor.load(path)


def test_missing_files_are_refused(exported: tuple, tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="model file missing"):
        OnnxActor.load(tmp_path / "nothing.onnx")
    path = copy_model(exported[0], tmp_path)
    metadata_path(path).unlink()
    with pytest.raises(ModelError, match=r"actor\.json"):
        OnnxActor.load(path)


def test_a_model_for_another_camera_or_rate_is_refused(exported: tuple) -> None:
    path = exported[0]
    with pytest.raises(ModelError, match="640x480 images, camera gives 1280x720"):
        OnnxActor.load(path, image_size=(1280, 720))
    with pytest.raises(ModelError, match=r"90\.0° camera"):
        OnnxActor.load(path, hfov_deg=60.0)
    with pytest.raises(ModelError, match="control period"):
        OnnxActor.load(path, control_period_s=0.1)
    with pytest.raises(ModelError, match="control period"):
        OnnxActor.load(path, control_period_s=0.03)


def test_a_model_trained_at_twice_the_loop_period_decides_every_other_tick(
    exported: tuple, tmp_path: Path
) -> None:
    path = copy_model(exported[0], tmp_path)
    edit_metadata(path, control_period_s=0.1)
    actor = OnnxActor.load(path, control_period_s=0.05)
    plain = OnnxActor.load(path, control_period_s=0.1)
    assert (actor.decimation, plain.decimation) == (2, 1)
    seen = [Detection(40.0 * k - 100, 30.0 - 10 * k, 1.0, 1.0, 640, 480) for k in range(6)]
    # Decisions on ticks 0, 2, 4; a detection arriving on an odd tick is used on the next one.
    ticks = [seen[0], seen[1], None, seen[3], None, None]
    flown = [actor.act(d, 6.0) for d in ticks]
    expected = [plain.act(d, 6.0) for d in (seen[0], seen[1], seen[3])]
    assert flown[0] == flown[1] == expected[0]
    assert flown[2] == flown[3] == expected[1]
    assert flown[4] == flown[5] == expected[2]
    assert expected[0] != expected[1]
    actor.reset()
    assert actor.act(None, 6.0) == plain.__class__.load(path).act(None, 6.0)


def test_a_layout_whose_shape_differs_from_the_graph_is_refused(
    exported: tuple, tmp_path: Path
) -> None:
    path = copy_model(exported[0], tmp_path)
    edit_metadata(
        path, observation__version="v2", observation__fields=list(get_layout("v2").fields)
    )
    with pytest.raises(ModelError, match=r"input shape .* needs \[N, 5\]"):
        OnnxActor.load(path)


def test_a_model_that_outputs_nan_is_caught_at_run_time(exported: tuple, tmp_path: Path) -> None:
    _, module = exported
    import copy

    bad = copy.deepcopy(module)
    with torch.no_grad():
        next(bad.parameters()).fill_(float("nan"))
    path = tmp_path / "actor.onnx"
    export_onnx(bad, 4, path)
    write_metadata(path, build_metadata(ENV, path, {}, {}))
    actor = OnnxActor.load(path)
    with pytest.raises(ModelOutputError, match="not a finite velocity"):
        actor.act(Detection(10.0, 10.0, 1.0, 1.0, 640, 480), 5.0)


def test_the_runtime_modules_do_not_import_torch() -> None:
    code = (
        "import sys\n"
        "import flightapp.policy.observation, flightapp.policy.actor, flightapp.policy.baseline\n"
        "import flightapp.policy.interface, flightapp.policy.reward, flightapp.policy.cli\n"
        "import flightapp.policy.residual, flightapp.controllers, flightapp.app\n"
        "bad = [m for m in ('torch', 'gymnasium', 'stable_baselines3') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
