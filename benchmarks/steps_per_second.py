"""TD3 training throughput on Hopper-v5 for uniform, PER and KLPER (N=8), with ratios to uniform.

    python benchmarks/steps_per_second.py [--steps 3000] [--repeats 3] [--threads 1]

Each run fills the storage with `--start` random steps, then trains for `--steps` steps; the figure
is training steps per second over the whole training phase (klperbench's recorded flush windows,
the final evaluation outside them), the median over `--repeats` rounds in which the strategies take
turns. All run in this one process on the same machine.
A second part times the replay machinery alone, each against a baseline run in the same process:
the vectorised sum tree against a per-sample Python loop, and batched KLPER scoring against a Python
loop over candidates with torch.distributions.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from timing import training_rate


def training_throughput(strategy: str, steps: int, start: int, threads: int, seed: int) -> float:
    extra = ["buffer.n_candidates=8"] if strategy == "klper" else []
    return training_rate(["env=hopper", f"buffer={strategy}", f"threads={threads}", f"seed={seed}", *extra], start, steps)


def sumtree_benchmark(capacity: int = 1_000_000, batch: int = 256, seconds: float = 2.0) -> tuple[float, float]:
    from klperbench.replay.sumtree import SumTree

    rng = np.random.default_rng(0)
    tree = SumTree(capacity)
    tree.set_many(np.arange(capacity), rng.random(capacity))

    def vectorised():
        idx = tree.sample(batch, rng, capacity)
        tree.set_many(idx, rng.random(batch))

    def per_sample_loop():  # the textbook implementation: one descent and one update per sample
        total = tree.total
        seg = total / batch
        for k in range(batch):
            u = (k + rng.random()) * seg
            node = 1
            for _ in range(tree.depth):
                left = 2 * node
                if u < tree.tree[left]:
                    node = left
                else:
                    u -= tree.tree[left]
                    node = left + 1
            tree.set_one(node - tree.n_leaves, rng.random())

    return calls_per_second(vectorised, seconds), calls_per_second(per_sample_loop, seconds)


def klper_scoring_benchmark(n: int = 8, b: int = 256, obs_dim: int = 11, act_dim: int = 3, seconds: float = 2.0):
    """Selection cost of KLPER: batched (one index draw, one actor pass, batched KL) vs a loop."""
    from klperbench.agents.base import ActionSpec, Actor
    from klperbench.replay.kl import isotropic_variance, kl_score

    torch.manual_seed(0)
    actor = Actor(obs_dim, act_dim, [256, 256], ActionSpec(-torch.ones(act_dim), torch.ones(act_dim)))
    obs = torch.randn(1_000_000, obs_dim)
    actions = torch.rand(1_000_000, act_dim) * 2 - 1
    g = torch.Generator().manual_seed(0)
    var = isotropic_variance(0.2, act_dim)

    @torch.no_grad()
    def batched():
        idx = torch.randint(0, obs.shape[0], (n * b,), generator=g)
        a_dot = (actor(obs[idx]) - actions[idx]).view(n, b, act_dim)
        return idx.view(n, b)[torch.argmin(kl_score(a_dot, var))]

    ref = torch.distributions.MultivariateNormal(torch.zeros(act_dim), 0.2 * torch.eye(act_dim))

    @torch.no_grad()
    def loop():
        best, best_idx = float("inf"), None
        for _ in range(n):
            idx = torch.randint(0, obs.shape[0], (b,), generator=g)
            a_dot = actor(obs[idx]) - actions[idx]
            dist = torch.distributions.MultivariateNormal(a_dot.mean(0), torch.cov(a_dot.T) + 1e-6 * torch.eye(act_dim))
            kl = torch.distributions.kl_divergence(dist, ref).item()
            if kl < best:
                best, best_idx = kl, idx
        return best_idx

    return calls_per_second(batched, seconds), calls_per_second(loop, seconds)


def calls_per_second(fn, seconds: float) -> float:
    fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=3000, help="training steps per run (after --start)")
    p.add_argument("--start", type=int, default=1000, help="random steps that fill the storage first")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    from machine import cpu_model

    print(f"CPU: {cpu_model()}")
    print(f"TD3 on Hopper-v5, {args.steps} training steps, {args.threads} thread(s), median of {args.repeats}")
    results, runs = {}, {s: [] for s in ("uniform", "per", "klper")}
    for seed in range(args.repeats):  # the arms alternate, round by round: a drifting machine tilts none of them
        for strategy in runs:
            runs[strategy].append(training_throughput(strategy, args.steps, args.start, args.threads, seed))
    for strategy, figures in runs.items():
        results[strategy] = statistics.median(figures)
        print(f"  {strategy:8s} {results[strategy]:7.1f} steps/s  (runs: {', '.join(f'{r:.1f}' for r in figures)})", flush=True)
    print("| strategy | steps/s | ratio to uniform |")
    print("|---|---|---|")
    for strategy, sps in results.items():
        print(f"| {strategy}{' (N=8)' if strategy == 'klper' else ''} | {sps:.1f} | {sps / results['uniform']:.2f}x |")

    vec, loop = sumtree_benchmark()
    print(
        f"\nsum tree at 1M capacity, sample(256) + update(256): vectorised {vec:.0f} calls/s, "
        f"per-sample loop {loop:.0f} calls/s ({vec / loop:.1f}x)"
    )
    batched, looped = klper_scoring_benchmark()
    print(
        f"KLPER selection, N=8, b=256, Hopper sizes: batched {batched:.0f} selections/s, "
        f"loop over candidates with torch.distributions {looped:.0f}/s ({batched / looped:.1f}x)"
    )


if __name__ == "__main__":
    main()
