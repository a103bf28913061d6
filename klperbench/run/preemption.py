"""Preemption and Ctrl-C: SIGTERM, SIGUSR1, SIGUSR2 and SIGINT ask a run to checkpoint and stop.

SLURM sends SIGTERM when it preempts or cancels a job and, with `--signal=USR1@120` (or submitit's
USR2), a user signal shortly before the time limit. The handler only sets a flag; the training loop
checks it after each environment step, writes a checkpoint there (a consistent point: no half-done
update) and raises `Preempted`, whose exit status is EXIT_REQUEUE. Rerunning the same command then
continues from that checkpoint.

Ctrl-C (SIGINT) does the same with exit status EXIT_INTERRUPTED (130, the shell's 128 + 2); a second
Ctrl-C before the checkpoint is written stops at once (KeyboardInterrupt), keeping the previous one.
"""

from __future__ import annotations

import signal
import threading

from klperbench.errors import KlperbenchError

EXIT_REQUEUE = 75  # EX_TEMPFAIL: "try again later"; see docs/clusters.md
EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for a Ctrl-C
SIGNALS = tuple(s for s in (signal.SIGTERM, getattr(signal, "SIGUSR1", None), getattr(signal, "SIGUSR2", None)) if s)


class Preempted(KlperbenchError):
    """The run was asked to stop by a signal and wrote a checkpoint to resume from."""

    exit_code = EXIT_REQUEUE

    def __init__(self, message: str, signum: int | None = None, step: int | None = None):
        super().__init__(message)
        self.step = step  # the env step of the checkpoint written before stopping
        if signum == signal.SIGINT:
            self.exit_code = EXIT_INTERRUPTED


class StopRequest:
    """Context manager that turns the preemption signals into a flag (main thread only)."""

    def __init__(self):
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (*SIGNALS, signal.SIGINT):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if signum == signal.SIGINT and self.signum == signal.SIGINT:
            signal.signal(signal.SIGINT, signal.default_int_handler)
            raise KeyboardInterrupt("a second Ctrl-C: stopped at once, without a new checkpoint")
        if signum == signal.SIGINT:
            import sys

            print(
                "\nklperbench: Ctrl-C: finishing this step and writing a checkpoint (Ctrl-C again to stop at once)",
                file=sys.stderr,
                flush=True,
            )
        self.signum = self.signum or signum

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str:
        if self.signum == signal.SIGINT:
            return "Ctrl-C (SIGINT)"
        return signal.Signals(self.signum).name if self.signum else ""

    def __exit__(self, *exc) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()
