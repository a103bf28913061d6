"""Learning parity of precision=bf16 with fp32: final returns of the same runs in both precisions.

    python benchmarks/bf16_parity.py                       # trains both arms, then the table (~1 h on 2 cores)
    python benchmarks/bf16_parity.py --bf16 DIR --fp32 DIR  # the table from runs already made

Each arm is `klperbench -m env=<env> buffer=<buffer> seed=0-<n-1>` with the given budget (default
HalfCheetah-v5, TD3, uniform, 3 seeds x 100k steps, 25k random, evaluation every 5,000 steps over 5
episodes: the parity budget of issue 12), bf16 under the ensemble launcher (the form bf16 is for),
fp32 solo. `--bf16/--fp32` take any directories holding runs (sweeps, or the runs of a bigger sweep,
e.g. the study's bf16 ensemble and benchmarks/parity_sb3.py's fp32 runs): the runs of `--env` and
`--buffer` are picked out, each arm's precision checked against its run configs.

Printed: per arm the final returns, mean, std (ddof=1), the mean's 95% bootstrap interval (SciPy,
percentile, 10,000 resamples), and whether each arm's mean lies inside the other's interval (the
parity criterion), with a Mann-Whitney U test and P(bf16 > fp32).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf
from scipy import stats as sps

ROOT = Path(__file__).resolve().parents[1]


def final_returns(where: Path, env: str, buffer: str, precision: str) -> dict[int, float]:
    """seed -> final evaluation return of the finished runs under `where` of that env and buffer."""
    out = {}
    for status_path in sorted(where.glob("**/status.json")):
        run = status_path.parent
        cfg_path = run / ".hydra" / "config.yaml"
        if not cfg_path.exists():
            continue
        cfg = OmegaConf.load(cfg_path)
        if cfg.env.name != env or cfg.buffer.name != buffer:
            continue
        status = json.loads(status_path.read_text())
        if status.get("status") != "finished":
            continue
        if str(cfg.get("precision", "fp32")) != precision:
            raise SystemExit(f"{run}: precision={cfg.get('precision', 'fp32')}, but it was given as the {precision} arm")
        out[int(cfg.seed)] = float(
            status["last_eval"]["return_mean"] if "final_return" in status else status["final_eval_return"]
        )  # the last evaluation, as published
    return out


def train(out: Path, args, precision: str) -> Path:
    from configs import run_cli

    sweep = out / precision
    launcher = ["hydra/launcher=ensemble"] if precision == "bf16" else []
    cmd = [
        str(Path(sys.executable).with_name("klperbench")),
        "-m",
        f"env={args.env}",
        "agent=td3",
        f"buffer={args.buffer}",
        f"seed=0-{args.seeds - 1}",
        f"train.total_steps={args.steps}",
        f"train.start_steps={args.start}",
        "train.eval_every=5000",
        "train.eval_episodes=5",
        f"precision={precision}",
        *launcher,
        f"hydra.sweep.dir={sweep}",
    ]
    print("$", " ".join(cmd[1:]), flush=True)
    run_cli(cmd)  # a bad --env or --buffer: the command line's message, and its exit status
    return sweep


def mean_interval(x: np.ndarray) -> tuple[float, float]:
    res = sps.bootstrap((x,), np.mean, n_resamples=10_000, confidence_level=0.95, method="percentile", random_state=0)
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bf16", type=Path, help="runs in bf16 (default: train them)")
    p.add_argument("--fp32", type=Path, help="runs in fp32 (default: train them)")
    p.add_argument("--env", default="halfcheetah")
    p.add_argument("--buffer", default="uniform")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 of each arm (trained, or picked out of --bf16/--fp32)")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--start", type=int, default=25_000)
    p.add_argument("--out", type=Path, default=ROOT / "outputs" / "bf16_parity")
    args = p.parse_args()
    sys.path.insert(0, str(Path(__file__).parent))
    from machine import cpu_model

    print(f"CPU: {cpu_model()}")
    arms = {"bf16": args.bf16 or train(args.out, args, "bf16"), "fp32": args.fp32 or train(args.out, args, "fp32")}
    returns = {
        name: {seed: v for seed, v in final_returns(where, args.env, args.buffer, name).items() if seed < args.seeds}
        for name, where in arms.items()
    }  # seeds 0 .. --seeds-1 of each arm
    for name, r in returns.items():
        if len(r) < 2:
            raise SystemExit(f"the {name} arm has {len(r)} finished {args.env}/{args.buffer} run(s) under {arms[name]}; need >= 2")
    x = {name: np.array([r[s] for s in sorted(r)]) for name, r in returns.items()}
    ci = {name: mean_interval(v) for name, v in x.items()}
    print(f"{args.env}, TD3, {args.buffer}: final evaluation return")
    print("| precision | seeds | final returns | mean | std (ddof=1) | mean's 95% bootstrap CI |")
    print("|---|---|---|---|---|---|")
    for name, v in x.items():
        print(
            f"| {name} | {sorted(returns[name])} | {np.round(v, 1).tolist()} | {v.mean():.1f} | {v.std(ddof=1):.1f} | "
            f"[{ci[name][0]:.1f}, {ci[name][1]:.1f}] |"
        )
    inside = {a: ci[b][0] <= x[a].mean() <= ci[b][1] for a, b in (("bf16", "fp32"), ("fp32", "bf16"))}
    u = sps.mannwhitneyu(x["bf16"], x["fp32"], alternative="two-sided")
    prob = u.statistic / (x["bf16"].size * x["fp32"].size)
    print(
        f"bf16 mean inside fp32's interval: {inside['bf16']}; fp32 mean inside bf16's: {inside['fp32']}; "
        f"Mann-Whitney U p = {u.pvalue:.2f}; P(bf16 > fp32) = {prob:.2f}"
    )
    print("parity holds" if all(inside.values()) else "parity NOT shown: the means fall outside each other's intervals")


if __name__ == "__main__":
    main()
