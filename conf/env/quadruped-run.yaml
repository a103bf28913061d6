# DeepMind Control Suite quadruped-run (1,000-step episodes, truncated; observation keys in the task's order).
name: quadruped-run
family: dmc
id: null
domain: quadruped
task: run
