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


LINE = "%s: step %d/%d, %.0f steps/s, %s left, last eval return %s"
# a member of a group makes one env step per group step: its steps/s is the group's divided by K
GROUP_LINE = "%s: step %d/%d, %.0f steps/s (its group of %d: %.0f env steps/s), %s left, last eval return %s"


def duration(seconds: float) -> str:
    """'45 s', '12 min', '3 h 20 min', '2 d 4 h': a time to wait, to the precision worth saying."""
    if not seconds < float("inf"):
        return "unknown"
    seconds = max(0.0, seconds)
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 600:
        minutes, rest = divmod(round(seconds), 60)
        return f"{minutes} min {rest} s" if rest else f"{minutes} min"
    minutes = seconds / 60
    if minutes < 90:
        return f"{minutes:.0f} min"
    hours, minutes = divmod(int(minutes), 60)
    if hours < 48:
        return f"{hours} h {minutes} min" if minutes else f"{hours} h"
    days, hours = divmod(hours, 24)
    return f"{days} d {hours} h" if hours else f"{days} d"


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

    def update(self, step: int, steps_per_second: float, group: tuple[int, float] | None = None, line: bool | None = None) -> None:
        """The steps done; `group`: (K, the group's env steps/s) where the run trains in a group of K > 1.
        `line`: log a progress line (True), not (False), or where every_s has passed or the run ends (None)."""
        if self._bar is not None:
            self._bar.update(step - self._last_step)
            if self.last_return is not None:
                self._bar.set_postfix(eval_return=f"{self.last_return:.1f}", refresh=False)
        now = time.perf_counter()
        due = (now - self._last_line >= self.every_s or step >= self.total) if line is None else line
        if self.mode != "none" and due:
            ret = "n/a" if self.last_return is None else f"{self.last_return:.2f}"
            left = duration((self.total - step) / steps_per_second if steps_per_second > 0 else float("inf"))
            line, args = (
                (LINE, (self.label, step, self.total, steps_per_second, left, ret))
                if group is None
                else (GROUP_LINE, (self.label, step, self.total, steps_per_second, *group, left, ret))
            )
            if self._bar is None:
                log.info(line, *args)
            else:
                to_log_files(line, *args)
            self._last_line = now
        self._last_step = step

    def close(self, step: int | None = None) -> None:
        """The bar ends at `step` where given: where the run stopped, not at its last flush."""
        if self._bar is not None:
            if step is not None and step != self._last_step:
                self._bar.update(step - self._last_step)
                self._last_step = step
            self._bar.close()
