# The residual actor (flightapp/policy/residual.py): a correction learned on top of the tracking
# controller, from the landing-target estimate (observation v3), at the flight loop's 20 Hz.
# Demonstrations are track itself (residual 0) with OU noise; cloning starts the actor at 0
# (= track); then DDPG/TD3 with TD3+BC's actor loss (lambda 0.25), which keeps the residual near
# what was flown. Domain randomisation: boat speed 0-4.5 m/s on a random course, sea state 1-3,
# wind 0-6 m/s with 0.8 m/s gusts, 50 ms extra command latency. Reward: residual_env's shaped
# variant (docs/EVALUATION.md). The residual's scale is 0.3 m/s per axis: with track's kp = 1/s
# a saturated residual is at worst a 0.3-0.4 m steady offset, inside the 2.0 x 2.6 m deck (at
# 1.0 m/s, online TD3 drove it off the deck within 10,000 steps: training success 100 % -> 0 %).
# Network 64/64 (not the paper's 300/200) and one gradient step per 4 env steps: the 2 shared
# cores. Reproduce: flightapp train --config configs/train_residual.yaml
algo: td3
seed: 0
residual: true
residual_reward: residual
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
out_dir: out/train_residual
env:
  mode: fast
  layout: v3
  max_speed_m_s: 0.3
  max_delta: 0.0
  descent_m_s: 0.3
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
