# @package _global_
# The sigma ablation's control arm: uniform replay (no reference; buffer.sigma is not a key of it).
defaults:
  - override /buffer: uniform
