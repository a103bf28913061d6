"""The mission sweep at a short budget: the ensemble launcher against one job per core under joblib.

    python benchmarks/ensemble_speed.py [--env hopper] [--agent td3] [--steps 3000] [--start 1000] [--seeds 5]

The same jobs (klper, per, uniform x `--seeds` seeds: 15 by default, `--agent` (TD3, DDPG or SAC), `--start` random steps then
`--steps` training steps, evaluations at step 0 and at the end) run as whole `klperbench -m` commands,
back to back on this machine:

    joblib       hydra/launcher=joblib n_jobs=<cores>, one torch thread per job (the baseline)
    as typed     no launcher named: the default for -m, the ensemble launcher, the jobs dealt to <cores>
                 groups run at once, one thread each
    ensemble-1   hydra/launcher=ensemble, one group of all jobs, <cores> threads
    ... and the ensemble arms again with precision=bf16 where the CPU has bf16 instructions, and
    the first ensemble arm once more in fp32 with scoring_precision=bf16 (KLPER's scoring pass alone
    in bf16).

The figure is aggregate env steps per second over the command's wall time (start-up, the random
phase, evaluations and writing included): jobs x (start + steps) / seconds. The joblib arm runs first
and again last, and ratios are against the mean of the two: on a shared machine whose speed drifts
over the 20 minutes of a run, a baseline measured once at one end tilts every ratio (the two joblib
figures are printed, so the drift is visible). The CPU model is printed first.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sweep(args, launcher: list[str], extra: list[str]) -> float:
    with tempfile.TemporaryDirectory() as d:
        cmd = [
            str(Path(sys.executable).with_name("klperbench")),
            "-m",
            f"env={args.env}",
            f"agent={args.agent}",
            "buffer=klper,per,uniform",
            f"seed=0-{args.seeds - 1}",
            f"train.total_steps={args.start + args.steps}",
            f"train.start_steps={args.start}",
            f"train.eval_every={args.start + args.steps}",
            "train.eval_episodes=1",
            "log.progress=none",
            f"hydra.sweep.dir={d}/sweep",
            *launcher,
            *extra,
        ]
        t = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True)
        seconds = time.perf_counter() - t
        if p.returncode != 0:  # what the command line said, its last line last, and its status
            print(f"the {' '.join(launcher)} sweep failed ({p.returncode}); klperbench said:", file=sys.stderr)
            sys.stderr.write(p.stderr[-2000:])
            sys.exit(p.returncode)
    jobs = 3 * args.seeds
    return jobs * (args.start + args.steps) / seconds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--agent", default="td3", help="td3, ddpg or sac (any agent with a stacked update)")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--start", type=int, default=1000)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--no-bf16", action="store_true")
    args = p.parse_args()
    for name, least in (("steps", 1), ("start", 0), ("seeds", 1)):  # --start 0: no random phase, as train.start_steps=0
        if getattr(args, name) < least:
            p.error(f"--{name} must be >= {least}, got {getattr(args, name)}")
    sys.path.insert(0, str(Path(__file__).parent))
    from configs import checked_compose
    from machine import cpu_model

    checked_compose([f"env={args.env}", f"agent={args.agent}", "buffer=klper"], "--env")  # before 20 minutes of sweeps

    from klperbench.hardware import cpu_has_bf16

    cores = os.cpu_count() or 1
    jobs = 3 * args.seeds
    per_group = -(-jobs // cores)
    print(
        f"CPU: {cpu_model()} ({cores} cores); {jobs} {args.agent} jobs of {args.env}, {args.start} random + {args.steps} training steps",
        flush=True,
    )
    arms = [
        ("joblib, 1 thread per job", ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={cores}"], []),
        # the mission command as a user types it: no launcher named, so the project's default (the
        # ensemble launcher with its own grouping: a task's jobs dealt to one group per core)
        (f"as typed (the default ensemble launcher: {cores} groups of <= {per_group}, 1 thread each)", [], []),
        (
            f"ensemble, 1 group of {jobs}, {cores} threads",
            ["hydra/launcher=ensemble", f"hydra.launcher.max_members={jobs}"],
            [f"threads={cores}"],
        ),
    ]
    bf16 = cpu_has_bf16() and not args.no_bf16
    precisions = {"fp32": ["precision=fp32"]}
    if bf16:
        precisions["fp32, bf16 scoring"] = ["precision=fp32", "scoring_precision=bf16"]  # the default arm only
        precisions["bf16"] = ["precision=bf16"]
    figures = []
    for name, launcher, extra in [*arms, arms[0]]:
        for precision, overrides in precisions.items() if not name.startswith("joblib") else [("fp32", [])]:
            if "scoring" in precision and name != arms[1][0]:
                continue
            figures.append((name, precision, sweep(args, launcher, [*extra, *overrides])))
            print(f"  {name}, {precision}: {figures[-1][2]:.1f} steps/s", flush=True)
    before, after = figures[0][2], figures[-1][2]
    baseline = (before + after) / 2
    print(f"joblib baseline: {before:.1f} first, {after:.1f} last, mean {baseline:.1f}")
    print("| arm | precision | aggregate env steps/s | vs joblib fp32 (mean of first and last) |")
    print("|---|---|---|---|")
    for name, precision, sps in figures:
        print(f"| {name} | {precision} | {sps:.1f} | {sps / baseline:.2f}x |", flush=True)
    if not bf16:
        print("bf16: not measured (this CPU has no bf16 instructions, or --no-bf16)")


if __name__ == "__main__":
    main()
