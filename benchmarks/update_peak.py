"""How near one update runs to the core's matmul peak: achieved GFLOP/s against a plain matmul's.

    python benchmarks/update_peak.py [--members 1 8] [--agents td3 ddpg sac] [--repeats 5]

For each agent (Hopper-v5's shapes: 11 observations, 3 actions, the agent's default widths and batch)
and each K: the matmul FLOPs of one update are counted by torch's FlopCounterMode (every mm, addmm,
bmm and baddbmm forward and backward; the elementwise work, the Q head's product and sum, Adam and
the soft updates are not FLOPs it counts, so the figure is the matmul share of the update's time),
per update over two consecutive updates (TD3's actor steps every second one, `CYCLE`); the update is
timed per update over rounds of 10 (median of `--repeats` rounds), alternately with two peaks in the same
precision:

  same shapes   every matmul the update makes (forward and backward, recorded by a dispatch mode:
                op, shapes, strides, dtypes), replayed alone on fresh tensors of those layouts: the
                time the update's matmuls take without anything between them, so `of same-shapes
                peak` = that time / the update's time (issue 39's "peak of a plain matmul of the
                same shapes");
  largest bmm   a plain batched matmul (K, batch, 256) x (K, 256, 256), the update's largest shape,
                at its rate for all the update's FLOPs (the first figure this benchmark printed; the
                narrow shapes, 11-17 inputs and 1-6 outputs, never reach it).

One thread; fp32, and bf16 (autocast) where the CPU has bf16 instructions. The CPU is printed first.
Issue 39's aim: the fp32 stacked update at >= 70% of the peak, bf16 >= 60%.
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


MATMULS = ("mm", "addmm", "bmm", "baddbmm")  # the ops FlopCounterMode counts for these updates
# Updates per count, recording and timing: TD3's actor steps at every policy_delay = 2nd update only,
# so one update's FLOPs are a critic-only update's or a critic-and-actor one's (0.315 or 0.490 GFLOP at
# K = 1). Counted over one update while the time was averaged over both kinds, TD3's figure read 0.78x
# too low before 2026-12-22 (benchmarks/README.md). DDPG and SAC make the same update every time.
CYCLE = 2


def record_matmuls(fn) -> list[tuple]:
    """Every matmul `fn()` makes, forward and backward: (op, args as (shape, stride, dtype) for tensors
    and as they are otherwise, kwargs)."""
    from torch.utils._python_dispatch import TorchDispatchMode

    def layout(a):
        return ("tensor", tuple(a.shape), a.stride(), a.dtype) if isinstance(a, torch.Tensor) else a

    class Record(TorchDispatchMode):
        calls: list = []

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            if func.overloadpacket.__name__ in MATMULS:
                self.calls.append((func, [layout(a) for a in args], dict(kwargs)))
            return func(*args, **kwargs)

    with Record() as rec:
        fn()
    return rec.calls


def replay_of(calls: list[tuple]):
    """A function that makes the recorded matmuls again, on fresh random tensors of the same shapes,
    strides (a transposed operand stays transposed, a broadcast bias stays broadcast) and dtypes."""

    def tensor(shape, stride, dtype):
        return torch.empty_strided(shape, stride, dtype=dtype).normal_()

    made = [(f, [tensor(*a[1:]) if isinstance(a, tuple) and a[:1] == ("tensor",) else a for a in args], kw) for f, args, kw in calls]

    def replay():
        with torch.no_grad():
            for f, args, kw in made:
                f(*args, **kw)

    return replay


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
    print(
        "| agent | K | precision | matmul GFLOP per update | matmul calls | update ms | achieved GFLOP/s | same-shapes matmuls ms "
        "| of same-shapes peak | largest bmm GFLOP/s | of its peak |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.agents:
        for k in args.members:
            for precision in precisions:
                cls, st, b = stack_of(name, k, precision)
                data = batch(k, b)
                update = lambda cls=cls, st=st, data=data: [cls.update_stack(st, data, None) for _ in range(CYCLE)]  # noqa: E731
                with FlopCounterMode(display=False) as counter:
                    update()
                flops = counter.get_total_flops() / CYCLE  # per update, over TD3's whole critic/actor cycle
                calls = record_matmuls(update)
                same = replay_of(calls)
                x, w = torch.randn(k, b, 256), torch.randn(k, 256, 256)
                if precision == "bf16":
                    x, w = x.bfloat16(), w.bfloat16()
                plain = lambda x=x, w=w: torch.bmm(x, w)  # noqa: E731
                upd, rep, mm = [], [], []
                for _ in range(args.repeats):  # alternated: the same window of the machine's speed for all three
                    upd += [t / CYCLE for t in median_ms(update, 1, 5)]
                    rep += [t / CYCLE for t in median_ms(same, 1, 5)]
                    mm += median_ms(plain, 1, 200)
                u, r, m = (statistics.median(x) for x in (upd, rep, mm))
                peak = 2 * k * b * 256 * 256 / (m * 1e-3) / 1e9
                achieved = flops / (u * 1e-3) / 1e9
                print(
                    f"| {name} | {k} | {precision} | {flops / 1e9:.3f} | {len(calls) / CYCLE:.1f} | {u:.2f} | {achieved:.1f} | {r:.2f} | "
                    f"**{100 * r / u:.0f}%** | {peak:.1f} | {100 * achieved / peak:.0f}% |",
                    flush=True,
                )
    if "bf16" not in precisions:
        print("bf16: not measured (this CPU has no bf16 instructions)")


if __name__ == "__main__":
    main()
