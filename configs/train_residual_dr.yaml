# The residual actor of configs/train_residual.yaml (read its comments first), with the two
# randomisations it lacked: each episode's descent rate uniform in 0.3-1.0 m/s (the mission's
# 0.3 and the evaluation's "descent 1 m/s"; the tracking law under the residual descends at the
# episode's rate) and its extra command latency uniform in 0-0.15 s (on top of the detector's).
# DDPG (the paper's algorithm; on 2026-12-15 the DDPG residual landed more first attempts than
# the TD3 one). The reward ablation of docs/EVALUATION.md trains this file three times, changing
# only the reward:
#   flightapp train --config configs/train_residual_dr.yaml --set residual_reward=paper
#   flightapp train --config configs/train_residual_dr.yaml --set residual_reward=residual
#   flightapp train --config configs/train_residual_dr.yaml --set residual_reward=precise
# The candidate of docs/EVALUATION.md adds the floor and seed 1 (export a checkpoint with the same
# --set options): --set residual_reward=precise --set residual_above_m=1.5 --set seed=1
# On the refit error model (2026-12-25, later) that candidate learned one constant push near the
# residual's limit; --set residual_action_weight=0.3 (the residual's cost per step, default 0.01)
# removes it (docs/EVALUATION.md, "The residual on the refit error model"); that model is still
# not better than track in pixels mode, and is not shipped.
algo: ddpg
seed: 0
residual: true
residual_reward: precise
total_timesteps: 200000
max_minutes: 60
phase1_steps: 0
hidden: [64, 64]
buffer_size: 200000
gamma: 0.99
actor_lr: 0.0001
critic_lr: 0.001
tau: 0.005
batch_size: 256
ou_sigma: 0.1
ou_theta: 0.5
ou_dt: 0.05
learning_starts: 0
train_freq: 4
gradient_steps: 1
torch_threads: 1
demo_steps: 10000
demo_noise_sigma: 0.15
bc_steps: 2000
critic_warmup_steps: 5000
bc_lambda: 0.25
select_best: false
checkpoint_every: 25000
eval_tests: 20
out_dir: out/train_residual_dr
env:
  mode: fast
  layout: v3
  max_speed_m_s: 0.3
  max_delta: 0.0
  descent_m_s: 0.3
  descent_range_m_s: [0.3, 1.0]
  start_altitude_m: 10.0
  boat_range_m: 4.0
  max_steps: 1500
  reward: paper
  reward_on_truth: true
  lost_after_s: 0.5
  blind_below_m: 1.5
  boat_speed_m_s: [0.0, 4.5]
  sea_state: [1, 3]
  wind_speed_m_s: [0.0, 6.0]
  gust_sigma_m_s: 0.8
  extra_latency_s: 0.05
  extra_latency_range_s: [0.0, 0.15]
