"""`python -m klperbench.job RUN_DIR`: train one sweep job; the child process of sweep.run_isolated.

The job's resolved config is read from RUN_DIR/.job-config.yaml; log lines go to stderr and are
appended to RUN_DIR/klperbench.log (the file Hydra opened for the job). The exit status is the one a
single run would have: 0 finished, 2 bad config or plugin, 3 divergence, 75 preempted (checkpoint
written), 1 anything else (with its traceback).
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from omegaconf import OmegaConf

from klperbench import registry, rundir, train
from klperbench.errors import KlperbenchError
from klperbench.preemption import EXIT_INTERRUPTED, Preempted
from klperbench.sweep import JOB_CONFIG


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    run_dir = Path(argv[0])
    fmt = logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    root = logging.getLogger()
    root.setLevel(logging.INFO)
    for handler in (logging.StreamHandler(sys.stderr), logging.FileHandler(run_dir / "klperbench.log", mode="a")):
        handler.setFormatter(fmt)
        root.addHandler(handler)

    registry.register_configs()
    cfg = OmegaConf.load(run_dir / JOB_CONFIG)
    try:
        result = train.run(cfg, run_dir)
    except Preempted as e:
        print(f"klperbench: preempted: {e}", file=sys.stderr, flush=True)
        return e.exit_code
    except KlperbenchError as e:
        rundir.record_failure(run_dir, e)
        print(f"klperbench: error: {run_dir.name}: {e}", file=sys.stderr, flush=True)
        return e.exit_code
    except KeyboardInterrupt as e:
        rundir.record_failure(run_dir, e)
        print(rundir.interrupted_message(run_dir), file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    except BaseException as e:
        rundir.record_failure(run_dir, e)
        raise
    print(rundir.result_line(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
