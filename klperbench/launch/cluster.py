"""Where an ensemble launcher's groups train: child processes on this machine, or one cluster job
per group: through submitit (`hydra.launcher.cluster=slurm`: one SLURM array task per group; `local`:
submitit's local executor, the same path on one machine, which the tests run), or one Ray task per
group (`cluster=ray`, on a running Ray cluster or a local instance).

    here:     python -m klperbench.launch.job DIR_1 ... DIR_K       groups_at_once children at a time
    cluster:  executor.batch(): GroupJob([DIR_1 ... DIR_K]) per group (a SLURM array of len(groups) tasks)
              each cluster job: GroupJob() -> python -m klperbench.launch.job DIR_1 ... DIR_K, signals passed on
    preemption or time limit (SLURM's USR2, signal_delay_s before the end): the group's child
              checkpoints every member and exits 75; submitit's own handler then requeues the cluster job
              (GroupJob.checkpoint), and the requeued cluster job resumes every member from its checkpoint.

A group's process that is killed (SIGKILL, the OOM killer, a lost node) leaves each unfinished member
failed with its newest checkpoint named, so `klperbench resume=<sweep dir>` resumes every member. On a
cluster the group's child dies with its cluster job (never an orphan still training into the run directories),
and Ray runs a task whose worker or node was lost again, up to `max_num_timeout` times: the new Ray task
resumes every member from its newest checkpoint.
"""

from __future__ import annotations

import ctypes
import logging
import signal
import time
from pathlib import Path

from klperbench.launch import child as job_child
from klperbench.launch.executor import executor, ray_init_arguments
from klperbench.launch.sweep import _submitit_requeue_handler, _wait_forwarding_signals, record_killed, resume_point
from klperbench.run.preemption import EXIT_INTERRUPTED, EXIT_REQUEUE, SIGNALS
from klperbench.run.rundir import read_status, write_status

log = logging.getLogger("klperbench")


def run_here(planned: list[list[Path]], at_once: int, clock=None) -> None:
    """One child process per group, at most `at_once` at a time, with the preemption signals and
    Ctrl-C passed on as sweep.py does; a killed child's unfinished members are marked failed."""
    pending, running, received = list(planned), {}, []

    def forward(signum, frame):
        received.append(signum)
        for child in running.values():
            if signum != signal.SIGINT:  # a terminal's Ctrl-C reached the children already (same process group)
                child.send_signal(signum)

    previous = {sig: signal.signal(sig, forward) for sig in (*SIGNALS, signal.SIGINT)}
    try:
        while pending or running:
            while pending and len(running) < at_once and not received:
                dirs = pending.pop(0)
                running[tuple(dirs)] = job_child.start(dirs)
            if not running:
                break
            for dirs, child in list(running.items()):
                rc = child.poll()
                if rc is not None:
                    del running[dirs]
                    outcome(list(dirs), rc)
            if clock is not None:
                clock.poll()
            time.sleep(0.2)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if signal.SIGINT in received:
        raise SystemExit(EXIT_INTERRUPTED)
    if received:
        raise SystemExit(EXIT_REQUEUE)


def outcome(dirs: list[Path], rc: int) -> None:
    """Say how a group's child ended; a child killed by a signal could not record it itself."""
    if rc >= 0:
        if rc not in (0, EXIT_REQUEUE, EXIT_INTERRUPTED):
            log.error("group of %d runs ended with exit status %d (see each run's status.json and klperbench.log)", len(dirs), rc)
        return
    name = signal.Signals(-rc).name
    for run_dir in unfinished(dirs):
        record_killed(run_dir, name, " (its group's process)")
    log.error("the process of a group of %d runs was killed by %s", len(dirs), name)


def unfinished(dirs: list[Path]) -> list[Path]:
    return [d for d in dirs if (read_status(d) or {}).get("status") not in ("finished", "failed")]


def die_with_parent() -> None:
    """In a cluster job's child (preexec_fn): SIGKILL when the cluster job's process dies (Linux
    PR_SET_PDEATHSIG), so a lost cluster job leaves no child training on into the run directories that its
    retry resumes (the retry's RunLock would otherwise find them busy)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # not Linux: the child outlives a killed cluster job, as any process would
        pass


class GroupJob:
    """One group as the callable of a cluster job (a submitit job, a Ray task): pickled, run there,
    and under submitit requeued as itself after a preemption or time-limit signal (`checkpoint`)."""

    def __init__(self, dirs: list[Path]):
        self.dirs = [str(d) for d in dirs]

    def __call__(self) -> int:
        child = job_child.start([Path(d) for d in self.dirs], preexec=die_with_parent)
        rc, received, previous = _wait_forwarding_signals(child)
        if rc == EXIT_REQUEUE and received:
            usr_sig, requeue = _submitit_requeue_handler(previous)
            if requeue is not None:
                log.warning("group of %d runs checkpointed after a preemption signal; requeueing it through submitit", len(self.dirs))
                requeue(usr_sig, None)  # requeues the cluster job and exits this process
        outcome([Path(d) for d in self.dirs], rc)
        return rc

    def checkpoint(self, *args, **kwargs):
        from submitit.helpers import DelayedSubmission

        return DelayedSubmission(self, *args, **kwargs)  # the same group: each member resumes from its checkpoint


def run_on_cluster(planned: list[list[Path]], options, folder: Path, threads: int) -> None:
    """One submitit job per group (one array on SLURM), then wait for all of them. A cluster job that fails
    without its members saying so (killed, its node lost) leaves them failed, resumable."""
    ex = executor(options, folder, threads)  # options were checked before anything was written (preflight)
    with ex.batch():
        jobs = [ex.submit(GroupJob(dirs)) for dirs in planned]
    log.info(
        "ensemble launcher: %d group%s submitted to submitit's %s executor (job ids %s; logs in %s)",
        len(jobs),
        "s" * (len(jobs) != 1),
        options.cluster,
        ", ".join(str(j.job_id) for j in jobs),
        folder,
    )
    for job, dirs in zip(jobs, planned):
        try:
            job.result()
        except Exception as e:  # submitit's FailedJobError / UncompletedJobError: the cluster job itself failed
            cluster_job_failed(dirs, f"cluster job {job.job_id}", e)


def cluster_job_failed(dirs: list[Path], what: str, e: Exception) -> None:
    """A group's cluster job died without its members saying so: each unfinished member failed,
    with where it resumes from."""
    reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    for run_dir in unfinished(dirs):
        write_status(run_dir, status="failed", error=f"its group's {what} failed ({reason}); {resume_point(run_dir)}")
    log.error("the %s of a group of %d runs failed: %s", what, len(dirs), reason)


def train_group(dirs: list[str]) -> int:
    """A group trained where this function runs (a Ray task): its child, signals passed on."""
    return GroupJob([Path(d) for d in dirs])()


def run_on_ray(planned: list[list[Path]], options, threads: int) -> None:
    """One Ray task per group (each takes `threads` CPUs), then wait for all of them. A task whose worker
    or node is lost runs again (Ray's max_retries = max_num_timeout), resuming its members; one that
    still fails leaves its unfinished members failed, resumable."""
    import ray

    if not ray.is_initialized():
        try:
            ray.init(**ray_init_arguments(options))
        except Exception as e:  # no cluster at that address, a token it wants, a local start that failed
            for dirs in planned:
                cluster_job_failed(dirs, f"Ray start (ray.init({ray_init_arguments(options)}))", e)
            return
    task = ray.remote(num_cpus=threads, max_retries=int(options.max_num_timeout))(train_group)
    refs = [task.remote([str(d) for d in dirs]) for dirs in planned]
    log.info("ensemble launcher: %d group%s submitted as Ray tasks", len(refs), "s" * (len(refs) != 1))
    for ref, dirs in zip(refs, planned):
        try:
            ray.get(ref)
        except Exception as e:  # ray.exceptions.WorkerCrashedError, TaskError, ...
            cluster_job_failed(dirs, "Ray task", e)
