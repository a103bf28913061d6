"""Parity of klperbench's TD3, DDPG or SAC (uniform replay) with stable-baselines3's under the same settings.

    pip install -e '.[bench]'
    python benchmarks/parity_sb3.py                              # TD3, HalfCheetah-v5, 5 seeds x 100k steps each
    python benchmarks/parity_sb3.py --agent ddpg --steps 50000 --start 10000 --seeds 3   # DDPG at a shorter budget
    python benchmarks/parity_sb3.py --steps 3000 --start 1000 --seeds 2 --eval-every 1000   # a smoke run
    python benchmarks/parity_sb3.py --agent sac --env hopper                # SAC, Hopper-v5 (terminations)
    python benchmarks/parity_sb3.py --agent sac --env hopper --side sb3 --sb3-seeds 0,2,4 --jobs 1   # one side, some seeds
    python benchmarks/parity_sb3.py --seeds 17 --side klperbench --launcher ensemble --jobs 1   # 17 TD3 seeds, one stack
    python benchmarks/parity_sb3.py --seeds 17 --side klperbench --jobs 1   # the same, one run at a time (each kept when it ends)
    python benchmarks/parity_sb3.py --seeds 17 --side none --out benchmarks/results/parity_td3/halfcheetah   # compare kept runs
    python benchmarks/parity_sb3.py --relabel her --env fetch-reach-sparse --steps 10000 --start 1000 --eval-every 1000 --metric success
        # HER (klperbench relabel=her; SB3 HerReplayBuffer), the success rate compared

Both sides use the KLPER paper's TD3 settings: 256-256 networks, Adam lr 1e-3, batch 256, `--start`
uniform-random steps (25k; SB3's as uniform only under `--sb3-warmup uniform`, the default: SB3 adds its
action noise to them otherwise, sb3_agents.py), exploration noise N(0, (0.1 scale)^2), target smoothing 0.2 / clip 0.5,
policy delay 2, tau 0.005, gamma 0.99, a 1M replay buffer, one update per step, and bootstrapping
through time-limit truncation (SB3: handle_timeout_termination=True; klperbench: terminated only).
`--agent ddpg`: the KLPER paper's DDPG on both sides: 400-300 networks, Adam actor 1e-4 / critic
3e-4 (SB3 has one learning rate for both: its schedule is switched off and each optimizer set), batch
64, tau 0.005, no target smoothing, the actor every update, one critic, no weight decay.
`--agent sac`: klperbench's SAC defaults on both sides (agents/sac.py): 256-256, Adam 3e-4 for actor,
critics and temperature, batch 256, tau 0.005, gamma 0.99, the temperature learned from 1.0 towards
the target entropy -|A|, `--start` 10k random steps, no action noise (SB3: ent_coef="auto").
`--relabel her` (goal tasks, TD3 or SAC): klperbench's relabel=her (future, fraction 0.8) against
SB3's HerReplayBuffer (future, n_sampled_goal 4: her_ratio 0.8); both networks see the same input,
achieved_goal, desired_goal and observation concatenated in that order (SB3's MultiInputPolicy
concatenates the dict's sorted keys; klperbench's env.obs_keys is set to match). What still differs
is said in docs/goals.md: SB3 relabels exactly int(0.8 b) rows of a batch and samples finished
episodes only. `--metric success` compares the final success rate instead of the return.
The evaluation protocol is klperbench's for both: the deterministic actor every `--eval-every` steps
(and at step 0) over `--eval-episodes` episodes of a separate env reset with seeds eval_seed + i.

klperbench's runs are a sweep of its own command line; SB3's are written as run directories of the
same shape (eval.csv, status.json, .hydra/config.yaml with agent.name=sb3_td3), so
`klperbench-report OUT/klperbench OUT/sb3` draws both. This script prints the final-return table:
mean, std (ddof=1), IQM with a 95% stratified-bootstrap interval, and P(klperbench > SB3) with its
interval, the difference of the means (klperbench - SB3) with its Welch 95% t-interval, plus the CPU
model.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def klperbench_runs(args, out: Path) -> None:
    from configs import run_cli

    sweep = out / "klperbench"
    exe = str(Path(sys.executable).with_name("klperbench"))
    if (sweep / "multirun.yaml").exists():  # an interrupted benchmark: its finished runs are kept, the others resume
        print(f"resuming {sweep}", flush=True)
        cmd = [exe, f"resume={sweep}"]
    else:
        cmd = [
            exe,
            "-m",
            f"env={args.env}",
            f"agent={args.agent}",
            "buffer=uniform",
            f"seed=0-{args.seeds - 1}",
            f"train.total_steps={args.steps}",
            f"train.start_steps={args.start}",
            f"train.eval_every={args.eval_every}",
            f"train.eval_episodes={args.eval_episodes}",
            "log.progress=lines",
            "train.checkpoint_every=10000",
            *her_overrides(args),
            *launcher(args),
            f"hydra.sweep.dir={sweep}",
        ]
    run_cli(cmd)  # a bad --env: the command line's message, and its exit status


GOAL_KEYS = ["achieved_goal", "desired_goal", "observation"]  # SB3's MultiInputPolicy input, in its (sorted) order


def her_overrides(args) -> list[str]:
    """klperbench's side of `--relabel her`: HER, and the networks' input SB3's policy has."""
    if args.relabel != "her":
        return []
    return ["relabel=her", f"env.obs_keys=[{','.join(GOAL_KEYS)}]"]


def launcher(args) -> list[str]:
    """joblib: one process per run, `--jobs` at once; ensemble: the seeds trained as `--jobs` stacked
    groups (a member is bit-identical to its solo run, tests/launch/test_ensemble.py), the cheap way to many seeds."""
    if args.launcher == "joblib":
        return ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={args.jobs}"]
    return ["hydra/launcher=ensemble", f"hydra.launcher.groups_at_once={args.jobs}"]


# --metric: (eval.csv column, the runs' evaluations it averages: "last" = the last --last, "all" = every one)
METRIC = {"return": ("return_mean", "last"), "success": ("success_rate", "last"), "success_auc": ("success_rate", "all")}
_metric = ["return_mean", "last"]  # set by main


def final_return(run_dir: Path, last: int) -> float:
    """The mean of a run's last `last` evaluations (the return, or the success rate under --metric
    success), as klperbench-report's final return."""
    from klperbench.recording.table import read_eval_table

    values = [row[_metric[0]] for row in read_eval_table(run_dir / "eval.csv")]
    return float(np.mean(values if _metric[1] == "all" else values[-last:]))


def sb3_run(args, seed: int, out: Path) -> float:
    """One SB3 TD3, DDPG or SAC run, written as a klperbench-shaped run directory; returns its final return."""
    import torch
    from omegaconf import OmegaConf
    from sb3_agents import check_ddpg_rates, sb3_model
    from stable_baselines3.common.callbacks import BaseCallback

    from klperbench.cli.compose import compose
    from klperbench.families import make_env
    from klperbench.member import derived_seeds
    from klperbench.recording.table import EvalTable
    from klperbench.run.evaluation import evaluate

    torch.set_num_threads(1)
    name = f"sb3_{args.agent}"
    cfg = compose(
        [
            f"env={args.env}",
            f"agent={args.agent}",
            "buffer=uniform",
            f"seed={seed}",
            f"agent.name={name}",
            f"train.total_steps={args.steps}",
            f"train.start_steps={args.start}",
            f"train.eval_every={args.eval_every}",
            f"train.eval_episodes={args.eval_episodes}",
            *her_overrides(args),
        ]
    )
    run_dir = out / "sb3" / f"{seed}_{name}_uniform_{args.env}_seed{seed}"
    status = run_dir / "status.json"
    if status.exists() and json.loads(status.read_text()).get("status") == "finished":  # done by an earlier, interrupted call
        return final_return(run_dir, args.last)
    if run_dir.exists():  # an SB3 run has no checkpoint here: an unfinished one starts again
        import shutil

        shutil.rmtree(run_dir)
    (run_dir / ".hydra").mkdir(parents=True, exist_ok=True)
    (run_dir / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    s_env = derived_seeds(seed, 5)[0]
    env, eval_env = make_env(cfg.env, seed=s_env % 2**31), make_env(cfg.env, seed=(s_env + 1) % 2**31)
    eval_seed = (s_env + 1) % 2**31
    as_input = lambda obs: obs  # noqa: E731
    if args.relabel == "her":  # SB3 trains on the task's dict observation; evaluation splits the flat one back
        env, as_input = goal_dict_env(cfg.env, env)
    model = sb3_model(
        args.agent, env, args.start, 1_000_000, seed, her=args.relabel == "her", warmup=args.sb3_warmup
    )  # the module doc's settings
    table = EvalTable(run_dir / "eval.csv")

    class Actor:  # klperbench's evaluate() calls agent.act(obs tensor) -> action tensor
        @staticmethod
        def act(obs):
            return torch.as_tensor(model.predict(as_input(obs.numpy()), deterministic=True)[0])

    def evaluate_at(step: int) -> dict:
        row = {"env_step": step, **evaluate(Actor, eval_env, args.eval_episodes, eval_seed, torch.device("cpu"))}
        table.append(row)
        return row

    class Every(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % args.eval_every == 0 or self.num_timesteps == args.steps:
                evaluate_at(self.num_timesteps)
            return True

    evaluate_at(0)
    model.learn(total_timesteps=args.steps, callback=Every())
    if args.agent == "ddpg":
        check_ddpg_rates(model)
    from klperbench.recording.table import final_return as mean_of_last

    final = mean_of_last(list(np.genfromtxt(run_dir / "eval.csv", delimiter=",", names=True)["return_mean"]))
    import stable_baselines3

    from klperbench.run.rundir import write_status  # with the versions and the machine, as klperbench's runs

    write_status(
        run_dir, status="finished", final_return=float(final), stable_baselines3=stable_baselines3.__version__, sb3_warmup=args.sb3_warmup
    )
    return final_return(run_dir, args.last)


def goal_dict_env(env_cfg, flat_env):
    """The goal task with its dict observation (what SB3's HerReplayBuffer needs), made as klperbench
    makes it minus the flattening, and the function that splits a flat observation (GOAL_KEYS'
    order) back into that dict."""
    flatten = flat_env  # klperbench's FlattenGoal, outermost
    inner = flatten.env
    sizes = [int(np.prod(inner.observation_space.spaces[k].shape)) for k in GOAL_KEYS]
    cuts = np.cumsum(sizes)[:-1]

    def as_input(obs: np.ndarray) -> dict:
        return dict(zip(GOAL_KEYS, np.split(obs, cuts, axis=-1)))

    return inner, as_input


def sb3_seeds(p: argparse.ArgumentParser, args) -> list[int]:
    """`--sb3-seeds` as a list of seeds in 0..SEEDS-1 (all of them when not given)."""
    if args.sb3_seeds is None:
        return list(range(args.seeds))
    try:
        seeds = [int(s) for s in args.sb3_seeds.split(",")]
    except ValueError:
        p.error(f"--sb3-seeds must be comma-separated integers, got {args.sb3_seeds!r}")
    if not seeds or any(not 0 <= s < args.seeds for s in seeds):
        p.error(f"--sb3-seeds must lie in 0..{args.seeds - 1} (--seeds {args.seeds}), got {args.sb3_seeds!r}")
    return seeds


def finished_returns(args, side: Path) -> list[float]:
    """The final returns of a side's finished runs, by seed."""
    runs = sorted(side.glob("*_seed*"), key=lambda d: int(re.search(r"_seed(\d+)", d.name).group(1)))  # a tag may follow
    done = [d for d in runs if (d / "status.json").exists() and json.loads((d / "status.json").read_text()).get("status") == "finished"]
    return [final_return(d, args.last) for d in done]


def parity_verdict(ours: np.ndarray, theirs: np.ndarray, margin: float) -> str:
    """The difference with its Welch 95% interval, and the TOST of |difference| < margin x |SB3's mean|
    at 5% (equivalent when the 90% interval lies inside the margin), with what the seeds can detect."""
    from klperbench.report import compare
    from klperbench.report.compare import pooled_std

    ref = 1.0 if _metric[0] == "success_rate" else abs(float(theirs.mean()))  # a rate: differences and margin in points
    d, lo, hi = compare.welch_difference(ours, theirs)
    _, lo90, hi90 = compare.welch_difference(ours, theirs, confidence=0.90)
    p = compare.tost_p_value(ours, theirs, margin * ref)
    s = compare.pooled_std(ours, theirs)
    mdd = compare.minimum_detectable_difference(s, ours.size, theirs.size)
    need = compare.seeds_for_equivalence(s, margin * ref)
    verdict = "EQUIVALENT" if p < 0.05 else "NOT SHOWN EQUIVALENT (the seeds cannot tell; this is not a difference either)"
    if not pooled_std(ours, theirs) > 0:  # every run alike (all at success 1): the endpoint cannot tell them apart
        return f"every run scored {float(ours[0]):.3f}: no spread, so no test applies (a ceiling; compare --metric success_auc)"
    of = "the success rate's range [0, 1], i.e. points" if _metric[0] == "success_rate" else "SB3's mean"
    digits = 2 if _metric[0] == "success_rate" else 1  # a rate in [0, 1], a return in its own units
    return (
        f"difference of means klperbench - SB3: {d:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}] (Welch 95% t-interval), "
        f"{100 * d / ref:+.1f}% [{100 * lo / ref:+.1f}%, {100 * hi / ref:+.1f}%] of {of}\n"
        f"TOST at 5%, margin +-{100 * margin:.0f}% of {of} (+-{margin * ref:.{digits}f}): p = {p:.3f}, {verdict}; "
        f"90% interval [{100 * lo90 / ref:+.1f}%, {100 * hi90 / ref:+.1f}%]\n"
        f"at {ours.size} + {theirs.size} seeds a two-sided 5% test detects {mdd:.{digits}f} ({100 * mdd / ref:.1f}% of {of}) "
        f"with 80% power; showing equivalence within +-{100 * margin:.0f}% (TOST, 80% power if the true difference is 0) "
        f"needs about {need} seeds per side (pooled std {s:.1f})"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="halfcheetah", help="a klperbench env config name (default halfcheetah)")
    p.add_argument("--agent", choices=("td3", "ddpg", "sac"), default="td3")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--start", type=int, default=None, help="random steps (default: 25k for TD3 and DDPG, 10k for SAC)")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--eval-every", type=int, default=5_000)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2, help="runs at once (one torch thread each)")
    p.add_argument(
        "--launcher",
        choices=("joblib", "ensemble"),
        default="joblib",
        help="klperbench's side: one process per run (joblib) or its seeds stacked in --jobs ensembles",
    )
    p.add_argument("--out", type=Path, default=ROOT / "outputs" / "parity_sb3")
    p.add_argument("--last", type=int, default=3, help="final return: the mean of the last LAST evaluations (default 3)")
    p.add_argument(
        "--margin",
        type=float,
        default=0.10,
        help="equivalence margin of the TOST, as a fraction of SB3's mean final return (default 0.10); under --metric success "
        "an absolute difference of the success rate (0.10: 10 points)",
    )
    p.add_argument(
        "--side",
        choices=("both", "klperbench", "sb3", "none"),
        default="both",
        help="train one side only (two processes, one core each, can share the work), or none: compare the finished "
        "runs in --out; the table needs both sides' runs",
    )
    p.add_argument("--sb3-seeds", default=None, help="comma-separated SB3 seeds to train (default: all of 0..SEEDS-1)")
    p.add_argument("--relabel", choices=("none", "her"), default="none", help="her: HER on a goal task (module doc)")
    p.add_argument(
        "--sb3-warmup",
        choices=("uniform", "noisy"),
        default="uniform",
        help="SB3's random warm-up actions: uniform, as klperbench's (its action noise switched off for them), or noisy: SB3's "
        "own, the noise added and clipped (benchmarks/sb3_agents.py); the kept TD3 and DDPG runs used noisy",
    )
    p.add_argument(
        "--metric",
        choices=tuple(METRIC),
        default="return",
        help="what is compared: the final return, the final success rate (both the mean of the last --last evaluations), "
        "or success_auc: the mean success rate over every evaluation (how soon a run learns, where the final rate is at 1)",
    )
    args = p.parse_args()
    _metric[:] = METRIC[args.metric]
    if args.relabel == "her" and args.agent == "ddpg":
        p.error("--relabel her covers --agent td3 and sac")
    if not 0 < args.margin < 1:
        p.error(f"--margin must be in (0, 1) (a fraction of SB3's mean), got {args.margin}")
    args.start = args.start if args.start is not None else (10_000 if args.agent == "sac" else 25_000)
    if args.seeds < 2:
        p.error("--seeds must be >= 2 (the intervals and P(klperbench > SB3) need two runs a side)")
    seeds = sb3_seeds(p, args)
    if args.side == "none" and not any((args.out / s).is_dir() for s in ("klperbench", "sb3")):
        p.error(f"--side none compares the runs in --out, and {args.out} has neither klperbench/ nor sb3/")

    from machine import cpu_model

    from klperbench.report import stats

    doing = f"the finished runs in {args.out} compared" if args.side == "none" else f"{args.jobs} runs at once"
    print(f"CPU: {cpu_model()}; {args.agent}, {args.env}, {args.seeds} seeds x {args.steps} steps, {doing}", flush=True)
    if args.side in ("both", "klperbench"):
        klperbench_runs(args, args.out)
    if args.side in ("both", "sb3"):
        with ProcessPoolExecutor(args.jobs) as pool:
            list(pool.map(sb3_run, [args] * len(seeds), seeds, [args.out] * len(seeds)))
    ours, theirs = finished_returns(args, args.out / "klperbench"), finished_returns(args, args.out / "sb3")
    if len(ours) < args.seeds or len(theirs) < args.seeds:
        print(
            f"finished so far: klperbench {np.round(ours, 1).tolist()}, SB3 {np.round(theirs, 1).tolist()}; "
            f"the comparison needs {args.seeds} a side"
        )
        return
    x, y = np.array(ours)[:, None], np.array(theirs)[:, None]
    lo, hi = min(x.min(), y.min()), max(x.max(), y.max())
    hi = hi if hi > lo else lo + 1.0  # every run alike (all at success 1): no scale to normalise by
    nx, ny = (x - lo) / (hi - lo), (y - lo) / (hi - lo)  # for the IQM intervals on a common scale
    measure = {"return": "final return", "success": "final success rate", "success_auc": "mean success rate"}[args.metric]
    print(f"| implementation | seeds | {measure} | std (ddof=1) | IQM [95% CI] |")
    print("|---|---|---|---|---|")
    agent = args.agent.upper()
    for name, raw, norm in ((f"klperbench {agent}", x, nx), (f"stable-baselines3 {agent}", y, ny)):
        iqm, ci_lo, ci_hi = stats.iqm_with_ci(norm, reps=5000)
        back = lambda v: lo + v * (hi - lo)  # noqa: E731
        print(
            f"| {name} | {raw.size} | {raw.mean():.1f} | {raw.std(ddof=1):.1f} | {back(iqm):.1f} [{back(ci_lo):.1f}, {back(ci_hi):.1f}] |"
        )
    prob, p_lo, p_hi = stats.probability_of_improvement_with_ci(x, y, reps=5000)
    print(
        f"P(klperbench > SB3) = {prob:.2f} [{p_lo:.2f}, {p_hi:.2f}]; runs: klperbench {np.round(ours, 1).tolist()}, "
        f"SB3 {np.round(theirs, 1).tolist()}"
    )
    print(parity_verdict(x[:, 0], y[:, 0], args.margin))
    print(f"curves: klperbench-report {args.out / 'klperbench'} {args.out / 'sb3'}")


if __name__ == "__main__":
    main()
