# @package _global_
# The paper's DDPG grid: its six tasks x uniform, PER, KLPER and the controls klper_random, klper_true_noise x 5 seeds, its hyperparameters and
# evaluation schedule (every 5,000 steps, 5 episodes), 1M steps per run (as for TD3).
#   klperbench -m experiment=paper_ddpg                 150 runs
#   klperbench -m experiment=paper_ddpg budget=laptop   the small form (see conf/budget/laptop.yaml)
defaults:
  - override /agent: ddpg
train:
  total_steps: 1000000
  eval_every: 5000
  eval_episodes: 5
hydra:
  sweeper:
    params:
      env: hopper,walker2d,halfcheetah,inverted_pendulum,reacher,lunarlander
      buffer: klper,per,uniform,klper_random,klper_true_noise,klper_max  # with the controls (docs/strategies.md, "What the KL rule prefers"): klper_max takes the highest-KL candidate
      seed: range(0,5)
  sweep:
    dir: outputs/multirun/paper_ddpg/${now:%Y-%m-%d_%H-%M-%S}
