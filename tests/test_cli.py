"""The command line as a user types it, run as a subprocess."""

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import TINY, klperbench_cli
from klperbench.cli import rewrite_seed_ranges
from klperbench.errors import KlperbenchError
from klperbench.logging.read import read_recording
from klperbench.logging.table import read_eval_table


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
    dirs = job_dirs(tmp_path)
    assert len(dirs) == 6, [d.name for d in dirs]
    tag = "_agent.batch_size=32,buffer.capacity=5000"  # overrides of agent/buffer/env keys name the job too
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
        assert steps.tolist() == [row["env_step"] for row in table] == [300, 600]
        assert values.tolist() == [row["return_mean"] for row in table]
        assert rec.scalars["eval/return_std"][1].tolist() == [row["return_std"] for row in table]
        kl_steps, kl = rec.scalars["kl/trained_batch"]
        assert len(kl) == 400 and np.isfinite(kl).all()  # one per update: steps 200..599
        assert kl_steps[0] == 201 and kl_steps[-1] == 600
        for key in ("loss/critic", "loss/actor", "q/mean", "train/episode_return", "perf/steps_per_second"):
            assert key in rec.scalars, key
        if "_klper_" in d.name:
            assert len(rec.bar_charts["klper/candidate_kl_hist"]) == 8  # 400 updates / 50
            assert "klper/candidate_kl_quantiles/q50" in rec.scalars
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
    r = klperbench_cli(["-m", "buffer=klper", "buffer.n_candidates=1,2", *TINY, "train.total_steps=300", "train.eval_every=300"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    names = sorted(d.name for d in job_dirs(tmp_path))
    assert names == [
        "0_td3_klper_inverted_pendulum_seed0_agent.batch_size=32,buffer.capacity=5000,buffer.n_candidates=1",
        "1_td3_klper_inverted_pendulum_seed0_agent.batch_size=32,buffer.capacity=5000,buffer.n_candidates=2",
    ]


@pytest.mark.slow
def test_single_run_reports_its_recording(tmp_path):
    r = klperbench_cli([*TINY, "agent=ddpg", "buffer=klper_true_noise"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    (run,) = tmp_path.glob("outputs/runs/*")
    assert "ddpg_klper_true_noise_inverted_pendulum_seed0" in run.name
    assert r.stdout.strip().splitlines()[-1].endswith(f"recording: {run / 'recording.rrd'}")


def test_help_lists_groups_and_strategies(tmp_path):
    r = klperbench_cli(["--help"], cwd=tmp_path)
    assert r.returncode == 0
    for text in ("agent: ddpg, td3", "buffer: klper, klper_max, klper_random, klper_true_noise, per, uniform", "seed=0-4",
                 "klperbench-tasks"):
        assert text in r.stdout, text
    (env_line,) = [line for line in r.stdout.splitlines() if line.startswith("env: ")]
    options = env_line[5:].split(", ")
    for name in ("hopper", "walker2d", "halfcheetah", "inverted_pendulum", "reacher", "lunarlander", "cheetah-run",
                 "humanoid-walk", "fetch-reach", "point-maze", "adroit-door", "dmc", "robotics", "gymnasium"):
        assert name in options, name


BAD_INPUTS = [
    (["agent=sac"], "agent/sac", "td3"),
    (["buffer=lap"], "buffer/lap", "klper"),
    (["env=ant_maze_huge"], "env/ant_maze_huge", "walker2d"),
    (["buffer.n_candidates=0"], "buffer.n_candidates must be >= 1, got 0", None),
    (["buffer.sigma=0"], "buffer.sigma must be > 0", None),
    (["buffer.sigma=-0.5"], "buffer.sigma must be > 0", None),
    (["agent.batch_size=1"], "agent.batch_size must be >= 2", None),
    (["agent.batch_size=64", "buffer.capacity=32"], "agent.batch_size=64 exceeds buffer.capacity=32", None),
    (["train.eval_every=0"], "train.eval_every must be > 0", None),
    (["seed=4-0"], "seed=4-0", "A <= B"),
    (["seed=a-b"], "'a-b' is not an integer", None),
    (["seed=1.5"], "'1.5' is not an integer", None),
    (["env.id=CartPole-v1"], "Discrete(2)", "Box"),
    (["env.id=Hoper-v5"], "not a registered Gymnasium environment", "Hopper-v5"),
    (["device=tpu"], "device='tpu'", "cpu, cuda"),
]


@pytest.mark.parametrize("args,message,valid", BAD_INPUTS, ids=[" ".join(a) for a, _, _ in BAD_INPUTS])
def test_bad_input_gets_one_clear_message(tmp_path, args, message, valid):
    r = klperbench_cli([*TINY, *args], cwd=tmp_path)
    assert r.returncode != 0
    out = r.stderr + r.stdout
    assert message in out, out[-2000:]
    if valid:
        assert valid in out
    assert "Traceback" not in out
    # nothing that looks like a finished run
    for status in tmp_path.glob("outputs/**/status.json"):
        assert json.loads(status.read_text())["status"] == "failed"
    assert not list(tmp_path.glob("outputs/**/recording.rrd"))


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
    r = klperbench_cli(["hydra.mode=MULTIRUN", "buffer=uniform", "seed=0-2", *TINY, "train.total_steps=300", "train.eval_every=300"], cwd=tmp_path)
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
    # not on a terminal: plain log lines with steps, steps/s and the last evaluation
    r = klperbench_cli([*[a for a in TINY if not a.startswith("log.progress")]], cwd=tmp_path)
    assert r.returncode == 0
    assert "step 600/600" in r.stdout and "steps/s, last eval return" in r.stdout
