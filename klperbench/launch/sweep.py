"""Fault-isolated sweeps: each multirun job trains in its own child process, and the sweep ends with
a summary of the jobs that did not finish and the command that re-runs only them.

    launcher (basic, joblib, submitit, ray) --> hydra_main(cfg) in the launcher's process
        --> run_isolated(cfg, run_dir): python -m klperbench.launch.job <run_dir>   (the training; forked
            from this process where that is safe: child.py)
    SweepReport.on_multirun_end --> summary of <sweep dir>/*/status.json

A job that raises, diverges, is refused a plugin, or is killed outright (SIGKILL, the OOM killer, a
segfault in a simulator) ends only its child: its launcher process records the failure in the job's
status.json and returns, so every other job runs to the end and keeps its results, whatever the
launcher. Preemption signals reaching the launcher's process are forwarded to the child, which
checkpoints and exits with EXIT_REQUEUE; under submitit the job is then requeued through submitit's
own handler, so the requeued job resumes from that checkpoint.
"""

from __future__ import annotations

import logging
import os
import re
import shlex
import signal
import statistics
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from klperbench.errors import CheckpointError
from klperbench.files import write_text_atomic
from klperbench.launch import child as job_child
from klperbench.launch.clock import SweepClock
from klperbench.launch.job import JOB_CONFIG
from klperbench.recording.table import FINAL_WINDOW, final_return, read_eval_table
from klperbench.report.collect import find_runs, group
from klperbench.run.preemption import EXIT_INTERRUPTED, EXIT_REQUEUE, SIGNALS
from klperbench.run.rundir import EVAL_TABLE, STATUS, finished_status, read_status, restore_hydra_files, resume_point, write_status

log = logging.getLogger("klperbench")

DRIVER_PID: int | None = None  # the process that runs the sweep (set by cli.main)
_sweep_dir: Path | None = None
last_summary: SweepSummary | None = None


def _submitit_requeue_handler(previous: dict):
    """submitit's checkpoint-and-requeue handler, if this process is a submitit job."""
    try:
        from submitit.core.job_environment import JobEnvironment
    except ImportError:
        return None, None
    sig = JobEnvironment._usr_sig()
    handler = previous.get(sig, signal.getsignal(sig))
    if getattr(handler, "__name__", "") == "checkpoint_and_try_requeue":
        return sig, handler
    return None, None


def run_isolated(cfg: DictConfig, run_dir: Path) -> float | None:
    """Train one sweep job in a child process; never raises for the job's own failure."""
    run_dir.mkdir(parents=True, exist_ok=True)
    config_yaml = OmegaConf.to_yaml(cfg, resolve=True)
    try:
        done = finished_status(run_dir, config_yaml)
    except CheckpointError:
        done = None  # the child says so, as one message, and exits 2
    if done is not None:
        restore_hydra_files(run_dir)  # .hydra/ as the run that trained here had it, not this visit's
        final = status_final_return(done)
        print(f"klperbench: {run_dir} already finished (final return {final:.2f}); not training again", flush=True)
        return final
    write_text_atomic(run_dir / JOB_CONFIG, config_yaml)
    child = job_child.start([run_dir])
    rc, received, previous = _wait_forwarding_signals(child, SweepClock(run_dir.parent, float(cfg.log.progress_every_s)))
    return _outcome(run_dir, rc, received, previous)


def _wait_forwarding_signals(child: subprocess.Popen, clock=None) -> tuple[int, list[int], dict]:
    """Wait for the job's child, passing the preemption signals on to it: (exit status, signals
    received, the handlers that were in place before)."""
    received: list[int] = []
    previous: dict = {}

    def forward(signum, frame):
        received.append(signum)
        try:
            child.send_signal(signum)
        except ProcessLookupError:
            pass

    def interrupt(signum, frame):
        # A Ctrl-C at the terminal reaches the child too (same process group): do not send it a second
        # one, which would stop it at once instead of letting it checkpoint.
        received.append(signum)
        if not _own_process_group(child.pid):
            forward(signum, frame)

    on_main_thread = threading.current_thread() is threading.main_thread()
    if on_main_thread:
        for sig in SIGNALS:
            previous[sig] = signal.signal(sig, forward)
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, interrupt)
    try:
        while True:
            try:
                return child.wait(timeout=1.0), received, previous
            except subprocess.TimeoutExpired:
                if clock is not None:
                    clock.poll()  # the sweep's progress line
    finally:
        if on_main_thread:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def _outcome(run_dir: Path, rc: int, received: list[int], previous: dict) -> float | None:
    """The job's final return, its failure recorded, or the sweep stopped (Ctrl-C, preemption)."""
    if rc == 0:
        return status_final_return(read_status(run_dir) or {})
    if rc < 0:  # killed by a signal: the child could not record it itself
        name = signal.Signals(-rc).name
        record_killed(run_dir, name)
        log.error("job %s was killed by %s", run_dir.name, name)
        return None
    if signal.SIGINT in received:
        raise SystemExit(EXIT_INTERRUPTED)  # Ctrl-C stops the whole sweep; the summary says where each job is
    if rc == EXIT_INTERRUPTED:
        return None  # a Ctrl-C sent to this job alone: it checkpointed; the sweep goes on
    if rc == EXIT_REQUEUE:
        usr_sig, requeue = _submitit_requeue_handler(previous)
        if requeue is not None:
            log.warning("job %s checkpointed after a preemption signal; requeueing it through submitit", run_dir.name)
            requeue(usr_sig, None)  # requeues and exits this process
        if received and os.getpid() == DRIVER_PID:
            raise SystemExit(EXIT_REQUEUE)  # the basic launcher's own process was signalled: stop the sweep
        return None
    log.error("job %s failed with exit status %d (see its status.json and klperbench.log)", run_dir.name, rc)
    return None


def record_killed(run_dir: Path, signal_name: str, whose: str = "") -> None:
    """status.json of a job whose process a signal killed (it could not say so itself): failed, with
    where it can resume from."""
    write_status(run_dir, status="failed", error=f"killed by {signal_name}{whose}; {resume_point(run_dir)}", killed_by=signal_name)


def _own_process_group(pid: int) -> bool:
    """True if process `pid` is in this process's group (a terminal's signals reach both)."""
    try:
        return os.getpgid(pid) == os.getpgrp()
    except OSError:
        return False


@dataclass
class JobState:
    path: Path
    status: str
    error: str | None


@dataclass
class SweepSummary:
    sweep_dir: Path
    jobs: list[JobState]

    @property
    def unfinished(self) -> list[JobState]:
        return [j for j in self.jobs if j.status != "finished"]

    @property
    def exit_code(self) -> int:
        bad = self.unfinished
        if not bad:
            return 0
        return EXIT_REQUEUE if all(j.status == "preempted" for j in bad) else 1

    def text(self) -> str:
        bad = self.unfinished
        lines = [f"klperbench: sweep {self.sweep_dir}: {len(self.jobs) - len(bad)} of {len(self.jobs)} jobs finished"]
        lines += results_table(self.sweep_dir)
        report = f"klperbench-report {shlex.quote(str(self.sweep_dir))}"
        if not bad:
            return "\n".join([*lines, f"report (figures, tables, statistics): {report}"])
        lines[0] += f", {len(bad)} did not:"
        lines[1:1] = [f"  {j.path.name}: {j.status}" + (f": {_without_hint(j.error)}" if j.error else "") for j in bad]
        lines.append("re-run only these (finished jobs are skipped, the others resume from their newest checkpoint):")
        lines.append(f"  klperbench resume={shlex.quote(str(self.sweep_dir))}")
        lines.append("or one of them alone:")
        lines.append(f"  klperbench resume={shlex.quote(str(bad[0].path))}")
        lines.append(f"report of the finished jobs so far (figures, tables, statistics; the others marked incomplete): {report}")
        return "\n".join(lines)


def _without_hint(error: str) -> str:
    """A job's error without the resume command it ends with (the summary says that command once)."""
    return re.split(r"; (?:to continue, )?run the same command again or: klperbench resume=", error)[0]


def results_table(sweep_dir: Path) -> list[str]:
    """Final evaluation return per line (runs that differ only in the seed), finished runs only."""
    try:
        lines = [line for line in group(find_runs([sweep_dir])) if line.finished]
    except Exception as e:  # the summary must not fail because one run's files are odd
        return [f"  (no results table: {type(e).__name__}: {e})"]
    if not lines:
        return []
    out = [f"final return (a run's mean of its last {FINAL_WINDOW} evaluations), mean ± std over seeds (ddof=1):"]
    width = max(len(f"{line.task}  {line.label}") for line in lines)
    for line in lines:
        finals = [final_return(r.returns) for r in line.finished]
        spread = f" ± {_std(finals):.1f}" if len(finals) > 1 else ""
        seeds = f"{len(finals)} seed{'s' if len(finals) > 1 else ''}"
        missing = f", {len(line.incomplete)} unfinished" if line.incomplete else ""
        missing += f", {len(line.repeats)} repeated seed(s) not counted" if line.repeats else ""
        out.append(f"  {f'{line.task}  {line.label}'.ljust(width)}  {sum(finals) / len(finals):10.1f}{spread}  ({seeds}{missing})")
    return out


def status_final_return(status: dict) -> float | None:
    """A finished run's final return from its status.json (`final_eval_return`: what runs before the one
    definition, table.final_return, wrote: their last evaluation)."""
    return status.get("final_return", status.get("final_eval_return"))


def _std(values: list[float]) -> float:
    return statistics.stdev(values)


def summarize(sweep_dir: Path) -> SweepSummary:
    jobs = []
    for d in sorted((p for p in Path(sweep_dir).iterdir() if (p / ".hydra").is_dir()), key=_job_order):
        s = read_status(d)
        if s is not None:
            status, error = s.get("status", "unknown"), s.get("error")
        elif not (d / STATUS).exists():
            status, error = "not started", "the job never began training (see its klperbench.log)"
        else:
            status, error = "unreadable status", f"{d / 'status.json'} is not a JSON object"
        if status == "running":
            status, error = "killed", "status.json still said 'running' when the sweep ended"
        if status == "finished":
            try:
                read_eval_table(d / EVAL_TABLE)
            except (OSError, ValueError) as e:  # finished once, but its results are damaged: not counted
                status, error = "finished, results unreadable", str(e)
        jobs.append(JobState(d, status, error))
    return SweepSummary(Path(sweep_dir), jobs)


def _job_order(path: Path):
    head = path.name.split("_", 1)[0]
    return (int(head), path.name) if head.isdigit() else (1 << 30, path.name)


class SweepReport(Callback):
    """Hydra callback (conf/config.yaml): remembers the sweep dir, prints the summary at the end."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        global _sweep_dir
        _sweep_dir = Path(str(config.hydra.sweep.dir))

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        report()


def report() -> SweepSummary | None:
    """Print the summary of the sweep this process ran (if it ran one)."""
    global last_summary
    if _sweep_dir is None or not _sweep_dir.is_dir():
        return None
    last_summary = summarize(_sweep_dir)
    print(last_summary.text(), file=sys.stderr if last_summary.unfinished else sys.stdout, flush=True)
    return last_summary
