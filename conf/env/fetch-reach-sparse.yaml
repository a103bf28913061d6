# gymnasium-robotics FetchReach-v4 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: fetch-reach-sparse
family: robotics
id: FetchReach-v4
