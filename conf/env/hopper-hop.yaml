# DeepMind Control Suite hopper-hop (1,000-step episodes, truncated; observation keys in the task's order).
name: hopper-hop
family: dmc
id: null
domain: hopper
task: hop
