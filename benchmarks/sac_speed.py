"""Solo SAC: klperbench's against stable-baselines3's with the same settings, timed the same way.

    pip install -e '.[bench]'
    python benchmarks/sac_speed.py [--env hopper] [--steps 3000] [--start 1000] [--repeats 3] [--threads 1]

Arms, each a whole run in this process, alternated over `--repeats` rounds (klperbench, SB3, klperbench,
SB3, ...), the median reported:
    klperbench   klperbench's Trainer, agent=sac, buffer=uniform (and buffer=klper, N=8), fp32
    sb3          stable-baselines3's SAC: 256-256, Adam 3e-4, batch 256, tau 0.005, ent_coef="auto"
The figure for every arm is the whole training phase: `--steps` env steps (one update each) after
`--start` random ones, over the wall time from the first update to the last. klperbench's is the sum
of its recorded flush intervals inside that phase (perf/steps_per_second, flushes every 500 steps, so
the flushes' own writing is included); SB3's is a clock read in its callback at the phase's first
and last step. The CPU model is printed first.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

FLUSH = 500


def klperbench_sac(env_name: str, strategy: str, steps: int, start: int, seed: int, threads: int) -> float:
    from klperbench.cli.compose import compose
    from klperbench.recording.read import read_recording
    from klperbench.run.train import Trainer

    overrides = [
        f"env={env_name}",
        "agent=sac",
        f"buffer={strategy}",
        f"train.total_steps={start + steps}",
        f"train.start_steps={start}",
        f"train.eval_every={start + steps}",
        "train.eval_episodes=1",
        f"log.flush_every={FLUSH}",
        "log.progress=none",
        f"seed={seed}",
        f"threads={threads}",
    ]
    deterministic, fill = torch.are_deterministic_algorithms_enabled(), torch.utils.deterministic.fill_uninitialized_memory
    try:
        with tempfile.TemporaryDirectory() as d:
            result = Trainer(compose(overrides), d).run()
            at, sps = read_recording(result.recording).scalars["perf/steps_per_second"]
    finally:  # the Trainer turns torch's deterministic mode on; the SB3 arm runs as it ships
        torch.use_deterministic_algorithms(deterministic)
        torch.utils.deterministic.fill_uninitialized_memory = fill
    inside = (at > start) & (at <= start + steps)  # the flush intervals that end inside the training phase
    return float(inside.sum() * FLUSH / (FLUSH / sps[inside]).sum())


def sb3_sac(env_id: str, steps: int, start: int, seed: int) -> float:
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    env = gym.make(env_id)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        buffer_size=start + steps,
        learning_starts=start,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        ent_coef="auto",
        policy_kwargs={"net_arch": [256, 256]},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    marks = {}

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in (start, start + steps):
                marks[self.num_timesteps] = time.perf_counter()
            return True

    model.learn(total_timesteps=start + steps, callback=Clock())
    return steps / (marks[start + steps] - marks[start])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="hopper", help="klperbench env config name (default hopper = Hopper-v5)")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--start", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    if args.start % FLUSH or args.steps % FLUSH or args.steps < FLUSH:
        p.error(f"--start and --steps must be multiples of {FLUSH} (klperbench's flush interval here), --steps at least {FLUSH}")
    sys.path.insert(0, str(Path(__file__).parent))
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
    print(
        f"CPU: {cpu_model()}; {env_id}, {args.start} random + {args.steps} training steps, {args.threads} thread(s), "
        f"median of {args.repeats} alternated rounds",
        flush=True,
    )
    figures = {name: [] for name in arms}
    for r in range(args.repeats):
        for name, arm in arms.items():
            torch.set_num_threads(args.threads)
            torch.set_flush_denormal(False)  # SB3 as it ships; klperbench's Trainer sets its own
            figures[name].append(arm(r))
            print(f"  round {r}: {name} {figures[name][-1]:.1f} steps/s", flush=True)
    median = {name: statistics.median(v) for name, v in figures.items()}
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
