"""Per-task normalisation of final returns for the aggregate: (x - low) / (high - low).

`fixed` (the default): low is the task's random-policy return and high its reference return, both
stored with the package (reference_scores.yaml, written by benchmarks/reference_scores.py, each
reference with its source), so a line's score does not depend on which other lines are in the report.
`minmax` (asked for with --normalise minmax): low and high are the smallest and largest final return
of the runs in this report on the task; adding a line (a collapsing one) then rescales every other.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml

METHODS = ("fixed", "minmax")
TABLE = Path(__file__).with_name("reference_scores.yaml")


@lru_cache(maxsize=1)
def reference_scores() -> dict[str, dict]:
    """{task: {"random": r, "reference": h or None, "reference_source": text}} from the package's table."""
    return yaml.safe_load(TABLE.read_text())


def ranges(method: str, finals: dict[str, np.ndarray]) -> tuple[dict[str, tuple[float, float]], list[str]]:
    """(low, high) per task that has them, and notes on the tasks left out (no stored reference)."""
    if method == "minmax":
        return {t: (float(np.min(v)), float(np.max(v))) for t, v in finals.items()}, []
    table, out, missing = reference_scores(), {}, []
    for t in finals:
        row = table.get(t) or {}
        if row.get("reference") is None:
            missing.append(t)
        else:
            out[t] = (float(row["random"]), float(row["reference"]))
    notes = (
        [
            f"Tasks left out of the aggregate: {', '.join(missing)} (no stored reference return to normalise by; "
            "--normalise minmax scales each task by the range of this report's runs instead)."
        ]
        if missing
        else []
    )
    return out, notes


def describe(method: str, tasks: list[str]) -> str:
    """One sentence for the report's methods: what 0 and 1 mean, and each reference's source."""
    if method == "minmax":
        return (
            "Scores for the aggregate are final returns normalised per task by the range of final returns of all runs "
            "in this report on that task, (x - min) / (max - min) (--normalise minmax): adding or removing a line "
            "rescales the others."
        )
    table = reference_scores()
    refs = "; ".join(
        f"{t}: random {table[t]['random']:g}, reference {table[t]['reference']:g} ({table[t]['reference_source']})"
        for t in tasks
        if t in table and table[t].get("reference") is not None
    )
    return (
        "Scores for the aggregate are final returns normalised per task by fixed scores stored with klperbench, "
        "(x - random) / (reference - random): 0 is a uniform-random policy's return, 1 the reference" + (f" ({refs})." if refs else ".")
    )
