"""What making a member's numbers independent of its group costs (issue 39), arms alternated in one process.

    python benchmarks/group_independence_cost.py [--rounds 7]

Two changes made a member bit-identical to its solo run whatever K:
  adam     the fused Adam kernel over each member's slice as a tensor of its own (per_member=True)
           against one call over the stacked tensors (per_member=False), for TD3's actor and critics
           at K = 1, 8 and 15 (Hopper-v5's shapes: 11 observations, 3 actions, 256-256);
  head     a critic's one-output layer for K = 1 as a product and a sum against the batched matmul.
And one whole TD3 update (uniform replay, batch 256) for K = 1 and 8 with the current code, against
which the two costs are put: the fraction of an update each adds. One thread; the CPU is printed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

B = 256  # TD3's batch


def adam_arms(k: int):
    from update_peak import batch, stack_of  # TD3 at Hopper-v5's shapes, as the peak benchmark builds it

    cls, st, b = stack_of("td3", k, "fp32")
    cls.update_stack(st, batch(k, b), None)  # gradients and state in place
    opt = st.optimizers["critic"]
    arms = {}
    for per_member in (False, True):

        def step(per_member=per_member):
            opt.per_member = per_member
            opt.step()

        arms[per_member] = step
    update = lambda: cls.update_stack(st, batch(k, b), None)  # noqa: E731
    return arms, update


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=7)
    args = p.parse_args()
    torch.set_num_threads(1)
    from machine import cpu_model
    from update_peak import median_ms

    timed = lambda fn, n: median_ms(fn, 1, n)[0]  # noqa: E731  (ms per call after one warm call)

    print(f"CPU: {cpu_model()}; one thread; medians over {args.rounds} alternated rounds")
    for k in (1, 8, 15):
        arms, update = adam_arms(k)
        rounds = {False: [], True: [], "update": []}
        for _ in range(args.rounds):
            for key, fn in ((False, arms[False]), (True, arms[True]), ("update", update)):
                rounds[key].append(timed(fn, 20 if key == "update" else 200))
        one, split, upd = (statistics.median(rounds[x]) for x in (False, True, "update"))
        print(
            f"K = {k:2d}: critic Adam step {one:.3f} ms in one call, {split:.3f} ms per member ({split / one:.2f}x); "
            f"+{split - one:.3f} ms = {100 * (split - one) / upd:.1f}% of a {upd:.2f} ms update (two Adam steps per update "
            f"at most: the actor's every policy_delay-th)"
        )
    x, w, bias = torch.randn(1, B, 256), torch.randn(1, 256, 1), torch.randn(1, 1)
    matmul = lambda: torch.baddbmm(bias.unsqueeze(-2), x, w)  # noqa: E731
    product = lambda: (x * w.transpose(-1, -2)).sum(-1, keepdim=True) + bias.unsqueeze(-2)  # noqa: E731
    a, b = [], []
    for _ in range(args.rounds):
        a.append(timed(matmul, 2000))
        b.append(timed(product, 2000))
    print(
        f"K = 1 Q head forward ({B} x 256 -> 1): matmul {statistics.median(a) * 1e3:.1f} us, product and sum "
        f"{statistics.median(b) * 1e3:.1f} us ({statistics.median(b) / statistics.median(a):.2f}x)"
    )


if __name__ == "__main__":
    main()
