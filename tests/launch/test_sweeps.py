"""Sweeps that survive their jobs: fault isolation with every launcher, the summary, submitit requeue."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import TINY, klperbench_cli

pytestmark = pytest.mark.slow

SMALL = [*TINY, "train.checkpoint_every=200", "threads=1"]


def job_dirs(sweep: Path) -> dict[str, Path]:
    return {d.name.split("_", 1)[0]: d for d in sorted(sweep.iterdir()) if (d / ".hydra").is_dir()}


def status(d: Path) -> dict:
    return json.loads((d / "status.json").read_text())


@pytest.mark.minutes
@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_failed_and_killed_jobs_do_not_take_the_sweep_down(tmp_path, launcher):
    sweep = tmp_path / "sweep"
    extra = ["hydra/launcher=basic"] if launcher == "basic" else ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]
    # Job 1 is killed outright (SIGKILL at step 300); job 2 is refused when its env is made
    # (CartPole-v1 has Discrete actions: a problem only making the env reveals, so it is the job's
    # own failure, not the command's; a bad value the preflight can see refuses the whole sweep).
    ids = "env.id=InvertedPendulum-v5,InvertedDoublePendulum-v5,CartPole-v1,Reacher-v5"  # four runs (a repeat is refused)
    args = ["-m", ids, *SMALL, "env=gymnasium", *extra, f"hydra.sweep.dir={sweep}"]  # each task named by its id
    r = klperbench_cli(args, cwd=tmp_path, env={"KLPERBENCH_FAULT": "step@300/in=1_td3"})
    assert r.returncode == 1, r.stderr[-3000:]
    jobs = job_dirs(sweep)
    assert sorted(jobs) == ["0", "1", "2", "3"]
    for ok in ("0", "3"):  # the others ran to the end and kept everything
        assert status(jobs[ok])["status"] == "finished"
        assert [line.split(",")[0] for line in (jobs[ok] / "eval.csv").read_text().splitlines()] == ["env_step", "0", "300", "600"]
    assert (
        status(jobs["1"])["status"] == "failed"
        and status(jobs["1"])["error"] == "killed by SIGKILL; its newest checkpoint is at env step 200"
    )
    assert status(jobs["2"])["status"] == "failed" and "'CartPole-v1' has action space Discrete(2)" in status(jobs["2"])["error"]
    summary = r.stderr[r.stderr.index("klperbench: sweep ") :]
    assert f"klperbench: sweep {sweep}: 2 of 4 jobs finished, 2 did not:" in summary
    assert f"  {jobs['1'].name}: failed: killed by SIGKILL" in summary
    assert f"  {jobs['2'].name}: failed: ConfigError: env 'CartPole-v1' has action space Discrete(2)" in summary
    assert f"klperbench resume={sweep}" in summary

    if launcher == "basic":  # the command it names re-runs only the unfinished jobs
        finished_mtime = (jobs["0"] / "eval.csv").stat().st_mtime_ns
        r = klperbench_cli([f"resume={sweep}"], cwd=tmp_path, env={"KLPERBENCH_FAULT": "step@300/in=1_td3"})
        assert r.returncode == 1
        assert status(jobs["1"])["status"] == "finished" and status(jobs["1"])["resumed_from"] == 200
        assert (jobs["0"] / "eval.csv").stat().st_mtime_ns == finished_mtime
        assert r.stdout.count("already finished") == 2
        assert "3 of 4 jobs finished, 1 did not:" in r.stderr and jobs["2"].name in r.stderr


@pytest.fixture(scope="module")
def basic_sweep(tmp_path_factory):
    sweep = tmp_path_factory.mktemp("basic") / "sweep"
    r = klperbench_cli(["-m", "buffer=uniform,per", *SMALL, "hydra/launcher=basic", f"hydra.sweep.dir={sweep}"], cwd=sweep.parent)
    assert r.returncode == 0, r.stderr[-3000:]
    tables = {k: (d / "eval.csv").read_text() for k, d in job_dirs(sweep).items()}
    assert sorted(tables) == ["0", "1"] and all(len(t.splitlines()) == 4 for t in tables.values())  # header, 0, 300, 600
    return tables


@pytest.mark.minutes
# One pytest-xdist worker for the local Ray instances. submitit_local's jobs are held to the run
# trained here by test_submitit_requeues_a_preempted_job_which_resumes_exactly, requeue and all.
@pytest.mark.xdist_group("ray")
def test_the_ray_launcher_gives_the_basic_launchers_results(tmp_path, basic_sweep):
    sweep = tmp_path / "sweep"
    env = {"RAY_AUTH_MODE": "disabled", "RAY_USAGE_STATS_ENABLED": "0"}
    ray = [  # a local Ray instance bound to loopback, no dashboard, two CPUs
        "hydra/launcher=ray",
        "+hydra.launcher.ray.init.num_cpus=2",
        "+hydra.launcher.ray.init.include_dashboard=false",
        "+hydra.launcher.ray.init._node_ip_address=127.0.0.1",
    ]
    r = klperbench_cli(["-m", "buffer=uniform,per", *SMALL, *ray, f"hydra.sweep.dir={sweep}"], cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"klperbench: sweep {sweep}: 2 of 2 jobs finished" in r.stdout
    assert {k: (d / "eval.csv").read_text() for k, d in job_dirs(sweep).items()} == basic_sweep


def test_submitit_requeues_a_preempted_job_which_resumes_exactly(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    args = [*SMALL, "buffer=per", "train.total_steps=900", "train.checkpoint_every=1000"]
    ref = tmp_path / "ref"
    r = klperbench_cli([*args, f"hydra.run.dir={ref}"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]

    sweep = tmp_path / "sweep"
    exe = Path(sys.executable).with_name("klperbench")
    cmd = [str(exe), "-m", *args, "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10", f"hydra.sweep.dir={sweep}"]
    env = {k: v for k, v in os.environ.items() if k not in ("KLPERBENCH_FAULT", "HYDRA_FULL_ERROR")}
    driver = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    job_pid, deadline = None, time.time() + 180
    while time.time() < deadline:  # the submitit job process, once its training has evaluated once
        tables = list(sweep.glob("0_*/eval.csv"))
        if tables and len(tables[0].read_text().splitlines()) >= 3:  # header, step 0, the first scheduled one
            found = subprocess.run(["pgrep", "-f", f"submitit.core._submit {sweep}/"], capture_output=True, text=True).stdout.split()
            if found:
                job_pid = int(found[0])
                break
        time.sleep(0.05)
    assert job_pid is not None, "the submitit job never started training"
    os.kill(job_pid, signal.SIGUSR2)  # what SLURM sends before a time limit (submitit's default signal)
    out, err = driver.communicate(timeout=300)
    assert driver.returncode == 0, err[-3000:]
    (job,) = job_dirs(sweep).values()
    s = status(job)
    assert s["status"] == "finished" and 300 <= s["resumed_from"] < 900
    logs = "".join(p.read_text() for p in sweep.glob(".submitit/*/*_log.err"))
    assert "Caught signal SIGUSR2" in logs and "stopped by SIGUSR2" in logs
    assert (job / "eval.csv").read_text() == (ref / "eval.csv").read_text()


def test_a_launcher_whose_extra_is_missing_names_the_extra(monkeypatch):
    from klperbench.cli import main as cli
    from klperbench.errors import KlperbenchError

    cli.check_launcher_extra(["hydra/launcher=ray", "hydra/launcher=submitit_local"])  # installed: no error
    monkeypatch.setattr(cli, "_missing", lambda module: True)
    for launcher, extra in (("ray", "ray"), ("submitit_slurm", "slurm"), ("slurm", "slurm")):
        with pytest.raises(
            KlperbenchError,
            match=rf"hydra/launcher={launcher} needs klperbench's optional extra '{extra}': pip install 'klperbench\[{extra}\]'",
        ):
            cli.check_launcher_extra([f"hydra/launcher={launcher}"])
    cli.check_launcher_extra(["hydra/launcher=joblib"])


def test_slurm_preset_requeues_on_time_limits(compose):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    launcher = compose(["hydra/launcher=slurm", "hydra.launcher.partition=cpu"], return_hydra_config=True).hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert launcher.max_num_timeout > 0 and launcher.signal_delay_s >= 60 and launcher.partition == "cpu"


def test_a_sweep_run_again_into_its_directory_with_another_config_is_refused(tmp_path):
    """Job 0's directory holds a finished run of 300 steps; the same sweep with 600 was refused in the
    job's child, while the directory still said 'finished': the sweep ended '1 of 1 jobs finished', exit
    0, with the 300-step run's return. Now the command is refused before anything is written."""
    sweep = tmp_path / "sweep"
    args = ["-m", *TINY, "seed=0", "train.total_steps=300", "train.eval_every=300", f"hydra.sweep.dir={sweep}"]
    assert klperbench_cli(args, cwd=tmp_path).returncode == 0
    (job,) = job_dirs(sweep).values()
    before = {p.relative_to(sweep): p.read_bytes() for p in sweep.rglob("*") if p.is_file() and p.name != ".lock"}
    r = klperbench_cli([*args, "train.total_steps=600"], cwd=tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("klperbench: error: sweep job 0 (") and line.endswith(
        f"{job} holds a finished run of a different config: train.total_steps: 300 in the checkpoint, 600 now. "
        "Choose a new output directory for this one"
    )
    assert {p.relative_to(sweep): p.read_bytes() for p in sweep.rglob("*") if p.is_file() and p.name != ".lock"} == before
    r = klperbench_cli([f"resume={sweep}"], cwd=tmp_path)  # the same sweep again: its finished job is skipped
    assert r.returncode == 0 and "already finished" in r.stdout, r.stderr[-2000:]
    assert "earlier sweep" not in r.stderr


def test_a_sweep_of_other_overrides_into_a_used_directory_is_told_what_resume_will_replay(tmp_path):
    """Hydra's multirun.yaml records the last command only: after a second sweep of other seeds into the
    same directory, resume= replays that one. It runs (adding seeds to a sweep is legitimate), with a
    note saying so; the earlier job stays."""
    sweep = tmp_path / "sweep"
    args = ["-m", *TINY, "train.total_steps=300", "train.eval_every=300", f"hydra.sweep.dir={sweep}"]
    assert klperbench_cli([*args, "seed=0"], cwd=tmp_path).returncode == 0
    r = klperbench_cli([*args, "seed=1"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    notes = [ln for ln in r.stderr.splitlines() if "earlier sweep" in ln]
    assert len(notes) == 1 and notes[0].startswith(f"klperbench: note: {sweep} holds an earlier sweep (")
    assert "seed=0" in notes[0] and f"resume={sweep} will replay this sweep's jobs, not the earlier ones" in notes[0]
    runs = sorted(d.name for d in sweep.iterdir() if (d / ".hydra").is_dir())  # both are job 0 of their sweep
    assert len(runs) == 2 and "seed0" in runs[0] and "seed1" in runs[1], runs
    r = klperbench_cli([f"resume={sweep}"], cwd=tmp_path)  # replays seed=1 only: one job, already finished
    assert r.returncode == 0 and r.stdout.count("already finished") == 1, r.stdout[-2000:]
    assert "earlier sweep" not in r.stderr
