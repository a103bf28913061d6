# DeepMind Control Suite walker-run (1,000-step episodes, truncated; observation keys in the task's order).
name: walker-run
family: dmc
id: null
domain: walker
task: run
