"""Start-up: where a short `klperbench` run's time goes before and around its training.

    python benchmarks/startup.py [--repeats 5]

Arms, each a fresh process timed from launch to exit, alternated over `--repeats` rounds, medians
reported with their ratio to importing torch (the floor of any run):
    torch       python -c "import torch"
    +dynamo     python -c "import torch, torch._dynamo": what any torch.optim optimizer (its first
                step) or torch.use_deterministic_algorithms would add; klperbench imports neither
    refused     klperbench env=inverted_pendulum buffer=nosuch: imports, plugin registration, one
                composition, the one-line refusal
    tiny run    the tests' tiny run: InvertedPendulum-v5, 600 steps (400 updates at batch 32), two
                evaluations, a recording; the preflight's and Hydra's compositions included
"""

from __future__ import annotations

import argparse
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


def arms(folder: Path) -> dict[str, tuple[list[str], int]]:
    """name -> (command, the exit status it must end with)."""
    python, klperbench = sys.executable, str(Path(sys.executable).with_name("klperbench"))
    return {
        "torch": ([python, "-c", "import torch"], 0),
        "+dynamo": ([python, "-c", "import torch, torch._dynamo"], 0),
        "refused": ([klperbench, "env=inverted_pendulum", "buffer=nosuch"], 2),
        "tiny run": ([klperbench, *TINY, f"hydra.run.dir={folder}/run"], 0),
    }


def timed(command: list[str], status: int, cwd: Path) -> float:
    start = time.perf_counter()
    p = subprocess.run(command, cwd=cwd, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if p.returncode != status:
        sys.exit(f"startup.py: {' '.join(command[-2:])} exited {p.returncode}, not {status}: {p.stderr.strip()[-2000:]}")
    return seconds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    sys.path.insert(0, str(Path(__file__).parent))
    from machine import cpu_model

    print(f"CPU: {cpu_model()}; each arm a fresh process, {args.repeats} rounds alternated", flush=True)
    times: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.repeats):
            for name, (command, status) in arms(Path(folder)).items():
                times.setdefault(name, []).append(timed(command, status, Path(folder)))
                shutil.rmtree(Path(folder) / "run", ignore_errors=True)
    floor = statistics.median(times["torch"])
    for name, seconds in times.items():
        median = statistics.median(seconds)
        print(f"{name:>9}: {median:6.2f} s median ({min(seconds):.2f}-{max(seconds):.2f}), {median / floor:.2f}x importing torch")


if __name__ == "__main__":
    main()
