# gymnasium-robotics FetchPushDense-v4 (dense reward; flat observation = observation + desired_goal; the sparse task is env=fetch-push-sparse).
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: fetch-push
family: robotics
id: FetchPushDense-v4
