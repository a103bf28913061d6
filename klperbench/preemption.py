"""Preemption: SIGTERM, SIGUSR1 and SIGUSR2 ask a run to checkpoint and stop.

SLURM sends SIGTERM when it preempts or cancels a job and, with `--signal=USR1@120` (or submitit's
USR2), a user signal shortly before the time limit. The handler only sets a flag; the training loop
checks it after each environment step, writes a checkpoint there (a consistent point: no half-done
update) and raises `Preempted`, whose exit status is EXIT_REQUEUE. Rerunning the same command then
continues from that checkpoint.
"""

from __future__ import annotations

import signal
import threading

from klperbench.errors import KlperbenchError

EXIT_REQUEUE = 75  # EX_TEMPFAIL: "try again later"; see README, "Clusters and preemption"
SIGNALS = tuple(s for s in (signal.SIGTERM, getattr(signal, "SIGUSR1", None), getattr(signal, "SIGUSR2", None)) if s)


class Preempted(KlperbenchError):
    """The run was asked to stop by a signal and wrote a checkpoint to resume from."""

    exit_code = EXIT_REQUEUE


class StopRequest:
    """Context manager that turns the preemption signals into a flag (main thread only)."""

    def __init__(self):
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        self.signum = signum

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else ""

    def __exit__(self, *exc) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()
