# Any gymnasium-robotics task (a sparse goal task with relabel=her, or a Dense-reward variant without):
#   klperbench env=robotics env.id=FetchSlideDense-v4
name: ${.id}
family: robotics
id: ???
