"""Progress of one run: a tqdm bar on a terminal, plain periodic log lines otherwise."""

from __future__ import annotations

import logging
import sys
import time

log = logging.getLogger("klperbench")


class Progress:
    def __init__(self, total: int, mode: str, every_s: float, label: str, start: int = 0):
        if mode == "auto":
            mode = "bar" if sys.stderr.isatty() else "lines"
        if mode not in ("bar", "lines", "none"):
            from klperbench.errors import ConfigError

            raise ConfigError(f"log.progress={mode!r}; choose one of auto, bar, lines, none")
        self.mode, self.total, self.every_s, self.label = mode, total, every_s, label
        self.last_return: float | None = None
        self._t0 = self._last_line = time.perf_counter()
        self._last_step = start  # a resumed run starts where its checkpoint is
        self._bar = None
        if mode == "bar":
            import os

            from tqdm import tqdm

            # A terminal that reports a 0 x 0 size (a bare pty) would hide the bar: assume 100 x 20 there.
            try:
                size = os.get_terminal_size(sys.stderr.fileno())
                sized = size.columns > 0 and size.lines > 0
            except OSError:
                sized = False
            self._bar = tqdm(
                total=total, initial=start, desc=label, unit="step", smoothing=0.05, dynamic_ncols=sized,
                ncols=None if sized else 100, nrows=None if sized else 20,
            )

    def update(self, step: int, steps_per_second: float) -> None:
        """Called at each flush with the number of steps done."""
        if self._bar is not None:
            self._bar.update(step - self._last_step)
            if self.last_return is not None:
                self._bar.set_postfix(eval_return=f"{self.last_return:.1f}", refresh=False)
        elif self.mode == "lines":
            now = time.perf_counter()
            if now - self._last_line >= self.every_s or step >= self.total:
                ret = "n/a" if self.last_return is None else f"{self.last_return:.2f}"
                log.info("%s: step %d/%d, %.0f steps/s, last eval return %s", self.label, step, self.total, steps_per_second, ret)
                self._last_line = now
        self._last_step = step

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
