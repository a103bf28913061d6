# @package _global_
# The first study (docs/study_td3/): TD3 on HalfCheetah-v5 and Hopper-v5, the five strategies (KLPER,
# its two controls, PER, uniform) x 3 seeds, 100k steps per run (25k random first, the paper's
# hyperparameters), evaluation every 5,000 steps over 5 episodes. docs/study_td3 ran it as
#   klperbench -m experiment=study_td3 hydra/launcher=ensemble hydra.launcher.max_members=15 precision=bf16
# (2 ensembles of 15, about 2 hours each on one core of an AMX Intel); its Hopper half was rerun in
# fp32 with env=hopper and the default max_members (groups of 8 + 7, 2 h 05 min on 2 cores with other
# runs beside it), because bf16 as it was then collapsed TD3 on Hopper (docs/study_td3/README.md).
defaults:
  - override /agent: td3
train:
  total_steps: 100000
  start_steps: 25000
  eval_every: 5000
  eval_episodes: 5
hydra:
  sweeper:
    params:
      env: halfcheetah,hopper
      buffer: uniform,per,klper,klper_random,klper_true_noise
      seed: range(0,3)
  sweep:
    dir: outputs/multirun/study_td3/${now:%Y-%m-%d_%H-%M-%S}
