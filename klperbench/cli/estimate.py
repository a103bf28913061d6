"""How long a command's work will take, said before it trains: the runs, their env steps, and an
estimate from the rates this machine has measured for runs of the same kind (run/rates.py).

    klperbench: work: 15 runs x 1,000,000 env steps; estimate: about 1 d 17 h on this machine, from the
    rates measured here (td3 klper on hopper: 85 steps/s in groups of 8, ...); the progress lines refine it

The estimate follows the launcher: the ensemble launcher's groups (grouping.groups, K members cost
K member-steps per loop) `groups_at_once` at a time, joblib's n_jobs at a time, the basic launcher one
after another. Where a kind was never measured here it says so rather than guess. The sweep's plan
(env steps left, the estimate, when it began) goes to the launchers in KLPERBENCH_SWEEP_PLAN, for
the sweep's own progress line (launch/clock.py).
"""

from __future__ import annotations

import heapq
import json
import os
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from klperbench import private_apis
from klperbench.launch.clock import PLAN_VARIABLE
from klperbench.launch.grouping import groups, processes_at_once
from klperbench.recording.progress import duration
from klperbench.run import checkpoint, rates
from klperbench.run.rundir import read_status


def steps_left(cfg: DictConfig, run_dir: Path | None) -> int:
    """Env steps a job still has to train: none if its run finished, else from its newest checkpoint."""
    total = int(cfg.train.total_steps)
    if run_dir is None or not run_dir.is_dir():
        return total
    if (read_status(run_dir) or {}).get("status") == "finished":
        return 0
    try:
        info = checkpoint.manifest(run_dir)
    except checkpoint.CheckpointError:
        info = None
    return total - int(info["env_step"]) if info else total


def _plain(cfg: DictConfig) -> DictConfig:
    if "hydra" not in cfg:  # the preflight's plan: already without it
        return cfg
    plain = OmegaConf.to_container(cfg, resolve=False)
    plain.pop("hydra", None)
    return OmegaConf.create(plain)


def work_line(jobs: list[tuple[DictConfig, Path | None]], launcher: DictConfig | None) -> str:
    """The one line said before training; sets the sweep's plan for its progress line."""
    left = [(c, steps_left(c, d)) for c, d in jobs]
    todo = [(c, n) for c, n in left if n > 0]
    totals = {int(c.train.total_steps) for c, _ in left}
    runs = f"{len(left)} run{'s' * (len(left) != 1)}"
    work = (
        f"{runs} x {next(iter(totals)):,} env steps"
        if len(totals) == 1
        else f"{runs}, {sum(int(c.train.total_steps) for c, _ in left):,} env steps"
    )
    skipped = len(left) - len(todo)
    if skipped or any(n < int(c.train.total_steps) for c, n in todo):
        work += f" ({sum(n for _, n in todo):,} still to train{f'; {skipped} finished, skipped' if skipped else ''})"
    seconds, said = estimate([_plain(c) for c, _ in todo], [n for _, n in todo], launcher)
    os.environ[PLAN_VARIABLE] = json.dumps({"steps": sum(n for _, n in todo), "estimate_s": seconds, "started": time.time()})
    return f"klperbench: work: {work}; {said}"


def estimate(configs: list[DictConfig], steps: list[int], launcher: DictConfig | None) -> tuple[float | None, str]:
    """(seconds, in words) for these jobs under this launcher; (None, why not) where it cannot say."""
    if not configs:
        return 0.0, "nothing to train"
    target = str((launcher or {}).get("_target_", ""))
    ensemble = target.endswith(".EnsembleLauncher")
    if launcher is not None and (launcher.get("cluster") if ensemble else target not in (private_apis.BASIC_LAUNCHER, JOBLIB)):
        return None, "no estimate: the jobs train on a cluster, at its machines' speed"
    known = rates.read()
    if ensemble:
        at_once = processes_at_once(launcher.get("groups_at_once"), configs[0])
        planned = groups(list(zip(configs, steps)), launcher.get("max_members"), at_once)
        units = [[(c, n, len(g)) for c, n in g] for g in planned]
    else:
        at_once = int(launcher.get("n_jobs") or 1) if target == JOBLIB else 1
        units = [[(c, n, 1)] for c, n in zip(configs, steps)]
    times, used, missing = [], {}, []
    for unit in units:
        keys = [rates.kind(c, k) for c, _, k in unit]
        costs = [rates.member_seconds(key, known) for key in keys]
        if any(cost is None for cost in costs):
            missing += [key for key, cost in zip(keys, costs) if cost is None]
            continue
        used.update({key: cost for key, cost in zip(keys, costs)})
        times.append(max(n for _, n, _ in unit) * sum(costs))
    if missing:
        return None, (
            f"no estimate yet: no run of the kind {_kind_words(missing[0])} has been measured on this machine "
            f"({len(set(missing))} kind(s) unmeasured; a run records its rate after its first minute of learning); "
            "the progress lines give the time left once training starts"
        )
    seconds = makespan(times, at_once)
    shown = ", ".join(f"{_kind_words(k)}: {1 / (cost * int(k.rpartition('=')[2])):.0f} steps/s" for k, cost in list(used.items())[:3])
    more = f" and {len(used) - 3} more" if len(used) > 3 else ""
    return (
        seconds,
        f"estimate: about {duration(seconds)} on this machine, from the rates measured here ({shown}{more}); the progress lines refine it",
    )


JOBLIB = "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"


def makespan(times: list[float], slots: int) -> float:
    """Wall time of jobs of these durations on `slots` workers, each job to the first free worker, in order."""
    free = [0.0] * max(1, slots)
    for t in times:
        heapq.heappush(free, heapq.heappop(free) + t)
    return max(free)


def _kind_words(key: str) -> str:
    """'td3 klper on hopper, in groups of 8' from a rates key."""
    _cpu, _device, task, agent, strategy, relabel, _precision, _threads, members = key.rsplit("|", 8)
    k = int(members.partition("=")[2])
    return f"{agent} {strategy}{'' if relabel == 'none' else ' ' + relabel} on {task}{f' in groups of {k}' if k > 1 else ''}"
