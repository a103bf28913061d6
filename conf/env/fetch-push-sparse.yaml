# gymnasium-robotics FetchPush-v4 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: fetch-push-sparse
family: robotics
id: FetchPush-v4
