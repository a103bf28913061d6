# DeepMind Control Suite cheetah-run (1,000-step episodes, truncated; observation keys in the task's order).
name: cheetah-run
family: dmc
id: null
domain: cheetah
task: run
