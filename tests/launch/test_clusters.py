"""Groups on clusters (launch/cluster.py): submitit jobs with a requeued group resuming exactly, Ray
tasks with a lost one rerun, bad cluster options refused before anything is written."""

import json
import shutil

import pytest
from conftest import TINY, klperbench_cli
from omegaconf import OmegaConf


@pytest.mark.minutes
def test_cluster_groups_run_as_submitit_jobs_and_a_requeued_group_resumes_exactly(tmp_path):
    """hydra.launcher.cluster=local: the group is one submitit job (what a SLURM array task is under
    cluster=slurm). SLURM's pre-time-limit signal (USR2) to the job: every member checkpoints, submitit
    requeues the job, every member resumes, and the evaluations equal those of the group trained here."""
    pytest.importorskip("submitit")
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    args = [
        "-m",
        *TINY,
        "threads=1",
        "buffer=uniform,per",
        "seed=0",
        "train.total_steps=900",
        "train.checkpoint_every=1000",
        "hydra/launcher=ensemble",
        "hydra.launcher.max_members=2",
    ]
    here = tmp_path / "here"
    assert klperbench_cli([*args, f"hydra.sweep.dir={here}"], tmp_path).returncode == 0

    sweep = tmp_path / "sweep"
    cmd = [
        str(Path(sys.executable).with_name("klperbench")),
        *args,
        "hydra.launcher.cluster=local",
        "hydra.launcher.timeout_min=10",
        f"hydra.sweep.dir={sweep}",
    ]
    env = {k: v for k, v in os.environ.items() if k not in ("KLPERBENCH_FAULT", "HYDRA_FULL_ERROR")}
    driver = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    job_pid, deadline = None, time.time() + 180
    while time.time() < deadline and job_pid is None:  # the submitit job, once both members have evaluated once
        tables = list(sweep.glob("*/eval.csv"))
        if len(tables) == 2 and all(len(t.read_text().splitlines()) >= 3 for t in tables):
            found = subprocess.run(["pgrep", "-f", f"submitit.core._submit {sweep}/"], capture_output=True, text=True).stdout.split()
            job_pid = int(found[0]) if found else None
        time.sleep(0.05)
    assert job_pid is not None, "the group's submitit job never started training"
    os.kill(job_pid, signal.SIGUSR2)
    out, err = driver.communicate(timeout=300)
    assert driver.returncode == 0, err[-3000:]
    assert "2 jobs in 1 group of one task and agent config, one local job each" in out + err
    logs = "".join(p.read_text() for p in sweep.glob(".submitit/*/*_log.err")) + "".join(
        p.read_text() for p in sweep.glob(".submitit/*_log.err")
    )
    assert "Caught signal SIGUSR2" in logs and "requeueing it through submitit" in logs
    for d in sorted(p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith(".")):
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "finished" and 300 <= status["resumed_from"] < 900 and status["members_together"] == 2
        assert (d / "eval.csv").read_text() == (here / d.name / "eval.csv").read_text()


@pytest.mark.minutes
@pytest.mark.xdist_group("ray")  # one pytest-xdist worker for the local Ray instances
def test_cluster_ray_trains_each_group_as_one_ray_task_and_reruns_a_lost_one(tmp_path):
    """hydra.launcher.cluster=ray on a local Ray instance: two tasks are two groups, two Ray tasks. One
    task's worker is SIGKILLed after its members' first checkpoint: its child dies with it, Ray runs the
    task again, both its members resume from the checkpoint, and every member's evaluations equal
    those of the same groups trained here."""
    pytest.importorskip("ray")
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    args = [
        "-m",
        *TINY,
        "threads=1",
        "env=inverted_pendulum,pendulum",
        "buffer=uniform,per",
        "seed=0",
        "hydra/launcher=ensemble",
        "hydra.launcher.max_members=2",
        "train.total_steps=1000",
        "train.checkpoint_every=400",
    ]
    here = tmp_path / "here"
    assert klperbench_cli([*args, f"hydra.sweep.dir={here}"], tmp_path).returncode == 0
    sweep = tmp_path / "ray"
    ray = [
        "hydra.launcher.cluster=ray",
        "+hydra.launcher.ray.num_cpus=2",
        "+hydra.launcher.ray.include_dashboard=false",
        "+hydra.launcher.ray._node_ip_address=127.0.0.1",
    ]
    env = {
        **{k: v for k, v in os.environ.items() if k not in ("KLPERBENCH_FAULT", "HYDRA_FULL_ERROR")},
        "RAY_AUTH_MODE": "disabled",
        "RAY_USAGE_STATS_ENABLED": "0",
    }
    cmd = [str(Path(sys.executable).with_name("klperbench")), *args, *ray, f"hydra.sweep.dir={sweep}"]
    driver = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    is_pendulum = lambda name: "_pendulum_" in name and "inverted" not in name  # noqa: E731
    # Ray's start and the groups' first 500 steps took up to 222 s of this window on a busy 2-core VM;
    # the wait ends as soon as the group is found, so a long window costs a passing run nothing.
    killed, deadline = None, time.time() + 480
    while killed is None and time.time() < deadline and driver.poll() is None:
        tables = sweep.glob("*/status.json") if sweep.exists() else []
        pendulum = [json.loads(t.read_text()) for t in tables if is_pendulum(t.parent.name)]
        if len(pendulum) == 2 and all(s.get("status") == "running" and s.get("env_step", 0) >= 500 for s in pendulum):
            workers = subprocess.run(["pgrep", "-f", "ray::train_group"], capture_output=True, text=True).stdout.split()
            for pid in map(int, workers):  # the pendulum group's worker: the parent of the child training it
                children = subprocess.run(["pgrep", "-a", "-P", str(pid)], capture_output=True, text=True).stdout
                if "klperbench.launch.job" in children and "inverted" not in children:
                    os.kill(pid, signal.SIGKILL)
                    killed = pid
        time.sleep(0.05)
    assert killed is not None, "the pendulum group's Ray task was not found training"
    out, err = driver.communicate(timeout=400)
    assert driver.returncode == 0, err[-3000:]
    assert "4 jobs in 2 groups of one task and agent config, one ray job each" in out + err
    assert "2 groups submitted as Ray tasks" in out + err
    runs = sorted(d.name for d in sweep.iterdir() if d.is_dir() and not d.name.startswith("."))
    assert len(runs) == 4
    for name in runs:
        status = json.loads((sweep / name / "status.json").read_text())
        assert status["status"] == "finished" and status["members_together"] == 2
        assert (status["resumed_from"] in (400, 800)) if is_pendulum(name) else status["resumed_from"] is None, (name, status)
        assert (sweep / name / "eval.csv").read_text() == (here / name / "eval.csv").read_text()


@pytest.mark.parametrize(
    "bad, message",
    [
        (
            "hydra.launcher.cluster=kubernetes",
            "hydra.launcher.cluster must be one of local, slurm, ray or null (the groups train here), got 'kubernetes'",
        ),
        ("hydra.launcher.timeout_min=0", "hydra.launcher.timeout_min must be an integer >= 1, got 0"),
        (
            "+hydra.launcher.submitit.slurm_partitoin=cpu",
            "Unknown argument 'partitoin' for executor 'slurm' in parameter 'slurm_partitoin'",
        ),
        (
            "hydra.launcher.submitit.slurm_qos=low",
            "could not override hydra.launcher.submitit.slurm_qos: Key 'slurm_qos' is not in struct; "
            "a key Hydra's config does not have yet is added with a leading '+'",
        ),
        pytest.param(
            "hydra.launcher.cluster=slurm",
            'hydra.launcher.cluster=slurm: Could not detect "srun"',
            marks=pytest.mark.skipif(bool(shutil.which("srun")), reason="this machine is a SLURM node"),
        ),
    ],
)
def test_bad_cluster_options_are_refused_before_anything_is_written(tmp_path, bad, message):
    pytest.importorskip("submitit")
    sweep = tmp_path / "sweep"
    cluster = [] if "cluster=" in bad else ["hydra.launcher.cluster=local"]
    p = klperbench_cli(["-m", *TINY, "buffer=uniform,per", "hydra/launcher=ensemble", *cluster, bad, f"hydra.sweep.dir={sweep}"], tmp_path)
    assert p.returncode == 2 and message in p.stderr, p.stderr[-3000:]
    assert p.stderr.startswith("klperbench: error:") and not sweep.exists()


def test_a_ray_that_cannot_start_leaves_every_unfinished_member_failed_and_resumable(tmp_path, monkeypatch):
    """ray.init failing (no cluster at the address, a token it wants) is not a traceback: each group's
    unfinished members are failed with the reason and where they resume; a finished one stays."""
    import importlib.machinery
    import sys
    import types

    from klperbench.launch.cluster import run_on_ray
    from klperbench.run.rundir import read_status, write_status

    def refuse(**kwargs):
        raise ConnectionError(f"no Ray cluster at {kwargs['address']}")

    fake = types.ModuleType("ray")
    fake.__spec__ = importlib.machinery.ModuleSpec("ray", None)  # "installed", for the extra's check
    fake.is_initialized, fake.init = (lambda: False), refuse
    monkeypatch.setitem(sys.modules, "ray", fake)
    dirs = [[tmp_path / "a", tmp_path / "b"], [tmp_path / "c"]]
    for d in sum(dirs, []):
        d.mkdir()
    write_status(tmp_path / "b", status="finished")
    finished = read_status(tmp_path / "b")
    options = OmegaConf.create({"ray": {"address": "10.0.0.1:6379"}, "max_num_timeout": 1})
    run_on_ray(dirs, options, threads=1)
    for name in ("a", "c"):
        status = read_status(tmp_path / name)
        assert status["status"] == "failed"
        assert status["error"] == (
            "its group's Ray start (ray.init({'address': '10.0.0.1:6379'})) failed "
            "(no Ray cluster at 10.0.0.1:6379); it had written no checkpoint"
        )
    assert finished["status"] == "finished" and read_status(tmp_path / "b") == finished
