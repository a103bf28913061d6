# @package _global_
# Which sampling strategy helps once goals are relabelled: four sparse goal tasks x uniform, PER,
# LAP and KLPER, all under hindsight relabelling (relabel=her: future goals, fraction 0.8), TD3 with
# its defaults, 5 seeds, 1M steps per run (docs/goals.md).
#   klperbench -m experiment=goals_td3                 80 runs
#   klperbench -m experiment=goals_td3 budget=laptop   the small form: 48 runs of 20k steps
# 1,000 random steps before the first update, as stable-baselines3's HER settings for these tasks
# (rl-baselines3-zoo's learning_starts); evaluation every 10,000 steps over 10 episodes, so a success
# rate moves in steps of 0.1.
defaults:
  - override /agent: td3
  - override /relabel: her
train:
  total_steps: 1000000
  start_steps: 1000
  eval_every: 10000
  eval_episodes: 10
hydra:
  sweeper:
    params:
      env: fetch-reach-sparse,fetch-push-sparse,point-maze-sparse,ant-maze-sparse
      buffer: uniform,per,lap,klper
      seed: range(0,5)
  sweep:
    dir: outputs/multirun/goals_td3/${now:%Y-%m-%d_%H-%M-%S}
