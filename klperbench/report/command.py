"""`klperbench-report DIR [DIR ...] [-o OUT]`: a report folder from sweep or run directories."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from klperbench import version_line
from klperbench.report.build import ReportArgumentError, build


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="klperbench-report",
        description="Figures, tables and statistics from klperbench runs.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # the version line unwrapped
    p.add_argument(
        "--version", action="version", version=version_line(), help="print the versions of klperbench and its libraries, and exit"
    )
    p.add_argument("dirs", nargs="+", type=Path, help="sweep directories (outputs/multirun/...) or single run directories")
    p.add_argument("-o", "--out", type=Path, help="report folder (default: <first dir>/report)")
    p.add_argument("--bootstrap", type=int, default=2000, help="bootstrap resamples for the intervals (default 2000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (default 0)")
    p.add_argument("--last", type=int, default=3, help="a run's final return is the mean of its last LAST evaluations (default 3)")
    p.add_argument(
        "--baseline",
        metavar="LINE",
        help="compare every line with this one (a line's label, e.g. 'td3 uniform'); default: every pair of lines",
    )
    p.add_argument(
        "--normalise",
        choices=("fixed", "minmax"),
        default="fixed",
        help="the aggregate's per-task scale: fixed random and reference returns stored with klperbench "
        "(default), or the range of this report's runs (minmax)",
    )
    p.add_argument(
        "--no-screenshot",
        action="store_true",
        help="skip the Rerun web-viewer screenshot (it needs Chromium and Playwright, and waits until the viewer has laid out "
        "its views: under a minute on an idle machine, up to 5 minutes on a busy one)",
    )
    return p


def show_progress() -> None:
    """klperbench's own progress lines (a screenshot taken, a run left out) on stderr, message only. Only
    klperbench's loggers: the libraries' INFO lines (matplotlib's 'generated new fontManager' on a
    machine's first report) stay out, their warnings still come through Python's last-resort handler."""
    own = logging.getLogger("klperbench")
    own.setLevel(logging.INFO)
    for handler in [h for h in own.handlers if getattr(h, "klperbench_report", False)]:
        own.removeHandler(handler)  # an earlier call's, bound to the stderr of its time
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler.klperbench_report = True
    own.addHandler(handler)


def main(argv: list[str] | None = None) -> None:
    p = parser()
    args = p.parse_args(argv)
    show_progress()
    out = args.out or args.dirs[0] / "report"
    if args.bootstrap < 1:
        p.error(f"--bootstrap must be >= 1, got {args.bootstrap}")
    if args.last < 1:
        p.error(f"--last must be >= 1 (evaluations averaged into the final return), got {args.last}")
    try:
        report = build(
            args.dirs,
            out,
            reps=args.bootstrap,
            seed=args.seed,
            screenshot=not args.no_screenshot,
            last=args.last,
            baseline=args.baseline,
            normalisation=args.normalise,
        )
    except (FileNotFoundError, FileExistsError, ReportArgumentError) as e:
        print(f"klperbench-report: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    n_runs = sum(len(l.runs) for l in report.lines)
    print(f"klperbench-report: {n_runs} runs in {len(report.lines)} lines; report: {out / 'index.html'}")
    for note in report.notes:
        print(f"  note: {note}")
    if report.damaged:  # a corrupt file is bad input: the report of the intact runs stands, the exit says so
        n = report.damaged
        print(
            f"klperbench-report: error: {n} damaged file{'s' * (n != 1)}, each named in a note above and left out of "
            f"every number and figure; the report at {out / 'index.html'} covers the intact runs only",
            file=sys.stderr,
        )
        raise SystemExit(1)


if __name__ == "__main__":
    main()
