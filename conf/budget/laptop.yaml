# @package _global_
# The small form of any preset, for a laptop: 20k steps with 1k random start steps, evaluation
# every 2,000 steps, 3 seeds. `klperbench -m experiment=paper_td3 budget=laptop` is 90 runs of 20k
# steps (how long that takes on two cores: docs/presets.md).
train:
  total_steps: 20000
  start_steps: 1000
  eval_every: 2000
  eval_episodes: 5
hydra:
  sweeper:
    params:
      seed: range(0,3)
