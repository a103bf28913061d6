# HalfCheetah-v5: Gymnasium MuJoCo (the paper used the -v2 task; -v5 is today's maintained version).
defaults:
  - /env_family/gymnasium@_here_  # the keys family gymnasium declares, with their defaults
  - _self_
name: halfcheetah
id: HalfCheetah-v5
family: gymnasium
