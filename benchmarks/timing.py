"""klperbench's training phase timed as every benchmark arm is: one whole run, its rate read from its recording.

    rate = training_rate(["env=hopper", "buffer=uniform", "seed=0"], start=1000, steps=3000)

The run is klperbench's Trainer on the given overrides, with `start` random steps, then `steps`
training steps and 500 more, whose last step evaluates: so the final evaluation falls outside the
timed phase, as it does for the SB3 and minimal-loop arms. The rate is over the whole training phase
(start, start + steps]: the recorded 500-step flush windows that tile it (their own writing included),
durations summed, i.e. their rates' harmonic mean. torch's deterministic settings, which the Trainer
turns on, are restored afterwards, so arms run after it (SB3's, a minimal loop) run as they ship.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from collections.abc import Callable

import numpy as np
import torch

FLUSH = 500  # env steps per flush window


def training_rate(overrides: list[str], start: int, steps: int) -> float:
    """Training-phase env steps per second of one klperbench run (see the module doc)."""
    from klperbench.cli.compose import compose
    from klperbench.recording.read import read_recording
    from klperbench.run.train import Trainer

    timed = [
        *overrides,
        f"train.total_steps={start + steps + FLUSH}",
        f"train.start_steps={start}",
        f"train.eval_every={start + steps + FLUSH}",
        "train.eval_episodes=1",
        f"log.flush_every={FLUSH}",
        "log.progress=none",
    ]
    deterministic, fill = torch.are_deterministic_algorithms_enabled(), torch.utils.deterministic.fill_uninitialized_memory
    try:
        with tempfile.TemporaryDirectory() as d:
            result = Trainer(compose(timed), d).run()
            at, sps = read_recording(result.recording).scalars["perf/steps_per_second"]
    finally:
        torch.use_deterministic_algorithms(deterministic)
        torch.utils.deterministic.fill_uninitialized_memory = fill
    window = (at > start) & (at <= start + steps)
    return float(window.sum() / np.sum(1.0 / sps[window]))


def alternated(arms: dict[str, Callable[[int], float]], repeats: int, threads: int, echo: bool = False):
    """Each arm once per round, the arms in turn, `repeats` rounds: every arm is timed over the same window
    of the VM's drifting speed. Returns each arm's figures (one per round) and their medians."""
    figures = {name: [] for name in arms}
    for r in range(repeats):
        for name, arm in arms.items():
            torch.set_num_threads(threads)
            figures[name].append(arm(r))
            if echo:
                print(f"  round {r}: {name} {figures[name][-1]:.1f} steps/s", flush=True)
    return figures, {name: statistics.median(v) for name, v in figures.items()}


def rate_header(cpu: str, env_id: str, start: int, steps: int, threads: int, repeats: int) -> str:
    """The first line every rate benchmark prints: the CPU and what was timed."""
    return f"CPU: {cpu}; {env_id}, {start} random + {steps} training steps, {threads} thread(s), median of {repeats} alternated rounds"


def rate_arguments(description: str) -> argparse.ArgumentParser:
    """The options every rate benchmark takes: the task, the timed window and the rounds."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--env", default="hopper", help="klperbench env config name (default hopper = Hopper-v5)")
    p.add_argument("--steps", type=int, default=3000, help=f"training steps timed (a multiple of {FLUSH})")
    p.add_argument("--start", type=int, default=1000, help=f"random steps before them (a multiple of {FLUSH})")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    return p


def checked_window(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse a window klperbench's flush windows do not tile (training_rate reads whole windows)."""
    if args.start % FLUSH or args.steps % FLUSH or args.steps < FLUSH:
        p.error(
            f"--start and --steps must be multiples of {FLUSH} (klperbench's flush windows tile the training "
            f"phase), --steps at least {FLUSH}; got {args.start} and {args.steps}"
        )
