# DeepMind Control Suite hopper-stand (1,000-step episodes, truncated; observation keys in the task's order).
name: hopper-stand
family: dmc
id: null
domain: hopper
task: stand
