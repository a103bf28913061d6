"""How near one update runs to the core's matmul peak: achieved GFLOP/s against a plain matmul's.

    python benchmarks/update_peak.py [--members 1 8] [--agents td3 ddpg sac] [--repeats 5]

For each agent (Hopper-v5's shapes: 11 observations, 3 actions, the agent's default widths and batch)
and each K: the matmul FLOPs of one update are counted by torch's FlopCounterMode (every mm, addmm,
bmm and baddbmm forward and backward; the elementwise work, the Q head's product and sum, Adam and
the soft updates are not FLOPs it counts, so the figure is the matmul share of the update's time);
the update is timed (median of `--repeats` rounds of 20); the peak is a plain batched matmul
(K, batch, 256) x (K, 256, 256), the update's largest shape, timed alternately with it, in the same
precision. One thread; fp32, and bf16 (autocast) where the CPU has bf16 instructions. The CPU is
printed first. Issue 39's aim: the fp32 stacked update at >= 70% of that peak, bf16 >= 60%.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

OBS, ACT = 11, 3


def stack_of(name: str, k: int, precision: str):
    from omegaconf import OmegaConf

    from klperbench.agents.base import ActionSpec
    from klperbench.agents.ddpg import DDPG
    from klperbench.agents.sac import SAC
    from klperbench.agents.td3 import TD3

    cls = {"td3": TD3, "ddpg": DDPG, "sac": SAC}[name]
    spec = ActionSpec(-torch.ones(ACT), torch.ones(ACT))
    members = []
    for s in range(k):
        torch.manual_seed(s)
        members.append(cls(OmegaConf.structured(cls.Config()), OBS, spec, torch.device("cpu"), torch.Generator().manual_seed(s)))
    return cls, cls.stack_members(members, precision), int(members[0].cfg.batch_size)


def batch(k: int, b: int):
    from klperbench.replay.storage import Transitions

    g = torch.Generator().manual_seed(k)
    return Transitions(
        torch.randn(k, b, OBS, generator=g),
        torch.rand(k, b, ACT, generator=g) * 2 - 1,
        torch.randn(k, b, generator=g),
        torch.randn(k, b, OBS, generator=g),
        (torch.rand(k, b, generator=g) < 0.05).float(),
    )


def median_ms(fn, rounds: int, n: int) -> list[float]:
    fn()
    out = []
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t) / n * 1e3)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", type=int, nargs="+", default=[1, 8])
    p.add_argument("--agents", nargs="+", default=["td3", "ddpg", "sac"], choices=["td3", "ddpg", "sac"])
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    if min(args.members) < 1:
        p.error("--members must be >= 1")
    torch.set_num_threads(1)
    from machine import cpu_model
    from torch.utils.flop_counter import FlopCounterMode

    from klperbench.hardware import cpu_has_bf16

    precisions = ["fp32"] + (["bf16"] if cpu_has_bf16() else [])
    print(f"CPU: {cpu_model()}; one thread; {args.repeats} rounds, medians")
    print("| agent | K | precision | matmul GFLOP per update | update ms | achieved GFLOP/s | peak GFLOP/s (plain bmm) | of peak |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.agents:
        for k in args.members:
            for precision in precisions:
                cls, st, b = stack_of(name, k, precision)
                data = batch(k, b)
                with FlopCounterMode(display=False) as counter:
                    cls.update_stack(st, data, None)
                flops = counter.get_total_flops()
                x, w = torch.randn(k, b, 256), torch.randn(k, 256, 256)
                if precision == "bf16":
                    x, w = x.bfloat16(), w.bfloat16()
                update = lambda cls=cls, st=st, data=data: cls.update_stack(st, data, None)  # noqa: E731
                plain = lambda x=x, w=w: torch.bmm(x, w)  # noqa: E731
                upd, mm = [], []
                for _ in range(args.repeats):  # alternated: the same window of the machine's speed for both
                    upd += median_ms(update, 1, 10)
                    mm += median_ms(plain, 1, 200)
                u, m = statistics.median(upd), statistics.median(mm)
                peak = 2 * k * b * 256 * 256 / (m * 1e-3) / 1e9
                achieved = flops / (u * 1e-3) / 1e9
                print(
                    f"| {name} | {k} | {precision} | {flops / 1e9:.3f} | {u:.2f} | {achieved:.1f} | {peak:.1f} | "
                    f"{100 * achieved / peak:.0f}% |",
                    flush=True,
                )
    if "bf16" not in precisions:
        print("bf16: not measured (this CPU has no bf16 instructions)")


if __name__ == "__main__":
    main()
