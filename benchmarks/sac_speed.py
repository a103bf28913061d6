"""Solo SAC: klperbench's against stable-baselines3's with the same settings, timed the same way.

    pip install -e '.[bench]'
    python benchmarks/sac_speed.py [--env hopper] [--steps 3000] [--start 1000] [--repeats 3] [--threads 1]

Arms, each a whole run in this process, alternated over `--repeats` rounds (klperbench, SB3, klperbench,
SB3, ...), the median reported:
    klperbench   klperbench's Trainer, agent=sac, buffer=uniform (and buffer=klper, N=8), fp32
    sb3          stable-baselines3's SAC: 256-256, Adam 3e-4, batch 256, tau 0.005, ent_coef="auto"
The figure for every arm is the whole training phase: `--steps` env steps (one update each) after
`--start` random ones, over the wall time from the first update to the last. klperbench's is its
recorded 500-step flush windows that tile that phase, the final evaluation outside them
(`timing.training_rate`); SB3's is a clock read in its callback at the phase's first and last step
(`sb3_agents.training_rate`). The CPU model is printed first.
"""

from __future__ import annotations

import torch
from sb3_agents import sb3_model
from sb3_agents import training_rate as sb3_training_rate
from timing import alternated, checked_window, rate_arguments, rate_header, training_rate


def klperbench_sac(env_name: str, strategy: str, steps: int, start: int, seed: int, threads: int) -> float:
    return training_rate([f"env={env_name}", "agent=sac", f"buffer={strategy}", f"seed={seed}", f"threads={threads}"], start, steps)


def sb3_sac(env_id: str, steps: int, start: int, seed: int) -> float:
    import gymnasium as gym

    return sb3_training_rate(sb3_model("sac", gym.make(env_id), start, start + steps, seed), start, steps)


def main() -> None:
    p = rate_arguments(__doc__.splitlines()[0])
    args = p.parse_args()
    checked_window(p, args)
    from configs import checked_compose
    from machine import cpu_model

    env_id = checked_compose([f"env={args.env}", "agent=sac"], "--env").env.id
    arms = {
        f"klperbench SAC, {s}": (lambda r, s=s: klperbench_sac(args.env, s, args.steps, args.start, r, args.threads))
        for s in ("uniform", "klper")
    }
    try:
        import stable_baselines3  # noqa: F401
    except ImportError as e:
        raise SystemExit("stable-baselines3 is not installed: pip install -e '.[bench]'") from e
    arms["stable-baselines3 SAC"] = lambda r: sb3_sac(env_id, args.steps, args.start, r)
    print(rate_header(cpu_model(), env_id, args.start, args.steps, args.threads, args.repeats), flush=True)

    def arm_as_sb3_ships(arm):
        def run(r):
            torch.set_flush_denormal(False)  # SB3 as it ships; klperbench's Trainer sets its own
            return arm(r)

        return run

    arms = {name: arm_as_sb3_ships(arm) for name, arm in arms.items()}
    figures, median = alternated(arms, args.repeats, args.threads, echo=True)
    ref = median["stable-baselines3 SAC"]
    print("| arm | training steps/s (median) | runs | vs SB3 |")
    print("|---|---|---|---|")
    for name, value in median.items():
        print(f"| {name} | {value:.1f} | {', '.join(f'{v:.1f}' for v in figures[name])} | {value / ref:.2f}x |")
    rounds = zip(figures["klperbench SAC, uniform"], figures["stable-baselines3 SAC"])
    print(f"per round, klperbench SAC uniform / SB3: {', '.join(f'{a / b:.2f}' for a, b in rounds)}")
    print(f"KLPER/uniform (SAC): {median['klperbench SAC, klper'] / median['klperbench SAC, uniform']:.2f}")


if __name__ == "__main__":
    main()
