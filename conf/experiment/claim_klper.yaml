# @package _global_
# The pre-registered test of KLPER's claim (docs/preregistration.md): TD3 on the paper's six tasks at
# 1M steps, KLPER against PER, LAP and uniform, 10 seeds per arm (the power plan, benchmarks/power_plan.py, is in
# docs/preregistration.md: 10 are more than the primary endpoint needs and keep each task's estimate readable). Evaluation every 5,000
# steps over 10 episodes; the final return is the mean of the last 3 evaluations (klperbench-report).
#   klperbench -m experiment=claim_klper
#   klperbench-report outputs/multirun/claim_klper/<date> --baseline "td3 klper"
# The report's first table is then the document's test (KLPER - each comparator, failed runs scored 0).
defaults:
  - override /agent: td3
train:
  total_steps: 1000000
  eval_every: 5000
  eval_episodes: 10
hydra:
  sweeper:
    params:
      env: hopper,walker2d,halfcheetah,inverted_pendulum,reacher,lunarlander
      buffer: klper,per,lap,uniform
      seed: range(0,10)
  sweep:
    dir: outputs/multirun/claim_klper/${now:%Y-%m-%d_%H-%M-%S}
