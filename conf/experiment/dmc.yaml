# @package _global_
# TD3 with uniform, PER and KLPER on eight DeepMind Control Suite tasks, 5 seeds, 500k steps
# (the usual state-based DMC budget), evaluated every 10,000 steps over 10 episodes.
#   klperbench -m experiment=dmc [budget=laptop]
defaults:
  - override /agent: td3
train:
  total_steps: 500000
  eval_every: 10000
  eval_episodes: 10
hydra:
  sweeper:
    params:
      env: cheetah-run,walker-walk,walker-run,hopper-hop,finger-spin,reacher-hard,cartpole-swingup,ball_in_cup-catch
      buffer: klper,per,uniform
      seed: range(0,5)
  sweep:
    dir: outputs/multirun/dmc/${now:%Y-%m-%d_%H-%M-%S}
