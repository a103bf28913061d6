"""The `klperbench` console script: argv rewritten, plugins registered, every job checked, then the
Hydra main.

    argv --overrides.py--> seed ranges, 1e6-style integers, resume=DIR expanded
         --register()----> every strategy/agent entry point stored in Hydra's ConfigStore (plugins are
                           selectable by name here and in every launcher's workers)
         --preflight.py--> every job composed and checked: a bad command exits 2 with one line and
                           writes nothing
         --hydra_main----> one run (train.py) or, under -m, one child process per job (sweep.py)

Code that calls `hydra.compose` directly must call `register()` first (klperbench.cli.compose does).
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from klperbench import private_apis, registry, version_line
from klperbench.cli import help_text, preflight
from klperbench.cli.estimate import work_line
from klperbench.cli.overrides import check_flags, expand_resume, flags_first, rewrite_exact_integers, rewrite_seed_ranges
from klperbench.config import top_level_keys
from klperbench.errors import KlperbenchError
from klperbench.launch import child as job_child
from klperbench.launch import sweep
from klperbench.recording.table import final_return
from klperbench.run import rundir, train


def register() -> None:
    """Store the schema and every registered strategy and agent in Hydra's ConfigStore, and the
    resolver of the help text; make the ensemble launcher findable."""
    help_text.register_resolver()
    registry.register_configs()
    private_apis.share_config_store()  # each composition copied the whole store (private_apis.py)


@hydra.main(version_base="1.3", config_path="pkg://klperbench.conf", config_name="config")
def hydra_main(cfg: DictConfig) -> float | None:
    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    if hydra_cfg.mode == RunMode.MULTIRUN:
        return sweep.run_isolated(cfg, run_dir)  # a failing job must not end the sweep
    fresh = rundir.is_fresh(run_dir)
    try:
        trainer = train.Trainer(cfg, run_dir)
        trainer.before_training = lambda: print(work_line([(cfg, run_dir)], None), file=sys.stderr, flush=True)
        result = trainer.run()
    except BaseException as e:
        refused = isinstance(e, KlperbenchError) and fresh and not (run_dir / rundir.STATUS).exists()
        if refused:
            rundir.remove_refused(run_dir)  # refused before training began: leave nothing behind
        code = rundir.exit_status(e, [run_dir], record=not refused)
        if code is None:
            raise
        raise SystemExit(code) from None
    print(rundir.result_line(result))
    return final_return([e["return_mean"] for e in result.evaluations])


_LAUNCHER_EXTRAS = {
    "submitit_local": ("hydra_plugins.hydra_submitit_launcher", "slurm"),
    "submitit_slurm": ("hydra_plugins.hydra_submitit_launcher", "slurm"),
    "slurm": ("hydra_plugins.hydra_submitit_launcher", "slurm"),
    "ray": ("hydra_plugins.hydra_ray_launcher", "ray"),
    "ray_aws": ("hydra_plugins.hydra_ray_launcher", "ray"),
}


def check_launcher_extra(argv: list[str]) -> None:
    """A launcher from an optional extra that is not installed: say which extra, not 'not found'."""
    for arg in argv:
        key, _, value = arg.lstrip("+~").partition("=")
        if key == "hydra/launcher" and value in _LAUNCHER_EXTRAS:
            module, extra = _LAUNCHER_EXTRAS[value]
            if _missing(module):
                raise KlperbenchError(
                    f"hydra/launcher={value} needs klperbench's optional extra {extra!r}: pip install 'klperbench[{extra}]' "
                    "(launchers always available: basic, joblib)"
                )


ONE_MODE = {
    "--cfg": "prints one job's config",
    "-c": "prints one job's config",
    "--info": "prints Hydra's information",
    "-i": "prints Hydra's information",
    "--shell-completion": "installs shell completion",
    "-sc": "installs shell completion",
}


def check_modes(argv: list[str]) -> None:
    """Hydra runs one of -m, --cfg, --info, --shell-completion; say so instead of its traceback."""
    if not any(a in ("-m", "--multirun") for a in argv):
        return
    other = next((a for a in argv if a.partition("=")[0] in ONE_MODE), None)
    if other is not None:
        raise KlperbenchError(
            f"{other.partition('=')[0]} {ONE_MODE[other.partition('=')[0]]} and cannot be combined with -m; drop -m "
            "and give one value per swept key (e.g. klperbench buffer=per --cfg job) to see what a job gets"
        )


def _missing(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is None
    except ModuleNotFoundError:
        return True


def _warn_broken_plugins() -> None:
    for entry in registry.broken_entries():
        kind = registry.KIND_WORDS[entry.kind][0]
        print(f"klperbench: warning: {kind} plugin {entry.name!r} from {entry.distribution} is unusable: {entry.error}", file=sys.stderr)


def resolved_cfg(argv: list[str]) -> list[str]:
    """`--cfg job` shows what the job gets: its interpolations resolved (Hydra's --resolve), so a
    default computed for the agent (buffer.n_candidates: ${kb_klper_default:...}) reads as its value."""
    for i, a in enumerate(argv[:-1]):
        if a in ("--cfg", "-c") and argv[i + 1] == "job" and "--resolve" not in argv:
            return [*argv, "--resolve"]
    return argv


def prepare(argv: list[str]) -> list[str]:
    """The command line as Hydra gets it (argv rewritten), after every job was composed and checked
    before anything is written; KlperbenchError naming the first problem."""
    check_flags(argv, top_level_keys())
    argv = rewrite_exact_integers(rewrite_seed_ranges(flags_first(expand_resume(argv))))
    check_launcher_extra(argv)
    check_modes(argv)
    job_child.start_method()  # KLPERBENCH_JOB_START, checked before anything is written
    argv = resolved_cfg(argv)
    register()
    preflight.check_command(argv)
    if preflight.planned is not None:  # a sweep: its work, before Hydra launches a job
        print(work_line(*preflight.planned), file=sys.stderr, flush=True)
    return argv


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--version" in argv:  # Hydra's own says only "Hydra 1.3.8"
        print(version_line())
        return
    job_child.forks_from_here()  # before any work: the threads its libraries started at import
    try:
        argv = prepare(argv)
    except KlperbenchError as e:  # before any run exists: nothing to record
        raise SystemExit(rundir.exit_status(e, [], record=False)) from None
    _warn_broken_plugins()
    sys.argv = [sys.argv[0], *argv]
    sweep.DRIVER_PID = os.getpid()
    known = preflight.composed_mode  # Hydra's main would compose the config once more to read hydra.mode
    try:
        with private_apis.known_mode(known[0]) if known is not None else contextlib.nullcontext():
            hydra_main()
    except SystemExit as e:
        if e.code in (sweep.EXIT_REQUEUE, sweep.EXIT_INTERRUPTED) and sweep.last_summary is None:
            sweep.report()  # a sweep stopped by a signal: say where each job stands
        raise
    if sweep.last_summary is not None and sweep.last_summary.exit_code:
        raise SystemExit(sweep.last_summary.exit_code)


if __name__ == "__main__":
    main()
