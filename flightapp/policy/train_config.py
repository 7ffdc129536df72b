"""Training configuration: one dataclass, read from ``configs/train*.yaml``.

Defaults are the paper's DDPG settings (docs/EVALUATION.md, "The paper's settings, side by
side"); every deviation is a key in the YAML file and is reported in that table.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from flightapp.policy.env import EnvConfig
from flightapp.policy.residual_env import ACTION_WEIGHT as RESIDUAL_ACTION_WEIGHT
from flightapp.policy.residual_env import REWARDS as RESIDUAL_REWARDS
from flightapp.policy.residual_env import check_action_weight

ALGOS = ("ddpg", "td3", "sac")


@dataclass(frozen=True)
class TrainConfig:
    """How to train the actor (SB3 off-policy algorithms)."""

    algo: str = "ddpg"
    """"ddpg" (the paper), "td3" or "sac" for comparison."""
    seed: int = 0
    """Seeds the env, the networks and the exploration noise."""
    total_timesteps: int = 100_000
    """Environment steps (the paper: 1800 episodes of up to 1000 steps)."""
    max_minutes: float = 0.0
    """Stop early after this much wall time (0: no limit)."""
    phase1_steps: int = 10_000
    """Steps with the boat at one fixed position (the paper's phase 1); random after that."""
    hidden: tuple[int, ...] = (300, 200)
    """Hidden layers of actor and critic (the paper: 300 and 200)."""
    buffer_size: int = 50_000
    gamma: float = 0.99
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    tau: float = 1e-3
    """Target-network update factor."""
    batch_size: int = 512
    ou_sigma: float = 0.2
    """Ornstein-Uhlenbeck exploration noise (DDPG/TD3), in action units."""
    ou_theta: float = 0.15
    ou_dt: float = 1e-2
    learning_starts: int = 1_000
    train_freq: int = 1
    """Train every this many env steps ..."""
    gradient_steps: int = 1
    """... with this many gradient steps."""
    torch_threads: int = 1
    """The machine's 2 cores are shared: 1 (or 2 at most)."""
    demo_steps: int = 0
    """Deviation (0 = the paper): fill the replay buffer first with this many steps flown by the
    P-controller plus OU noise (demonstrations, as in DDPG-from-demonstrations)."""
    demo_kp_per_s: float = 1.0
    """Gain of the demonstrating P-controller (configs/baseline.yaml's)."""
    demo_noise_sigma: float = 0.2
    """OU noise added to the demonstrations (so the critic sees more than one action)."""
    bc_steps: int = 0
    """Deviation (0 = the paper): supervised steps that start the actor at the demonstrator."""
    critic_warmup_steps: int = 0
    """Deviation (0 = the paper): gradient steps on the demonstrations with the actor frozen,
    so the actor starts learning from a critic that already knows the task."""
    bc_lambda: float = 0.0
    """Deviation (0 = the paper's actor loss): TD3+BC's actor loss with this lambda (2.5 in
    its paper), which keeps the actor near the replay buffer's actions."""
    select_best: bool = False
    """Deviation (False = the paper keeps the last actor): after training, fly every checkpoint
    and the final actor on the fast protocol and keep the best (train.select_best)."""
    checkpoint_every: int = 25_000
    eval_tests: int = 50
    """Fast-mode paper-protocol tests run on the final actor (figures go into the metadata)."""
    out_dir: str = "out/train"
    residual: bool = False
    """Train a residual on the tracking controller (``flightapp.policy.residual``): the actor's
    action corrects ``track``'s command; ``env.layout`` must be "v3" and ``env.max_speed_m_s``
    is the residual's scale (m/s per axis). Demonstrations are then ``track`` itself (action 0)
    with OU noise, and cloning starts the actor at 0, i.e. at ``track``."""
    residual_reward: str = "residual"
    """With ``residual``: "residual" (shaped, residual_env), "precise" (shaped, with the
    touchdown error taken off the landing's reward) or "paper" (equation 5)."""
    residual_above_m: float = 0.0
    """With ``residual``: below this height above the deck the residual is 0 (``track``'s own
    command), in training and in flight (the model's metadata carries it); 0: no floor."""
    residual_action_weight: float = RESIDUAL_ACTION_WEIGHT
    """With ``residual`` and a shaped reward: the cost per step of the residual flown,
    ``weight · |a|²`` (a in units of the residual's scale; residual_env ``ACTION_WEIGHT``)."""
    env: EnvConfig = field(default_factory=EnvConfig)

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"TrainConfig.algo: {self.algo!r}, expected one of {ALGOS}")
        if not 1 <= self.torch_threads <= 2:
            raise ValueError(f"TrainConfig.torch_threads: {self.torch_threads}, expected 1 or 2")
        if self.residual and self.env.layout != "v3":
            raise ValueError(f"TrainConfig.residual: env.layout is {self.env.layout!r}, needs v3")
        if not self.residual and self.env.layout == "v3":
            raise ValueError("TrainConfig.env.layout v3 is the residual's: set residual: true")
        if self.residual_reward not in RESIDUAL_REWARDS:
            raise ValueError(
                f"TrainConfig.residual_reward: {self.residual_reward!r}, expected one of "
                f"{RESIDUAL_REWARDS}"
            )
        if not (math.isfinite(self.residual_above_m) and self.residual_above_m >= 0):
            raise ValueError(
                f"TrainConfig.residual_above_m: {self.residual_above_m!r} must be >= 0"
            )
        check_action_weight(self.residual_action_weight, "TrainConfig.residual_action_weight")
        if self.residual and self.select_best:
            raise ValueError("TrainConfig.select_best: not for residual (flightapp evaluate it)")
        for name in ("actor_lr", "critic_lr", "tau", "gamma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 < v <= 1):
                raise ValueError(f"TrainConfig.{name}: {v!r} must be in (0, 1]")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; known: {sorted(names)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key == "env":
            kwargs[key] = _build(EnvConfig, value or {}, f"{where}.env")
        elif isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {e}") from e


def train_config_from_dict(data: dict[str, Any], where: str = "train config") -> TrainConfig:
    cfg: TrainConfig = _build(TrainConfig, data, where)
    return cfg


def load_train_config(path: Path, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Read a YAML file; ``overrides`` are dotted keys (``env.max_speed_m_s``)."""
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping at the top level")
    for dotted, value in (overrides or {}).items():
        node = data
        *parents, leaf = dotted.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return train_config_from_dict(data, str(path))
