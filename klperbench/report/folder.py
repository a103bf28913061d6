"""The report folder: which existing folder a new report may replace.

A report is written to a temporary folder beside `-o OUT` and renamed onto it, so a crash leaves no
half-written report; an earlier report at OUT is removed first. Only a report may be removed so:
`-o` naming a run or sweep directory (`klperbench-report SWEEP -o SWEEP`), `outputs/`, or any other
folder would delete results. Every report carries MARKER; a report from before the marker existed
is recognised by its files (index.html among only the flat files a report writes).
"""

from __future__ import annotations

from pathlib import Path

MARKER = ".klperbench-report"
MARKER_TEXT = "A klperbench report folder: klperbench-report -o replaces it whole.\n"
REPORT_SUFFIXES = {".csv", ".md", ".png", ".svg", ".html", ".sh"}  # every file a report writes


def is_report(folder: Path) -> bool:
    if (folder / MARKER).is_file():
        return True
    entries = list(folder.iterdir())
    return (folder / "index.html").is_file() and all(e.is_file() and e.suffix in REPORT_SUFFIXES for e in entries)


def check_out(out: Path, run_paths: list[Path]) -> None:
    """Raise FileExistsError unless `out` is free for a report: absent, an empty folder, or an earlier report
    that holds none of the runs being reported."""
    out = out.resolve()
    holds = [p for p in run_paths if p == out or out in p.parents]
    if holds:
        raise FileExistsError(
            f"-o {out} holds the run {holds[0]} being reported; a report replaces its folder whole, so "
            f"it would delete the runs: name a new folder (-o {out / 'report'})"
        )
    if not out.exists():
        return
    if not out.is_dir():
        raise FileExistsError(f"-o {out} is a file, not a report folder: name a new folder")
    if any(out.iterdir()) and not is_report(out):
        raise FileExistsError(
            f"-o {out} is a folder but not a klperbench report (it has no {MARKER}); a report replaces "
            f"its folder whole, so it would delete what is there: name a new folder or an earlier report"
        )


def mark(folder: Path) -> None:
    (folder / MARKER).write_text(MARKER_TEXT)
