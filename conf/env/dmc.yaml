# Any DeepMind Control Suite task without a config file of its own:
#   klperbench env=dmc env.domain=fish env.task=swim
name: ${.domain}-${.task}
family: dmc
id: null
domain: ???
task: ???
