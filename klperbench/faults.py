"""Fault injection for the kill-and-resume tests: real SIGKILLs at chosen points of a run.

Set KLPERBENCH_FAULT to one or more comma-separated `point@step` entries, optionally filtered to one
seed with `/seed=N`:

    KLPERBENCH_FAULT=step@1700                      SIGKILL after env step 1700 completes
    KLPERBENCH_FAULT=checkpoint-written@1000        after the checkpoint's temporary file is written,
                                                    before its rename
    KLPERBENCH_FAULT=checkpoint-renamed@1000        after the rename, before latest.json names it
    KLPERBENCH_FAULT=step@300/seed=1                only in the run with seed 1 (a sweep's one job)
    KLPERBENCH_FAULT=step@300/in=_per_              only in runs whose directory name contains "_per_"
    KLPERBENCH_FAULT=ctrl-c:step@700                after env step 700, SIGINT to the whole process
                                                    group, as a terminal's Ctrl-C (the run checkpoints)
    KLPERBENCH_FAULT=ctrl-c-twice:step@700          two of them at once (the run stops at once)
    KLPERBENCH_FAULT=enospc:eval@300                the eval.csv row of step 300 fails with ENOSPC
                                                    (also enospc:checkpoint@N, enospc:recording@N:
                                                    the checkpoint, or the recording's flush, at step N)

Each fault fires once per run directory: a marker file `.fault-<point>-<step>` is written just before
the kill, so the resumed run goes past the same point. Without the variable a call returns after one
test of an empty list.
"""

from __future__ import annotations

import errno
import os
import signal
from pathlib import Path

VARIABLE = "KLPERBENCH_FAULT"
_run_dir: Path | None = None
_seed: int | None = None
_points: list[tuple[str, int, str, str]] = []  # parsed once per run: the per-step call is one list test


def configure(run_dir: str | Path, seed: int) -> None:
    global _run_dir, _seed, _points
    _run_dir, _seed = Path(run_dir), int(seed)
    _points = _parse(os.environ.get(VARIABLE, ""))


def _parse(spec: str) -> list[tuple[str, int, str, str]]:
    out = []
    for item in filter(None, (s.strip() for s in spec.split(","))):
        where, _, only = item.partition("/")
        point, _, step = where.partition("@")
        key, _, value = only.partition("=")
        out.append((point, int(step), key, value))
    return out


def _applies(key: str, value: str) -> bool:
    if not key:
        return True
    if key == "seed":
        return int(value) == _seed
    if key == "in":
        return value in _run_dir.name
    raise ValueError(f"{VARIABLE}: unknown filter {key!r}; use /seed=N or /in=TEXT")


def disk_full(name: str, step: int, path) -> None:
    """OSError(ENOSPC) if KLPERBENCH_FAULT names enospc:(name, step) and it has not fired here yet: the
    write of `name` (checkpoint, eval, recording) at env step `step` finds the disk full, once."""
    if not _points:
        return
    for p, s, key, value in _points:
        if p == f"enospc:{name}" and s == step and _applies(key, value):
            marker = _run_dir / f".fault-enospc-{name}-{step}"
            if marker.exists():
                continue
            marker.write_text("fired\n")
            raise OSError(errno.ENOSPC, f"No space left on device (injected by {VARIABLE})", str(path))


def point(name: str, step: int) -> None:
    """SIGKILL this process if KLPERBENCH_FAULT names (name, step) and it has not fired here yet."""
    if not _points:
        return
    for p, s, key, value in _points:
        kind, _, at = p.partition(":")
        if (at or kind) == name and s == step and _applies(key, value):
            marker = _run_dir / f".fault-{p.replace(':', '-')}-{step}"
            if marker.exists():
                continue
            marker.write_text("fired\n")
            if kind == "ctrl-c":
                os.killpg(os.getpgrp(), signal.SIGINT)
            elif kind == "ctrl-c-twice":
                os.killpg(os.getpgrp(), signal.SIGINT)
                os.killpg(os.getpgrp(), signal.SIGINT)
            else:
                os.kill(os.getpid(), signal.SIGKILL)
