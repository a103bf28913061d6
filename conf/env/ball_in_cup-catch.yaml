# DeepMind Control Suite ball_in_cup-catch (1,000-step episodes, truncated; observation keys in the task's order).
defaults:
  - /env_family/dmc@_here_  # the keys family dmc declares, with their defaults
  - _self_
name: ball_in_cup-catch
family: dmc
domain: ball_in_cup
task: catch
