# DeepMind Control Suite cartpole-swingup (1,000-step episodes, truncated; observation keys in the task's order).
name: cartpole-swingup
family: dmc
id: null
domain: cartpole
task: swingup
