# gymnasium-robotics FetchPickAndPlace-v4 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: fetch-pick-and-place-sparse
family: robotics
id: FetchPickAndPlace-v4
