"""The command line as a user types it, run as a subprocess."""

import json
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import AGENTS, STRATEGIES, TINY, console_script, klperbench_cli

from klperbench.cli.overrides import rewrite_seed_ranges
from klperbench.errors import KlperbenchError
from klperbench.recording.read import read_recording
from klperbench.recording.table import read_eval_table


@pytest.mark.parametrize(
    "arg,expected",
    [
        ("seed=0-4", "seed=range(0,5)"),
        ("seed=3", "seed=3"),
        ("seed=0,1,2", "seed=0,1,2"),
        ("seed=range(0,5)", "seed=range(0,5)"),
        ("seed=0-2,7", "seed=0,1,2,7"),
        ("+seed=1-2", "+seed=range(1,3)"),
        ("env.id=Hopper-v5", "env.id=Hopper-v5"),
        ("buffer.n_candidates=1-4", "buffer.n_candidates=1-4"),
    ],
)
def test_seed_range_rewrite(arg, expected):
    assert rewrite_seed_ranges([arg]) == [expected]


@pytest.mark.parametrize("arg", ["seed=4-0", "seed=a-b", "seed=1.5", "seed=", "seed=0-x"])
def test_bad_seed_values(arg):
    with pytest.raises(KlperbenchError, match="seed="):
        rewrite_seed_ranges([arg])


def job_dirs(root: Path) -> list[Path]:
    return sorted(p.parent for p in root.glob("outputs/multirun/*/*/status.json"))


@pytest.mark.slow
def test_mission_multirun_three_strategies_two_seeds(tmp_path):
    r = klperbench_cli(["-m", "buffer=klper,per,uniform", "seed=0-1", *TINY], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    # the default launcher for -m is the ensemble launcher: the jobs train in groups over the cores, and
    # the log says the groups' and the sweep's env steps/s; no note about idle cores
    assert "klperbench: note:" not in r.stderr, r.stderr[:2000]
    assert "ensemble launcher: 6 jobs in" in r.stderr + r.stdout and "env steps/s for the sweep" in r.stderr + r.stdout
    dirs = job_dirs(tmp_path)
    # the summary: every line's final return over its seeds, and what to run next
    summary = r.stdout[r.stdout.index("klperbench: sweep ") :].splitlines()
    assert summary[0].endswith(": 6 of 6 jobs finished")
    assert summary[1] == "final return (a run's mean of its last 3 evaluations), mean ± std over seeds (ddof=1):"
    for row, buffer in zip(summary[2:5], ("klper", "per", "uniform")):
        # one definition of the final return: the mean of the last 3 evaluations, as in status.json and the report
        finals = [np.mean([e["return_mean"] for e in read_eval_table(d / "eval.csv")[-3:]]) for d in dirs if f"_{buffer}_" in d.name]
        assert finals == [json.loads((d / "status.json").read_text())["final_return"] for d in dirs if f"_{buffer}_" in d.name]
        mean, std = np.mean(finals), np.std(finals, ddof=1)
        assert row.split() == ["inverted_pendulum", "td3", buffer, f"{mean:.1f}", "±", f"{std:.1f}", "(2", "seeds)"], row
    assert summary[5] == f"report (figures, tables, statistics): klperbench-report outputs/multirun/{dirs[0].parent.name}"
    assert len(dirs) == 6, [d.name for d in dirs]
    tag = "_agent.batch_size=32,agent.hidden=[64,64],buffer.capacity=5000"  # overrides of agent/buffer/env keys name the job too
    names = {d.name.split("_", 1)[1] for d in dirs}
    assert names == {f"td3_{b}_inverted_pendulum_seed{s}{tag}" for b in ("klper", "per", "uniform") for s in (0, 1)}
    ids = set()
    for d in dirs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "finished"
        rec = read_recording(d / "recording.rrd")
        assert rec.application_id == "klperbench" and rec.has_blueprint
        ids.add(rec.recording_id)
        table = read_eval_table(d / "eval.csv")
        steps, values = rec.scalars["eval/return"]
        assert steps.tolist() == [row["env_step"] for row in table] == [0, 300, 600]  # step 0: the untrained policy
        assert values.tolist() == [row["return_mean"] for row in table]
        assert rec.scalars["eval/return_std"][1].tolist() == [row["return_std"] for row in table]
        kl_steps, kl = rec.scalars["kl/trained_batch"]
        # KLPER: one per update (steps 200..599, from its own A_dot); the others: one per actor step (every
        # policy_delay = 2nd update, from the actor pass that step makes), none at the other updates
        buffer = d.name.split("_")[2]
        assert len(kl) == (400 if buffer == "klper" else 200) and np.isfinite(kl).all(), (buffer, len(kl))
        if buffer != "klper":
            assert kl_steps.tolist() == list(range(202, 601, 2))  # after env steps 202, 204, ...: updates 2, 4, ...
        assert kl_steps[0] == (201 if buffer == "klper" else 202) and kl_steps[-1] == 600
        for key in ("loss/critic", "loss/actor", "q/mean", "train/episode_return", "perf/steps_per_second"):
            assert key in rec.scalars, key
        if "_klper_" in d.name:
            assert len(rec.bar_charts["klper/candidate_kl_hist"]) == 8  # 400 updates / 50
            assert "klper/candidate_kl_quantiles/q50" in rec.scalars
            deferred = ("klper/offpolicy/selected", "klper/offpolicy/median", "klper/age/median", "klper/warmup/selected")
            for key in ("klper/selected_kl", *deferred):
                # one per update at its step; all but the first computed at the flushes (KLPER.batched_info)
                assert rec.scalars[key][0].tolist() == kl_steps.tolist(), key
        if "_per_" in d.name:
            beta = rec.scalars["per/beta"][1]
            assert beta[0] == pytest.approx(0.4 + 0.6 * 200 / 600) and beta[-1] == pytest.approx(0.4 + 0.6 * 599 / 600)
    assert len(ids) == 6  # unique recording ids: the viewer would drop duplicates
    # the seed is what differs between seed=0 and seed=1
    a = read_recording(next(d for d in dirs if "uniform_inverted_pendulum_seed0" in d.name) / "recording.rrd")
    b = read_recording(next(d for d in dirs if "uniform_inverted_pendulum_seed1" in d.name) / "recording.rrd")
    assert not np.array_equal(a.scalars["loss/critic"][1], b.scalars["loss/critic"][1])


@pytest.mark.slow
def test_ablation_sweep_names_each_job(tmp_path):
    # -m between overrides, as users type it: Hydra's parser alone stops at 'unrecognized arguments'
    r = klperbench_cli(
        ["buffer=klper", "-m", "buffer.n_candidates=1,2", *TINY, "train.total_steps=300", "train.eval_every=300"], cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr[-3000:]
    names = sorted(d.name for d in job_dirs(tmp_path))
    assert names == [
        "0_td3_klper_inverted_pendulum_seed0_agent.batch_size=32,agent.hidden=[64,64],buffer.capacity=5000,buffer.n_candidates=1",
        "1_td3_klper_inverted_pendulum_seed0_agent.batch_size=32,agent.hidden=[64,64],buffer.capacity=5000,buffer.n_candidates=2",
    ]


@pytest.mark.slow
def test_single_run_reports_its_recording(tmp_path):
    # 6e2: a budget written as RL papers write it
    r = klperbench_cli([*TINY, "agent=ddpg", "buffer=klper_true_noise", "train.total_steps=6e2"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    (run,) = tmp_path.glob("outputs/runs/*")
    assert "ddpg_klper_true_noise_inverted_pendulum_seed0" in run.name
    last = r.stdout.strip().splitlines()[-1]
    rows = read_eval_table(run / "eval.csv")
    final = rows[-1]
    mean = np.mean([e["return_mean"] for e in rows])  # steps 0, 300, 600: the last 3
    assert f"final return {mean:.2f} (mean of the evaluations at steps 0, 300, 600); last evaluation {final['return_mean']:.2f}" in last
    assert last.endswith(f"recording: {run / 'recording.rrd'}")
    from klperbench.run.rundir import CONFIG_HEADER

    assert (run / "config.yaml").read_text().startswith(CONFIG_HEADER)  # which of the three start_steps trained
    status = json.loads((run / "status.json").read_text())
    assert status["env_step"] == status["total_steps"] == 600 and status["torch_threads"] == 1  # threads defaults to 1
    assert status["last_eval"] == {"env_step": 600, "return_mean": final["return_mean"], "return_std": final["return_std"]}
    # what the numbers came from: versions as the installed distributions say, the CPU as /proc/cpuinfo does
    from importlib import metadata

    assert status["versions"] == {
        "klperbench": metadata.version("klperbench"),
        "python": sys.version.split()[0],
        **{d: metadata.version(d) for d in ("torch", "gymnasium", "mujoco", "hydra-core", "rerun-sdk")},
    }
    info = Path("/proc/cpuinfo").read_text()
    name = re.search(r"^model name\s*: (.*)$", info, re.M).group(1).strip()
    family, model = (re.search(rf"^{key}\s*: (\d+)$", info, re.M) for key in ("cpu family", "model"))
    cpu = f"{name} (family {family.group(1)} model {model.group(1)})" if family and model else name
    import torch

    gpu = torch.cuda.get_device_name() if torch.cuda.is_available() else None
    assert status["machine"] == {"cpu": cpu, "cores": os.cpu_count(), "gpu": gpu}


def test_help_lists_groups_and_strategies(tmp_path):
    r = klperbench_cli(["--help"], cwd=tmp_path)
    assert r.returncode == 0
    for text in (
        f"agent: {', '.join(AGENTS)}",
        f"buffer: {', '.join(STRATEGIES)}",
        "seed=0-4",
        "klperbench-tasks",
    ):
        assert text in r.stdout, text
    (env_line,) = [line for line in r.stdout.splitlines() if line.startswith("env: ")]
    options = env_line[5:].split(", ")
    for name in (
        "hopper",
        "walker2d",
        "halfcheetah",
        "inverted_pendulum",
        "reacher",
        "lunarlander",
        "cheetah-run",
        "humanoid-walk",
        "fetch-reach",
        "point-maze",
        "adroit-door",
        "dmc",
        "robotics",
        "gymnasium",
    ):
        assert name in options, name


BAD_INPUTS = [
    # As typed (a subprocess each): one case of each place a bad command is caught, from argv's rewriting
    # to a sweep's job and Hydra's modes, and those refused only once Hydra's run has begun (an env.id
    # that names no environment: made in the run, which is then removed). The same main() refuses the
    # rest in process below (PREFLIGHT), with the same assertions, before Hydra's run.
    (["agent=sacc"], "unknown agent 'sacc': did you mean agent=sac? valid choices: ddpg, sac, td3", None),
    (
        ["agent=sac", "agent.policy_noise=0.1"],
        "unknown key agent.policy_noise: did you mean agent=td3 (it has policy_noise)? agent has "
        "name, batch_size, start_steps, gamma, tau, hidden, actor_lr, critic_lr, alpha_lr, alpha, alpha_init, target_entropy",
        None,
    ),
    (["experiment=paper_td33"], "unknown experiment 'paper_td33': did you mean experiment=paper_td3?", "study_td3"),
    (["buffer.sigma=0"], "buffer.sigma must be > 0", None),
    (["seed=4-0"], "seed=4-0", "A <= B"),
    (["env=gymnasium", "env.id=CartPole-v1"], "Discrete(2)", "Box"),
    (["env.id=Hoper-v5"], "not a registered Gymnasium environment", "Hopper-v5"),  # a typo: named as one, not as a rename
    # another task under a named preset's name would be filed and averaged as that preset's task
    (
        ["env.id=Walker2d-v5"],
        "env.id=Walker2d-v5 changes the task of env=inverted_pendulum (id InvertedPendulum-v5), but its "
        "runs would still be named 'inverted_pendulum' and averaged with inverted_pendulum's in reports; use env=walker2d, "
        "env=gymnasium env.id=Walker2d-v5 (named by the task itself), or name the task: env.name=NAME",
        None,
    ),
    (
        ["-m", "env.id=InvertedPendulum-v5,Hopper-v5"],
        "sweep job 1 (env.id=Hopper-v5): env.id=Hopper-v5 changes the task of env=inverted_pendulum",
        "use env=hopper, env=gymnasium env.id=Hopper-v5",
    ),
    (["device=tpu"], "device='tpu'", "cpu, cuda"),
    (
        ["-m", "buffer=klper,per", "--cfg", "job"],
        "--cfg prints one job's config and cannot be combined with -m",
        "klperbench buffer=per --cfg job",
    ),
]


@pytest.mark.parametrize("args,message,valid", BAD_INPUTS, ids=[" ".join(a) for a, _, _ in BAD_INPUTS])
def test_bad_input_gets_one_clear_message(tmp_path, args, message, valid):
    r = klperbench_cli([*TINY, *args], cwd=tmp_path)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert r.stdout == ""
    (line,) = r.stderr.strip().splitlines()  # one line, in klperbench's style
    assert line.startswith("klperbench: error: ") and message in line, line
    if valid:
        assert valid in line
    # refused before training: nothing written, no run or sweep directory
    assert not (tmp_path / "outputs").exists(), sorted(map(str, tmp_path.rglob("*")))


PREFLIGHT = [
    # Hydra's composition errors, re-said in one line with the valid choices and a near match
    (["buffer=klpr"], f"unknown buffer 'klpr': did you mean buffer=klper? valid choices: {', '.join(STRATEGIES)}", None),
    (["env=hoper"], "did you mean env=hopper?", "walker2d"),
    (
        ["buffer.sigmaa=0.1"],
        "unknown key buffer.sigmaa: did you mean buffer.sigma? buffer has name, capacity, n_step, n_candidates, sigma",
        None,
    ),
    # the key Hydra's own hint would add: refused against the strategy's schema
    (["+buffer.sigmaa=0.1"], "unknown key buffer.sigmaa: did you mean buffer.sigma?", None),
    (["+train.totl_steps=3"], "unknown key train.totl_steps: did you mean train.total_steps?", None),
    (["+agent.gama=0.9"], "unknown key agent.gama: did you mean agent.gamma?", None),
    (["agnt=td3"], "unknown key agnt: did you mean agent?", None),
    # a key that lives elsewhere, or in another strategy or agent; a path through a value or a list
    (["eval.episodes=2"], "unknown key eval.episodes: did you mean train.eval_episodes? the config has seed, device,", None),
    (["+eval.episodes=2"], "unknown key eval.episodes: did you mean train.eval_episodes? the config has seed, device,", None),
    (["train.batch_size=64"], "unknown key train.batch_size: did you mean agent.batch_size? train has total_steps,", None),
    (["+train.batch_size=64"], "unknown key train.batch_size: did you mean agent.batch_size? train has total_steps,", None),
    (["agent.lr=0.1"], "unknown key agent.lr: did you mean agent.actor_lr or agent.critic_lr? agent has name,", None),
    (["train.seed=3"], "unknown key train.seed: did you mean seed?", None),
    # an option measured and left out says why (torch.compile was slower: benchmarks/README.md)
    (["compile=true"], "unknown key compile: there is no compile option: torch.compile made every update slower", "seed, device"),
    (
        ["buffer.alpha=0.3"],
        "unknown key buffer.alpha: did you mean buffer=lap or buffer=pal or buffer=per (they have alpha)? buffer has name,",
        None,
    ),
    (["agent.critic_weight_decay=0.1"], "did you mean agent=ddpg (it has critic_weight_decay)?", None),
    (
        ["+buffer.alpha=0.3"],
        "unknown key buffer.alpha: did you mean buffer=lap or buffer=pal or buffer=per (they have alpha)? buffer has name,",
        None,
    ),  # the schema's path
    (["+foo=1"], "unknown key foo: the config has seed, device,", None),
    (["seed.x=1"], "seed.x: seed is a value (0), not a config node with keys", None),
    (["agent.hidden.x=3"], "agent.hidden.x: agent.hidden is a list ([", None),
    (["train.total_steps=1.5e0"], "train.total_steps=1.5e0: Value '1.5' of type 'float' could not be converted to Integer", None),
    (["train.total_steps=abc"], "train.total_steps=abc: Value 'abc' of type 'str' could not be converted to Integer", None),
    (["buffer=klper,per"], "Ambiguous value for argument 'buffer=klper,per'", "--multirun"),
    (["x=["], "could not parse the argument 'x=['", None),
    # a budget that never trains
    (
        ["train.total_steps=300", "train.start_steps=1000"],
        "train.total_steps=300 is not above train.start_steps=1000: the run would end before its first update",
        None,
    ),
    (["threads=0"], "threads must be >= 1", None),
    (["agent=ddpg", "agent.critic_weight_decay=-1"], "agent.critic_weight_decay must be >= 0, got -1.0", None),
    (["agent.tau=0"], "agent.tau must be in (0, 1], got 0.0", None),
    # SAC's own ranges and a key of TD3's and DDPG's exploration that SAC does not have
    (["agent=sac", "agent.alpha=-0.1"], "agent.alpha (a fixed temperature) must be >= 0 or null (learned), got -0.1", None),
    (["agent=sac", "agent.alpha_lr=0"], "agent.alpha_lr must be > 0, got 0.0", None),
    (["agent=sac", "agent.alpha_init=0"], "agent.alpha_init must be > 0 (its log is learned), got 0.0", None),
    (["agent=sac", "agent.critic_lr=-3e-4"], "agent.actor_lr and agent.critic_lr must be > 0, got 0.0003, -0.0003", None),
    (["agent=sac", "agent.gamma=1.5"], "agent.gamma must be in [0, 1], got 1.5", None),
    (["agent=sac", "agent.tau=2"], "agent.tau must be in (0, 1], got 2.0", None),
    # the replay baselines' ranges
    (["buffer=lap", "buffer.alpha=-1"], "buffer.alpha must be >= 0, got -1.0", None),
    (["buffer=pal", "buffer.alpha=-0.5"], "buffer.alpha must be >= 0, got -0.5", None),
    (["buffer=laber", "buffer.m=0"], "buffer.m must be >= 1 (the large batch is m times the trained one), got 0", None),
    (["buffer=ere", "buffer.eta0=0"], "buffer.eta0 must be in (0, 1], got 0.0", None),
    (["buffer=ere", "buffer.eta0=1.5"], "buffer.eta0 must be in (0, 1], got 1.5", None),
    (["buffer=ere", "buffer.eta_final=2"], "buffer.eta_final must be in (0, 1], got 2.0", None),
    (["buffer=ere", "buffer.c_min=0"], "buffer.c_min must be >= 1, got 0", None),
    (["buffer=ere", "buffer.cycle=0"], "buffer.cycle must be >= 1 (updates per phase), got 0", None),
    (
        ["agent=sac", "agent.expl_noise=0.2"],
        "unknown key agent.expl_noise: did you mean agent=ddpg or agent=td3 (they have expl_noise)?",
        None,
    ),
    # silent before: a negative smoothing std drew the same noise as a positive one, a negative clip
    # pinned every target action's noise to -c, a negative time limit never ended a truncating task's
    # evaluation, and an empty name filed the run under td3/klper//seed0
    (["agent.policy_noise=-0.2"], "agent.policy_noise must be >= 0 (a standard deviation), got -0.2", None),
    (["agent.noise_clip=-1"], "agent.noise_clip must be >= 0", None),
    (["env.max_episode_steps=-1"], "env.max_episode_steps must be >= 1 (or null: the task's own time limit), got -1", None),
    (["env.max_episode_steps=0"], "env.max_episode_steps must be >= 1", None),
    (["env.name="], "env.name='': a run's task needs a name", "env.name=NAME"),
    (["buffer.action_units=percent"], "buffer.action_units='percent'; choose one of raw, normalized", None),
    (["-m", "buffer=klper,per", "buffer.n_candidates=0"], "sweep job 0 (buffer=klper): buffer.n_candidates must be >= 1, got 0", None),
    (["-m", "buffer=uniform,perr"], "sweep job 1 (buffer=perr): unknown buffer 'perr': did you mean buffer=per?", None),
    # a swept group's key outside the sweep: Hydra sets it in the default buffer (klper) first
    (
        ["-m", "buffer=per,lap", "buffer.alpha=0.5"],
        "under -m, buffer.alpha outside the sweep is set in the default buffer before the sweep picks each job's buffer: "
        "write ++buffer.alpha=0.5 to set it in each job's buffer",
        None,
    ),
    (
        ["-m", "buffer=per,uniform", "++buffer.alpha=0.5"],
        "sweep job 1 (buffer=uniform): unknown key buffer.alpha:",
        "buffer has name, capacity",
    ),
    # a preset, budget or reference that does not exist: while their groups were `optional` in
    # conf/config.yaml, Hydra skipped the missing option and the command trained the default run
    (
        ["experiment=paper_td33"],
        "unknown experiment 'paper_td33': did you mean experiment=paper_td3? "
        "valid choices: ablation_n, ablation_sigma, baselines_td3, claim_klper, dmc, goals_td3, paper_ddpg, paper_td3, study_td3",
        None,
    ),
    (["budget=laptp"], "unknown budget 'laptp': did you mean budget=laptop? valid choices: laptop", None),
    (
        ["klper_reference=sigma_0.3"],
        "unknown klper_reference 'sigma_0.3': did you mean klper_reference=sigma_0.5? "
        "valid choices: control_klper_random, control_uniform, sigma_0.01, sigma_0.04, sigma_0.05, "
        "sigma_0.1, sigma_0.2, sigma_0.5, true_noise",
        None,
    ),
    (["-m", "experiment=ablation_n,abltion_sigma"], "unknown experiment 'abltion_sigma': did you mean experiment=ablation_sigma?", None),
    # jobs sharing a directory: the second was refused there and the sweep still ended "1 of 1 jobs finished", exit 0
    (
        ["-m", "seed=0,1", "hydra.sweep.subdir=same"],
        "hydra.sweep.subdir=same puts sweep jobs 0 and 1 into one directory (same); each job needs its own: put ${hydra.job.num} in it",
        None,
    ),
    (["-m", "seed=0,1", "buffer=klper,per", "hydra.sweep.subdir=s${seed}"], "puts sweep jobs 0 and 1 into one directory (s0)", None),
    # a value swept twice is the same run twice: trained again, counted once in a report
    (["-m", "seed=0,0"], "seed=0,0 sweeps 0 more than once: each repeat is a second job of the same run", "drop the repeat"),
    (["-m", "seed=0-4,3"], "seed=0,1,2,3,4,3 sweeps 3 more than once", None),
    (["-m", "buffer=klper,per,klper", "seed=0,1"], "buffer=klper,per,klper sweeps klper more than once", None),
    (["precision=fp16"], "precision='fp16'; choose one of fp32, bf16, fp64", None),
    (["scoring_precision=fp64"], "scoring_precision='fp64'; choose one of fp32, bf16 (or leave it unset: the run's precision)", None),
    (
        ["-m", "seed=0,1", "hydra/launcher=ensemble", "hydra.launcher.max_members=0"],
        "hydra.launcher.max_members must be an integer >= 1 or null (automatic), got 0",
        None,
    ),
    (
        ["-m", "seed=0,1", "hydra/launcher=ensemble", "hydra.launcher.groups_at_once=0"],
        "hydra.launcher.groups_at_once must be an integer >= 1 or null (automatic), got 0",
        None,
    ),
    # a launcher option under a launcher that lacks it names the launcher that has it, '+' or not
    (
        ["-m", "seed=0,1", "hydra/launcher=basic", "hydra.launcher.max_members=8"],
        "unknown key hydra.launcher.max_members: did you mean hydra/launcher=ensemble (it has max_members)? "
        "the basic launcher has no options",
        None,
    ),
    (
        ["-m", "seed=0,1", "hydra/launcher=basic", "+hydra.launcher.max_members=8"],
        "unknown key hydra.launcher.max_members: did you mean hydra/launcher=ensemble (it has max_members)? "
        "the basic launcher has no options",
        None,
    ),
    (
        ["-m", "seed=0,1", "hydra/launcher=joblib", "+hydra.launcher.max_members=8"],
        "did you mean hydra/launcher=ensemble (it has max_members)? the joblib launcher has n_jobs, backend,",
        None,
    ),
    (
        ["-m", "seed=0,1", "hydra/launcher=ensemble", "hydra.launcher.max_member=8"],
        "unknown key hydra.launcher.max_member: did you mean hydra.launcher.max_members? "
        "the ensemble launcher has max_members, groups_at_once,",
        None,
    ),
    (["-m", "seed=0,1", "hydra/launcher=ensemble", "hydra.launcher.n_jobs=2"], "did you mean hydra/launcher=joblib (it has n_jobs)?", None),
    (
        ["hydra.sweep.foo=1"],
        "could not override hydra.sweep.foo: Key 'foo' not in 'SweepDir'; "
        "a key Hydra's config does not have yet is added with a leading '+' (+hydra.sweep.foo=1)",
        None,
    ),
    (["-m", "seed=0,1", "hydra/launcher=ensembel"], "unknown hydra/launcher 'ensembel': did you mean hydra/launcher=ensemble?", None),
    (
        ["-m", "experiment=paper_td3", "train.start_steps=2000000"],
        "sweep job 0 (buffer=klper seed=0): train.total_steps=600 is not above",
        None,
    ),
    # options that are overrides (Hydra's argparse usage names no override)
    (
        ["--resume", "outputs/multirun/x"],
        "--resume is not an option: resume is a config key, given as resume=outputs/multirun/x (DIR:",
        None,
    ),
    (["--resume"], "given as resume=DIR (DIR: a run directory, or a sweep directory to resume all its jobs)", None),
    (["--seed=3"], "--seed is not an option: seed is a config key, given as seed=3", None),
    (["--buffer", "per"], "given as buffer=per", None),
    (["--fast"], "unknown option --fast: klperbench takes KEY=VALUE overrides", "--multirun"),
    # goal relabelling and n-step returns (docs/goals.md)
    (
        ["relabel=her"],
        "relabel=her relabels goals, and env=inverted_pendulum (InvertedPendulum-v5) has none; the goal tasks: ",
        "env=fetch-reach-sparse",
    ),
    (["env=adroit-door", "relabel=her"], "env=adroit-door (AdroitHandDoor-v1) has none", "env=point-maze-sparse"),
    (["relabel=hr"], "unknown relabel 'hr': did you mean relabel=her? valid choices: her, none", None),
    (["env=fetch-reach-sparse", "relabel=her", "relabel.fraction=1.5"], "relabel.fraction must be in [0, 1]", None),
    (
        ["env=fetch-reach-sparse", "relabel=her", "relabel.goal_selection=past"],
        "relabel.goal_selection='past' is not a goal selection",
        "future, final, episode",
    ),
    (["env=fetch-reach-sparse", "relabel.fraction=0.5"], "unknown key relabel.fraction: did you mean relabel=her (it has fraction)?", None),
    (["buffer.n_step=0"], "buffer.n_step must be an integer >= 1", None),
    (
        ["buffer=per", "buffer.n_step=-3"],
        "buffer.n_step must be an integer >= 1 (the rewards each target sums; 1: one-step targets), got -3",
        None,
    ),
    (["-m", "buffer=uniform,per", "buffer.n_step=0"], "sweep job 0 (buffer=uniform): buffer.n_step must be an integer >= 1", None),
    # moved from the as-typed list: the same refusals, in process
    (["buffer=lapp"], "unknown buffer 'lapp': did you mean buffer=lap?", "klper"),
    (["env=ant_maze_huge"], "unknown env 'ant_maze_huge': did you mean env=ant-maze?", "walker2d"),
    (["buffer.n_candidates=0"], "buffer.n_candidates must be >= 1, got 0", None),
    (["buffer.sigma=-0.5"], "buffer.sigma must be > 0", None),
    (["agent.batch_size=1"], "agent.batch_size must be >= 2", None),
    (["agent.batch_size=64", "buffer.capacity=32"], "agent.batch_size=64 exceeds buffer.capacity=32", None),
    (["train.eval_every=0"], "train.eval_every must be > 0", None),
    (["seed=a-b"], "'a-b' is not an integer", None),
    (["seed=1.5"], "'1.5' is not an integer", None),
    (
        ["env=walker-walk", "env.task=run"],
        "env.task=run changes the task of env=walker-walk (task walk)",
        "use env=walker-run, env=dmc env.domain=walker env.task=run (named by the task itself)",
    ),
]


@pytest.mark.parametrize("args,message,valid", PREFLIGHT, ids=[" ".join(a) for a, _, _ in PREFLIGHT])
def test_refused_before_anything_is_written(tmp_path, monkeypatch, capsys, args, message, valid):
    """The same command line, in process (fast): nothing on stdout, one line on stderr, exit 2, no outputs/."""
    from klperbench.cli import main as command

    def reached(*a, **k):  # its logging and run directory would outlive the refusal in this process
        pytest.fail("refused only in Hydra's run: the case belongs in BAD_INPUTS, run as typed")

    monkeypatch.setattr(command, "hydra_main", reached)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        command.main([*TINY, *args])
    assert e.value.code == 2
    out, err = capsys.readouterr()
    assert out == ""
    (line,) = err.strip().splitlines()
    assert line.startswith("klperbench: error: ") and message in line, line
    if valid:
        assert valid in line
    assert not (tmp_path / "outputs").exists()


def test_scientific_notation_budgets_are_integers():
    from klperbench.cli.overrides import rewrite_exact_integers

    assert rewrite_exact_integers(["train.total_steps=1e6", "train.start_steps=2.5e4", "train.eval_every=5E3"]) == [
        "train.total_steps=1000000",
        "train.start_steps=25000",
        "train.eval_every=5000",
    ]
    assert rewrite_exact_integers(["-m", "train.total_steps=1e5,2e5", "agent.critic_lr=1e-3", "x=1.5e0"]) == [
        "-m",
        "train.total_steps=100000,200000",
        "agent.critic_lr=1e-3",
        "x=1.5e0",
    ]
    assert rewrite_exact_integers(["hydra.run.dir=out/1e6", "env.id=Hopper-v5", "seed=range(0,5)"]) == [
        "hydra.run.dir=out/1e6",
        "env.id=Hopper-v5",
        "seed=range(0,5)",
    ]


def test_version_names_klperbench_and_its_libraries(tmp_path):
    """Hydra's --version said only 'Hydra 1.3.8'; both commands say klperbench's and the libraries'."""
    from importlib import metadata

    import klperbench

    want = (
        f"klperbench {klperbench.__version__} (torch {metadata.version('torch')}, gymnasium {metadata.version('gymnasium')}, "
        f"mujoco {metadata.version('mujoco')}, hydra-core {metadata.version('hydra-core')}, rerun-sdk {metadata.version('rerun-sdk')})"
    )
    assert klperbench.__version__ == metadata.version("klperbench")
    for args in (["--version"], ["env=pendulum", "--version"]):
        r = klperbench_cli(args, cwd=tmp_path)
        assert (r.returncode, r.stdout.strip()) == (0, want), r.stderr
    for command in ("klperbench-report", "klperbench-tasks"):
        other = console_script(command, ["--version"])
        assert (other.returncode, other.stdout.strip()) == (0, want), other.stderr
    assert not (tmp_path / "outputs").exists()


def test_flags_go_first_and_overrides_keep_their_order():
    from klperbench.cli.overrides import flags_first

    assert flags_first(["env=walker2d", "-m", "seed=0-4", "buffer=per"]) == ["-m", "env=walker2d", "seed=0-4", "buffer=per"]
    assert flags_first(["seed=3", "--cfg", "job", "env=hopper", "--resolve"]) == ["--cfg", "job", "--resolve", "seed=3", "env=hopper"]
    assert flags_first(["a=1", "-cn", "other", "-p", "agent", "b=2"]) == ["-cn", "other", "-p", "agent", "a=1", "b=2"]
    # --info's value is optional: only one of its choices is taken as the value
    assert flags_first(["a=1", "--info", "defaults", "b=2"]) == ["--info", "defaults", "a=1", "b=2"]
    assert flags_first(["--info", "a=1"]) == ["--info", "a=1"]
    assert flags_first(["--cfg=job", "a=1"]) == ["--cfg=job", "a=1"]


def test_flags_after_overrides_reach_hydra(tmp_path, monkeypatch, capsys):
    from klperbench.cli.main import main

    monkeypatch.chdir(tmp_path)
    main(["seed=3", "--cfg", "job", "env=pendulum"])
    out = capsys.readouterr().out
    assert "seed: 3" in out.splitlines() and "  id: Pendulum-v1" in out.splitlines()


@pytest.mark.parametrize("arg,one", [("seed=0-4", "seed=0"), ("seed=3-3", "seed=3"), ("seed=range(2,10,2)", "seed=VALUE")])
def test_a_seed_sweep_without_m_is_named_as_typed(tmp_path, monkeypatch, capsys, arg, one):
    """Hydra said "Sweep parameters 'seed=range(0,5)' requires --multirun", of an argument nobody typed."""
    from klperbench.cli.main import main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(["env=pendulum", arg])
    assert e.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"klperbench: error: {arg} is a sweep, one run per value: add -m (klperbench -m {arg} ...) to run them all, "
        f"or give one value ({one})"
    ]
    assert not (tmp_path / "outputs").exists()


def test_scientific_notation_composes_as_integer(compose):
    from klperbench.cli.overrides import rewrite_exact_integers

    cfg = compose(rewrite_exact_integers(["train.total_steps=1e6", "agent.actor_lr=1e3"]))
    assert cfg.train.total_steps == 1_000_000 and isinstance(cfg.train.total_steps, int)
    assert cfg.agent.actor_lr == 1000.0


@pytest.mark.slow
def test_divergence_stops_the_run_and_keeps_the_record(tmp_path):
    r = klperbench_cli([*TINY, "agent.critic_lr=1e15", "train.total_steps=1000"], cwd=tmp_path)
    assert r.returncode == 3
    assert "training diverged: loss/critic became a NaN or inf at env step" in r.stderr
    (run,) = tmp_path.glob("outputs/runs/*")
    status = json.loads((run / "status.json").read_text())
    assert status["status"] == "failed" and "diverged" in status["error"]
    rec = read_recording(run / "recording.rrd")
    steps, loss = rec.scalars["loss/critic"]
    assert len(loss) > 0 and np.isfinite(loss).all()  # everything before the bad step, nothing after
    bad_step = int(r.stderr.split("at env step ")[1].split(";")[0])
    assert steps.max() < bad_step


@pytest.mark.slow
def test_seed_range_with_hydra_mode_multirun(tmp_path):
    r = klperbench_cli(
        ["hydra.mode=MULTIRUN", "buffer=uniform", "seed=0-2", *TINY, "train.total_steps=300", "train.eval_every=300"], cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert sorted(d.name.split("_seed")[1][0] for d in job_dirs(tmp_path)) == ["0", "1", "2"]


@pytest.mark.slow
def test_progress_bar_on_a_terminal_and_log_lines_otherwise(tmp_path):
    import os
    import pty
    import subprocess
    import sys

    args = [str(Path(sys.executable).with_name("klperbench")), *[a for a in TINY if not a.startswith("log.progress")]]
    leader, follower = pty.openpty()
    proc = subprocess.Popen(args, cwd=tmp_path, stdin=follower, stdout=follower, stderr=follower, close_fds=True)
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=300)
    terminal = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, terminal[-2000:]
    assert "600/600" in terminal and "step/s" in terminal  # tqdm's bar
    assert "left, last eval return" not in terminal  # the log lines do not break the bar...
    (run,) = tmp_path.glob("outputs/runs/*")
    assert "step 600/600" in (run / "klperbench.log").read_text()  # ...but the run's log file has them
    # not on a terminal: plain log lines with steps, steps/s and the last evaluation
    r = klperbench_cli([*[a for a in TINY if not a.startswith("log.progress")]], cwd=tmp_path)
    assert r.returncode == 0
    assert "step 600/600" in r.stdout and "left, last eval return" in r.stdout


def test_near_key_prefers_siblings_then_words_then_the_same_name_elsewhere_then_the_whole_path():
    from klperbench.checks import key_paths, near_key

    tree = {
        "seed": 0,
        "agent": {"actor_lr": 1, "critic_lr": 2, "batch_size": 3},
        "train": {"eval_episodes": 5, "total_steps": 9},
        "env": {"kwargs": {}, "name": "x"},
        "buffer": {"name": "y"},
    }
    assert key_paths(tree) == [
        "seed",
        "agent",
        "agent.actor_lr",
        "agent.critic_lr",
        "agent.batch_size",
        "train",
        "train.eval_episodes",
        "train.total_steps",
        "env",
        "env.kwargs",
        "env.name",
        "buffer",
        "buffer.name",
    ]
    siblings = lambda key: list(tree[key.partition(".")[0]])  # noqa: E731
    assert near_key("train.totl_steps", siblings("train"), tree) == "did you mean train.total_steps? "  # a close sibling
    assert near_key("agent.lr", siblings("agent"), tree) == "did you mean agent.actor_lr or agent.critic_lr? "  # a word of one
    assert near_key("train.batch_size", siblings("train"), tree) == "did you mean agent.batch_size? "  # same name elsewhere
    assert near_key("train.name", siblings("train"), tree) == "did you mean env.name or buffer.name? "
    assert near_key("eval.episodes", [], tree) == "did you mean train.eval_episodes? "  # the whole path
    assert near_key("agent.zzz", siblings("agent"), tree) == ""  # nothing near: no guess
    assert near_key("agent.xlr", siblings("agent"), tree) == ""  # not its own ancestor (agent: 0.71 alike)


def test_resume_of_a_directory_that_is_neither_names_those_below_it_that_would_work(tmp_path, monkeypatch):
    """resume=outputs: the run and sweep directories below it, newest first (a sweep's own runs left to
    it), five at most and a count of the rest; none below: said."""
    import time

    from klperbench.cli.overrides import expand_resume

    monkeypatch.chdir(tmp_path)
    sweeps = [tmp_path / "outputs" / "multirun" / "2026-01-01" / f"12-00-0{i}" for i in range(7)]
    for i, sweep in enumerate(sweeps):
        (sweep / "0_td3_uniform_hopper_seed0" / ".hydra").mkdir(parents=True)
        (sweep / "0_td3_uniform_hopper_seed0" / ".hydra" / "overrides.yaml").write_text("[]\n")
        (sweep / "multirun.yaml").write_text("{}\n")
        os.utime(sweep, (time.time() - 100 + i, time.time() - 100 + i))
    run = tmp_path / "outputs" / "2026-01-02" / "09-00-00"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text("[]\n")
    with pytest.raises(KlperbenchError) as e:
        expand_resume(["resume=outputs"])
    said = str(e.value)
    assert "outputs is neither a run directory (no .hydra/overrides.yaml) nor a sweep directory (no multirun.yaml)" in said
    shown = re.findall(r"resume=(\S+?)(?:,| and|$)", said.split("newest first: ")[1])
    assert shown == [str(Path("outputs/2026-01-02/09-00-00"))] + [str(s.relative_to(tmp_path)) for s in sweeps[::-1][:4]], said
    assert said.endswith(" and 3 more") and "seed0" not in said
    (tmp_path / "empty").mkdir()
    with pytest.raises(KlperbenchError, match="no run or sweep directory is below it either"):
        expand_resume(["resume=empty"])


def test_the_public_keys_are_listed_once_and_rendered_into_help_and_the_readme(compose):
    """config.PUBLIC_KEYS is the one list: `--help` renders it, the README's table is its rendering
    (regenerate with klperbench.config.public_keys_markdown()), and every key exists in the schema."""
    from klperbench.cli.help_text import help_template
    from klperbench.config import PUBLIC_KEYS, public_keys_markdown, top_level_keys

    text = help_template()
    for key, what in PUBLIC_KEYS:
        assert re.search(rf"^  {re.escape(key)} +{re.escape(what)}$", text, re.M), key
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    block = readme.split("<!-- public keys: generated from klperbench.config.PUBLIC_KEYS (tests/cli/test_cli.py) -->\n")[1]
    assert block.split("\n<!-- end of the public keys -->")[0] == public_keys_markdown()
    from omegaconf import OmegaConf

    cfg = compose(["buffer=klper", "env=fetch-reach-sparse", "relabel=her"])
    for key, _ in PUBLIC_KEYS:
        if not key.startswith("hydra."):
            parent, _, leaf = key.rpartition(".")
            assert leaf in (OmegaConf.select(cfg, parent) if parent else cfg), f"{key} is not a key of the composed config"
    assert {k for k, _ in PUBLIC_KEYS if "." not in k} <= set(top_level_keys())
