"""Hydra's view of klperbench's ensemble launcher (`hydra/launcher=ensemble`). Hydra only loads
launchers from the hydra_plugins package; the launcher's work is in klperbench/launch/ensemble.py and
klperbench/launch/cluster.py. (No `from __future__ import annotations`: Hydra executes this module before it
is in sys.modules, where dataclasses cannot resolve string annotations.)"""

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.core.utils import JobReturn
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, OmegaConf


@dataclass
class EnsembleLauncherConf:
    _target_: str = "hydra_plugins.klperbench_ensemble_launcher.ensemble_launcher.EnsembleLauncher"
    # Runs per group (one process, one stack of agents); null: as many as fill groups_at_once processes
    # (a task's 15 jobs on 2 cores: groups of 8 and 7), on a GPU or a cluster all of a task's jobs.
    max_members: int | None = None
    # Group processes at the same time on this machine; null: one per `threads` cores (CPU), one on a GPU.
    groups_at_once: int | None = None
    # null: the groups train here. slurm: one SLURM array task per group, through submitit (extra
    # 'slurm'); local: submitit's local executor (the same path on this machine); ray: one Ray task
    # per group (extra 'ray'). Options below as in
    # conf/hydra/launcher/slurm.yaml; any other submitit parameter by its AutoExecutor name in `submitit`
    # with a leading '+' (e.g. +hydra.launcher.submitit.slurm_account=abc).
    cluster: str | None = None
    partition: str | None = None
    timeout_min: int = 240  # per task; a group that needs longer checkpoints and is requeued
    signal_delay_s: int = 120  # SLURM's USR2 this long before the time limit: every member checkpoints
    max_num_timeout: int = 20  # requeues after a time limit (preemptions do not count); under cluster=ray: retries of a lost task
    cpus_per_task: int | None = None  # null: the runs' `threads`
    mem_gb: float | None = None  # null: the partition's default (a member holds its replay memory)
    gpus_per_node: int | None = None
    array_parallelism: int = 90
    submitit: dict[str, Any] = field(default_factory=dict)
    # cluster=ray: ray.init's arguments, with a leading '+' (+hydra.launcher.ray.address=auto for a
    # running cluster; empty: a local instance). Each group is one Ray task of `threads` CPUs.
    ray: dict[str, Any] = field(default_factory=dict)


ConfigStore.instance().store(group="hydra/launcher", name="ensemble", node=EnsembleLauncherConf, provider="klperbench")


class EnsembleLauncher(Launcher):
    def __init__(self, **options: Any) -> None:
        self.options = OmegaConf.structured(EnsembleLauncherConf(**options))
        self.config: DictConfig | None = None
        self.hydra_context: HydraContext | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config, self.hydra_context = config, hydra_context

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        from klperbench.launch.ensemble import launch

        return launch(self, job_overrides, initial_job_idx)
