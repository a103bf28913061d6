"""The ensemble launcher's `hydra.launcher.cluster` (cluster.py): submitit's executor for slurm and
local, built from the launcher's options, or Ray's init arguments for ray. The preflight builds the
same, so bad options are refused before any job directory is written."""

from __future__ import annotations

import importlib.util
from pathlib import Path

CLUSTERS = ("local", "slurm", "ray")


def executor_parameters(options, threads: int) -> tuple[dict, dict]:
    """submitit's AutoExecutor arguments from the launcher's options: (constructor, update_parameters)."""
    params = {
        "timeout_min": int(options.timeout_min),
        "cpus_per_task": int(options.cpus_per_task or threads),
        "slurm_signal_delay_s": int(options.signal_delay_s),
        "slurm_array_parallelism": int(options.array_parallelism),
    }
    for key, value in (("mem_gb", options.mem_gb), ("gpus_per_node", options.gpus_per_node), ("slurm_partition", options.partition)):
        if value is not None:
            params[key] = value
    params.update(dict(options.submitit or {}))
    return {"slurm_max_num_timeout": int(options.max_num_timeout)}, params


def executor(options, folder: Path, threads: int):
    """The submitit executor of `options.cluster`; ValueError naming the problem for bad options."""
    if options.cluster not in CLUSTERS:
        raise ValueError(
            f"hydra.launcher.cluster must be one of {', '.join(CLUSTERS)} or null (the groups train here), got {options.cluster!r}"
        )
    if options.cluster == "ray":
        return ray_init_arguments(options)
    try:
        import submitit
    except ImportError:
        raise ValueError(
            f"hydra.launcher.cluster={options.cluster} needs klperbench's optional extra 'slurm' "
            "(submitit): pip install 'klperbench[slurm]'"
        ) from None
    ctor, params = executor_parameters(options, threads)
    try:
        ex = submitit.AutoExecutor(folder=folder, cluster=str(options.cluster), **ctor)
    except RuntimeError as e:  # slurm without srun/sbatch on this machine
        raise ValueError(
            f"hydra.launcher.cluster={options.cluster}: {e} (submit from a machine of the cluster, "
            "or leave hydra.launcher.cluster null to train the groups here)"
        ) from None
    try:
        ex.update_parameters(**params)
    except (NameError, AssertionError, TypeError, ValueError) as e:
        said = "; ".join(line.strip() for line in str(e).splitlines() if line.strip() and not line.startswith("As a reminder"))
        raise ValueError(f"hydra.launcher: submitit refused a parameter: {said}") from None
    return ex


def ray_init_arguments(options) -> dict:
    """ray.init's keyword arguments (hydra.launcher.ray: address=auto for a running cluster, or a local
    instance's num_cpus, ...); ValueError if Ray is not installed."""
    if importlib.util.find_spec("ray") is None:
        raise ValueError("hydra.launcher.cluster=ray needs klperbench's optional extra 'ray': pip install 'klperbench[ray]'")
    return dict(options.ray or {})
