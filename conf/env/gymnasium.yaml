# Any task registered with Gymnasium (a Box action space is required):
#   klperbench env=gymnasium env.id=Ant-v5
defaults:
  - /env_family/gymnasium@_here_  # the keys family gymnasium declares, with their defaults
  - _self_
name: ${.id}
family: gymnasium
id: ???
