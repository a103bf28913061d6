# DeepMind Control Suite reacher-easy (1,000-step episodes, truncated; observation keys in the task's order).
defaults:
  - /env_family/dmc@_here_  # the keys family dmc declares, with their defaults
  - _self_
name: reacher-easy
family: dmc
domain: reacher
task: easy
