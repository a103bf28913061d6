"""Two installs of klperbench against each other on the same run: is a change speed-neutral?

    python benchmarks/checkout_speed.py BEFORE/.venv/bin/klperbench AFTER/.venv/bin/klperbench \
        [--repeats 3] [-- klperbench overrides ...]

Each install trains the same run (default: a solo TD3 + KLPER run on Hopper-v5, 3,000 steps of which
1,000 random, one evaluation episode at the end, one thread; `-- -m buffer=klper,per seed=0-1 ...`
times a sweep under the ensemble launcher instead), alternated A, B, A, B, ... so that a
VM's drift falls on both arms alike, and each command is timed whole (start-up included). It prints
the CPU model, every time, each arm's mean, and the ratio after / before with a 95% t-interval over
the paired repeats (each B against the A just before it).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import cpu_model  # noqa: E402

DEFAULT = [
    "env=hopper",
    "buffer=klper",
    "train.total_steps=3000",
    "train.start_steps=1000",
    "train.eval_every=3000",
    "train.eval_episodes=1",
    "log.progress=none",
    "threads=1",
]


def timed(exe: str, overrides: list[str]) -> float:
    with tempfile.TemporaryDirectory() as d:
        start = time.perf_counter()
        p = subprocess.run([exe, *overrides, f"hydra.run.dir={d}/run", f"hydra.sweep.dir={d}/sweep"], capture_output=True, text=True)
        seconds = time.perf_counter() - start
    if p.returncode != 0:
        sys.exit(f"{exe} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--repeats", type=int, default=3)
    argv = sys.argv[1:]
    cut = argv.index("--") if "--" in argv else len(argv)
    args = ap.parse_args(argv[:cut])
    overrides = argv[cut + 1 :] or DEFAULT  # klperbench's overrides, after --
    print(f"CPU: {cpu_model()}")
    print("run:", " ".join(overrides))
    timed(args.before, overrides)  # warm the caches of both (imports, the MuJoCo model) before timing
    timed(args.after, overrides)
    before, after = [], []
    for i in range(args.repeats):
        before.append(timed(args.before, overrides))
        after.append(timed(args.after, overrides))
        print(f"repeat {i}: before {before[-1]:.2f} s, after {after[-1]:.2f} s")
    ratios = [b / a for a, b in zip(before, after)]
    mean = statistics.mean(ratios)
    half = stats.t.ppf(0.975, len(ratios) - 1) * statistics.stdev(ratios) / len(ratios) ** 0.5 if len(ratios) > 1 else float("nan")
    print(f"before: {statistics.mean(before):.2f} s, after: {statistics.mean(after):.2f} s (means of {args.repeats})")
    print(f"after / before: {mean:.3f} [{mean - half:.3f}, {mean + half:.3f}] (95% t-interval over {len(ratios)} paired repeats)")


if __name__ == "__main__":
    main()
