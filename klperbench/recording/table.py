"""The evaluation results as a plain CSV file (eval.csv), for tools that do not read Rerun.

Numbers are written with repr(), which round-trips float64 exactly, so the file and the recording
hold the same values.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

from klperbench import faults
from klperbench.files import write_text_atomic

COLUMNS = ("env_step", "return_mean", "return_std", "return_min", "return_max", "episodes", "length_mean", "success_rate")


FINAL_WINDOW = 3  # a run's final return: the mean of its last 3 evaluations (klperbench-report --last changes it)


def final_return(returns, last: int = FINAL_WINDOW) -> float:
    """A run's final return, the one definition the closing table of a sweep, status.json, the last
    line of a run and the report use: the mean of its last `last` evaluation returns (all of them
    where it has fewer); nan for a run without evaluations."""
    tail = [float(r) for r in list(returns)[-last:]]
    return sum(tail) / len(tail) if tail else float("nan")


def untrained_in_window(steps, start_steps: int, last: int = FINAL_WINDOW) -> bool:
    """Whether a run's final-return window holds an evaluation of a policy that had not trained yet:
    one at an env step <= train.start_steps (the random warm-up, before the first update)."""
    return any(int(s) <= int(start_steps) for s in list(steps)[-last:])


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
        """One row more; where the write fails (a full disk) the file is cut back to the rows before it,
        so eval.csv never holds part of a row."""

        line = io.StringIO()
        csv.writer(line).writerow([_cell(row.get(c)) for c in COLUMNS])
        with open(self.path, "a", newline="") as f:
            size = f.tell()
            try:
                f.write(line.getvalue())
                faults.disk_full("eval", int(row["env_step"]), self.path)  # tests: the disk fills during the write
                f.flush()
                os.fsync(f.fileno())
            except BaseException:
                f.truncate(size)
                raise


def _cell(value) -> str:
    """repr() for floats (exact round trip), '' for a value the task does not report."""
    if value is None:
        return ""
    return repr(float(value)) if isinstance(value, float) else str(value)


REQUIRED = ("env_step", "return_mean")  # never empty in a table this module wrote


def read_eval_table(path: str | Path) -> list[dict]:
    """The rows of an eval.csv, numbers parsed; '' (not reported) reads as None. ValueError naming the
    file and the line if it is not such a table (no env_step and return_mean columns, a cell that is
    not a number, a row of the wrong length, a column it never has: a truncated or foreign file)."""
    with open(path, newline="") as f:
        lines = list(csv.reader(f))
    header = lines[0] if lines else []
    missing, foreign = [c for c in REQUIRED if c not in header], [c for c in header if c not in COLUMNS]
    if missing or foreign:
        why = f"no {' or '.join(missing)} column" if missing else f"{', '.join(foreign)}, which eval.csv has not"
        raise ValueError(f"{path} is not an eval.csv: its header {header} has {why}")
    return [_parse_row(header, cells, f"{path}, line {n}") for n, cells in enumerate(lines[1:], start=2) if cells]


def _parse_row(header: list[str], cells: list[str], where: str) -> dict:
    if len(cells) != len(header):
        raise ValueError(f"{where}: {len(cells)} cells where the header has {len(header)}")
    row = dict(zip(header, cells))
    empty = [c for c in REQUIRED if row[c] == ""]
    if empty:
        raise ValueError(f"{where}: no {' or '.join(empty)}")
    try:
        return {k: None if v == "" else int(v) if k in ("env_step", "episodes") else float(v) for k, v in row.items()}
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
