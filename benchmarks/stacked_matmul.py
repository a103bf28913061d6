"""What stacking K members buys at the matmul level: one TD3 critic's forward and backward (Hopper
sizes: 14 -> 256 -> 256 -> 1, batch 256) per member, stacked K at a time through klperbench's own
`stacked_mlp` (what its ensembles run: hidden weights stored as W^T, the one-output head of several
members a product and sum, the last layer in fp32 under bf16) against one member alone through the
same function (what each process of a joblib sweep runs).

    python benchmarks/stacked_matmul.py [--threads 1] [--ks 1,4,8,15] [--repeats 3]

Printed per K and precision: microseconds per member, and the ratio alone/stacked (> 1: stacking is
faster per member than one member per process). The same process, arms alternated, best of repeats.
This bounds what an ensemble can gain over one job per core once the loop's own overhead is gone.
"""

from __future__ import annotations

import argparse
import sys
import time
from contextlib import nullcontext
from pathlib import Path

import torch
from torch import nn

from klperbench.agents.stack import stacked_mlp

KINDS = [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear]


def layers(k: int, dims: list[int]) -> list[torch.Tensor]:
    """Stacked parameters as the ensembles hold them (agents/stack.py): W^T (k, in, out), bias (k, out)."""
    params = []
    for i, o in zip(dims, dims[1:]):
        params += [torch.randn(k, i, o, requires_grad=True), torch.randn(k, o, requires_grad=True)]
    return params


def step(params, x: torch.Tensor, bf16: bool) -> None:
    with torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else nullcontext():
        h = stacked_mlp(KINDS, params, x)
    h.float().sum().backward()


def per_member_us(k: int, bf16: bool, n: int) -> float:
    params, x = layers(k, [14, 256, 256, 1]), torch.randn(k, 256, 14)
    for _ in range(10):
        step(params, x, bf16)
    t = time.perf_counter()
    for _ in range(n):
        step(params, x, bf16)
    return (time.perf_counter() - t) / n / k * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--ks", default="1,4,8,15")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--n", type=int, default=100, help="steps per measurement")
    args = p.parse_args()
    sys.path.insert(0, str(Path(__file__).parent))
    from machine import cpu_model

    from klperbench.hardware import cpu_has_bf16

    torch.set_num_threads(args.threads)
    precisions = [False, True] if cpu_has_bf16() else [False]
    print(f"CPU: {cpu_model()}; {args.threads} thread(s); bf16 {'measured' if len(precisions) == 2 else 'skipped (no bf16 instructions)'}")
    print("| precision | K | us per member, stacked | us per member, alone (K = 1) | alone / stacked |")
    print("|---|---|---|---|---|")
    for bf16 in precisions:
        for k in (int(v) for v in args.ks.split(",")):
            alone, stacked = [], []
            for _ in range(args.repeats):
                alone.append(per_member_us(1, bf16, args.n))
                stacked.append(per_member_us(k, bf16, max(10, args.n // k)))
            a, s = min(alone), min(stacked)
            print(f"| {'bf16' if bf16 else 'fp32'} | {k} | {s:.0f} | {a:.0f} | {a / s:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
