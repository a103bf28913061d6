# DeepMind Control Suite hopper-hop (1,000-step episodes, truncated; observation keys in the task's order).
defaults:
  - /env_family/dmc@_here_  # the keys family dmc declares, with their defaults
  - _self_
name: hopper-hop
family: dmc
domain: hopper
task: hop
