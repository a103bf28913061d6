# @package _global_
# The sigma ablation's control arm: KLPER's N candidates with one chosen at random (no reference is
# used), so a sigma arm's difference from it is the KL rule's, not the N candidate draws'.
defaults:
  - override /buffer: klper_random
