"""`hydra/launcher=ensemble`: a multirun's jobs grouped by task and agent config, each group trained
as one ensemble in one child process (train.Trainer.group: K runs in lockstep, one stack of agents).

    launcher process: every job's directory and .hydra/ written as Hydra does (run_job)
        jobs grouped: same config but for seed and buffer (the strategy and its parameters), at most
        hydra.launcher.max_members per group (default: a task's jobs split evenly over the processes
        that run at once), dealt in serpentine order (grouping.deal); jobs that do not fit together
        form other groups
        per group: python -m klperbench.launch.job DIR_1 ... DIR_K   (hydra.launcher.groups_at_once at a time;
        default one per `threads` cores, one on a GPU), or with hydra.launcher.cluster=slurm one SLURM
        array task per group (cluster.py; default max_members: all of a task's jobs in one group)
    each run writes exactly what its solo job writes, so reports, the viewer and resume= are unchanged.

Killed groups, preemption, requeue and Ctrl-C: cluster.py.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobStatus, configure_log, filter_overrides, run_job, setup_globals
from omegaconf import DictConfig, OmegaConf, open_dict

from klperbench.files import write_text_atomic
from klperbench.launch.clock import SweepClock, steps_trained
from klperbench.launch.cluster import run_here, run_on_cluster, run_on_ray
from klperbench.launch.grouping import groups, processes_at_once
from klperbench.launch.job import JOB_CONFIG
from klperbench.launch.sweep import status_final_return
from klperbench.run.rundir import read_status

log = logging.getLogger("klperbench")


def _prepare(cfg: DictConfig):
    """The task function under this launcher: writes the job's config for its group's child."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    write_text_atomic(run_dir / JOB_CONFIG, OmegaConf.to_yaml(cfg, resolve=True))
    return cfg, run_dir


def launch(launcher, job_overrides, initial_job_idx: int) -> list[JobReturn]:
    setup_globals()
    config, context = launcher.config, launcher.hydra_context
    configure_log(config.hydra.hydra_logging, config.hydra.verbose)
    Path(str(config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
    returns, jobs = [], []
    for idx, overrides in enumerate(job_overrides, start=initial_job_idx):
        log.info("\t#%d : %s", idx, " ".join(filter_overrides(overrides)))
        sweep_config = context.config_loader.load_sweep_config(config, list(overrides))
        with open_dict(sweep_config):
            sweep_config.hydra.job.id = idx
            sweep_config.hydra.job.num = idx
        ret = run_job(
            hydra_context=context,
            task_function=_prepare,
            config=sweep_config,
            job_dir_key="hydra.sweep.dir",
            job_subdir_key="hydra.sweep.subdir",
        )
        configure_log(config.hydra.hydra_logging, config.hydra.verbose)
        returns.append(ret)
        jobs.append(ret.return_value)
    cluster = launcher.options.cluster
    at_once = 1 if cluster else processes_at_once(launcher.options.groups_at_once, jobs[0][0])
    planned = groups(jobs, launcher.options.max_members, at_once)
    log.info(
        "ensemble launcher: %d jobs in %d group%s of one task and agent config, %s: %s",
        len(jobs),
        len(planned),
        "s" * (len(planned) != 1),
        f"one {cluster} job each" if cluster else f"{at_once} at a time",
        "; ".join(f"{len(g)} x {g[0][0].agent.name} on {g[0][0].env.name}" for g in planned),
    )
    dirs = [[run_dir for _, run_dir in g] for g in planned]
    threads = int(jobs[0][0].threads or 1)
    started = time.perf_counter()
    if cluster == "ray":
        run_on_ray(dirs, launcher.options, threads)
    elif cluster:
        run_on_cluster(dirs, launcher.options, Path(str(config.hydra.sweep.dir)) / ".submitit", threads)
    else:
        run_here(dirs, at_once, SweepClock(Path(str(config.hydra.sweep.dir)), float(jobs[0][0].log.progress_every_s)))
    for ret, (_, run_dir) in zip(returns, jobs):
        ret.return_value = status_final_return(read_status(run_dir) or {})
        ret.status = JobStatus.COMPLETED
    if not cluster:
        log.info("ensemble launcher: %s", sweep_rate([run_dir for _, run_dir in jobs], time.perf_counter() - started))
    return returns


def sweep_rate(run_dirs: list[Path], seconds: float) -> str:
    """The sweep's env steps/s over all its groups: the steps its runs trained in this launch (from
    their status.json: total or reached, less where a resume began) over the launch's wall time."""
    steps = steps_trained(run_dirs, time.time() - seconds)
    return f"{len(run_dirs)} jobs, {steps} env steps trained in {seconds:.0f} s: {steps / max(seconds, 1e-9):.1f} env steps/s for the sweep"
