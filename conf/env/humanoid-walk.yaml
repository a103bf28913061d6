# DeepMind Control Suite humanoid-walk (1,000-step episodes, truncated; observation keys in the task's order).
name: humanoid-walk
family: dmc
id: null
domain: humanoid
task: walk
