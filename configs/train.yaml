# The shipped actor (models/actor.onnx). DDPG (SB3) with the paper's network (300/200), buffer
# (50,000), gamma (0.99), learning rates (actor 1e-4, critic 1e-3), OU noise and reward (eq. 5),
# and these deviations, each reported beside the paper's settings in docs/EVALUATION.md:
#   - action scale 1.5 m/s instead of 0.25 (a 1 m/s boat cannot be followed at 0.25 m/s), a
#     0.1 s control period, and 50 ms of extra command latency;
#   - no phase 1 (a fixed boat position taught a saturated constant action); phase 2 also
#     randomises the boat's speed (0-1.2 m/s), the sea state (1-3) and the wind (0-5 m/s);
#   - the reward's d from the true boat position (the detector's noise is one step's progress);
#   - start from demonstrations: 10,000 steps of the P-controller plus OU noise in the buffer,
#     behaviour cloning and a critic warm-up (DDPGfD), and TD3+BC's actor loss (lambda 2.5)
#     (DDPG from scratch did not learn in 15 min on this machine; see docs/EVALUATION.md);
#   - model selection: every checkpoint (step 0 = the cloned actor, before any online DDPG
#     update) and the final actor fly the fast protocol; the best is shipped;
#   - tau 5e-3, batch 256 (the 15-minute budget on 2 shared cores).
# Reproduce: flightapp train --config configs/train.yaml --ship
algo: ddpg
seed: 0
total_timesteps: 200000
max_minutes: 15
phase1_steps: 0
hidden: [300, 200]
buffer_size: 50000
gamma: 0.99
actor_lr: 0.0001
critic_lr: 0.001
tau: 0.005
batch_size: 256
ou_sigma: 0.15
ou_theta: 0.5
ou_dt: 0.1
learning_starts: 0
train_freq: 1
gradient_steps: 1
torch_threads: 1
demo_steps: 10000
demo_kp_per_s: 2.5
demo_noise_sigma: 0.2
bc_steps: 3000
critic_warmup_steps: 5000
bc_lambda: 2.5
select_best: true
checkpoint_every: 25000
eval_tests: 30
out_dir: out/train
env:
  mode: fast
  layout: v1
  max_speed_m_s: 1.5
  max_delta: 0.0
  descent_m_s: 0.3
  control_period_s: 0.1
  start_altitude_m: 10.0
  boat_range_m: 4.0
  max_steps: 1000
  reward: paper
  reward_on_truth: true
  lost_after_s: 0.5
  blind_below_m: 1.5
  boat_speed_m_s: [0.0, 1.2]
  sea_state: [1, 3]
  wind_speed_m_s: [0.0, 5.0]
  gust_sigma_m_s: 0.5
  extra_latency_s: 0.05
