# gymnasium-robotics AntMaze_UMazeDense-v5 (dense reward; flat observation = observation + desired_goal; the sparse task is env=ant-maze-sparse).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: ant-maze
family: robotics
id: AntMaze_UMazeDense-v5
