# @package _global_
# KLPER's reference Gaussian: the isotropic N(0, sigma I) over a sigma grid (variances, Eq. 14) with
# 0.04 (the paper's 0.2 read as a standard deviation), beside two controls: uniform replay and
# klper_random (the same N candidates, one taken at random). TD3, N=8, three tasks, 5 seeds.
# Each option of conf/klper_reference/ sets buffer.reference and buffer.sigma together (the controls
# select their buffer instead). The true-noise reference (klper_reference=true_noise) is not an arm:
# TD3's exploration std is 0.1 of an action scale that is 1 on these three tasks, so its reference
# diag(0.1^2) is sigma_0.01's, and the arm would train the same runs twice.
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
      klper_reference: sigma_0.01,sigma_0.04,sigma_0.05,sigma_0.1,sigma_0.2,sigma_0.5,control_uniform,control_klper_random
      seed: range(0,5)
  sweep:
    dir: outputs/multirun/ablation_sigma/${now:%Y-%m-%d_%H-%M-%S}
