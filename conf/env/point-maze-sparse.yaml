# gymnasium-robotics PointMaze_UMaze-v3 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: point-maze-sparse
family: robotics
id: PointMaze_UMaze-v3
