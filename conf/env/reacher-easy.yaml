# DeepMind Control Suite reacher-easy (1,000-step episodes, truncated; observation keys in the task's order).
name: reacher-easy
family: dmc
id: null
domain: reacher
task: easy
