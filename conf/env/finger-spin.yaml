# DeepMind Control Suite finger-spin (1,000-step episodes, truncated; observation keys in the task's order).
name: finger-spin
family: dmc
id: null
domain: finger
task: spin
