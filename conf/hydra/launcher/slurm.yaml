# klperbench's SLURM preset: hydra-submitit-launcher's submitit_slurm with requeue on preemption and
# on time limits (pip install 'klperbench[slurm]'). Each job is one run; a job that reaches its time
# limit or is preempted gets submitit's signal (USR2, signal_delay_s before the end), writes a
# checkpoint, and is requeued; the requeued job resumes from that checkpoint. See docs/clusters.md.
defaults:
  - submitit_slurm
  - _self_

timeout_min: 240  # per job; a 1M-step run that needs longer is requeued, up to max_num_timeout times
max_num_timeout: 20  # requeues after a time limit (preemptions do not count)
signal_delay_s: 120  # seconds between the signal and the kill: enough for a 1M-transition checkpoint
cpus_per_task: 2
tasks_per_node: 1
mem_gb: 8
array_parallelism: 90  # the paper's grid per agent: 6 tasks x 3 strategies x 5 seeds
