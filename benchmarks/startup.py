"""Start-up: where a short `klperbench` run's time goes before and around its training.

    python benchmarks/startup.py [--repeats 5] [--jobs 4]

Arms, each a fresh process timed from launch to exit, alternated over `--repeats` rounds, medians
reported with their ratio to importing torch (the floor of any run):
    torch       python -c "import torch"
    +dynamo     python -c "import torch, torch._dynamo": what any torch.optim optimizer (its first
                step) or torch.use_deterministic_algorithms would add; klperbench imports neither
    refused     klperbench env=inverted_pendulum buffer=nosuch: imports, plugin registration, one
                composition, the one-line refusal
    tiny run    the tests' tiny run: InvertedPendulum-v5, 600 steps (400 updates at batch 32), two
                evaluations, a recording; the preflight's and Hydra's compositions included
    sweep fork  `--jobs` tiny runs (seeds 0..jobs-1) under the basic launcher, one child process per job,
                each forked from the command's process (launch/child.py, the default)
    sweep exec  the same with KLPERBENCH_JOB_START=exec: each child a new interpreter, as before

Each arm's wall time and CPU time (its whole process tree: user + system) are printed; for the two
sweeps also the CPU time a fork saves per child, (exec - fork) / jobs, from the medians.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TINY = [
    "env=inverted_pendulum",
    "train.total_steps=600",
    "train.start_steps=200",
    "train.eval_every=300",
    "train.eval_episodes=2",
    "agent.batch_size=32",
    "buffer.capacity=5000",
    "log.progress=none",
    "threads=1",
]


def arms(folder: Path, jobs: int) -> dict[str, tuple[list[str], int, dict]]:
    """name -> (command, the exit status it must end with, its environment's additions)."""
    python, klperbench = sys.executable, str(Path(sys.executable).with_name("klperbench"))
    sweep = [klperbench, "-m", *TINY, f"seed=0-{jobs - 1}", "hydra/launcher=basic", f"hydra.sweep.dir={folder}/run"]
    return {
        "torch": ([python, "-c", "import torch"], 0, {}),
        "+dynamo": ([python, "-c", "import torch, torch._dynamo"], 0, {}),
        "refused": ([klperbench, "env=inverted_pendulum", "buffer=nosuch"], 2, {}),
        "tiny run": ([klperbench, *TINY, f"hydra.run.dir={folder}/run"], 0, {}),
        "sweep fork": (sweep, 0, {"KLPERBENCH_JOB_START": "fork"}),
        "sweep exec": (sweep, 0, {"KLPERBENCH_JOB_START": "exec"}),
    }


def _children_cpu() -> float:
    used = resource.getrusage(resource.RUSAGE_CHILDREN)
    return used.ru_utime + used.ru_stime


def timed(command: list[str], status: int, cwd: Path, env: dict) -> tuple[float, float]:
    """(wall seconds, CPU seconds of the process and every process it waited for)."""
    start, cpu = time.perf_counter(), _children_cpu()
    p = subprocess.run(command, cwd=cwd, capture_output=True, text=True, env={**os.environ, **env})
    seconds = time.perf_counter() - start
    if p.returncode != status:
        sys.exit(f"startup.py: {' '.join(command[-2:])} exited {p.returncode}, not {status}: {p.stderr.strip()[-2000:]}")
    return seconds, _children_cpu() - cpu


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--jobs", type=int, default=4, help="jobs of the two sweep arms")
    args = p.parse_args()
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.jobs < 1:
        p.error(f"--jobs must be >= 1, got {args.jobs}")
    sys.path.insert(0, str(Path(__file__).parent))
    from machine import cpu_model

    print(f"CPU: {cpu_model()}; each arm a fresh process, {args.repeats} rounds alternated", flush=True)
    times: dict[str, list[float]] = {}
    cpus: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.repeats):
            for name, (command, status, env) in arms(Path(folder), args.jobs).items():
                seconds, cpu = timed(command, status, Path(folder), env)
                times.setdefault(name, []).append(seconds)
                cpus.setdefault(name, []).append(cpu)
                shutil.rmtree(Path(folder) / "run", ignore_errors=True)
    floor = statistics.median(times["torch"])
    for name, seconds in times.items():
        median, cpu = statistics.median(seconds), statistics.median(cpus[name])
        print(
            f"{name:>10}: {median:6.2f} s median ({min(seconds):.2f}-{max(seconds):.2f}), {median / floor:.2f}x importing torch; "
            f"CPU {cpu:.2f} s"
        )
    fork, exec_ = statistics.median(cpus["sweep fork"]), statistics.median(cpus["sweep exec"])
    wall = statistics.median(times["sweep fork"]) / statistics.median(times["sweep exec"])
    saved = (exec_ - fork) / args.jobs
    print(f"a forked child saves {saved:.2f} CPU-s per job ({args.jobs} jobs); sweep fork/exec: CPU {fork / exec_:.2f}, wall {wall:.2f}")


if __name__ == "__main__":
    main()
