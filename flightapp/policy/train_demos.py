"""Demonstrations for DDPG (a deviation from the paper, off by default: ``demo_steps: 0``).

On this 2-core machine a DDPG actor trained from scratch does not get far in 15 minutes: OU
exploration at metres per second loses the boat within seconds and the tanh actor saturates
(docs/EVALUATION.md shows the runs). DDPG-from-demonstrations (Večerík et al. 2017) starts
instead from episodes flown by the baseline P-controller with OU noise:

1. ``collect``: those transitions go into SB3's replay buffer (the environment's observation,
   the action actually applied, the paper's reward);
2. ``clone``: the actor is fitted to the demonstrator's noise-free actions (behaviour cloning);
3. ``warm_up_critic``: the critic trains on the buffer with the actor frozen.

Then ordinary DDPG goes on from there (its own actor, OU noise, online data mixed with the
demonstrations in the buffer).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

from flightapp.policy.baseline import PGains
from flightapp.policy.evaluation import make_baseline
from flightapp.policy.train_config import TrainConfig


def collect(model: Any, env: Any, cfg: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """Fly ``cfg.demo_steps`` steps with the noisy P-controller (for a residual: track, action
    0) into ``model.replay_buffer``; returns the observations and the demonstrator's clean
    actions (for cloning)."""
    # A residual's demonstrator is track itself (residual action 0), inside the environment.
    ctrl = None if cfg.residual else make_baseline(cfg.env, PGains(cfg.demo_kp_per_s))
    noise = OrnsteinUhlenbeckActionNoise(
        np.zeros(2), cfg.demo_noise_sigma * np.ones(2), theta=cfg.ou_theta, dt=cfg.ou_dt
    )
    observations: list[np.ndarray] = []
    targets: list[np.ndarray] = []
    episodes, landed = 0, 0
    while len(observations) < cfg.demo_steps:
        obs, info = env.reset()
        if ctrl is not None:
            ctrl.reset()
        noise.reset()
        done = False
        while not done:
            if ctrl is None:
                clean = np.zeros(2, np.float32)
            else:
                clean = env.action_for(ctrl.act(info["detection"], info["height_m"]))
            action = np.clip(clean + noise(), -1.0, 1.0).astype(np.float32)
            next_obs, reward, terminated, truncated, info = env.step(action)
            # The P-controller's env may have held the previous command; a residual's is applied.
            applied = action if ctrl is None else env.builder.last_action
            model.replay_buffer.add(
                obs[None], next_obs[None], applied[None], np.array([reward]),
                np.array([terminated]), [{}],
            )  # fmt: skip
            observations.append(obs)
            targets.append(clean)
            obs, done = next_obs, terminated or truncated
        episodes += 1
        landed += int(bool(info["is_success"]))
    print(f"[train] demonstrations: {len(observations)} steps, {episodes} episodes, "
          f"{landed} landed", flush=True)  # fmt: skip
    return np.array(observations, np.float32), np.array(targets, np.float32)


def clone(model: Any, obs: np.ndarray, actions: np.ndarray, steps: int, seed: int) -> float:
    """Fit the actor (and its target) to the demonstrator; returns the final MSE."""
    actor = model.actor
    opt = torch.optim.Adam(actor.parameters(), lr=1e-3)
    rng = np.random.default_rng(seed)
    x, y = torch.from_numpy(obs), torch.from_numpy(actions)
    loss = torch.tensor(0.0)
    for _ in range(steps):
        idx = torch.from_numpy(rng.integers(0, len(x), size=256))
        loss = torch.nn.functional.mse_loss(actor(x[idx]), y[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.actor_target.load_state_dict(actor.state_dict())
    print(f"[train] behaviour cloning: {steps} steps, mse {loss.item():.4f}", flush=True)
    return float(loss.item())


def warm_up_critic(model: Any, steps: int, batch_size: int) -> None:
    """Train the critic on the buffer while the actor stays as cloned (its rate set to 0)."""
    model.actor_frozen = True
    model.train(gradient_steps=steps, batch_size=batch_size)
    model.actor_frozen = False
    model.actor_target.load_state_dict(model.actor.state_dict())
    print(f"[train] critic warm-up: {steps} gradient steps", flush=True)


def train_with_bc(model: Any, gradient_steps: int, batch_size: int) -> None:
    """SB3's TD3/DDPG update with the actor loss of TD3+BC (Fujimoto and Gu 2021)::

        actor_loss = -bc_lambda * Q(s, pi(s)) / mean|Q| + mean((pi(s) - a)^2)

    where ``a`` are the replay buffer's actions (the demonstrations, then the agent's own):
    the actor improves on the critic but cannot jump far from what was flown, which stops the
    saturation collapse seen without it. Used when ``TrainConfig.bc_lambda`` > 0.
    """
    from stable_baselines3.common.utils import polyak_update

    model.policy.set_training_mode(True)
    model._update_learning_rate([model.actor.optimizer, model.critic.optimizer])
    for _ in range(gradient_steps):
        model._n_updates += 1
        data = model.replay_buffer.sample(batch_size, env=model._vec_normalize_env)
        with torch.no_grad():
            noise = data.actions.clone().data.normal_(0, model.target_policy_noise)
            noise = noise.clamp(-model.target_noise_clip, model.target_noise_clip)
            next_actions = (model.actor_target(data.next_observations) + noise).clamp(-1, 1)
            next_q = torch.cat(model.critic_target(data.next_observations, next_actions), dim=1)
            next_q, _ = torch.min(next_q, dim=1, keepdim=True)
            target_q = data.rewards + (1 - data.dones) * model.gamma * next_q
        current = model.critic(data.observations, data.actions)
        critic_loss = torch.stack(
            [torch.nn.functional.mse_loss(q, target_q) for q in current]
        ).sum()
        model.critic.optimizer.zero_grad()
        critic_loss.backward()
        model.critic.optimizer.step()
        if model._n_updates % model.policy_delay == 0:
            pi = model.actor(data.observations)
            q = model.critic.q1_forward(data.observations, pi)
            lam = model.bc_lambda / q.abs().mean().detach().clamp(min=1e-6)
            actor_loss = -lam * q.mean() + torch.nn.functional.mse_loss(pi, data.actions)
            model.actor.optimizer.zero_grad()
            actor_loss.backward()
            model.actor.optimizer.step()
            polyak_update(model.critic.parameters(), model.critic_target.parameters(), model.tau)
            polyak_update(model.actor.parameters(), model.actor_target.parameters(), model.tau)
