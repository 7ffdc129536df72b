"""The residual actor on the tracking controller: observation v3, the tracker, the environment."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightapp.estimation.measurement import CameraGeometry
from flightapp.estimation.pose_buffer import PoseSample
from flightapp.estimation.target_filter import TargetEstimate
from flightapp.policy.env import EnvConfig, LandingEnv
from flightapp.policy.evaluation import TrackAgent, placements, run_attempt, scenario_env
from flightapp.policy.observation import (
    LAYOUTS,
    POS_SCALE_M,
    VEL_SCALE_M_S,
    estimate_observation,
)
from flightapp.policy.residual import ResidualTracker, recorded_floor_m, recorded_gains
from flightapp.policy.residual_env import ResidualLandingEnv
from flightapp.policy.residual_eval import ResidualAgent, evaluation_env
from flightapp.policy.track import TargetTracker, TrackGains
from flightapp.vision.detection import Detection

V3 = LAYOUTS["v3"].fields
CAMERA = CameraGeometry(640, 480, 90.0)


def field(obs: np.ndarray, name: str) -> float:
    return float(obs[V3.index(name)])


def estimate(
    north: float, east: float, vn: float, ve: float, *, lost: bool = False, t: float = 0.0
) -> TargetEstimate:
    cov = tuple(tuple(0.04 if i == j else 0.0 for j in range(4)) for i in range(4))
    return TargetEstimate(t, north, east, vn, ve, cov, 0.0, None, None, 0, lost)


def pose(yaw_deg: float, vn: float = 0.0, ve: float = 0.0, t: float = 0.0) -> PoseSample:
    return PoseSample(t, 0.0, 0.0, -10.0, vn, ve, 0.0, 0.0, 0.0, yaw_deg)


def test_v3_is_in_the_level_body_frame_so_the_heading_does_not_matter() -> None:
    est = estimate(2.0, 0.0, 1.0, 0.0)  # deck 2 m north, moving north at 1 m/s
    north = estimate_observation(est, pose(0.0), 5.0, np.zeros(2))
    east = estimate_observation(est, pose(90.0), 5.0, np.zeros(2))
    assert field(north, "rel_fwd_n") == pytest.approx(2.0 / POS_SCALE_M)
    assert field(north, "rel_right_n") == pytest.approx(0.0, abs=1e-6)
    # Facing east, the deck to the north is on the left.
    assert field(east, "rel_fwd_n") == pytest.approx(0.0, abs=1e-6)
    assert field(east, "rel_right_n") == pytest.approx(-2.0 / POS_SCALE_M)
    assert field(east, "deck_vright_n") == pytest.approx(-1.0 / VEL_SCALE_M_S)
    assert field(north, "tracking") == 1.0
    assert field(north, "height_n") == pytest.approx(0.5)
    assert field(north, "sigma_n") == pytest.approx(0.2)


def test_v3_predicts_the_estimate_to_the_pose_time_and_subtracts_the_vehicle_velocity() -> None:
    est = estimate(0.0, 0.0, 2.0, 0.0, t=1.0)
    obs = estimate_observation(est, pose(0.0, vn=0.5, t=1.5), 5.0, np.array([0.3, -2.0]))
    assert field(obs, "rel_fwd_n") == pytest.approx(1.0 / POS_SCALE_M)  # 2 m/s for 0.5 s
    assert field(obs, "rel_vfwd_n") == pytest.approx(1.5 / VEL_SCALE_M_S)
    assert (field(obs, "last_forward"), field(obs, "last_right")) == (pytest.approx(0.3), -1.0)


def test_v3_without_a_usable_estimate_says_so_and_carries_nothing_else() -> None:
    for est in (None, estimate(3.0, 3.0, 1.0, 1.0, lost=True)):
        obs = estimate_observation(est, pose(0.0), 4.0, np.zeros(2))
        assert field(obs, "tracking") == 0.0
        assert field(obs, "height_n") == pytest.approx(0.4)
        assert np.count_nonzero(obs) == 1


def test_v3_is_clipped_to_its_bounds() -> None:
    obs = estimate_observation(estimate(500.0, -500.0, 50.0, 0.0), pose(0.0), 500.0, np.zeros(2))
    lo, hi = LAYOUTS["v3"].bounds(640, 480)
    assert np.all(obs >= lo) and np.all(obs <= hi)
    assert field(obs, "rel_fwd_n") == 3.0 and field(obs, "rel_right_n") == -3.0


def fed(tracker: TargetTracker) -> TargetTracker:
    """Poses for 1 s at 20 Hz (facing east), and detections of a deck right of the centre."""
    for k in range(21):
        t = 0.05 * k
        tracker.on_pose(PoseSample(t, 0.0, 0.0, -10.8, 0.0, 0.0, 0.0, 0.0, 0.0, 90.0))
        if k % 2 == 0:
            tracker.on_detection(Detection(80.0, 20.0, 0.0, 1.0, 640, 480), t, 10.0)
    return tracker


def test_with_no_policy_the_residual_tracker_is_the_tracker() -> None:
    gains = TrackGains()
    plain = fed(TargetTracker(CAMERA, gains)).command(1.0, 10.0)
    residual = fed(ResidualTracker(CAMERA, None, 1.0, gains)).command(1.0, 10.0)
    assert residual == plain
    assert plain.tracking


def test_the_residual_is_added_in_the_body_frame_and_the_speed_limit_still_holds() -> None:
    gains = TrackGains(max_speed_m_s=5.0)
    plain = fed(TargetTracker(CAMERA, gains)).command(1.0, 10.0)
    forward = fed(ResidualTracker(CAMERA, lambda o: np.array([0.5, 0.0]), 1.0, gains))
    cmd = forward.command(1.0, 10.0)
    # Facing east: forward is +east.
    assert cmd.east_m_s == pytest.approx(plain.east_m_s + 0.5)
    assert cmd.north_m_s == pytest.approx(plain.north_m_s)
    assert cmd.down_m_s == plain.down_m_s
    assert forward.last_action.tolist() == pytest.approx([0.5, 0.0])
    fast = fed(ResidualTracker(CAMERA, lambda o: np.array([5.0, 5.0]), 5.0, gains))
    c = fast.command(1.0, 10.0)
    assert math.hypot(c.north_m_s, c.east_m_s) == pytest.approx(5.0)
    assert c.saturated


def test_without_an_estimate_no_residual_is_flown() -> None:
    tracker = ResidualTracker(CAMERA, lambda o: np.array([1.0, 1.0]), 1.0)
    tracker.on_pose(PoseSample(0.0, 0.0, 0.0, -10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    cmd = tracker.command(0.0, 10.0)
    assert (cmd.north_m_s, cmd.east_m_s, cmd.tracking) == (0.0, 0.0, False)
    assert tracker.last_action.tolist() == [0.0, 0.0]


def test_below_its_floor_the_residual_tracker_flies_tracks_own_command() -> None:
    gains = TrackGains(max_speed_m_s=5.0)
    push = lambda o: np.array([0.5, 0.0])  # noqa: E731 - a constant policy
    cases = ((10.0, 1.5, True), (1.2, 1.5, False), (1.2, 0.0, True), (-0.2, 0.0, True))
    for height, floor, pushed in cases:  # below 0: a heaving deck, no floor
        plain = fed(TargetTracker(CAMERA, gains)).command(1.0, height)
        tracker = fed(ResidualTracker(CAMERA, push, 1.0, gains, residual_above_m=floor))
        cmd = tracker.command(1.0, height)
        assert plain.tracking
        assert cmd.east_m_s == pytest.approx(plain.east_m_s + (0.5 if pushed else 0.0))
        assert tracker.last_residual_m_s == pytest.approx((0.0, 0.5) if pushed else (0.0, 0.0))
    # with a floor, an unknown height (no rangefinder, no deck height) flies track's own
    plain = fed(TargetTracker(CAMERA, gains)).command(1.0)
    blind = fed(ResidualTracker(CAMERA, push, 1.0, gains, residual_above_m=1.5))
    assert blind.command(1.0) == plain and blind.last_residual_m_s == (0.0, 0.0)
    with pytest.raises(ValueError, match="residual_above_m"):
        ResidualTracker(CAMERA, push, 1.0, gains, residual_above_m=-1.0)


def test_a_non_finite_residual_is_refused() -> None:
    tracker = fed(ResidualTracker(CAMERA, lambda o: np.array([math.nan, 0.0]), 1.0))
    with pytest.raises(ValueError, match="not finite"):
        tracker.command(1.0, 10.0)


def residual_config(speed: float = 1.0) -> EnvConfig:
    base = scenario_env(EnvConfig(max_steps=800), "boat 1 m/s", "fast", max_steps=800)
    return dataclasses.replace(base, layout="v3", boat_speed_m_s=(speed, speed))


def test_the_environment_with_zero_residual_flies_exactly_the_tracking_controller() -> None:
    cfg = residual_config()
    placement = placements(cfg, 1, seed=5)[0]
    env = ResidualLandingEnv(cfg)
    obs, _ = env.reset(seed=3, options={"placement": placement})
    assert env.observation_space.contains(obs)
    steps, done = 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        done, steps = terminated or truncated, steps + 1
    flat = evaluation_env(cfg)
    track = run_attempt(LandingEnv(flat), TrackAgent(flat), placement, seed=3)
    assert info["outcome"] == track["outcome"]
    assert info["t_s"] == pytest.approx(track["t_s"], abs=0.006)  # rounded there
    assert reward == pytest.approx(250.0 - 0.01) if info["is_success"] else reward < 0


def test_the_agent_with_no_actor_lands_as_the_tracker_does() -> None:
    cfg = evaluation_env(residual_config())
    p = placements(cfg, 1, seed=9)[0]
    a = run_attempt(LandingEnv(cfg), ResidualAgent(cfg, None), p, seed=1)
    b = run_attempt(LandingEnv(cfg), TrackAgent(cfg), p, seed=1)
    assert a == b


def test_the_environment_refuses_a_detection_layout() -> None:
    with pytest.raises(ValueError, match="builds v3"):
        ResidualLandingEnv(EnvConfig(layout="v1"))
    with pytest.raises(ValueError, match="reward"):
        ResidualLandingEnv(residual_config(), reward="made-up")


@pytest.fixture(scope="module")
def residual_model(tmp_path_factory: pytest.TempPathFactory):
    """An untrained residual (TD3, small network), exported with its metadata."""
    pytest.importorskip("torch")
    from flightapp.policy.export import export_model
    from flightapp.policy.train import make_model
    from flightapp.policy.train_config import TrainConfig

    cfg = TrainConfig(
        algo="td3", residual=True, env=residual_config(), hidden=(16, 16), residual_above_m=1.25
    )
    model = make_model(cfg, ResidualLandingEnv(cfg.env))
    path = tmp_path_factory.mktemp("residual") / "actor.onnx"
    return export_model(model, cfg, path, train_s=0.0, timesteps=0), cfg


def test_an_exported_residual_loads_as_one_and_the_app_flies_it_on_the_tracker(
    residual_model,
) -> None:
    from flightapp.config import load_config
    from flightapp.controllers import make_controller
    from flightapp.errors import ModelError
    from flightapp.policy.actor import OnnxActor

    path, cfg = residual_model
    actor = OnnxActor.load(path, control_period_s=cfg.env.control_period_s)
    assert actor.residual and actor.name.startswith("td3-residual v3")
    assert actor.meta.raw["residual"]["on"] == "track"
    with pytest.raises(ModelError, match="residual on the tracking controller"):
        actor.act(None, 5.0)
    app = load_config(None, {"controller.kind": "actor", "controller.model": str(path)})
    flown = make_controller(app)
    assert isinstance(flown, ResidualTracker)
    assert flown.residual_scale_m_s == cfg.env.max_speed_m_s
    assert flown.controller.gains.descent_m_s == app.mission.descent_rate_m_s
    assert flown.policy_actor is not None
    # the floor it was trained with goes with the model, into flight and evaluation
    assert actor.meta.raw["residual"]["above_m"] == 1.25 and flown.residual_above_m == 1.25
    evaluated = ResidualAgent(evaluation_env(cfg.env), actor)
    assert evaluated.tracker.residual_above_m == 1.25
    older = {k: v for k, v in actor.meta.raw["residual"].items() if k != "above_m"}
    assert recorded_floor_m({"residual": older}) == 0.0  # exported before the floor existed


def test_evaluate_flies_a_residual_model_next_to_track(residual_model, tmp_path) -> None:
    import json

    from flightapp.policy.cli import main

    path, _ = residual_model
    out = tmp_path / "eval.json"
    code = main(
        [
            *("evaluate", "--mode", "fast", "--tests", "2", "--attempts", "1"),
            *("--scenario", "paper", "--controller", "all", "--model", str(path)),
            *("--out", str(out)),
        ]
    )
    assert code == 0
    results = json.loads(out.read_text())["results"]
    assert set(results) == {"paper / actor", "paper / p-controller", "paper / track"}
    assert all(len(r["tests"]) == 2 for r in results.values())


def test_a_random_descent_rate_is_the_tracking_laws_too() -> None:
    cfg = dataclasses.replace(residual_config(0.0), descent_range_m_s=(0.9, 1.0))
    env = ResidualLandingEnv(cfg)
    env.reset(seed=4)
    rate = env.inner.descent_m_s
    assert 0.9 <= rate <= 1.0
    assert env.tracker.controller.gains.descent_m_s == rate
    sinks = []
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        if terminated or truncated:
            break
        if info["height_m"] > 3.0 and info["track_command"].down_m_s > 0:
            sinks.append(info["pose"].vd_m_s)
    # Above the final approach, in the cone, the vehicle sinks at the episode's rate (0.3 before).
    assert len(sinks) > 20 and np.median(sinks) == pytest.approx(rate, abs=0.05)


def test_the_precise_reward_takes_the_touchdown_error_off_the_landing() -> None:
    from flightapp.policy.residual_env import LANDING_REWARD, PRECISION_WEIGHT

    cfg = residual_config(0.0)
    placement = placements(cfg, 1, seed=5)[0]
    finals = {}
    for kind in ("residual", "precise"):
        env = ResidualLandingEnv(cfg, reward=kind)
        env.reset(seed=3, options={"placement": placement})
        done = False
        while not done:
            _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
            done = terminated or truncated
        assert info["is_success"]
        finals[kind] = (reward, info["touchdown_error_m"])
    (plain, err), (precise, err2) = finals["residual"], finals["precise"]
    assert err == err2 and plain == pytest.approx(LANDING_REWARD - 0.01)
    assert precise == pytest.approx(plain - PRECISION_WEIGHT * err) and err > 0


def test_the_action_weight_is_the_cost_of_the_residual_flown_per_step() -> None:
    """The same episode, a constant residual, under two weights: each step's reward differs by
    the weight times |a|^2 of the residual the tracker flew."""
    from flightapp.policy.train_config import TrainConfig

    cfg = residual_config(0.0)
    placement = placements(cfg, 1, seed=5)[0]
    action = np.array([0.5, -0.25], np.float32)
    rewards, flown = {}, []
    for weight in (0.0, 2.0):
        env = ResidualLandingEnv(cfg, reward="residual", action_weight=weight)
        env.reset(seed=3, options={"placement": placement})
        rewards[weight] = []
        for _ in range(40):
            _, reward, terminated, truncated, _ = env.step(action)
            rewards[weight].append(reward)
            if weight:
                flown.append(float(env.tracker.last_action @ env.tracker.last_action))
            if terminated or truncated:
                break
    assert len(rewards[0.0]) == len(rewards[2.0]) == 40
    assert max(flown) == pytest.approx(0.3125)  # 0.5^2 + 0.25^2, once the residual flies
    diff = np.subtract(rewards[0.0], rewards[2.0])
    assert diff == pytest.approx(2.0 * np.asarray(flown))
    for bad in (-1.0, float("inf"), True, "0.3"):
        with pytest.raises(ValueError, match="action_weight"):
            ResidualLandingEnv(cfg, action_weight=bad)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="residual_action_weight"):
            TrainConfig(residual=True, env=cfg, residual_action_weight=bad)  # type: ignore[arg-type]


def test_a_residual_training_config_needs_the_v3_layout() -> None:
    from flightapp.policy.train_config import TrainConfig

    with pytest.raises(ValueError, match="needs v3"):
        TrainConfig(residual=True)
    with pytest.raises(ValueError, match="set residual: true"):
        TrainConfig(env=residual_config())
    with pytest.raises(ValueError, match="residual_reward: 'shaped'"):
        TrainConfig(residual=True, env=residual_config(), residual_reward="shaped")


def test_residual_demonstrations_are_track_with_noise_and_cloning_starts_at_zero() -> None:
    torch = pytest.importorskip("torch")
    from flightapp.policy import train_demos
    from flightapp.policy.train import make_model
    from flightapp.policy.train_config import TrainConfig

    cfg = TrainConfig(
        algo="td3", residual=True, env=residual_config(), hidden=(16, 16), demo_steps=200
    )
    env = ResidualLandingEnv(cfg.env)
    env.reset(seed=0)
    model = make_model(cfg, env)
    obs, clean = train_demos.collect(model, env, cfg)
    assert len(obs) >= 200 and model.replay_buffer.size() == len(obs)
    assert not clean.any(), "the demonstrator is track: residual 0"
    stored = model.replay_buffer.actions[: len(obs)].reshape(-1, 2)
    assert np.abs(stored).max() > 0.01, "the applied (noisy) actions are what is stored"
    train_demos.clone(model, obs, clean, steps=300, seed=0)
    with torch.no_grad():
        out = model.actor(torch.from_numpy(obs[:50]))
    assert float(out.abs().max()) < 0.05


def test_a_model_flies_the_law_it_was_trained_on_not_todays_defaults() -> None:
    """Gains a model's metadata does not name existed after it was trained: they take the
    value that means "not there" (0), not today's defaults; named ones are kept."""
    old = recorded_gains({"residual": {"gains": {"kp_per_s": 1.0, "descent_m_s": 0.3}}})
    for name in ("final_descent_m_s", "restart_above_m", "velocity_above_m", "turn_window_s"):
        assert getattr(old, name) == 0.0, name
    named = recorded_gains(
        {"residual": {"gains": {"kp_per_s": 1.5, "velocity_above_m": 3.0, "turn_window_s": 3.0}}}
    )
    assert (named.kp_per_s, named.velocity_above_m, named.turn_window_s) == (1.5, 3.0, 3.0)


def test_export_takes_the_runs_overrides_so_the_floor_reaches_the_metadata(tmp_path) -> None:
    pytest.importorskip("torch")
    import argparse
    import json
    from pathlib import Path

    from flightapp.policy import cli
    from flightapp.policy.train import make_model
    from flightapp.policy.train_config import load_train_config

    root = Path(__file__).resolve().parents[1]
    config = root / "configs" / "train_residual_dr.yaml"
    sets = {"algo": "td3", "hidden": [16, 16], "residual_above_m": 1.5}
    cfg = load_train_config(config, sets)
    make_model(cfg, ResidualLandingEnv(cfg.env)).save(tmp_path / "ck.zip")
    parser = argparse.ArgumentParser()
    cli.add_parsers(parser.add_subparsers(dest="command"))
    out = tmp_path / "actor.onnx"
    args = parser.parse_args(
        ["export", str(tmp_path / "ck.zip"), "--config", str(config), "--out", str(out)]
        + [a for k, v in sets.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    )
    assert cli.run(args) == cli.EXIT_OK
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["residual"]["above_m"] == 1.5 and meta["training"]["algo"] == "td3"
    # a checkpoint exported after its run cannot know which error model it learned on
    assert meta["training"]["error_model_sha256"] is None
