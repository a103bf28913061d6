"""The evaluation results as a plain CSV file (eval.csv), for tools that do not read Rerun.

Numbers are written with repr(), which round-trips float64 exactly, so the file and the recording
hold the same values.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

COLUMNS = ("env_step", "return_mean", "return_std", "return_min", "return_max", "episodes", "length_mean")


class EvalTable:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        with open(self.path, "w", newline="") as f:
            csv.writer(f).writerow(COLUMNS)

    def append(self, row: dict) -> None:
        with open(self.path, "a", newline="") as f:
            csv.writer(f).writerow([repr(row[c]) if isinstance(row[c], float) else row[c] for c in COLUMNS])
            f.flush()
            os.fsync(f.fileno())


def read_eval_table(path: str | Path) -> list[dict]:
    """The rows of an eval.csv, numbers parsed."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: (int(v) if k in ("env_step", "episodes") else float(v)) for k, v in r.items()} for r in rows]
