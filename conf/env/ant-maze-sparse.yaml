# gymnasium-robotics AntMaze_UMaze-v5 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: ant-maze-sparse
family: robotics
id: AntMaze_UMaze-v5
