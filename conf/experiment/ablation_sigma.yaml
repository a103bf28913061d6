# @package _global_
# KLPER's reference Gaussian: the isotropic N(0, sigma I) over a sigma grid (variances), and the
# true-noise reference N(0, diag(exploration std^2)); TD3, N=8, three tasks, 5 seeds.
# Each option of conf/klper_reference/ sets buffer.reference and buffer.sigma together, so the
# true-noise variant runs once rather than once per sigma.
#   klperbench -m experiment=ablation_sigma [budget=laptop]
defaults:
  - override /agent: td3
  - override /buffer: klper
train:
  total_steps: 1000000
hydra:
  sweeper:
    params:
      env: hopper,walker2d,halfcheetah
      klper_reference: sigma_0.01,sigma_0.05,sigma_0.1,sigma_0.2,sigma_0.5,true_noise
      seed: range(0,5)
  sweep:
    dir: outputs/multirun/ablation_sigma/${now:%Y-%m-%d_%H-%M-%S}
