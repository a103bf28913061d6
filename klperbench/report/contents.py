"""What a report holds while it is built (`Report`: its lines, tables, figures and notes), and the
error for a report option that does not fit the runs."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from klperbench.report.collect import Line, SavedRun


@dataclass
class Report:
    out: Path
    lines: list[Line]
    reps: int = 2000
    notes: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    results: list[dict] = field(default_factory=list)
    aggregate: list[dict] = field(default_factory=list)
    improvement: list[dict] = field(default_factory=list)
    comparisons: list[dict] = field(default_factory=list)
    success: list[dict] = field(default_factory=list)  # goal tasks: final success rates (report/success.py)
    success_comparisons: list[dict] = field(default_factory=list)
    last: int = 3  # the final return is the mean of a run's last `last` evaluations
    baseline: str | None = None  # compare every line with this one, not every pair
    normalise: str = "fixed"  # the aggregate's per-task scale (normalise.METHODS)
    aggregate_tasks: list[str] = field(default_factory=list)
    screenshot: tuple[Path, str] | None = None  # (png, run name)
    unreadable_recordings: set[Path] = field(default_factory=set)  # left out of curves, screenshot, commands
    unreadable_configs: list[str] = field(default_factory=list)  # runs in no line, each said with its file
    damaged_runs: list[Path] = field(default_factory=list)  # an unreadable eval.csv or status.json: INCOMPLETE
    preregistered: Any = None  # experiment=claim_klper's runs: the pre-registered test (preregistered.Outcome)

    def viewable(self, run: SavedRun) -> bool:
        """Whether `run` has a recording that the report could read (or has not tried to yet)."""
        return run.recording.exists() and run.recording not in self.unreadable_recordings

    @property
    def damaged(self) -> int:
        """How many files the report could not read (each named in its notes): the command exits 1 if any."""
        return len(self.unreadable_configs) + len(self.damaged_runs) + len(self.unreadable_recordings)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


class ReportArgumentError(ValueError):
    """A report option that does not fit the runs (an unknown --baseline): exit 2, nothing written."""
