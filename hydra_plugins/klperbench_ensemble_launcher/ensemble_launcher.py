"""Hydra's view of klperbench's ensemble launcher (`hydra/launcher=ensemble`). Hydra only loads
launchers from the hydra_plugins package; the launcher's work is in klperbench/ensemble.py.
(No `from __future__ import annotations`: Hydra executes this module before it is in sys.modules,
where dataclasses cannot resolve string annotations.)"""

from dataclasses import dataclass
from typing import Optional, Sequence

from hydra.core.config_store import ConfigStore
from hydra.core.utils import JobReturn
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig


@dataclass
class EnsembleLauncherConf:
    _target_: str = "hydra_plugins.klperbench_ensemble_launcher.ensemble_launcher.EnsembleLauncher"
    # Runs per group (one process, one stack of agents); null: as many as fill groups_at_once processes
    # (a task's 15 jobs on 2 cores: groups of 8 and 7), on a GPU all of a task's jobs.
    max_members: Optional[int] = None
    # Group processes at the same time; null: one per `threads` cores (CPU), one on a GPU.
    groups_at_once: Optional[int] = None


ConfigStore.instance().store(group="hydra/launcher", name="ensemble", node=EnsembleLauncherConf, provider="klperbench")


class EnsembleLauncher(Launcher):
    def __init__(self, max_members: Optional[int] = None, groups_at_once: Optional[int] = None) -> None:
        self.max_members, self.groups_at_once = max_members, groups_at_once
        self.config: Optional[DictConfig] = None
        self.hydra_context: Optional[HydraContext] = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config, self.hydra_context = config, hydra_context

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        from klperbench.ensemble import launch

        return launch(self, job_overrides, initial_job_idx)
