"""Does KLPER pick the same candidate when its scoring pass runs in bf16? Measured on a real run.

    python benchmarks/klper_bf16_agreement.py [--env hopper] [--steps 5000] [--start 1000] [--seeds 2]

A TD3 + KLPER run trains as usual (fp32 scoring decides what it trains on); at every update the N
candidates are scored a second time from actions computed as the loop's scoring pass computes them
under precision=bf16 or scoring_precision=bf16 (`act_stack` under bf16 autocast: the whole actor in
bf16, each Linear fused with its activation on a CPU: `fused_ranking_mlp`), and the two choices
(argmin kappa) are compared. Prints the agreement (fraction of updates with the same choice) and the
median relative difference of the scores. KLPER's scoring pass may run in bf16 only if the agreement
is at least 0.99 (issue 11).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch


def measure(env: str, steps: int, start: int, seed: int) -> tuple[int, int, list[float]]:
    from klperbench.agents.base import full
    from klperbench.cli.compose import compose
    from klperbench.replay import klper as klper_module
    from klperbench.replay.kl import kl_score
    from klperbench.run.train import Trainer

    same, total, rel = 0, 0, []
    plain = klper_module.KLPER.choose
    overrides = [
        f"env={env}",
        "buffer=klper",
        f"train.total_steps={start + steps}",
        f"train.start_steps={start}",
        f"train.eval_every={start + steps}",
        "train.eval_episodes=1",
        "log.progress=none",
        f"seed={seed}",
    ]

    def choose(self, proposal, actions, ctx):
        nonlocal same, total
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            low = full(type(agent).act_stack(agent.stack, proposal.states.unsqueeze(0))[0])
        p = proposal.payload
        ref = self.reference_variance(ctx)
        s32 = kl_score((actions - p["stored_actions"]).view(p["n"], p["b"], -1), ref)
        s16 = kl_score((low - p["stored_actions"]).view(p["n"], p["b"], -1), ref)
        same += int(torch.argmin(s32) == torch.argmin(s16))
        total += 1
        rel.append(float(((s16 - s32).abs() / s32.abs().clamp_min(1e-12)).median()))
        return plain(self, proposal, actions, ctx)

    klper_module.KLPER.choose = choose
    try:
        with tempfile.TemporaryDirectory() as d:
            trainer = Trainer(compose(overrides), d)
            agent = trainer.agent  # choose's: the run's agent, whose stacked actor the scoring pass runs
            trainer.run()
    finally:
        klper_module.KLPER.choose = plain
    return same, total, rel


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--start", type=int, default=1000)
    p.add_argument("--seeds", type=int, default=2)
    args = p.parse_args()
    sys.path.insert(0, str(Path(__file__).parent))
    from configs import checked_compose
    from machine import cpu_model

    checked_compose([f"env={args.env}", "buffer=klper"], "--env")

    print(f"CPU: {cpu_model()}; {args.env}, {args.start} random + {args.steps} training steps, {args.seeds} seeds", flush=True)
    same = total = 0
    rel: list[float] = []
    for seed in range(args.seeds):
        s, t, r = measure(args.env, args.steps, args.start, seed)
        print(f"seed {seed}: same candidate in {s} of {t} updates ({s / t:.4f})", flush=True)
        same, total, rel = same + s, total + t, rel + r
    print(
        f"agreement {same / total:.4f} over {total} updates; median relative score difference {np.median(rel):.2e}; "
        f"bf16 scoring {'allowed (>= 0.99)' if same / total >= 0.99 else 'not allowed (< 0.99): the scoring pass stays fp32'}"
    )


if __name__ == "__main__":
    main()
