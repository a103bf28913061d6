# Pendulum-v1 (Gymnasium classic control): swing up and hold; 200-step episodes that end only by the
# time limit (truncated, never terminated). Not a paper task: the quick start, because TD3 learns it in
# a few thousand steps (return about -1500 untrained, about -150 to -200 learned).
defaults:
  - /env_family/gymnasium@_here_  # the keys family gymnasium declares, with their defaults
  - _self_
name: pendulum
id: Pendulum-v1
family: gymnasium
