# The default experiment: TD3 with KLPER on Hopper-v5. Every key is documented in README.md and `klperbench --help`.
defaults:
  - klperbench_run
  - _self_
  - agent: td3
  - buffer: klper
  - relabel: none  # her: hindsight relabelling on goal tasks (docs/goals.md)
  - env: hopper
  # The three groups below are null (unselected) by default, and not `optional`: Hydra skips an optional
  # group's missing option without a word, so experiment=paper_td33 trained the default run instead of
  # being refused with the valid choices.
  - experiment: null  # presets (conf/experiment): paper_td3, paper_ddpg, ablation_n, ...
  # after experiment: ablation_sigma's control arms (uniform, klper_random) replace its buffer=klper
  - klper_reference: null  # ablation_sigma's options (conf/klper_reference)
  - budget: null  # budget=laptop: the small form of any preset
  # Multiruns (-m) train their jobs as ensembles over the machine's cores (klperbench/launch/ensemble.py):
  # in fp32 a member's run is its solo run bit for bit whatever its group, and the mission sweep runs
  # faster than one job per core under joblib (docs/speed.md). A single run is
  # unchanged. hydra/launcher=basic (one job after another), joblib, slurm or ray still choose another.
  - override hydra/launcher: ensemble

seed: 0
device: cpu

hydra:
  callbacks:
    sweep_report:  # the end-of-sweep summary of jobs that did not finish (klperbench/launch/sweep.py)
      _target_: klperbench.launch.sweep.SweepReport
  job:
    name: klperbench
    chdir: false
    config:
      override_dirname:
        exclude_keys: [agent, buffer, relabel, env, seed, device, threads, resume, hydra.launcher.n_jobs]
  # a relabeller other than none is named after the strategy: 0_td3_uniform_her_fetch-reach-sparse_seed0
  run:
    dir: outputs/runs/${now:%Y-%m-%d_%H-%M-%S}_${agent.name}_${buffer.name}${kb_relabel:${relabel.name}}_${kb_safe:${env.name}}_seed${seed}${kb_tag:${hydra.job.override_dirname}}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${kb_job_num:${hydra.job.num}}_${agent.name}_${buffer.name}${kb_relabel:${relabel.name}}_${kb_safe:${env.name}}_seed${seed}${kb_tag:${hydra.job.override_dirname}}
  help:
    app_name: klperbench
    template: ${kb_help:}
