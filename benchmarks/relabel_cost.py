"""What hindsight relabelling and n-step returns cost, against plain uniform replay, in one process.

    python benchmarks/relabel_cost.py [--rows 20000] [--calls 300] [--repeats 5] [--runs 2]

Three measurements, each printed with the CPU model; every arm is timed in alternated rounds, so all
of them share the same window of the VM's drifting speed, and the medians are reported:

    gather   one update's rows, b = 256 drawn uniformly from a FetchReach-v4 storage of --rows
             transitions (random actions, 50-step episodes): the storage's own `get` (what every
             run without relabelling or n-step does), ReplayRows with HER (future, 0.8), with
             n_step=3, and with both; beside them one stacked TD3 update on such a batch, for scale.
             The cost per update is (gather + update) / (plain gather + update).
    add      Storage.add of a Hopper-shaped transition (11 + 3 + 11 floats) with its episode
             bookkeeping, against the same add without it (the code before episodes were recorded):
             what a task without goals pays per env step.
    runs     (--runs N > 0) whole training runs on fetch-reach-sparse, TD3 + uniform, with and without
             relabel=her: training-phase env steps/s (timing.training_rate), N alternated rounds.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from machine import cpu_model

BATCH = 256


def fetch_member(rows: int, overrides: list[str]):
    """A TD3 member on FetchReach-v4 (sparse) whose storage holds `rows` random-action transitions."""
    from klperbench import registry
    from klperbench.cli.compose import compose
    from klperbench.config import typed_run
    from klperbench.member import Member
    from klperbench.rl import store

    cfg = compose(["env=fetch-reach-sparse", "buffer=uniform", "relabel=her", *overrides])
    classes = [registry.get(k, n) for k, n in (("agents", "td3"), ("strategies", "uniform"), ("relabellers", "her"))]
    m = Member(typed_run(cfg, *(c.Config for c in classes)), classes[0], classes[1], torch.device("cpu"), classes[2])
    m.start()
    rng = np.random.default_rng(0)
    for t in range(rows):
        store(m, t, rng.uniform(-1, 1, 4).astype(np.float32))
    return m


def gather_arms(rows: int, calls: int) -> dict:
    """name -> a function timing `calls` gathers (or updates) and returning microseconds per call."""
    from klperbench.member import Group
    from klperbench.replay.rows import ReplayRows

    her = fetch_member(rows, [])
    storage = her.storage
    both = ReplayRows(storage, 3, 0.99, her.rows.relabeller, her.goals)
    n_step = ReplayRows(storage, 3, 0.99)
    group = Group([her])
    gen = torch.Generator().manual_seed(1)
    draws = [torch.randint(0, len(storage), (BATCH,), generator=gen) for _ in range(calls)]
    batch = storage.get(draws[0])

    def timed(work):
        def arm(_round: int) -> float:
            t = time.perf_counter()
            for idx in draws:
                work(idx)
            return 1e6 * (time.perf_counter() - t) / calls

        return arm

    return {
        "plain get": timed(storage.get),
        "HER": timed(her.rows.get),
        "n-step 3": timed(n_step.get),
        "HER + n-step 3": timed(both.get),
        "TD3 update": timed(lambda idx: group.training.update([batch], [None])),
    }


def add_arms(n: int) -> dict:
    """Storage.add with its episode bookkeeping, and without it, on Hopper-shaped rows."""
    from klperbench.replay.storage import Storage

    class WithoutEpisodes(Storage):
        def _record_episode(self, i, ended, next_achieved_goal) -> None:  # the add of before episodes were recorded
            pass

    rng = np.random.default_rng(0)
    obs, act = rng.standard_normal((n, 11)), rng.standard_normal((n, 3))
    ends = rng.random(n) < 0.005

    def timed(cls):
        def arm(_round: int) -> float:
            s = cls(n, 11, 3)
            t = time.perf_counter()
            for i in range(n):
                s.add(obs[i], act[i], 1.0, obs[i], False, bool(ends[i]))
            return 1e9 * (time.perf_counter() - t) / n

        return arm

    return {"add with episodes": timed(Storage), "add without": timed(WithoutEpisodes)}


def run_arms(steps: int) -> dict:
    from timing import training_rate

    base = ["env=fetch-reach-sparse", "agent=td3", "buffer=uniform", "seed=0", "threads=1"]
    return {
        "run, relabel=none": lambda r: training_rate([*base, "relabel=none"], start=1000, steps=steps),
        "run, relabel=her": lambda r: training_rate([*base, "relabel=her"], start=1000, steps=steps),
    }


def medians(arms: dict, repeats: int) -> dict:
    figures = {name: [] for name in arms}
    for r in range(repeats):
        for name, arm in arms.items():
            torch.set_num_threads(1)
            figures[name].append(arm(r))
    return {name: statistics.median(v) for name, v in figures.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, default=20_000, help="transitions in the FetchReach storage (default 20,000)")
    p.add_argument("--calls", type=int, default=300, help="gathers per arm and round")
    p.add_argument("--adds", type=int, default=100_000, help="adds per arm and round")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--runs", type=int, default=0, help="rounds of whole runs with and without HER (0: none)")
    p.add_argument("--run-steps", type=int, default=3000)
    args = p.parse_args()
    if args.rows < BATCH:
        p.error(f"--rows must be >= {BATCH} (one batch)")
    print(f"CPU: {cpu_model()}; 1 thread, medians of {args.repeats} alternated rounds", flush=True)
    g = medians(gather_arms(args.rows, args.calls), args.repeats)
    plain, update = g["plain get"], g["TD3 update"]
    print(f"\nOne update's rows, b = {BATCH}, FetchReach-v4 storage of {args.rows} rows (microseconds per call):")
    print("| arm | us per call | x plain get | per update: (gather + TD3 update) / (plain get + TD3 update) |")
    print("|---|---|---|---|")
    for name, us in g.items():
        ratio = "-" if name == "TD3 update" else f"{(us + update) / (plain + update):.3f}"
        print(f"| {name} | {us:.0f} | {us / plain:.2f} | {ratio} |")
    a = medians(add_arms(args.adds), args.repeats)
    print(f"\nStorage.add, Hopper-shaped rows ({args.adds} adds; nanoseconds per add):")
    print(
        f"| with episode bookkeeping | without | ratio |\n|---|---|---|\n| {a['add with episodes']:.0f} | {a['add without']:.0f} | "
        f"{a['add with episodes'] / a['add without']:.3f} |"
    )
    if args.runs:
        r = medians(run_arms(args.run_steps), args.runs)
        none, her = r["run, relabel=none"], r["run, relabel=her"]
        print(f"\nWhole runs, fetch-reach-sparse, TD3 + uniform, 1000 random + {args.run_steps} training steps (env steps/s):")
        print(f"| relabel=none | relabel=her | her / none |\n|---|---|---|\n| {none:.1f} | {her:.1f} | {her / none:.3f} |")


if __name__ == "__main__":
    main()
