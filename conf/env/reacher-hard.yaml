# DeepMind Control Suite reacher-hard (1,000-step episodes, truncated; observation keys in the task's order).
name: reacher-hard
family: dmc
id: null
domain: reacher
task: hard
