# DeepMind Control Suite finger-spin (1,000-step episodes, truncated; observation keys in the task's order).
defaults:
  - /env_family/dmc@_here_  # the keys family dmc declares, with their defaults
  - _self_
name: finger-spin
family: dmc
domain: finger
task: spin
