# Any gymnasium-robotics task (a sparse goal task with relabel=her, or a Dense-reward variant without):
#   klperbench env=robotics env.id=FetchSlideDense-v4
defaults:
  - /env_family/robotics@_here_  # the keys family robotics declares, with their defaults
  - _self_
name: ${.id}
family: robotics
id: ???
