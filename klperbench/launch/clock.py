"""The sweep's own progress line, every log.progress_every_s (30 s) whatever the launcher: env steps
trained over all its runs (their status.json, which each run updates as often), the sweep's env
steps/s since it began, and the time left at that rate.

    klperbench: sweep: 1,500,000 of 15,000,000 env steps (10%), 410 env steps/s, about 9 h 20 min left
    (estimated before it began: 9 h 50 min)

The plan (env steps to train, the estimate, when it began) comes from the command line's preflight
(cli/estimate.py) in KLPERBENCH_SWEEP_PLAN, which every launcher's processes inherit. Each process that
waits for a sweep's jobs polls the clock; a lock file in the sweep directory lets one line through per
period, so joblib's workers do not repeat it.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import time
from pathlib import Path

from klperbench.recording.progress import duration
from klperbench.run.rundir import read_status

log = logging.getLogger("klperbench")

PLAN_VARIABLE = "KLPERBENCH_SWEEP_PLAN"
CLOCK_FILE = ".progress-clock"


def steps_trained(run_dirs, since: float) -> int:
    """Env steps these runs trained since `since` (a time.time()): status.json's env step, less where a
    resume began, for the runs whose status was written since (one finished before was not trained)."""
    steps = 0
    for d in run_dirs:
        status = Path(d) / "status.json"
        try:
            if status.stat().st_mtime < since:
                continue
        except OSError:
            continue
        s = read_status(Path(d)) or {}
        steps += max(0, int(s.get("env_step") or 0) - int(s.get("resumed_from") or 0))
    return steps


class SweepClock:
    def __init__(self, sweep_dir: Path, every_s: float = 30.0):
        self.sweep_dir, self.every_s = Path(sweep_dir), every_s
        try:
            self.plan = json.loads(os.environ.get(PLAN_VARIABLE, ""))
        except ValueError:
            self.plan = None  # a launcher run without the command line's preflight: no plan, no line
        self._next = time.monotonic()

    def poll(self) -> None:
        """Log the sweep's line where a period has passed since the last one of any process of the sweep
        (read once a second: a joblib worker's clock starts anew with each job, the sweep's does not)."""
        if self.plan is None or time.monotonic() < self._next:
            return
        self._next = time.monotonic() + min(1.0, self.every_s)
        if self._claim():
            log.info("%s", self.line())

    def line(self) -> str:
        planned, started = int(self.plan["steps"]), float(self.plan["started"])
        done = min(planned, steps_trained((p.parent for p in self.sweep_dir.glob("*/status.json")), started))
        rate = done / max(time.time() - started, 1e-9)
        left = f"about {duration((planned - done) / rate)} left" if rate > 0 else "the time left follows once its runs report"
        before = self.plan.get("estimate_s")
        said = f" (estimated before it began: {duration(before)})" if before is not None else ""
        share = f" ({100 * done / planned:.0f}%)" if planned else ""
        return f"sweep: {done:,} of {planned:,} env steps{share}, {rate:.0f} env steps/s, {left}{said}"

    def _claim(self) -> bool:
        """True for the one process whose turn it is this period."""
        try:
            with open(self.sweep_dir / CLOCK_FILE, "a+") as f:
                fcntl.flock(f, fcntl.LOCK_EX)
                f.seek(0)
                try:
                    last = float(f.read())
                except ValueError:  # a new sweep: its period starts now
                    last = None
                if last is not None and time.time() - last < self.every_s:
                    return False
                f.seek(0)
                f.truncate()
                f.write(str(time.time()))
                return last is not None
        except OSError:
            return False
