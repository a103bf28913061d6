"""The env steps/s this machine has measured, per kind of run, kept so that a command can say how long
its work will take before it trains (cli/estimate.py).

    $XDG_CACHE_HOME/klperbench/rates.json (~/.cache/...; KLPERBENCH_RATES names another file)
        {"<cpu>|<device>|<task>|<agent>|<strategy>|<relabel>|<precision>|threads=<t>|members=<K>":
            {"steps_per_second": ..., "runs": n, "measured": "2026-12-24"}}

A run writes its own kind's rate when it finishes, and once after its first minute of learning
(`Measured`: the warm-up's random steps are not counted), so a long run's first minutes already inform
the next command. `steps_per_second` is a member's env steps per second: in a group of K it is the
group's loop rate (the group makes K env steps per loop). The newest measurement weighs half (an
exponential mean): the machine's speed drifts.
"""

from __future__ import annotations

import datetime
import fcntl
import json
import os
from pathlib import Path

from klperbench.files import write_text_atomic
from klperbench.hardware import cpu_name

VARIABLE = "KLPERBENCH_RATES"


def rates_file() -> Path:
    if os.environ.get(VARIABLE):
        return Path(os.environ[VARIABLE])
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "klperbench" / "rates.json"


def kind(cfg, members: int = 1) -> str:
    """The key of a run's kind: what sets its speed on this machine (a config: typed or plain)."""
    relabel = cfg.relabel.name if "relabel" in cfg and cfg.relabel is not None else "none"
    parts = (cpu_name(), str(cfg.device), cfg.env.name, cfg.agent.name, cfg.buffer.name, relabel, str(cfg.precision))
    return "|".join(map(str, parts)) + f"|threads={cfg.threads}|members={members}"


def read() -> dict[str, dict]:
    """Every rate measured here; {} where none is (or the file is damaged: it is a cache)."""
    try:
        data = json.loads(rates_file().read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def record(key: str, steps_per_second: float) -> None:
    """Fold one measurement into the file (locked: the runs of a sweep finish at once). A failure to
    write is silent: the cache is a convenience, never a reason for a run to fail."""
    if not steps_per_second > 0:
        return
    path = rates_file()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path.with_name(path.name + ".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            data = read()
            old = data.get(key) or {}
            rate = steps_per_second if not old.get("steps_per_second") else 0.5 * (old["steps_per_second"] + steps_per_second)
            data[key] = {"steps_per_second": rate, "runs": int(old.get("runs", 0)) + 1, "measured": str(datetime.date.today())}
            write_text_atomic(path, json.dumps(data, indent=1, sort_keys=True))
    except OSError:
        pass


def member_seconds(key: str, known: dict[str, dict]) -> float | None:
    """Seconds one env step of a member of this kind costs in a group of K (the key's `members=K`):
    K's own measurement, else the nearest other K's, scaled as if each member cost the same; None
    where no group size of this kind was measured."""
    base, _, k = key.rpartition("|members=")
    found = {
        int(other.rpartition("|members=")[2]): v["steps_per_second"]
        for other, v in known.items()
        if other.rpartition("|members=")[0] == base
    }
    if not found:
        return None
    nearest = min(found, key=lambda m: (abs(m - int(k)), m))
    return 1.0 / (nearest * found[nearest])


class Measured:
    """A run's rate over its learning steps, recorded after their first minute and again at the run's
    end. The warm-up's steps (train.start_steps of random actions, no update) run several times faster
    than learning ones: measured over them, the rate told a later command that a long sweep would take
    a small fraction of its time. An estimate counts every step at the learning rate, so the work left
    in a warm-up is estimated long rather than short."""

    EARLY_S = 60.0

    def __init__(self, key: str, t0: float, first_step: int, learns_from: int):
        self.key, self.early_done = key, False
        self.t0, self.first_step = (t0, first_step) if first_step >= learns_from else (None, None)

    def learning_began(self, now: float, step: int) -> None:
        """The warm-up's last step is done: the measured window starts here."""
        self.t0, self.first_step = now, step

    def tick(self, now: float, step: int) -> None:
        if self.t0 is not None and not self.early_done and now - self.t0 >= self.EARLY_S:
            self.early_done = True
            record(self.key, (step - self.first_step) / (now - self.t0))

    def finish(self, now: float, step: int) -> None:
        """Record the rate over every learning step this session made (none: nothing recorded)."""
        if self.t0 is not None and step > self.first_step:
            record(self.key, (step - self.first_step) / max(now - self.t0, 1e-9))
