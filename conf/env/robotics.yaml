# Any gymnasium-robotics task (use a Dense-reward variant for TD3/DDPG without HER):
#   klperbench env=robotics env.id=FetchSlideDense-v4
name: ${.id}
family: robotics
id: ???
