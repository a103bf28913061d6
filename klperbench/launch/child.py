"""A job's child process (a sweep job, an ensemble group): forked from the launcher's process where
that is safe, else a new interpreter, with the same exit status, signals and output either way.

    start(dirs) --fork--> the child begins as a new process would (signal handlers, logging and exit
                          handlers of its own: nothing of the launcher's runs there) and runs
                          job.main(dirs); its status is what `python -m klperbench.launch.job` would exit with
                --exec--> python -m klperbench.launch.job DIR_1 ... DIR_K

A forked child finds torch, Hydra, the simulators and every plugin already imported (seconds saved per
child, each job or group of a sweep). Only the `klperbench` command's own process forks (cli/main.py
calls `forks_from_here` as it starts: its threads are then its main one and the BLAS pool numpy starts,
which is fork-safe), and only while it runs no other: a thread pool started since (torch's OpenMP pool
after a parallel op, Rerun's runtime) would be missing in the child, whose first use of it could hang,
and a CUDA context cannot cross a fork. Elsewhere (joblib's, submitit's and Ray's workers) and whenever
`why_not_fork` finds one of these, a new interpreter is started. KLPERBENCH_JOB_START=exec always
starts a new interpreter (for a plugin library that is not fork-safe).
"""

from __future__ import annotations

import atexit
import logging
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from klperbench.errors import KlperbenchError
from klperbench.launch import job
from klperbench.run.preemption import SIGNALS

START = "KLPERBENCH_JOB_START"
START_METHODS = ("fork", "exec")


def command(dirs: list[Path]) -> list[str]:
    """The new interpreter's command line (also what a forked child's sys.argv says)."""
    return [sys.executable, "-m", "klperbench.launch.job", *map(str, dirs)]


def _threads() -> int | None:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return None  # not Linux: never forked


_threads_at_start: int | None = None  # this process's threads when the command began (None: not the command's process)


def forks_from_here() -> None:
    """Called by the `klperbench` command as it starts: its children may be forked from this process."""
    global _threads_at_start
    _threads_at_start = _threads()


def start_method() -> str:
    """KLPERBENCH_JOB_START, checked: fork (where safe, the default) or exec."""
    method = os.environ.get(START, "fork")
    if method not in START_METHODS:
        raise KlperbenchError(f"{START} must be one of {', '.join(START_METHODS)}, got {method!r}")
    return method


def why_not_fork() -> str | None:
    """Why a child must be a new interpreter here, or None where forking this process is safe."""
    if start_method() == "exec":
        return f"{START}=exec"
    if _threads_at_start is None or not hasattr(os, "fork"):
        return "not the klperbench command's own process (a launcher's worker), or no fork on this platform"
    if threading.active_count() > 1 or _threads() != _threads_at_start:
        return "this process runs threads (a library's thread pool) that a forked child would lack"
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_initialized():
        return "CUDA is initialised in this process"
    return None


def start(dirs: list[Path], preexec: Callable[[], None] | None = None):
    """The child training `dirs` (one job, or a group as one ensemble): a Popen, or a ForkedChild with
    the same pid, poll, wait, send_signal and returncode. `preexec` runs in the child before the job."""
    if why_not_fork() is not None:
        return subprocess.Popen(command(dirs), preexec_fn=preexec)
    return fork(lambda: _job(dirs, preexec), command(dirs))


def _job(dirs: list[Path], preexec: Callable[[], None] | None) -> int:
    sys.argv = [job.__file__, *map(str, dirs)]  # as `python -m klperbench.launch.job DIRS` sets it
    if preexec is not None:
        preexec()
    return job.main([str(d) for d in dirs], forked_from=os.getppid())


class ForkedChild:
    """A forked child as sweep.py and cluster.py use a Popen."""

    def __init__(self, pid: int, args: list[str]):
        self.pid, self.args, self.returncode = pid, args, None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)  # -N: killed by signal N, as Popen says
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if end is None else end - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.02 if left is None else min(0.02, left))
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)


def fork(target: Callable[[], int | None], args: list[str]) -> ForkedChild:
    """Run target() in a forked child that exits with its status; signals are blocked across the fork,
    so that none reaches the child before it has a new process's handlers."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()  # else what this process had buffered would be written again by the child
    for handler in _handlers():
        handler.flush()
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, signal.valid_signals())
    pid = os.fork()
    if pid == 0:
        _exit_as_a_process(target, mask)
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    return ForkedChild(pid, args)


def _exit_as_a_process(target: Callable[[], int | None], mask) -> None:
    """In the forked child: begin as a new interpreter would, run target, end as one would; never returns."""
    code = 1
    try:
        _new_process_state()
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        code = _status(target)
        atexit._run_exitfuncs()  # the child's own (Rerun's, say); the launcher's were cleared
        logging.shutdown()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


def _status(target: Callable[[], int | None]) -> int:
    """target's exit status as the interpreter would make it (SystemExit, a traceback, Ctrl-C)."""
    try:
        return _exit_code(target())
    except SystemExit as e:
        return _exit_code(e.code)
    except KeyboardInterrupt:
        traceback.print_exc()
        sys.stderr.flush()
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # Python ends an uncaught Ctrl-C so: killed by SIGINT
        os.kill(os.getpid(), signal.SIGINT)
        return 130
    except BaseException:
        traceback.print_exc()
        return 1


def _exit_code(code) -> int:
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    print(code, file=sys.stderr)
    return 1


def _new_process_state() -> None:
    """What the launcher's process set up and a new interpreter would not have: its signal handlers,
    its log handlers (Hydra's console and job files), its exit handlers."""
    for sig in SIGNALS:
        signal.signal(sig, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for handler in _handlers():
        for logger in _loggers():
            logger.removeHandler(handler)
        handler.close()
    logging.root.setLevel(logging.WARNING)
    atexit._clear()


def _loggers() -> list[logging.Logger]:
    return [logging.root, *(lg for lg in logging.root.manager.loggerDict.values() if isinstance(lg, logging.Logger))]


def _handlers() -> list[logging.Handler]:
    return list({id(h): h for lg in _loggers() for h in lg.handlers}.values())
