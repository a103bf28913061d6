"""The `klperbench` console script: seed ranges, plugin registration, then the Hydra main.

Before Hydra parses argv, `seed=A-B` is rewritten to `seed=range(A,B+1)` (A..B inclusive), always,
with or without -m and with every launcher (Hydra itself would read "0-4" as a string). Then every
entry point of `klperbench.strategies` / `klperbench.agents` is stored in Hydra's ConfigStore, so
plugins are selectable by name in the main process and in every launcher's workers. Code that calls
`hydra.compose` directly must call `klperbench.cli.register()` first.
"""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from klperbench import preflight
from klperbench.errors import KlperbenchError
from klperbench.preflight import rewrite_exact_integers

_SEED_KEY = re.compile(r"^(\+{0,2})(seed)=(.*)$")
_RANGE = re.compile(r"^(-?\d+)-(-?\d+)$")
_INT = re.compile(r"^-?\d+$")
_HYDRA_RANGE = re.compile(r"^range\(\s*-?\d+\s*(,\s*-?\d+\s*){0,2}\)$")


def rewrite_seed_ranges(argv: list[str]) -> list[str]:
    """Rewrite `seed=A-B` to `seed=range(A,B+1)`; reject seeds that are not integers.

    Accepted: seed=3, seed=0-4, seed=0,1,2, seed=0-2,7 (expanded to a list), seed=range(0,5).
    Raises KlperbenchError for seed=4-0, seed=a-b, seed=1.5 and the like.
    """
    out = []
    for arg in argv:
        m = _SEED_KEY.match(arg)
        if not m:
            out.append(arg)
            continue
        prefix, key, value = m.groups()
        value = value.strip()
        if _HYDRA_RANGE.match(value):
            out.append(arg)
            continue
        items = [v.strip() for v in value.split(",")]
        seeds: list[str] = []
        ranges = 0
        for item in items:
            r = _RANGE.match(item)
            if r:
                a, b = int(r.group(1)), int(r.group(2))
                if a > b:
                    raise KlperbenchError(f"seed={value}: the range {item} is empty ({a} > {b}); write seed=A-B with A <= B")
                seeds += [str(s) for s in range(a, b + 1)]
                ranges += 1
            elif _INT.match(item):
                seeds.append(item)
            else:
                raise KlperbenchError(
                    f"seed={value}: {item!r} is not an integer; seeds are integers: seed=3, seed=0-4 "
                    "(0 to 4 inclusive), seed=0,1,2 or seed=range(0,5)"
                )
        if len(items) == 1 and ranges == 1:
            a, b = (int(x) for x in _RANGE.match(items[0]).groups())
            out.append(f"{prefix}{key}=range({a},{b + 1})")
        else:
            out.append(f"{prefix}{key}={','.join(seeds)}")
    return out


def register() -> None:
    """Store the schema and every registered strategy and agent in Hydra's ConfigStore."""
    from klperbench import config, registry  # noqa: F401  (config registers the resolvers)

    registry.register_configs()


def record_failure(run_dir: Path, e: BaseException) -> None:
    """status.json says failed, with the error, unless the run itself already said so.

    A finished run's status stays (a refused attempt to reuse its directory does not undo it), and
    so does that of a directory another process is training in.
    """
    from klperbench.train import STATUS, RunDirBusy, write_status

    if isinstance(e, RunDirBusy):
        return
    status = Path(run_dir) / STATUS
    try:
        current = json.loads(status.read_text()).get("status")
    except (OSError, ValueError):
        current = None
    if current not in ("failed", "finished"):
        write_status(Path(run_dir), status="failed", error=f"{type(e).__name__}: {e}")


def interrupted_message(run_dir: Path) -> str:
    """What a run stopped at once (second Ctrl-C) tells the user: where it can continue from."""
    from klperbench.checkpoint import CheckpointError, manifest

    try:
        info = manifest(run_dir)
    except CheckpointError:
        info = None
    if not info:
        return f"klperbench: stopped at once; {run_dir} has no checkpoint, so the same command starts over"
    return (f"klperbench: stopped at once; the newest checkpoint is at env step {info['env_step']}: "
            f"to continue, run the same command again or: klperbench resume={run_dir}")


def is_fresh(run_dir: Path) -> bool:
    """True if run_dir holds only what Hydra wrote for this command (no earlier run's files)."""
    return all(p.name in (".hydra", "klperbench.log") for p in run_dir.iterdir())


def remove_refused(run_dir: Path) -> None:
    """Delete the directory Hydra made for a command refused before training (and an `outputs/runs`
    or `outputs` above it that is left empty)."""
    import shutil

    shutil.rmtree(run_dir, ignore_errors=True)
    for parent in (run_dir.parent, run_dir.parent.parent):
        if parent.name not in ("runs", "outputs"):
            break
        try:
            parent.rmdir()  # outputs/runs and outputs, if Hydra made them for this command alone
        except OSError:
            break


def report_result(result) -> None:
    """The run's last line: where it is, its final evaluation return (and the first, to show the
    learning), and its recording."""
    evals = result.evaluations
    final = evals[-1]["return_mean"] if evals else float("nan")
    if result.already_finished:
        print(f"klperbench: {result.run_dir} already finished (final eval return {final:.2f}); not training again; recording: {result.recording}")
        return
    first = f", from {evals[0]['return_mean']:.2f} at step {evals[0]['env_step']}" if len(evals) > 1 else ""
    resumed = f", resumed from env step {result.resumed_from}" if result.resumed_from is not None else ""
    print(f"klperbench: finished {result.run_dir} (final eval return {final:.2f} at step {evals[-1]['env_step'] if evals else 0}"
          f"{first}{resumed}); recording: {result.recording}")


@hydra.main(version_base="1.3", config_path="pkg://klperbench.conf", config_name="config")
def hydra_main(cfg: DictConfig) -> float | None:
    from hydra.types import RunMode

    from klperbench import sweep, train
    from klperbench.preemption import EXIT_INTERRUPTED, Preempted

    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    if hydra_cfg.mode == RunMode.MULTIRUN:
        return sweep.run_isolated(cfg, run_dir)  # a failing job must not end the sweep
    fresh = is_fresh(run_dir)
    try:
        result = train.run(cfg, run_dir)
    except Preempted as e:
        print(f"klperbench: preempted: {e}", file=sys.stderr)
        raise SystemExit(e.exit_code) from None
    except BaseException as e:
        if isinstance(e, KlperbenchError) and fresh and not (run_dir / train.STATUS).exists():
            remove_refused(run_dir)  # refused before training began: leave nothing behind
        else:
            record_failure(run_dir, e)
        if isinstance(e, KlperbenchError):
            print(f"klperbench: error: {e}", file=sys.stderr)
            raise SystemExit(e.exit_code) from None
        if isinstance(e, KeyboardInterrupt):
            print(interrupted_message(run_dir), file=sys.stderr)
            raise SystemExit(EXIT_INTERRUPTED) from None
        raise
    report_result(result)
    return result.evaluations[-1]["return_mean"]


_RESUME = re.compile(r"^\+{0,2}resume=(.*)$")


def expand_resume(argv: list[str]) -> list[str]:
    """`resume=DIR`: the command that made DIR, pointed at DIR, plus any other arguments given.

    DIR is a run directory (it has .hydra/overrides.yaml: the run's own overrides are replayed with
    hydra.run.dir=DIR) or a sweep directory (it has multirun.yaml: the sweep's overrides, launcher
    included, are replayed with -m and hydra.sweep.dir=DIR). The run then continues from its newest
    checkpoint; finished jobs are reported and skipped. An argument given beside resume= that changes
    the config is refused by the checkpoint check, naming the difference.
    """
    found = [(i, m.group(1)) for i, a in enumerate(argv) if (m := _RESUME.match(a))]
    if not found:
        return argv
    if len(found) > 1 or "," in found[0][1]:
        raise KlperbenchError("resume= takes one directory (a run or a whole sweep), e.g. resume=outputs/multirun/2026-01-01_12-00-00")
    i, value = found[0]
    rest = argv[:i] + argv[i + 1 :]
    where = Path(value).expanduser()
    if not where.is_dir():
        raise KlperbenchError(f"resume={value}: no such directory; name a run directory (with .hydra/) or a sweep directory (with multirun.yaml)")
    if (where / ".hydra" / "overrides.yaml").exists():
        saved = [str(o) for o in OmegaConf.load(where / ".hydra" / "overrides.yaml")]
        rest = [a for a in rest if a not in ("-m", "--multirun")]
        return [*saved, *rest, f"hydra.run.dir={where}"]
    if (where / "multirun.yaml").exists():
        hydra_overrides = OmegaConf.load(where / "multirun.yaml").hydra.overrides
        task = [str(o) for o in hydra_overrides.task]
        launcher = [str(o) for o in hydra_overrides.hydra if not str(o).startswith(("hydra.sweep.dir=", "hydra.mode="))]
        rest = [a for a in rest if a not in ("-m", "--multirun")]
        return ["-m", *task, *launcher, *rest, f"hydra.sweep.dir={where}"]
    raise KlperbenchError(
        f"resume={value}: {where} is neither a run directory (no .hydra/overrides.yaml) nor a sweep directory (no multirun.yaml)"
    )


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


def _missing(module: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(module) is None
    except ModuleNotFoundError:
        return True


def main(argv: list[str] | None = None) -> None:
    from klperbench import sweep

    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        argv = rewrite_exact_integers(rewrite_seed_ranges(expand_resume(argv)))
        check_launcher_extra(argv)
        register()
        preflight.check_command(argv)  # every job composed and checked before Hydra writes anything
    except KlperbenchError as e:
        print(f"klperbench: error: {e}", file=sys.stderr)
        raise SystemExit(e.exit_code) from None
    from klperbench import registry

    for entry in registry.broken_entries():
        print(
            f"klperbench: warning: {'strategy' if entry.kind == 'strategies' else 'agent'} plugin {entry.name!r} from {entry.distribution} is unusable: {entry.error}",
            file=sys.stderr,
        )
    sys.argv = [sys.argv[0], *argv]
    sweep.DRIVER_PID = os.getpid()
    try:
        hydra_main()
    except SystemExit as e:
        if e.code in (sweep.EXIT_REQUEUE, sweep.EXIT_INTERRUPTED) and sweep.last_summary is None:
            sweep.report()  # a sweep stopped by a preemption signal: say where each job stands
        raise
    if sweep.last_summary is not None and sweep.last_summary.exit_code:
        raise SystemExit(sweep.last_summary.exit_code)


if __name__ == "__main__":
    main()
