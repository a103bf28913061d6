"""A run directory's lifecycle: the lock, status.json, the finished-run check, failures and the last
line a run prints. Nothing here trains; the training loop (train.py) and the command line (cli/main.py,
launch/job.py, launch/sweep.py) share it.

    <run dir>/  recording.rrd  eval.csv  status.json  config.yaml  checkpoints/  klperbench.log  .hydra/
                .hydra-accepted/  (.hydra/ as it was for the command that trained here)
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from klperbench import library_versions
from klperbench.errors import ConfigError, KlperbenchError
from klperbench.files import is_disk_full, write_text_atomic
from klperbench.hardware import cpu_name
from klperbench.recording.table import FINAL_WINDOW, final_return, read_eval_table
from klperbench.run import checkpoint
from klperbench.run.preemption import EXIT_INTERRUPTED, Preempted

RECORDING = "recording.rrd"
EVAL_TABLE = "eval.csv"
STATUS = "status.json"
CONFIG = "config.yaml"  # the resolved config, written when a run starts
CONFIG_HEADER = (  # config.yaml's first lines: of the three start_steps it holds, which one trained
    "# The resolved config this run trained with. Of its three start_steps, train.start_steps is the warm-up\n"
    "# that trained (uniform random actions before the first update): env.start_steps where the task sets one\n"
    "# (null: none), else agent.start_steps, the agent's default.\n"
)
LOG = "klperbench.log"  # the log Hydra opens for a run (job.py appends a group's lines to each)
HYDRA_FILES, ACCEPTED_HYDRA_FILES = ".hydra", ".hydra-accepted"


@dataclass
class RunResult:
    run_dir: Path
    recording: Path
    evaluations: list[dict] = field(default_factory=list)
    steps_per_second: float = 0.0
    already_finished: bool = False  # run_dir held a finished run of this config; nothing was trained
    resumed_from: int | None = None  # the checkpoint's env step, if this run continued one
    error: BaseException | None = None  # why this member of a group stopped (status.json says failed)


def write_status(run_dir: Path, **fields) -> None:
    """status.json, replaced atomically: {'status': 'running' | 'finished' | 'failed' | 'preempted', ...},
    with the versions and the machine the run's numbers (and its steps/s) came from."""
    fields = {**fields, "versions": library_versions(), "machine": machine()}
    write_text_atomic(Path(run_dir) / STATUS, json.dumps(fields, indent=2))


@functools.cache
def machine() -> dict:
    """The CPU model and core count, and the GPU where torch sees one."""
    import torch

    gpu = torch.cuda.get_device_name() if torch.cuda.is_available() else None
    return {"cpu": cpu_name(), "cores": os.cpu_count(), "gpu": gpu}


def read_status(run_dir: Path) -> dict | None:
    """status.json's fields; None where it is missing or damaged (not JSON, or JSON but not an object)."""
    try:
        status = json.loads((Path(run_dir) / STATUS).read_text())
    except (OSError, ValueError):
        return None
    return status if isinstance(status, dict) else None


def last_eval(evaluations: list[dict]) -> dict | None:
    """The newest evaluation, as status.json shows it: env step, mean return (and success rate)."""
    if not evaluations:
        return None
    e = evaluations[-1]
    keep = ("env_step", "return_mean", "return_std", "success_rate")
    return {k: e[k] for k in keep if e.get(k) is not None}


def finished_status(run_dir: Path, config_yaml: str) -> dict | None:
    """status.json of a run of this config that finished in run_dir; None if none finished there.

    Raises CheckpointError if the finished run had another config, or if its eval.csv cannot be read
    (its files are left as they are).
    """
    status = read_status(run_dir)
    if status is None and (Path(run_dir) / STATUS).exists():
        _refuse_if_results_of_a_finished_run(Path(run_dir), config_yaml)
    if status is None or status.get("status") != "finished":
        return None
    saved = Path(run_dir) / CONFIG
    try:
        differences = checkpoint.config_differences(saved.read_text(), config_yaml) if saved.exists() else []
    except (OSError, UnicodeDecodeError, yaml.YAMLError, AttributeError) as e:  # damaged: the run cannot be checked
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise checkpoint.CheckpointError(
            f"{saved} cannot be read ({why}), so the finished run in {run_dir} cannot be checked against this config; "
            f"its results are kept: restore {CONFIG} or choose a new output directory"
        ) from None
    if differences:
        raise checkpoint.CheckpointError(
            f"{run_dir} holds a finished run of a different config: {'; '.join(differences[:12])}. "
            "Choose a new output directory for this one"
        )
    try:
        read_eval_table(Path(run_dir) / EVAL_TABLE)
    except (OSError, ValueError) as e:  # its results are damaged: say so, never report it as finished
        raise checkpoint.CheckpointError(
            f"{run_dir} is marked finished but its results cannot be read ({e}); move the directory away to train the run again"
        ) from None
    return status


def _refuse_if_results_of_a_finished_run(run_dir: Path, config_yaml: str) -> None:
    """status.json is unreadable (it is written atomically, so something else damaged it). If eval.csv
    reaches the run's last step, the run had finished and deleted its checkpoints: training again
    would start over and overwrite its results, so refuse. Otherwise the run goes on as any run
    whose status is unknown (from its checkpoint, or from the start). The last step is the one of the
    config the run trained with (its config.yaml), else this command's."""
    saved = run_dir / CONFIG
    try:
        total = int(yaml.safe_load(saved.read_text() if saved.exists() else config_yaml)["train"]["total_steps"])
        last = read_eval_table(run_dir / EVAL_TABLE)[-1]["env_step"]
    except (OSError, ValueError, KeyError, IndexError, TypeError, yaml.YAMLError):
        return
    if last >= total and not checkpoint.checkpoint_dir(run_dir).exists():
        raise checkpoint.CheckpointError(
            f"{run_dir / STATUS} cannot be read, but {EVAL_TABLE} reaches the run's last step ({last}) and no checkpoint "
            f"is left: the run had finished, and training again would overwrite its results. Repair {STATUS} "
            '(e.g. {"status": "finished"}) or move the directory away'
        )


class RunDirBusy(ConfigError):
    """Another process holds the run directory; its files, status.json included, are not ours to touch."""


class RunLock:
    """An exclusive lock on a run directory: two processes never train into the same one.

    flock is released by the kernel when the holder dies, even by SIGKILL, so a killed run never
    leaves a stale lock behind.
    """

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / ".lock"
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(self._fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(self._fd)
            raise RunDirBusy(
                f"another klperbench process (pid {holder}) is training in {self.path.parent}; wait for it or use another directory"
            ) from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def keep_hydra_files(run_dir: Path) -> None:
    """Copy .hydra/ (what Hydra wrote for the command now training here) to .hydra-accepted/.

    Hydra rewrites .hydra/ before a job's own checks run, so a command refused in this directory (a
    finished run of another config, a checkpoint of another seed, another process training here) would
    leave .hydra/ describing a run that never happened: the report would group the run by it and
    `resume=` would replay it. `restore_hydra_files` puts this copy back.
    """
    source, kept = Path(run_dir) / HYDRA_FILES, Path(run_dir) / ACCEPTED_HYDRA_FILES
    if not source.is_dir():  # a run built by a script (compose() and Trainer), not by Hydra
        return
    kept.mkdir(exist_ok=True)
    for f in source.glob("*.yaml"):
        write_text_atomic(kept / f.name, f.read_text())


def restore_hydra_files(run_dir: Path) -> None:
    """.hydra/ as the command that trained here left it (`keep_hydra_files`), where another rewrote it."""
    kept = Path(run_dir) / ACCEPTED_HYDRA_FILES
    for f in kept.glob("*.yaml") if kept.is_dir() else []:
        target = Path(run_dir) / HYDRA_FILES / f.name
        text = f.read_text()
        if not target.exists() or target.read_text() != text:
            write_text_atomic(target, text)


def record_failure(run_dir: Path, e: BaseException) -> None:
    """status.json says failed, with the error, unless the run itself already said so; .hydra/ is put
    back as the run that trained here had it (`restore_hydra_files`).

    A finished run's status stays (a refused attempt to reuse its directory does not undo it), and
    so does that of a directory another process is training in.
    """
    restore_hydra_files(run_dir)
    if isinstance(e, RunDirBusy):
        return
    if (Path(run_dir) / STATUS).exists() and read_status(run_dir) is None:
        return  # damaged before this run could say anything (it writes atomically): left for the user to see
    current = (read_status(run_dir) or {}).get("status")
    if current not in ("failed", "finished"):
        write_status(Path(run_dir), status="failed", error=f"{type(e).__name__}: {e}")


def is_fresh(run_dir: Path) -> bool:
    """True if run_dir holds only what Hydra wrote for this command (no earlier run's files)."""
    return all(p.name in (".hydra", LOG) for p in Path(run_dir).iterdir())


def remove_refused(run_dir: Path) -> None:
    """Delete the directory Hydra made for a command refused before training (and an `outputs/runs`
    or `outputs` above it that is left empty)."""
    shutil.rmtree(run_dir, ignore_errors=True)
    for parent in (run_dir.parent, run_dir.parent.parent):
        if parent.name not in ("runs", "outputs"):
            break
        try:
            parent.rmdir()  # outputs/runs and outputs, if Hydra made them for this command alone
        except OSError:
            break


def exit_status(e: BaseException, run_dirs: list[Path], label: str = "", record: bool = True) -> int | None:
    """The one mapping from how a run, or a group's runs, stopped to its exit status and last line on
    stderr (the command line's runs, a sweep's child jobs and a group's child process all use it):

    | stopped by | status.json | last line | exit |
    |---|---|---|---|
    | Preempted (SIGTERM, SIGUSR1, SIGUSR2) | preempted (by the loop) | klperbench: preempted: ... | 75 |
    | KlperbenchError (bad input, plugin, divergence) | failed, with the message | klperbench: error: [label: ]... | 2 (3: divergence) |
    | KeyboardInterrupt (a second Ctrl-C) | failed | where the run can continue from | 130 |
    | anything else (a bug) | failed, with the error | (the traceback follows) | None: the caller re-raises, exit 1 |

    `record=False`: nothing is written (a run refused before it began leaves no directory behind)."""
    if isinstance(e, Preempted):
        print(f"klperbench: preempted: {e}", file=sys.stderr, flush=True)
        return e.exit_code
    if record:
        for d in run_dirs:
            try:
                record_failure(d, e)
            except OSError as written:  # a full disk: the run said what it could before it stopped
                if not is_disk_full(written):
                    raise
    if isinstance(e, KlperbenchError):
        print(f"klperbench: error: {label}{e}", file=sys.stderr, flush=True)
        return e.exit_code
    if isinstance(e, KeyboardInterrupt):
        for d in run_dirs:
            print(interrupted_message(d), file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    return None


def resume_point(run_dir: Path) -> str:
    """Where a run that stopped can resume from, in words (its newest checkpoint's env step)."""
    try:
        info = checkpoint.manifest(run_dir)
    except checkpoint.CheckpointError:
        info = None
    return f"its newest checkpoint is at env step {info['env_step']}" if info else "it had written no checkpoint"


def interrupted_message(run_dir: Path) -> str:
    """What a run stopped at once (second Ctrl-C) tells the user: where it can continue from."""
    try:
        info = checkpoint.manifest(run_dir)
    except checkpoint.CheckpointError:
        info = None
    if not info:
        return f"klperbench: stopped at once; {run_dir} has no checkpoint, so the same command starts over"
    return (
        f"klperbench: stopped at once; the newest checkpoint is at env step {info['env_step']}: "
        f"to continue, run the same command again or: klperbench resume={run_dir}"
    )


def result_line(result: RunResult) -> str:
    """The run's last line: where it is, its final return (the mean of its last evaluations: table.py's
    one definition), its last and first evaluations (to show the learning), and its recording."""
    evals = result.evaluations
    if result.already_finished:
        return f"klperbench: {result.run_dir} already finished ({final_words(evals)}); not training again; recording: {result.recording}"
    first = f", from {evals[0]['return_mean']:.2f} at step {evals[0]['env_step']}" if len(evals) > 1 else ""
    resumed = f", resumed from env step {result.resumed_from}" if result.resumed_from is not None else ""
    last = f"; last evaluation {evals[-1]['return_mean']:.2f} at step {evals[-1]['env_step']}{first}" if evals else ""
    return f"klperbench: finished {result.run_dir} ({final_words(evals)}{last}{resumed}); recording: {result.recording}"


def final_words(evals: list[dict]) -> str:
    """'final return 61.20 (mean of the evaluations at steps 4000, 5000, 6000)', as every summary says it."""
    window = evals[-FINAL_WINDOW:]
    steps = ", ".join(str(e["env_step"]) for e in window)
    final = final_return([e["return_mean"] for e in evals])
    return f"final return {final:.2f} (mean of the evaluations at step{'s' * (len(window) > 1)} {steps})"
