"""The evaluation results as a plain CSV file (eval.csv), for tools that do not read Rerun.

Numbers are written with repr(), which round-trips float64 exactly, so the file and the recording
hold the same values.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

from klperbench.files import write_text_atomic

COLUMNS = ("env_step", "return_mean", "return_std", "return_min", "return_max", "episodes", "length_mean", "success_rate")


class EvalTable:
    def __init__(self, path: str | Path, rows: list[dict] = ()):
        """A new table holding `rows` (a resumed run's evaluations up to its checkpoint), written to a
        temporary file and renamed, so an existing eval.csv is replaced whole or not at all."""
        self.path = Path(path)
        text = io.StringIO()
        w = csv.writer(text)
        w.writerow(COLUMNS)
        for row in rows:
            w.writerow([_cell(row.get(c)) for c in COLUMNS])
        write_text_atomic(self.path, text.getvalue(), durable=True)

    def append(self, row: dict) -> None:
        with open(self.path, "a", newline="") as f:
            csv.writer(f).writerow([_cell(row.get(c)) for c in COLUMNS])
            f.flush()
            os.fsync(f.fileno())


def _cell(value) -> str:
    """repr() for floats (exact round trip), '' for a value the task does not report."""
    if value is None:
        return ""
    return repr(float(value)) if isinstance(value, float) else str(value)


def read_eval_table(path: str | Path) -> list[dict]:
    """The rows of an eval.csv, numbers parsed; '' (not reported) reads as None."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))

    def parse(k, v):
        if v == "":
            return None
        return int(v) if k in ("env_step", "episodes") else float(v)

    return [{k: parse(k, v) for k, v in r.items()} for r in rows]
