# Any task registered with Gymnasium (a Box action space is required):
#   klperbench env=gymnasium env.id=Ant-v5
name: ${.id}
family: gymnasium
id: ???
