"""torch.compile of the stacked update against the eager one: what an opt-in `compile=true` would buy.

    python benchmarks/compile_update.py [--members 1 8] [--agents td3 ddpg sac] [--repeats 5] [--mode default]

For each agent (Hopper-v5's shapes, the agent's defaults) and each K, two stacks of the same members:
one updated eagerly (`update_stack` as the loop calls it), one through `torch.compile(update_stack)`.
The optimizer steps, the soft updates and the members' generator draws stay eager
(torch.compiler.disable: the fused Adam kernel mutates its inputs in place, which Inductor refuses,
and the draws must be each member's own generator's), so Dynamo compiles the forward passes and
losses between them, and AOTAutograd their backward. Printed: the compile time (the first four
updates, both branches of the delayed actor update included) with Inductor's on-disk cache empty
(a fresh TORCHINDUCTOR_CACHE_DIR) and again with it filled (what a second run on the same machine
pays), then the two update times (median of `--repeats` rounds of 10, the arms alternated), and
their ratio. One thread, fp32. The CPU is printed first.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def keep_eager() -> None:
    """Mark the in-place steps and the draws as not for Dynamo, where the agents look them up."""
    from klperbench.agents import base, ddpg, sac, stack, td3

    step, soft = torch.compiler.disable(base.optimizer_step), torch.compiler.disable(base.soft_update)
    for module in (base, td3, ddpg, sac):
        module.optimizer_step, module.soft_update = step, soft
    stack.Stack.noise = torch.compiler.disable(stack.Stack.noise)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", type=int, nargs="+", default=[1, 8])
    p.add_argument("--agents", nargs="+", default=["td3", "ddpg", "sac"], choices=["td3", "ddpg", "sac"])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--mode", default="default", help="torch.compile's mode (default, max-autotune-no-cudagraphs, ...)")
    args = p.parse_args()
    if min(args.members) < 1 or args.repeats < 1:
        p.error("--members and --repeats must be >= 1")
    torch.set_num_threads(1)
    from machine import cpu_model
    from update_peak import batch, median_ms, stack_of

    os.environ["TORCHINDUCTOR_CACHE_DIR"] = tempfile.mkdtemp(prefix="compile_update_")  # cold: nothing compiled before
    keep_eager()
    mode = None if args.mode == "default" else args.mode
    print(f"CPU: {cpu_model()}; torch {torch.__version__}; one thread; fp32; mode {args.mode}; {args.repeats} rounds, medians")
    print("| agent | K | compile s, cold cache | compile s, warm cache | eager ms | compiled ms | compiled / eager time |")
    print("|---|---|---|---|---|---|---|")
    for name in args.agents:
        for k in args.members:
            cls, eager_stack, b = stack_of(name, k, "fp32")
            _, compiled_stack, _ = stack_of(name, k, "fp32")
            data = batch(k, b)
            compile_s = []
            for _ in ("cold", "warm"):  # the second after Dynamo forgets its graphs: Inductor's disk cache serves it
                torch._dynamo.reset()
                compiled = torch.compile(cls.update_stack.__func__, mode=mode)
                t = time.perf_counter()
                for _ in range(4):
                    compiled(cls, compiled_stack, data, None)
                compile_s.append(time.perf_counter() - t)
            eager_arm = lambda cls=cls, st=eager_stack, data=data: cls.update_stack(st, data, None)  # noqa: E731
            compiled_arm = lambda cls=cls, st=compiled_stack, data=data, f=compiled: f(cls, st, data, None)  # noqa: E731
            eager_ms, compiled_ms = [], []
            for _ in range(args.repeats):  # alternated: the same window of the machine's speed for both
                eager_ms += median_ms(eager_arm, 1, 10)
                compiled_ms += median_ms(compiled_arm, 1, 10)
            e, c = statistics.median(eager_ms), statistics.median(compiled_ms)
            print(f"| {name} | {k} | {compile_s[0]:.1f} | {compile_s[1]:.1f} | {e:.2f} | {c:.2f} | {c / e:.2f} |", flush=True)


if __name__ == "__main__":
    main()
