# @package _global_
# KLPER against the replay baselines a reviewer asks for, under identical TD3 agents, seeds and
# evaluation: the paper's six tasks x uniform, PER, LAP, PAL, LaBER, ERE, CER, KLPER and klper_random
# x 5 seeds, 1M steps per run (the paper's budget and evaluation schedule).
#   klperbench -m experiment=baselines_td3                 270 runs
#   klperbench -m experiment=baselines_td3 budget=laptop   the small form: 162 runs of 20k steps
defaults:
  - override /agent: td3
train:
  total_steps: 1000000
  eval_every: 5000
  eval_episodes: 5
hydra:
  sweeper:
    params:
      env: hopper,walker2d,halfcheetah,inverted_pendulum,reacher,lunarlander
      buffer: uniform,per,lap,pal,laber,ere,cer,klper,klper_random
      seed: range(0,5)
  sweep:
    dir: outputs/multirun/baselines_td3/${now:%Y-%m-%d_%H-%M-%S}
