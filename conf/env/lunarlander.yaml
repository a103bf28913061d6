# LunarLander-v3 with continuous actions (the paper's LunarLanderContinuous-v2).
defaults:
  - /env_family/gymnasium@_here_  # the keys family gymnasium declares, with their defaults
  - _self_
name: lunarlander
id: LunarLander-v3
family: gymnasium
kwargs:
  continuous: true
