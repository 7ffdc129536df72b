# The paper's DDPG settings as far as our world allows (for the side-by-side in
# docs/EVALUATION.md): action scale 0.25 m/s, hidden 300/200, buffer 50,000, gamma 0.99, actor
# lr 1e-4, critic lr 1e-3, tau 1e-3, batch 512, OU noise, reward eq. (5) on the detected d,
# phase 1 (one boat position) then phase 2 (random), static boat, calm sea. Only the budget is
# ours: 15 minutes instead of 24 hours.
# Run: flightapp train --config configs/train_paper.yaml
algo: ddpg
seed: 0
total_timesteps: 200000
max_minutes: 15
phase1_steps: 20000
hidden: [300, 200]
buffer_size: 50000
gamma: 0.99
actor_lr: 0.0001
critic_lr: 0.001
tau: 0.001
batch_size: 512
ou_sigma: 0.2
ou_theta: 0.15
ou_dt: 0.01
learning_starts: 1000
train_freq: 1
gradient_steps: 1
torch_threads: 1
eval_tests: 30
out_dir: out/train_paper
env:
  mode: fast
  layout: v1
  max_speed_m_s: 0.25
  descent_m_s: 0.3
  control_period_s: 0.1
  start_altitude_m: 10.0
  boat_range_m: 4.0
  max_steps: 1000
  reward: paper
  reward_on_truth: false
  lost_after_s: 0.5
  blind_below_m: 1.5
  boat_speed_m_s: [0.0, 0.0]
  sea_state: [1, 1]
  wind_speed_m_s: [0.0, 0.0]
  gust_sigma_m_s: 0.0
  extra_latency_s: 0.05
