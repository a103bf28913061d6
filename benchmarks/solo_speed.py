"""One agent at the limit: klperbench's solo TD3 against a minimal TD3 loop and stable-baselines3.

    pip install -e '.[bench]'        # stable-baselines3, for its arm (skipped if absent)
    python benchmarks/solo_speed.py [--env Hopper-v5] [--steps 3000] [--start 1000] [--repeats 3] [--threads 1] [--no-bf16]

Arms, each a whole run in this process, alternated over `--repeats` rounds, the median reported:
    minimal      a hand-written TD3 loop on klperbench's Storage: the same networks, fused Adam
                 (klperbench's, agents/adam.py) and equations, no logging, no diagnostics, no
                 evaluation (the lower bound on overhead),
                 with subnormals flushed as klperbench does, and once more with them kept
    klperbench   klperbench's Trainer with uniform, PER and KLPER (N=8) replay, in fp32, and again
                 with precision=bf16 where the CPU has bf16 instructions (KLPER's scoring pass in bf16);
                 there, KLPER once more in fp32 with scoring_precision=bf16 (only its scoring pass in bf16)
    sb3          stable-baselines3's TD3 with the same hyperparameters
The figure is training-phase env steps per second: `--steps` steps after `--start` random ones,
timed from the first update to the last for every arm (klperbench: the flush windows of 500 steps
that tile the training phase, their recorded durations summed, the final evaluation outside them).
Ratios are printed against the minimal loop and against SB3
(both fp32), and KLPER/uniform and PER/uniform within each precision (KLPER with bf16 scoring
against fp32 uniform).
"""

from __future__ import annotations

import copy
import time

import numpy as np
import torch
from sb3_agents import sb3_model
from sb3_agents import training_rate as sb3_training_rate
from timing import alternated, checked_window, rate_arguments, rate_header, training_rate


def minimal(env_id: str, steps: int, start: int, seed: int) -> float:
    """TD3 (Fujimoto et al., 2018) in 40 lines: the floor any loop around it is measured against."""
    import gymnasium as gym
    from torch import nn

    from klperbench.agents.adam import Adam
    from klperbench.replay.storage import Storage

    env = gym.make(env_id)
    m, l = env.observation_space.shape[0], env.action_space.shape[0]
    scale = torch.as_tensor(env.action_space.high, dtype=torch.float32)
    torch.manual_seed(seed)

    def mlp(i, o, out=None):
        return nn.Sequential(nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, o), *([out] if out else []))

    actor, q1, q2 = mlp(m, l, nn.Tanh()), mlp(m + l, 1), mlp(m + l, 1)
    actor_t, q1_t, q2_t = (copy.deepcopy(n) for n in (actor, q1, q2))
    opt_a = Adam(list(actor.parameters()), 1e-3)  # klperbench's: torch's fused kernel without torch.optim's Python
    opt_c = Adam([*q1.parameters(), *q2.parameters()], 1e-3)
    storage, rng = Storage(steps + start, m, l), np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    t0 = None
    for step in range(start + steps):
        if step == start:
            t0 = time.perf_counter()
        if step < start:
            a = rng.uniform(-1, 1, l).astype(np.float32) * scale.numpy()
        else:
            with torch.no_grad():
                a = (scale * actor(torch.as_tensor(obs, dtype=torch.float32)) + 0.1 * scale * torch.randn(l)).clamp(-scale, scale).numpy()
        nxt, r, term, trunc, _ = env.step(a)
        storage.add(obs, a, float(r), nxt, bool(term))
        obs = env.reset()[0] if term or trunc else nxt
        if step < start:
            continue
        storage.flush()
        b = storage.get(torch.randint(0, len(storage), (256,)))
        with torch.no_grad():
            eps = (0.2 * scale * torch.randn_like(b.action)).clamp(-0.5 * scale, 0.5 * scale)
            a2 = (scale * actor_t(b.next_obs) + eps).clamp(-scale, scale)
            x2 = torch.cat([b.next_obs, a2], -1)
            y = b.reward + 0.99 * (1 - b.terminated) * torch.minimum(q1_t(x2), q2_t(x2)).squeeze(-1)
        x = torch.cat([b.obs, b.action], -1)
        loss = (q1(x).squeeze(-1) - y).pow(2).mean() + (q2(x).squeeze(-1) - y).pow(2).mean()
        opt_c.zero_grad(set_to_none=True)
        loss.backward()
        opt_c.step()
        if step % 2 == 0:
            pi_loss = -q1(torch.cat([b.obs, scale * actor(b.obs)], -1)).mean()
            opt_a.zero_grad(set_to_none=True)
            pi_loss.backward()
            opt_a.step()
            with torch.no_grad():
                for t, s in ((actor_t, actor), (q1_t, q1), (q2_t, q2)):
                    torch._foreach_lerp_(list(t.parameters()), list(s.parameters()), 0.005)
    return steps / (time.perf_counter() - t0)


def klperbench_run(
    env_name: str, strategy: str, steps: int, start: int, seed: int, precision: str = "fp32", extra: tuple = (), threads: int = 1
) -> float:
    overrides = [f"env={env_name}", f"buffer={strategy}", f"seed={seed}", f"precision={precision}", f"threads={threads}", *extra]
    return training_rate(overrides, start, steps)  # the Trainer sets torch's threads


def sb3(env_id: str, steps: int, start: int, seed: int) -> float:
    import gymnasium as gym

    return sb3_training_rate(sb3_model("td3", gym.make(env_id), start, start + steps, seed), start, steps)


def arm_name(strategy: str, precision: str) -> str:
    return f"klperbench {strategy}" + ("" if precision == "fp32" else f", precision={precision}")


def flushing(on: bool, arm):
    """arm() with subnormal floats flushed to zero (on) or kept, on this thread (1 thread by default)."""
    torch.set_flush_denormal(on)
    return arm()


def main() -> None:
    p = rate_arguments(__doc__.splitlines()[0])
    p.add_argument("--no-bf16", action="store_true", help="skip the precision=bf16 arms")
    args = p.parse_args()
    checked_window(p, args)
    from configs import checked_compose
    from machine import cpu_model

    from klperbench.hardware import cpu_has_bf16

    torch.set_num_threads(args.threads)
    env_id = checked_compose([f"env={args.env}"], "--env").env.id
    # klperbench flushes subnormal floats to zero (train.py); the minimal loop runs so too, so that the
    # ratio measures the loop's overhead, and once more as a plain script runs (subnormals kept) to show
    # what the flush is worth. SB3 runs as it ships (subnormals kept).
    arms = {
        "minimal TD3 loop": lambda s: flushing(True, lambda: minimal(env_id, args.steps, args.start, s)),
        "minimal TD3 loop, subnormals kept": lambda s: flushing(False, lambda: minimal(env_id, args.steps, args.start, s)),
    }
    precisions = ["fp32"] + (["bf16"] if cpu_has_bf16() and not args.no_bf16 else [])
    for precision in precisions:
        for strategy in ("uniform", "per", "klper"):
            arms[arm_name(strategy, precision)] = lambda s, strategy=strategy, precision=precision: klperbench_run(
                args.env, strategy, args.steps, args.start, s, precision, threads=args.threads
            )
    scored = "klperbench klper, scoring_precision=bf16"
    if "bf16" in precisions:
        arms[scored] = lambda s: klperbench_run(
            args.env, "klper", args.steps, args.start, s, "fp32", ("scoring_precision=bf16",), threads=args.threads
        )
    try:
        import stable_baselines3  # noqa: F401

        arms["stable-baselines3 TD3"] = lambda s: flushing(False, lambda: sb3(env_id, args.steps, args.start, s))
    except ImportError:
        print("stable-baselines3 not installed (pip install -e '.[bench]'): its arm is skipped")
    print(rate_header(cpu_model(), env_id, args.start, args.steps, args.threads, args.repeats), flush=True)
    figures, median = alternated(arms, args.repeats, args.threads)
    floor, ref = median["minimal TD3 loop"], median.get("stable-baselines3 TD3")
    print("| arm | training steps/s (median) | runs | vs minimal | vs SB3 |")
    print("|---|---|---|---|---|")
    for name, value in median.items():
        vs_sb3 = f"{value / ref:.2f}x" if ref else "n/a"
        print(f"| {name} | {value:.1f} | {', '.join(f'{v:.0f}' for v in figures[name])} | {value / floor:.2f}x | {vs_sb3} |")
    for precision in precisions:
        u = median[arm_name("uniform", precision)]
        print(
            f"{precision}: KLPER/uniform {median[arm_name('klper', precision)] / u:.2f}, "
            f"PER/uniform {median[arm_name('per', precision)] / u:.2f}"
        )
    if scored in median:
        print(f"fp32, scoring_precision=bf16: KLPER/uniform {median[scored] / median[arm_name('uniform', 'fp32')]:.2f}")
    if len(precisions) == 1:
        print("bf16: not measured (this CPU has no bf16 instructions, or --no-bf16)")


if __name__ == "__main__":
    main()
