"""Progress of one run: a tqdm bar on a terminal, plain periodic log lines otherwise.

The log lines always reach the run's klperbench.log: under the bar they go to the log files alone
(the root logger's file handlers, which Hydra and the sweep job set up), so the terminal shows the
bar and the file keeps the history.
"""

from __future__ import annotations

import logging
import sys
import time

log = logging.getLogger("klperbench")


LINE = "%s: step %d/%d, %.0f steps/s, last eval return %s"
# a member of a group makes one env step per group step: its steps/s is the group's divided by K
GROUP_LINE = "%s: step %d/%d, %.0f steps/s (its group of %d: %.0f env steps/s), last eval return %s"


def to_log_files(msg: str, *args) -> None:
    """Write one INFO record to the log files only (not to the terminal the bar is drawn on)."""
    record = log.makeRecord(log.name, logging.INFO, __file__, 0, msg, args, None)
    seen = set()
    logger: logging.Logger | None = log
    while logger is not None:
        for handler in logger.handlers:
            if isinstance(handler, logging.FileHandler) and id(handler) not in seen:
                seen.add(id(handler))
                handler.handle(record)
        logger = logger.parent if logger.propagate else None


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
                total=total,
                initial=start,
                desc=label,
                unit="step",
                smoothing=0.05,
                dynamic_ncols=sized,
                ncols=None if sized else 100,
                nrows=None if sized else 20,
            )

    def update(self, step: int, steps_per_second: float, group: tuple[int, float] | None = None) -> None:
        """Called at each flush with the number of steps done; `group`: (K, the group's env steps/s)
        where the run trains in a group of K > 1."""
        if self._bar is not None:
            self._bar.update(step - self._last_step)
            if self.last_return is not None:
                self._bar.set_postfix(eval_return=f"{self.last_return:.1f}", refresh=False)
        now = time.perf_counter()
        if self.mode != "none" and (now - self._last_line >= self.every_s or step >= self.total):
            ret = "n/a" if self.last_return is None else f"{self.last_return:.2f}"
            line, args = (
                (LINE, (self.label, step, self.total, steps_per_second, ret))
                if group is None
                else (GROUP_LINE, (self.label, step, self.total, steps_per_second, *group, ret))
            )
            if self._bar is None:
                log.info(line, *args)
            else:
                to_log_files(line, *args)
            self._last_line = now
        self._last_step = step

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
