# Any DeepMind Control Suite task without a config file of its own:
#   klperbench env=dmc env.domain=fish env.task=swim
defaults:
  - /env_family/dmc@_here_  # the keys family dmc declares, with their defaults
  - _self_
name: ${.domain}-${.task}
family: dmc
domain: ???
task: ???
