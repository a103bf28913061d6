"""Ctrl-C as a terminal sends it (SIGINT to the whole foreground process group), and what a run says
about itself while it trains.

The signals are sent by the run itself at a chosen step (KLPERBENCH_FAULT=ctrl-c:step@N, see
klperbench/faults.py) to its own process group; each command runs in a new session, so the group is
the command's processes alone, as at a terminal.
"""

import json
from pathlib import Path

import pytest
from conftest import TINY, run_in_session

from klperbench.recording.table import read_eval_table

RUN = [*TINY, "train.total_steps=1000", "train.checkpoint_every=400"]


def status_of(run_dir: Path) -> dict:
    return json.loads((run_dir / "status.json").read_text())


@pytest.mark.slow
def test_ctrl_c_checkpoints_says_how_to_continue_and_resumes(tmp_path):
    run_dir = tmp_path / "run"
    r = run_in_session([*RUN, f"hydra.run.dir={run_dir}"], tmp_path, fault="ctrl-c:step@700")
    assert r.returncode == 130, r.stderr[-2000:]
    assert "Ctrl-C: finishing this step and writing a checkpoint (Ctrl-C again to stop at once)" in r.stderr
    assert (
        f"stopped by Ctrl-C (SIGINT) after env step 700 with a checkpoint there; to continue, run the same "
        f"command again or: klperbench resume={run_dir}"
    ) in r.stderr
    assert "Traceback" not in r.stderr
    status = status_of(run_dir)
    assert status["status"] == "preempted" and status["env_step"] == 700
    assert json.loads((run_dir / "checkpoints" / "latest.json").read_text())["env_step"] == 700
    again = run_in_session([f"resume={run_dir}"], tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "resumed from env step 700" in again.stdout
    assert status_of(run_dir)["status"] == "finished"
    assert [e["env_step"] for e in read_eval_table(run_dir / "eval.csv")] == [0, 300, 600, 900, 1000]


@pytest.mark.slow
def test_second_ctrl_c_stops_at_once(tmp_path):
    run_dir = tmp_path / "run"
    r = run_in_session([*RUN, f"hydra.run.dir={run_dir}"], tmp_path, fault="ctrl-c-twice:step@700")
    assert r.returncode == 130, r.stderr[-2000:]
    assert (
        "stopped at once; the newest checkpoint is at env step 400: to continue, run the same command again "
        f"or: klperbench resume={run_dir}"
    ) in r.stderr
    assert "Traceback" not in r.stderr
    status = status_of(run_dir)
    assert status["status"] == "failed" and "second Ctrl-C" in status["error"]
    assert json.loads((run_dir / "checkpoints" / "latest.json").read_text())["env_step"] == 400


@pytest.mark.slow
def test_ctrl_c_stops_a_sweep_and_resume_finishes_it(tmp_path):
    sweep = tmp_path / "sweep"
    # the basic launcher: one job after another (the ensemble launcher's Ctrl-C is tests/launch/test_ensemble.py's)
    r = run_in_session(
        ["-m", "buffer=uniform,per", *RUN, "hydra/launcher=basic", f"hydra.sweep.dir={sweep}"],
        tmp_path,
        fault="ctrl-c:step@700/in=_uniform_",
    )
    assert r.returncode == 130, r.stderr[-3000:]
    (job,) = [d for d in sweep.iterdir() if d.is_dir()]  # the sweep stopped: the second job never began
    assert "_uniform_" in job.name and status_of(job)["status"] == "preempted"
    assert f"klperbench resume={sweep}" in r.stderr
    # what to do next first: the resume command, then the report of what finished
    assert (
        r.stderr.index(f"klperbench resume={sweep}")
        < r.stderr.index("report of the finished jobs so far")
        < r.stderr.index(f"klperbench-report {sweep}")
    )
    again = run_in_session([f"resume={sweep}"], tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    jobs = sorted(d for d in sweep.iterdir() if (d / "status.json").exists())
    assert len(jobs) == 2 and all(status_of(d)["status"] == "finished" for d in jobs)


@pytest.mark.slow
def test_status_json_follows_the_run(tmp_path):
    """Killed between flushes: status.json says how far the run got and what its last evaluation was."""
    run_dir = tmp_path / "run"
    r = run_in_session([*RUN, "train.checkpoint_every=0", f"hydra.run.dir={run_dir}"], tmp_path, fault="step@450")
    assert r.returncode == -9
    status = status_of(run_dir)
    assert status["status"] == "running" and status["env_step"] == 400 and status["total_steps"] == 1000
    assert status["steps_per_second"] > 0
    untrained, first_eval = read_eval_table(run_dir / "eval.csv")
    assert untrained["env_step"] == 0
    assert status["last_eval"] == {k: first_eval[k] for k in ("env_step", "return_mean", "return_std")}
    assert status["last_eval"]["env_step"] == 300
