"""Train the landing actor with Stable-Baselines3 (DDPG as in the paper; TD3 and SAC to compare).

Reads top to bottom: seed everything, build the environment, build the algorithm with the paper's
settings (or the config's deviations), learn with a callback that logs every episode to CSV,
prints progress, switches from phase 1 (one boat position) to phase 2 (random positions) and
writes checkpoints; then export the actor to ONNX with its metadata, evaluate it briefly and draw
the paper's figures. Usage: ``flightapp train --config configs/train.yaml``.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

from flightapp.policy.env import LandingEnv
from flightapp.policy.train_config import TrainConfig

CSV_FIELDS = (
    "episode",
    "timestep",
    "phase",
    "reward",
    "length",
    "outcome",
    "success",
    "mean_speed_m_s",
    "wall_s",
)


def _with_actor_lr(cls: type[BaseAlgorithm]) -> type[BaseAlgorithm]:
    """SB3 uses one learning rate for actor and critic; the paper uses two (1e-4 and 1e-3)."""

    class SplitLR(cls):  # type: ignore[valid-type, misc]
        actor_lr: float = 1e-4
        actor_frozen: bool = False
        """Set while the critic warms up on demonstrations (train_demos.warm_up_critic)."""

        bc_lambda: float = 0.0

        def train(self, gradient_steps: int, batch_size: int = 100) -> None:
            if self.bc_lambda > 0:  # TD3+BC's actor loss (a deviation; see train_demos)
                from flightapp.policy.train_demos import train_with_bc

                train_with_bc(self, gradient_steps, batch_size)
            else:
                super().train(gradient_steps, batch_size)

        def _update_learning_rate(self, optimizers: Any) -> None:
            super()._update_learning_rate(optimizers)  # the critic's rate on every optimizer
            for group in self.actor.optimizer.param_groups:
                group["lr"] = 0.0 if self.actor_frozen else self.actor_lr

    SplitLR.__name__ = f"{cls.__name__}SplitLR"
    return SplitLR


def make_model(cfg: TrainConfig, env: LandingEnv) -> BaseAlgorithm:
    net = list(cfg.hidden)
    common: dict[str, Any] = {
        "learning_rate": cfg.critic_lr,
        "buffer_size": cfg.buffer_size,
        "learning_starts": cfg.learning_starts,
        "batch_size": cfg.batch_size,
        "tau": cfg.tau,
        "gamma": cfg.gamma,
        "train_freq": cfg.train_freq,
        "gradient_steps": cfg.gradient_steps,
        "policy_kwargs": {"net_arch": {"pi": net, "qf": net}},
        "seed": cfg.seed,
        "device": "cpu",
        "verbose": 0,
    }
    if cfg.algo in ("ddpg", "td3"):
        common["action_noise"] = OrnsteinUhlenbeckActionNoise(
            mean=np.zeros(2), sigma=cfg.ou_sigma * np.ones(2), theta=cfg.ou_theta, dt=cfg.ou_dt
        )
    algos: dict[str, type[BaseAlgorithm]] = {"ddpg": DDPG, "td3": TD3, "sac": SAC}
    algo = algos[cfg.algo]
    model = _with_actor_lr(algo)("MlpPolicy", env, **common)
    model.actor_lr = cfg.actor_lr  # type: ignore[attr-defined]
    if cfg.bc_lambda > 0 and cfg.algo == "sac":
        raise ValueError("TrainConfig.bc_lambda: only for ddpg and td3")
    model.bc_lambda = cfg.bc_lambda  # type: ignore[attr-defined]
    return model


class TrainingLog(BaseCallback):
    """Episode CSV, progress lines, the phase switch, checkpoints and the wall-time budget."""

    def __init__(self, cfg: TrainConfig, out: Path) -> None:
        super().__init__()
        self.cfg, self.out = cfg, out
        self.t0 = time.monotonic()
        self.episode, self.ep_reward, self.ep_len = 0, 0.0, 0
        self.recent: list[dict[str, Any]] = []
        self._file = (out / "episodes.csv").open("w", newline="")
        self._csv = csv.DictWriter(self._file, fieldnames=CSV_FIELDS)
        self._csv.writeheader()

    def _on_step(self) -> bool:
        reward = float(self.locals["rewards"][0])
        self.ep_reward += reward
        self.ep_len += 1
        if self.locals["dones"][0]:
            info = self.locals["infos"][0]
            row = {
                "episode": self.episode,
                "timestep": self.num_timesteps,
                "phase": self.training_env.get_attr("phase")[0],
                "reward": round(self.ep_reward, 3),
                "length": self.ep_len,
                "outcome": info.get("outcome") or "truncated",
                "success": int(bool(info.get("is_success"))),
                "mean_speed_m_s": round(float(info.get("mean_speed_m_s", 0.0)), 4),
                "wall_s": round(time.monotonic() - self.t0, 1),
            }
            self._csv.writerow(row)
            self._file.flush()
            self.recent = [*self.recent[-19:], row]
            self.logger.record(
                "flightapp/success_last20", np.mean([r["success"] for r in self.recent])
            )
            self.logger.record("flightapp/episode_reward", row["reward"])
            self.logger.record("flightapp/mean_speed_m_s", row["mean_speed_m_s"])
            self.logger.record("flightapp/episode_length", row["length"])
            self.episode, self.ep_reward, self.ep_len = self.episode + 1, 0.0, 0
        n = self.num_timesteps
        if n == self.cfg.phase1_steps:
            self.training_env.set_attr("phase", 2)
            print(f"[train] step {n}: phase 2 (random boat positions)", flush=True)
        if self.cfg.checkpoint_every and n % self.cfg.checkpoint_every == 0:
            self.model.save(self.out / "checkpoints" / f"step_{n}.zip")
        if n % 2000 == 0:
            self._progress(n)
        over = self.cfg.max_minutes > 0 and time.monotonic() - self.t0 > 60 * self.cfg.max_minutes
        if over:
            print(f"[train] wall-time budget of {self.cfg.max_minutes} min reached at step {n}")
        return not over

    def _progress(self, n: int) -> None:
        total, wall = self.cfg.total_timesteps, time.monotonic() - self.t0
        rate = n / max(wall, 1e-9)
        succ = np.mean([r["success"] for r in self.recent]) if self.recent else 0.0
        rew = np.mean([r["reward"] for r in self.recent]) if self.recent else 0.0
        bar = "#" * int(30 * n / total)
        print(
            f"[train] [{bar:<30}] {n}/{total} eps {self.episode} "
            f"success(last 20) {100 * succ:.0f}% reward {rew:.1f} "
            f"{rate:.0f} steps/s elapsed {wall / 60:.1f} min ETA {(total - n) / rate / 60:.1f} min",
            flush=True,
        )

    def _on_training_end(self) -> None:
        self._file.close()


def select_best(
    cfg: TrainConfig, out: Path, final: Path, error_model_sha256: str | None = None
) -> Path:
    """Model selection (a deviation: the paper keeps the last actor). Every checkpoint and the
    final actor fly the fast protocol (static and 1 m/s, ``cfg.eval_tests`` tests, 3 attempts,
    seeds disjoint from ``flightapp evaluate``'s); the best is copied to ``out/actor.onnx``."""
    import shutil

    from flightapp.policy.evaluation import quick_evaluation
    from flightapp.policy.export import export_checkpoint

    candidates = {"final": final}
    for ckpt in sorted((out / "checkpoints").glob("step_*.zip")):
        path = out / "candidates" / ckpt.stem / "actor.onnx"
        candidates[ckpt.stem] = export_checkpoint(ckpt, cfg, path, error_model_sha256)
    scores = {}
    for name, path in candidates.items():
        figures = quick_evaluation(path, cfg.env, cfg.eval_tests, seed=4242 + cfg.seed)
        scores[name] = sum(f["first_attempt_pct"] + f["success_pct"] for f in figures.values())
        print(f"[train] candidate {name}: {json.dumps(figures)}", flush=True)
    best = max(scores, key=lambda k: scores[k])
    print(f"[train] selected {best}", flush=True)
    if best != "final":
        for suffix in (".onnx", ".json"):
            shutil.copy(candidates[best].with_suffix(suffix), final.with_suffix(suffix))
    return final


def train(cfg: TrainConfig) -> dict[str, Any]:
    """Train, export and evaluate; returns a summary (also written to ``summary.json``)."""
    out = Path(cfg.out_dir)
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1))
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    from flightapp.policy.export import error_model_digest

    error_model_sha256 = error_model_digest()  # the file the environment is about to load
    env: Any
    if cfg.residual:
        from flightapp.policy.residual_env import ResidualLandingEnv

        env = ResidualLandingEnv(
            cfg.env,
            cfg.residual_reward,
            residual_above_m=cfg.residual_above_m,
            action_weight=cfg.residual_action_weight,
        )
    else:
        env = LandingEnv(cfg.env)
    env.phase = 1 if cfg.phase1_steps > 0 else 2
    env.reset(seed=cfg.seed)
    env.action_space.seed(cfg.seed)
    model = make_model(cfg, env)
    # SB3's own scalars (losses, episode reward) and ours (TrainingLog) go to TensorBoard.
    model.set_logger(configure(str(out / "tensorboard"), ["csv", "tensorboard"]))
    log = TrainingLog(cfg, out)
    t0 = time.monotonic()
    if cfg.demo_steps > 0:  # a deviation from the paper: start from demonstrations
        from flightapp.policy import train_demos

        obs, actions = train_demos.collect(model, env, cfg)
        if cfg.bc_steps > 0:
            train_demos.clone(model, obs, actions, cfg.bc_steps, cfg.seed)
        if cfg.critic_warmup_steps > 0:
            train_demos.warm_up_critic(model, cfg.critic_warmup_steps, cfg.batch_size)
        model.save(out / "checkpoints" / "step_0.zip")  # the cloned actor, before DDPG
    model.learn(total_timesteps=cfg.total_timesteps, callback=log)
    train_s = time.monotonic() - t0
    model.save(out / "model.zip")
    model.logger.close()  # flushes and closes the TensorBoard and CSV files
    print(
        f"[train] done: {log.num_timesteps} steps, {log.episode} episodes, {train_s / 60:.1f} min"
    )

    from flightapp.policy.evaluation import quick_evaluation
    from flightapp.policy.export import export_model, update_evaluation
    from flightapp.policy.training_plots import plot_training

    onnx_path = export_model(
        model, cfg, out / "actor.onnx", train_s, log.num_timesteps, error_model_sha256
    )
    if cfg.select_best:
        onnx_path = select_best(cfg, out, onnx_path, error_model_sha256)
    if cfg.residual:
        from flightapp.policy.residual_eval import quick_residual_evaluation
        from flightapp.policy.training_plots import plot_curves

        figures = quick_residual_evaluation(onnx_path, cfg.env, cfg.eval_tests, 10_000 + cfg.seed)
        update_evaluation(onnx_path, figures)
        plot_curves(out / "episodes.csv", out)
    else:
        figures = quick_evaluation(onnx_path, cfg.env, cfg.eval_tests, seed=10_000 + cfg.seed)
        plot_training(out / "episodes.csv", onnx_path, cfg.env, out)
    summary = {"train_s": round(train_s, 1), "timesteps": log.num_timesteps, **figures}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"[train] summary: {json.dumps(summary)}")
    return summary
