# gymnasium-robotics PointMaze_UMazeDense-v3 (dense reward; flat observation = observation + desired_goal; the sparse task is env=point-maze-sparse).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: point-maze
family: robotics
id: PointMaze_UMazeDense-v3
