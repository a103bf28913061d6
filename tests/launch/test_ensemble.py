"""Ensembles: K runs trained in lockstep as one stack of agents (agents/stack.py, rl.py, run/train.py,
hydra/launcher=ensemble). What they must hold: member k is its solo run (exactly in float64, to
the bit in fp32), each member writes its solo job's files, failures stay with their member."""

import json

import numpy as np
import pytest
import torch
from conftest import AGENTS, STRATEGIES, TINY, fp64_base, klperbench_cli, recorded_series, run_in_session


@pytest.mark.slow
@pytest.mark.parametrize("agent", AGENTS)
def test_fp32_members_are_bit_identical_to_their_solo_runs_in_groups_of_3_and_all(compose, tmp_path, agent):
    """A member's numbers do not depend on its group. One job of every built-in strategy
    (its own sampling, loss, scoring pass or nothing) trains solo, as one group of all, and three of them
    as a group of 3, in fp32 at one thread (a group of one is the solo run: Trainer.group of one job
    builds what Trainer does, a stack of K = 1): every member's eval.csv and every recorded series (the
    losses, Q values, KL diagnostics, priorities) equal its solo run's bit for bit. What made them
    differ: the one-output layer's matmul for K = 1 (stack.stacked_linear), the fused Adam kernel's
    vector tail (adam.py, per_member), and the per-sample loss form of LAP's companions (base.critic_loss)."""
    from klperbench.run.train import Trainer

    base = [
        "env=inverted_pendulum",
        f"agent={agent}",
        "train.total_steps=600",
        "train.start_steps=200",
        "train.eval_every=300",
        "train.eval_episodes=2",
        "agent.batch_size=64",
        "agent.hidden=[64,64]",
        "log.progress=none",
        "threads=1",
    ]
    jobs = STRATEGIES  # every registered strategy, each with a seed of its own
    cfgs = [compose([*base, f"buffer={b}", f"seed={i}"]) for i, b in enumerate(jobs)]
    solo = [Trainer(c, tmp_path / f"solo_{b}").run() for c, b in zip(cfgs, jobs)]
    assert all(r.error is None for r in solo)
    groups = {len(jobs): list(range(len(jobs))), 3: [1, 2, 5]}
    for size, members in groups.items():
        results = Trainer.group([(cfgs[i], tmp_path / f"g{size}_{jobs[i]}") for i in members]).run_all()
        for i, r in zip(members, results):
            assert r.error is None, (size, jobs[i], r.error)
            alone, member = tmp_path / f"solo_{jobs[i]}", tmp_path / f"g{size}_{jobs[i]}"
            assert (member / "eval.csv").read_text() == (alone / "eval.csv").read_text(), (size, jobs[i])
            assert recorded_series(member) == recorded_series(alone), (size, jobs[i])
    assert len({(tmp_path / f"solo_{b}" / "eval.csv").read_text() for b in jobs}) > 1  # the runs did differ


def test_fp64_ensemble_reproduces_the_solo_runs(compose, tmp_path):
    """uniform, PER and KLPER members of one InvertedPendulum-v5 TD3 ensemble, in float64, give exactly
    the evaluation returns of their solo runs (every random stream is the member's own). The fp32 test
    above holds every strategy under every agent to the bit; this one keeps the float64 path honest."""
    from klperbench.run.train import Trainer

    base = fp64_base(900, 2, "agent=td3")
    strategies = ["buffer=uniform", "buffer=per", "buffer=klper"]
    solo = [Trainer(compose([*base, s]), tmp_path / f"solo{i}").run() for i, s in enumerate(strategies)]
    group = Trainer.group([(compose([*base, s]), tmp_path / f"member{i}") for i, s in enumerate(strategies)]).run_all()
    for alone, member in zip(solo, group):
        assert member.error is None
        assert [e["return_mean"] for e in member.evaluations] == [e["return_mean"] for e in alone.evaluations]
        assert json.loads((member.run_dir / "status.json").read_text())["members_together"] == 3
    assert len({tuple(e["return_mean"] for e in r.evaluations) for r in solo}) > 1  # the strategies did differ


def test_a_diverging_member_leaves_and_the_others_finish(compose, tmp_path):
    from klperbench.run.train import Trainer

    jobs = [(compose([*TINY, f"seed={s}", "buffer=uniform", "precision=fp64"]), tmp_path / f"m{s}") for s in range(3)]
    trainer = Trainer.group(jobs)
    bad = trainer.runs[1].member.strategy
    plain = bad.sample

    def poisoned(batch_size, ctx):
        b = plain(batch_size, ctx)
        if ctx.step >= 400:
            b.weights = torch.full((batch_size,), float("nan"))
        return b

    bad.sample = poisoned
    results = trainer.run_all()
    assert results[0].error is None and results[2].error is None
    assert "diverged" in str(results[1].error)
    statuses = [json.loads((d / "status.json").read_text()) for _, d in jobs]
    assert [s["status"] for s in statuses] == ["finished", "failed", "finished"]
    assert "loss/critic" in statuses[1]["error"] and statuses[1]["env_step"] <= 500
    solo = Trainer(compose([*TINY, "seed=2", "buffer=uniform", "precision=fp64"]), tmp_path / "solo2").run()
    assert [e["return_mean"] for e in results[2].evaluations] == [e["return_mean"] for e in solo.evaluations]  # unaffected


def test_a_member_whose_strategy_raises_leaves_and_the_others_finish(compose, tmp_path):
    """Strategies that raise (in sample, in KLPER's choose, in their feedback) or hand back an index
    their storage does not have fail their members alone, each with its error in status.json at
    that step; the clean member finishes and equals its solo run (float64)."""
    from klperbench.run.train import Trainer

    broken_in = [None, "sample", "indices", "choose", "update"]  # member k's fault (None: clean)
    buffers = ["klper" if where == "choose" else "uniform" for where in broken_in]
    jobs = [(compose([*TINY, f"seed={k}", f"buffer={b}", "precision=fp64"]), tmp_path / f"m{k}") for k, b in enumerate(buffers)]
    trainer = Trainer.group(jobs)

    def breaking(where, plain):
        def broken(*args):
            step = trainer.step if where == "update" else args[-1].step
            if step < 400:
                return plain(*args)
            if where == "indices":
                b = plain(*args)
                b.indices = b.indices + 10**6
                return b
            raise RuntimeError(f"plugin bug in {where}")

        return broken

    for k, where in enumerate(broken_in):
        if where is not None:
            name = "sample" if where == "indices" else where
            strategy = trainer.runs[k].member.strategy
            setattr(strategy, name, breaking(where, getattr(strategy, name)))
    results = trainer.run_all()
    statuses = [json.loads((d / "status.json").read_text()) for _, d in jobs]
    assert [s["status"] for s in statuses] == ["finished", "failed", "failed", "failed", "failed"]
    assert results[0].error is None and all(r.error is not None for r in results[1:])
    for where, status in zip(broken_in[1:], statuses[1:]):
        assert status["env_step"] == 400
        assert ("IndexError" if where == "indices" else f"RuntimeError: plugin bug in {where}") in status["error"], status
    solo = Trainer(compose([*TINY, "seed=0", "buffer=uniform", "precision=fp64"]), tmp_path / "solo0").run()
    assert [e["return_mean"] for e in results[0].evaluations] == [e["return_mean"] for e in solo.evaluations]  # unaffected


def test_ensemble_launcher_from_the_command_line(tmp_path):
    """Two tasks make two groups (said in the log, not an error); each member writes its solo job's
    files; the sweep summary covers all; bad launcher options are refused before anything is written."""
    sweep = tmp_path / "sweep"
    args = [
        "-m",
        *[a for a in TINY if not a.startswith(("env=", "log.progress="))],
        "log.progress=lines",
        "env=inverted_pendulum,pendulum",
        "buffer=uniform,klper",
        "seed=0",
        "hydra/launcher=ensemble",
        "hydra.launcher.max_members=2",
        f"hydra.sweep.dir={sweep}",
    ]
    p = klperbench_cli(args, tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    said = p.stdout + p.stderr
    assert "4 jobs in 2 groups" in said and "2 x td3 on inverted_pendulum; 2 x td3 on pendulum" in said, said
    runs = sorted(d for d in sweep.iterdir() if d.is_dir())
    assert len(runs) == 4
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "finished" and status["members_together"] == 2
        assert (d / "recording.rrd").stat().st_size > 0 and (d / ".hydra" / "overrides.yaml").exists()
        assert len((d / "eval.csv").read_text().splitlines()) == 1 + 3  # header, steps 0, 300, 600
        labels = {
            o: f"td3/{o.name.split('_')[2]}/{'pendulum' if '_pendulum_' in o.name and 'inverted' not in o.name else 'inverted_pendulum'}"
            "/seed0"
            for o in runs
        }
        own = (d / "klperbench.log").read_text()
        assert f"{labels[d]}: step 600/600" in own  # its progress lines, not its group's other members'
        assert not any(f"{labels[o]}: step 600/600" in own for o in runs if labels[o] != labels[d])
    assert "4 of 4 jobs finished" in p.stdout
    for bad, message in (
        ("hydra.launcher.max_members=0", "hydra.launcher.max_members must be an integer >= 1 or null (automatic), got 0"),
        ("hydra.launcher.groups_at_once=-1", "hydra.launcher.groups_at_once must be an integer >= 1 or null (automatic), got -1"),
    ):
        other = tmp_path / "refused"
        p = klperbench_cli([*args[:-1], f"hydra.sweep.dir={other}", bad], tmp_path)
        assert p.returncode == 2 and message in p.stderr and len(p.stderr.strip().splitlines()) == 1
        assert not other.exists()


def test_sigkill_of_an_ensemble_process_every_member_resumes_exactly(tmp_path):
    """The group's process is killed after step 450 (checkpoints at 300); resume= continues both
    members from there, and their evaluations equal those of an ensemble never interrupted."""

    def args(sweep):
        return [
            "-m",
            *TINY,
            "buffer=uniform,per",
            "seed=0",
            "train.checkpoint_every=300",
            "hydra/launcher=ensemble",
            "hydra.launcher.max_members=2",
            f"hydra.sweep.dir={sweep}",
        ]

    sweep = tmp_path / "sweep"
    p = klperbench_cli(args(sweep), tmp_path, env={"KLPERBENCH_FAULT": "step@450"})
    assert p.returncode != 0
    runs = sorted(d for d in sweep.iterdir() if d.is_dir())
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "failed" and "killed by SIGKILL" in status["error"] and "env step 300" in status["error"]
    p = klperbench_cli([f"resume={sweep}"], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    whole = tmp_path / "whole"
    assert klperbench_cli(args(whole), tmp_path).returncode == 0
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "finished" and status["resumed_from"] == 300 and status["members_together"] == 2
        assert (d / "eval.csv").read_text() == (whole / d.name / "eval.csv").read_text()


def test_ctrl_c_checkpoints_every_member_and_resume_continues(tmp_path):
    sweep = tmp_path / "sweep"
    args = [
        "-m",
        *TINY,
        "buffer=uniform,klper",
        "seed=1",
        "train.checkpoint_every=0",
        "hydra/launcher=ensemble",
        "hydra.launcher.max_members=2",
        f"hydra.sweep.dir={sweep}",
    ]

    p = run_in_session(args, tmp_path, fault="ctrl-c:step@450")  # its own process group gets the Ctrl-C
    assert p.returncode == 130, p.stderr[-3000:]
    runs = sorted(d for d in sweep.iterdir() if d.is_dir())
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "preempted" and status["env_step"] == 450, status
    assert f"klperbench resume={sweep}" in p.stderr
    p = klperbench_cli([f"resume={sweep}"], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "finished" and status["resumed_from"] == 450


@pytest.mark.parametrize("agent", ["td3", "sac"])
def test_bf16_ensemble_trains_where_the_cpu_has_bf16(compose, tmp_path, agent):
    """precision=bf16: the update's forward passes in bf16 (the recorded losses are finite and differ
    from fp32's), weights and Adam state fp32; refused with the reason on CPUs without bf16."""
    from klperbench.errors import ConfigError
    from klperbench.hardware import cpu_has_bf16
    from klperbench.run.train import Trainer

    def jobs(precision):
        return [
            (compose([*TINY, f"seed={s}", "buffer=klper", f"precision={precision}", f"agent={agent}"]), tmp_path / f"{precision}{s}")
            for s in range(2)
        ]

    if not cpu_has_bf16():
        with pytest.raises(ConfigError, match="bf16 instructions"):
            Trainer.group(jobs("bf16"))
        return
    low = Trainer.group(jobs("bf16"))
    assert all(p.dtype == torch.float32 for p in low.runs[0].member.agent.actor.parameters())
    results = low.run_all()
    assert all(r.error is None for r in results)
    full = Trainer.group(jobs("fp32")).run_all()
    assert [e["env_step"] for e in results[0].evaluations] == [e["env_step"] for e in full[0].evaluations]
    from klperbench.recording.read import read_recording

    loss = lambda r: read_recording(r.recording).scalars["loss/critic"][1]  # noqa: E731
    low_loss, full_loss = loss(results[0]), loss(full[0])
    assert np.isfinite(low_loss).all() and low_loss.shape == full_loss.shape and not np.array_equal(low_loss, full_loss)
