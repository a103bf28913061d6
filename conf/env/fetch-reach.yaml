# gymnasium-robotics FetchReachDense-v4 (dense reward; flat observation = observation + desired_goal; the sparse task is env=fetch-reach-sparse).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: fetch-reach
family: robotics
id: FetchReachDense-v4
