seed: 2
device: cpu
threads: 1
precision: fp32
scoring_precision: null
deterministic: true
resume: null
agent:
  name: sb3_td3
  batch_size: 256
  start_steps: 25000
  gamma: 0.99
  tau: 0.005
  hidden:
  - 256
  - 256
  actor_lr: 0.001
  critic_lr: 0.001
  expl_noise: 0.1
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
buffer:
  name: uniform
  capacity: 1000000
  n_step: 1
relabel:
  name: none
env:
  name: halfcheetah
  family: gymnasium
  max_episode_steps: null
  start_steps: null
  id: HalfCheetah-v5
  kwargs: {}
train:
  total_steps: 100000
  start_steps: 25000
  eval_every: 5000
  eval_episodes: 5
  checkpoint_every: 50000
  checkpoint_every_minutes: 30.0
  checkpoint_keep: 1
log:
  flush_every: 1000
  histogram_every: 1000
  histogram_bins: 30
  kl_sigma: 0.1
  progress: auto
  progress_every_s: 30.0
