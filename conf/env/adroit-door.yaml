# gymnasium-robotics AdroitHandDoor-v1 (dense reward; flat observation = observation + desired_goal where the task has goals).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: adroit-door
family: robotics
id: AdroitHandDoor-v1
