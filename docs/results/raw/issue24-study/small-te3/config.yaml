revision: 3
env: pointmaze
preset:
- cpu
logdir: runs/study/small-te3
method: peg
picker: null
schedule: null
steps: 25000
seed: 0
device: auto
precision: fp32
compile: false
envs: 4
prefill: 2500
pretrain: 101
train_every: 3
batch: 16
seq_len: 50
recent_window: 0
recent_batch: false
replay_capacity: 2000000
eval_every: 100
eval_episodes: 1
checkpoint_every: 50
log_every: 10
progress: false
max_faults: 10
force_config: false
model:
  deter: 64
  stoch: 32
  hidden: 128
  units: 100
  layers: 3
  kl_balance: 0.8
  free_nats: 1.0
  lr: 0.0003
  eps: 1.0e-05
  grad_clip: 100.0
  weight_decay: 1.0e-06
  cnn_depth: 32
  normalise_state: false
behavior:
  units: 100
  layers: 3
  horizon: 15
  imagine_starts: 200
  discount: 0.99
  lam: 0.95
  actor_lr: 8.0e-05
  critic_lr: 8.0e-05
  actor_entropy: 0.0001
  slow_target_every: 100
  grad_clip: 100.0
  td_lr: 8.0e-05
  td_positives: 256
  td_negative_factor: 0.1
  ensemble: 5
  ensemble_lr: 0.0003
  weight_decay: 1.0e-06
  recompute_rollouts: false
go_explore:
  goal_steps: 25
  subgoal_threshold: 5.0
planner:
  kind: cem
  samples: 300
  iterations: 5
  horizon: 25
  elite_fraction: 0.2
  mppi_gamma: 2.0
  init_mean:
  - 0.0
  - 0.0
  init_std: 4.0
  search_low:
  - 0.0
  - 0.0
  search_high:
  - 10.0
  - 10.0
  research_every: 50
  last_returns: 0
novelty:
  buffer_size: 10000
  full_policy: fifo
  candidates: 10
  neighbors: 5
  generations: 2
  scope_shrink: 0.5
  add_reached: false
  descriptor: goal
density:
  bandwidth: 0.1
  fit_states: 10000
  candidates: 10000
  refit_every: 50
  rtol: 0.0
replay_search:
  candidates: 1000
  top_k: 0
