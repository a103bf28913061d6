# DeepMind Control Suite walker-walk (1,000-step episodes, truncated; observation keys in the task's order).
name: walker-walk
family: dmc
id: null
domain: walker
task: walk
