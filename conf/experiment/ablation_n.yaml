# @package _global_
# KLPER's number of candidate batches N, with TD3 on three of the paper's tasks, 5 seeds.
# N=1 is uniform replay exactly (the same batches under the same seed).
#   klperbench -m experiment=ablation_n [budget=laptop]
defaults:
  - override /agent: td3
  - override /buffer: klper
train:
  total_steps: 1000000
hydra:
  sweeper:
    params:
      env: hopper,walker2d,halfcheetah
      buffer.n_candidates: 1,2,4,8,16
      seed: range(0,5)
  sweep:
    dir: outputs/multirun/ablation_n/${now:%Y-%m-%d_%H-%M-%S}
