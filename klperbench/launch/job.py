"""`python -m klperbench.launch.job RUN_DIR [RUN_DIR ...]`: train one sweep job (the child process of
sweep.run_isolated), or a group of jobs as one ensemble (the ensemble launcher's child, ensemble.py);
the same main in a child forked from the launcher's process (child.py).

Each job's resolved config is read from RUN_DIR/.job-config.yaml; log lines go to stderr and are
appended to RUN_DIR/klperbench.log (the file Hydra opened for the job; in a group, the lines that
name another run stay out of it). The exit status is the one a single run would have: 0 finished,
2 bad config or plugin, 3 divergence, 75 preempted (checkpoint written), 1 anything else (with its
traceback); for a group, 0 if every run finished, else the first failed run's status.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

from omegaconf import OmegaConf

from klperbench import registry
from klperbench.errors import KlperbenchError
from klperbench.member import run_label
from klperbench.run import rundir, train

JOB_CONFIG = ".job-config.yaml"  # the job's resolved config, written by its launcher (sweep.py, ensemble.py)


class OnlyThisRun(logging.Filter):
    """In a group's child: keep the records that name another run of the group out of a run's log."""

    def __init__(self, own: set[str], others: set[str]):
        super().__init__()
        self.own, self.others = own, others - own  # a label two runs share names both

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return any(o in message for o in self.own) or not any(o in message for o in self.others)


def _log_to(run_dirs: list[Path]) -> None:
    """Log lines to stderr and to each run's klperbench.log (in a group, the lines of that run and
    those that name no run of the group: a run is named by its directory or its label)."""
    fmt = logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    root = logging.getLogger()
    root.setLevel(logging.INFO)
    stream = logging.StreamHandler(sys.stderr)
    stream.setFormatter(fmt)
    root.addHandler(stream)
    names = {d: {d.name, run_label(OmegaConf.load(d / JOB_CONFIG))} for d in run_dirs} if len(run_dirs) > 1 else {}
    for d in run_dirs:
        handler = logging.FileHandler(d / rundir.LOG, mode="a")
        handler.setFormatter(fmt)
        if names:
            handler.addFilter(OnlyThisRun(names[d], set().union(*(n for o, n in names.items() if o != d))))
        root.addHandler(handler)


def main(argv: list[str] | None = None, forked_from: int | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    run_dirs = [Path(a) for a in argv]
    _log_to(run_dirs)
    if forked_from is not None:
        logging.getLogger("klperbench").info("process %d, forked from the launcher's process %d", os.getpid(), forked_from)
    registry.register_configs()
    if len(run_dirs) > 1:
        return group_main(run_dirs)
    run_dir = run_dirs[0]
    cfg = OmegaConf.load(run_dir / JOB_CONFIG)
    try:
        result = train.run(cfg, run_dir)
    except BaseException as e:
        code = rundir.exit_status(e, [run_dir], label=f"{run_dir.name}: ")
        if code is None:
            raise
        return code
    print(rundir.result_line(result))
    return 0


def group_main(run_dirs: list[Path]) -> int:
    """K jobs of one task and agent config trained together (train.run_group)."""
    jobs = [(OmegaConf.load(d / JOB_CONFIG), d) for d in run_dirs]
    try:
        results = train.run_group(jobs)
    except BaseException as e:
        code = rundir.exit_status(e, run_dirs, label=f"group of {len(run_dirs)} runs: ")
        if code is None:
            raise
        return code
    for result in results:
        if result.error is None:
            print(rundir.result_line(result))
        else:
            e = result.error
            said = str(e) if isinstance(e, KlperbenchError) else f"{type(e).__name__}: {e} (the traceback is in its {rundir.LOG})"
            print(f"klperbench: error: {result.run_dir.name}: {said}", file=sys.stderr, flush=True)
    failed = [r.error for r in results if r.error is not None]
    return 0 if not failed else getattr(failed[0], "exit_code", 1)


if __name__ == "__main__":
    sys.exit(main())
