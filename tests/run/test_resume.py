"""Runs that survive: kill-and-resume exactness, preemption signals, refused checkpoints.

Kills are real SIGKILLs, fired by the run itself at chosen points through KLPERBENCH_FAULT
(klperbench/faults.py), or sent from here. "Exact" means number for number: eval.csv byte for byte and
every recorded series (losses, KL, priorities, histograms) value for value; only the wall-clock
series perf/steps_per_second may differ in value (its steps must still match).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TINY, assert_same_run, klperbench_cli

from klperbench.errors import KlperbenchError
from klperbench.recording.read import read_recording
from klperbench.recording.rerun_sink import complete_prefix_length, recording_id
from klperbench.run import checkpoint
from klperbench.run.preemption import EXIT_REQUEUE

# one worker for the module: its uninterrupted reference runs (`references`) are made once, not once per worker
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("resume")]

# 1500 steps, checkpoints at 400, 800, 1200; InvertedPendulum's short early episodes put the kill
# points both mid-episode and near episode ends.
RUN = [*TINY, "train.total_steps=1500", "train.eval_every=300", "train.checkpoint_every=400", "threads=1"]
KILLS = "step@700,checkpoint-written@800,checkpoint-renamed@1200"


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """Uninterrupted runs, one per strategy, made on first use."""
    made = {}

    def get(buffer: str, *extra: str) -> Path:
        key = (buffer, *extra)
        if key not in made:
            d = tmp_path_factory.mktemp(f"ref_{buffer}")
            r = klperbench_cli([*RUN, f"buffer={buffer}", *extra, f"hydra.run.dir={d}"], cwd=d)
            assert r.returncode == 0, r.stderr[-3000:]
            made[key] = d
        return made[key]

    return get


# The checkpoint files' crash points do not depend on the strategy: PER's run (a sum tree kept beside
# the storage) goes through all three. Uniform's resume after a SIGKILL is checked by
# test_sigkill_at_an_arbitrary_moment_then_resume_gives_the_same_run, KLPER's below.
def test_killed_three_times_and_resumed_gives_the_same_run(tmp_path, references):
    buffer = "per"
    ref = references(buffer)
    run_dir = tmp_path / "run"
    args = [*RUN, f"buffer={buffer}", f"hydra.run.dir={run_dir}"]
    env = {"KLPERBENCH_FAULT": KILLS}
    codes, seen = [], []
    for _ in range(6):
        r = klperbench_cli(args, cwd=tmp_path, env=env)
        codes.append(r.returncode)
        if r.returncode == 0:
            break
        info = checkpoint.manifest(run_dir)
        seen.append((info["env_step"], sorted(p.name for p in (run_dir / "checkpoints").iterdir())))
    assert codes == [-signal.SIGKILL] * 3 + [0], codes
    # 1: killed after step 700, newest checkpoint 400. 2: killed between writing the 800 checkpoint and
    # renaming it: the temporary file is there, latest.json still names 400. 3: killed after renaming
    # the 1200 checkpoint, before latest.json names it: the run resumes from 800.
    assert seen == [
        (400, ["latest.json", "step_000000400.pt"]),
        (400, [".step_000000800.pt.tmp", "latest.json", "step_000000400.pt"]),
        (800, ["latest.json", "step_000000800.pt", "step_000001200.pt"]),
    ]
    assert "resumed from env step 800" in r.stdout
    assert_same_run(ref, run_dir)
    rec = read_recording(run_dir / "recording.rrd")
    from klperbench.run.rundir import CONFIG_HEADER

    config_yaml = (run_dir / "config.yaml").read_text().removeprefix(CONFIG_HEADER)
    assert rec.recording_id == recording_id(run_dir, config_yaml)  # the first session's id, kept
    status = json.loads((run_dir / "status.json").read_text())
    assert status["status"] == "finished" and status["resumed_from"] == 800
    assert not (run_dir / "checkpoints").exists()  # a finished run needs no checkpoint


# One mid-episode kill each (the crash points above do not depend on agent or strategy): KLPER under
# TD3 (its candidate draws); SAC with KLPER (its temperature, its optimizer and its policy spread, the
# reference of the off-policy measure, are part of the state a checkpoint must carry); LAP under DDPG
# (a sum tree of clipped priorities, the Huber loss) and ERE under SAC (its window's place in the
# update cycle): the baselines that keep state of their own.
@pytest.mark.parametrize(
    "buffer,extra",
    [
        ("klper", []),
        ("klper", ["agent=sac"]),
        ("lap", ["agent=ddpg"]),
        ("ere", ["agent=sac", "buffer.c_min=100", "buffer.cycle=50"]),
    ],
)
def test_killed_mid_episode_and_resumed_gives_the_same_run(tmp_path, references, buffer, extra):
    ref = references(buffer, *extra)
    run_dir = tmp_path / "run"
    args = [*RUN, f"buffer={buffer}", *extra, f"hydra.run.dir={run_dir}"]
    killed = klperbench_cli(args, cwd=tmp_path, env={"KLPERBENCH_FAULT": "step@1000"})
    assert killed.returncode == -signal.SIGKILL
    assert checkpoint.manifest(run_dir)["env_step"] == 800
    r = klperbench_cli(args, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "resumed from env step 800" in r.stdout
    assert_same_run(ref, run_dir)
    assert json.loads((run_dir / "status.json").read_text())["resumed_from"] == 800


def test_a_finished_run_is_reported_and_not_run_again(tmp_path, references):
    ref = references("uniform")
    before = {p.name: p.stat().st_mtime_ns for p in ref.iterdir() if p.is_file()}
    r = klperbench_cli([*RUN, "buffer=uniform", f"hydra.run.dir={ref}"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "already finished" in r.stdout and "not training again" in r.stdout
    for name in ("eval.csv", "recording.rrd", "status.json"):
        assert (ref / name).stat().st_mtime_ns == before[name]
    r = klperbench_cli([f"resume={ref}"], cwd=tmp_path)  # the same, by naming the directory
    assert r.returncode == 0 and "already finished" in r.stdout
    hydra_files = {f.name: f.read_text() for f in (ref / ".hydra").iterdir()}
    r = klperbench_cli([f"resume={ref}", "seed=7"], cwd=tmp_path)
    assert r.returncode == 2
    assert "finished run of a different config" in r.stderr and "seed: 0 in the checkpoint, 7 now" in r.stderr
    assert json.loads((ref / "status.json").read_text())["status"] == "finished"  # the refusal left it alone
    assert {f.name: f.read_text() for f in (ref / ".hydra").iterdir()} == hydra_files  # .hydra/ too (the report reads it)


@pytest.mark.parametrize("damaged", ['{"status": "fini', '["finished"]'], ids=["cut short", "JSON but not an object"])
def test_a_finished_run_whose_status_is_damaged_is_not_trained_over(tmp_path, references, damaged):
    """status.json unreadable, no checkpoint left and eval.csv at the last step: the run had finished.
    Training again would start over and overwrite its results; refused, every file as it was. The last
    step is the run's own (1500), not the command's (3000, which would not have been reached)."""
    import shutil

    run_dir = tmp_path / "copy"
    shutil.copytree(references("uniform"), run_dir)
    (run_dir / "status.json").write_text(damaged)  # the second was a traceback ('list' object has no attribute 'get')
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file() and p.name != ".lock"}
    r = klperbench_cli([f"resume={run_dir}", "train.total_steps=3000"], cwd=tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = r.stderr.strip().splitlines()
    assert line == (
        f"klperbench: error: {run_dir / 'status.json'} cannot be read, but eval.csv reaches the run's last step "
        "(1500) and no checkpoint is left: the run had finished, and training again would overwrite its "
        'results. Repair status.json (e.g. {"status": "finished"}) or move the directory away'
    )
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file() and p.name != ".lock"} == before


def test_a_finished_run_with_a_damaged_eval_table_is_refused_not_reported_as_finished(tmp_path, references):
    import shutil

    run_dir = tmp_path / "copy"
    shutil.copytree(references("uniform"), run_dir)
    table = run_dir / "eval.csv"
    table.write_text(table.read_text()[:-7])  # the last row cut short, as by a full disk
    damaged = table.read_text()
    r = klperbench_cli([f"resume={run_dir}"], cwd=tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith(f"klperbench: error: {run_dir} is marked finished but its results cannot be read ({table}, line ")
    assert "cells where the header has 8" in line and line.endswith("move the directory away to train the run again")
    assert table.read_text() == damaged and json.loads((run_dir / "status.json").read_text())["status"] == "finished"


def test_a_finished_run_with_a_damaged_config_is_refused_not_a_traceback(tmp_path, references):
    """config.yaml is what a finished run is checked against: damaged, the run cannot be checked, so the
    command is refused in one line (a yaml traceback before), every file as it was."""
    import shutil

    run_dir = tmp_path / "copy"
    shutil.copytree(references("uniform"), run_dir)
    (run_dir / "config.yaml").write_text("train: {total_steps: [")
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file() and p.name != ".lock"}
    r = klperbench_cli([f"resume={run_dir}"], cwd=tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith(f"klperbench: error: {run_dir / 'config.yaml'} cannot be read (while parsing a flow ")
    assert line.endswith(
        f"so the finished run in {run_dir} cannot be checked against this config; its results are kept: "
        "restore config.yaml or choose a new output directory"
    )
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file() and p.name != ".lock"} == before


def _start(run_dir: Path, cwd: Path, until=None) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("klperbench")
    env = {k: v for k, v in os.environ.items() if k != "KLPERBENCH_FAULT"}
    args = [str(exe), *RUN, "buffer=uniform", f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120

    def under_way() -> bool:  # an evaluation after step 0 was written
        table = run_dir / "eval.csv"
        return table.exists() and len(table.read_text().splitlines()) >= 3

    while time.time() < deadline:  # wait until training is under way, or for `until`
        if (until or under_way)():
            return proc
        time.sleep(0.01)
    raise AssertionError("the run never got there")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGUSR1], ids=["SIGTERM", "SIGUSR1"])
def test_preemption_signal_checkpoints_and_exits_for_requeue(tmp_path, references, sig):
    ref = references("uniform")
    run_dir = tmp_path / "run"
    proc = _start(run_dir, tmp_path)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == EXIT_REQUEUE, err[-2000:]
    status = json.loads((run_dir / "status.json").read_text())
    info = checkpoint.manifest(run_dir)
    assert status["status"] == "preempted" and signal.Signals(sig).name in status["error"]
    assert 300 <= info["env_step"] < 1500 and status["env_step"] == info["env_step"]
    assert f"stopped by {signal.Signals(sig).name} after env step {info['env_step']}" in err
    if sig == signal.SIGTERM:  # (once: a refused resume is the same after either signal)
        hydra_files = {f.name: f.read_text() for f in (run_dir / ".hydra").iterdir()}
        r = klperbench_cli([f"resume={run_dir}", "seed=7"], cwd=tmp_path)  # refused: its checkpoint is of seed 0
        assert r.returncode == 2 and "seed: 0 in the checkpoint, 7 now" in r.stderr, r.stderr[-2000:]
        # Hydra had rewritten .hydra/ for seed 7 before the refusal: put back, so resume= replays seed 0
        assert {f.name: f.read_text() for f in (run_dir / ".hydra").iterdir()} == hydra_files
    r = klperbench_cli([f"resume={run_dir}"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"resumed from env step {info['env_step']}" in r.stdout
    assert_same_run(ref, run_dir)


@pytest.mark.parametrize("seed", [0, 1])
def test_sigkill_at_an_arbitrary_moment_then_resume_gives_the_same_run(tmp_path, references, seed):
    """Killed at a seeded moment after the first checkpoint (step 400), before the run ends: mid-step,
    mid-episode or inside a later checkpoint's write; the resume starts from a checkpoint and ends in
    the uninterrupted run."""
    import random

    ref = references("uniform")
    run_dir = tmp_path / "run"
    delay = random.Random(seed).uniform(0.0, 0.5)  # from step 400 on, within the run (1500 steps)
    proc = _start(run_dir, tmp_path, until=lambda: checkpoint.manifest(run_dir) is not None)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    info = checkpoint.manifest(run_dir)
    assert proc.returncode == -signal.SIGKILL, f"the run ended before the kill {delay:.2f} s after its first checkpoint"
    assert json.loads((run_dir / "status.json").read_text())["status"] != "finished", delay
    r = klperbench_cli([f"resume={run_dir}"], cwd=tmp_path)
    assert r.returncode == 0, (delay, r.stderr[-2000:])
    assert info["env_step"] >= 400 and f"resumed from env step {info['env_step']}" in r.stdout, (delay, r.stdout[-2000:])
    assert_same_run(ref, run_dir)


def _checkpointed_run(compose, tmp_path, *extra):
    """An in-process run stopped by a SIGKILL-free route: train 400 steps, checkpoint, stop."""
    from klperbench.run.train import Trainer

    cfg = compose([*RUN, "buffer=per", "train.total_steps=1500", *extra])
    run_dir = tmp_path / "run"
    _preempted_at(Trainer(cfg, run_dir), 400)
    return run_dir


def _preempted_at(trainer, step: int) -> int:
    """Run `trainer` until env step `step`, where the preemption signal is delivered to this process
    (the run checkpoints and stops as a requeued job would); returns the first env step it trained."""
    from klperbench import faults

    original, steps = faults.point, []

    def stop_at(name, at):
        if name == "step":
            steps.append(at)
            if at == step:
                os.kill(os.getpid(), signal.SIGUSR1)
        original(name, at)

    faults.point = stop_at
    try:
        with pytest.raises(Exception) as stopped:
            trainer.run()
    finally:
        faults.point = original
    assert type(stopped.value).__name__ == "Preempted"
    return steps[0]


def test_checkpoint_of_another_config_or_version_is_refused(compose, tmp_path):
    from klperbench.run.train import Trainer

    run_dir = _checkpointed_run(compose, tmp_path)
    with pytest.raises(checkpoint.CheckpointError) as e:
        Trainer(compose([*RUN, "buffer=per", "seed=3"]), run_dir).run()
    assert "belongs to a different run" in str(e.value) and "seed: 0 in the checkpoint, 3 now" in str(e.value)
    with pytest.raises(checkpoint.CheckpointError) as e:
        Trainer(compose([*RUN, "buffer=uniform"]), run_dir).run()
    assert "buffer.name: 'per' in the checkpoint, 'uniform' now" in str(e.value)
    # Settings that do not change what is computed may differ: the run resumes (and is stopped again
    # a few steps on; training it to the end proves nothing more about the check).
    same = compose([*RUN, "buffer=per", "threads=2", "log.progress=lines", "train.checkpoint_every=1000"])
    assert _preempted_at(Trainer(same, run_dir), 410) == 401  # resumed after step 400, not started again
    assert checkpoint.manifest(run_dir)["env_step"] == 410

    run_dir = _checkpointed_run(compose, tmp_path / "v")
    state, info = checkpoint.load(run_dir)
    state["klperbench_version"] = "0.0.9"
    state["code_versions"]["strategy"] = "per from klperbench 0.0.9"
    checkpoint.save(run_dir, state, info["env_step"])
    with pytest.raises(checkpoint.CheckpointError) as e:
        Trainer(compose([*RUN, "buffer=per"]), run_dir).run()
    message = str(e.value)
    assert "klperbench version: 0.0.9 in the checkpoint, 0.1.0 now" in message
    assert "strategy code: per from klperbench 0.0.9 in the checkpoint, per from klperbench 0.1.0 now" in message


def test_a_key_added_since_the_checkpoint_differs_only_where_it_is_set():
    """A checkpoint written before a key existed resumes where the key is left unset (null), the
    run it was; set to a value, it is a difference, as is a key that was removed."""
    saved = "seed: 0\nprecision: fp32\n"
    assert checkpoint.config_differences(saved, saved + "scoring_precision: null\n") == []
    assert checkpoint.config_differences(saved, saved + "scoring_precision: bf16\n") == [
        "scoring_precision: '<absent>' in the checkpoint, 'bf16' now"
    ]
    assert checkpoint.config_differences(saved + "old_key: null\n", saved) == ["old_key: None in the checkpoint, '<absent>' now"]
    # n-step returns and relabelling came later: at 1 and none a run computes what it did before them
    now = saved + "buffer:\n  name: per\n  n_step: 1\nrelabel:\n  name: none\n"
    assert checkpoint.config_differences(saved + "buffer:\n  name: per\n", now) == []
    assert checkpoint.config_differences(saved + "buffer:\n  name: per\n", now.replace("n_step: 1", "n_step: 3")) == [
        "buffer.n_step: '<absent>' in the checkpoint, 3 now"
    ]


def test_corrupt_checkpoints_get_one_clear_message(compose, tmp_path):
    from klperbench.run.train import Trainer

    run_dir = _checkpointed_run(compose, tmp_path)
    info = checkpoint.manifest(run_dir)
    path = run_dir / "checkpoints" / info["file"]
    good = path.read_bytes()

    def refused() -> str:
        with pytest.raises(checkpoint.CheckpointError) as e:
            Trainer(compose([*RUN, "buffer=per"]), run_dir).run()
        return str(e.value)

    path.write_bytes(good[: len(good) // 2])
    assert "is truncated or altered" in refused()
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0xFF
    path.write_bytes(bytes(flipped))
    assert "is corrupt: its SHA-256 differs" in refused()

    # A file that matches its manifest but would run code when unpickled: weights_only refuses it.
    class Payload:
        def __reduce__(self):
            return (os.system, ("echo pwned > pwned.txt",))

    torch.save({"format": 1, "x": Payload()}, path)
    checkpoint.write_json_atomic(
        run_dir / "checkpoints" / "latest.json", {**info, "bytes": path.stat().st_size, "sha256": checkpoint._sha256(path)}
    )
    message = refused()
    assert "cannot be read safely" in message and not (tmp_path / "pwned.txt").exists() and not Path("pwned.txt").exists()

    (run_dir / "checkpoints" / "latest.json").write_text('{"file": "step_0')
    assert "latest.json is corrupt" in refused()

    path.write_bytes(good)  # the command line says the same in one line, no traceback
    checkpoint.write_json_atomic(run_dir / "checkpoints" / "latest.json", {**info, "bytes": len(good) - 1})
    r = klperbench_cli([*RUN, "buffer=per", "train.total_steps=1500", f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith("klperbench: error: checkpoint ") and "Traceback" not in r.stderr


def test_recording_that_lost_rows_is_refused(compose, tmp_path):
    from klperbench.run.train import Trainer

    run_dir = _checkpointed_run(compose, tmp_path)
    rec = run_dir / "recording.rrd"
    data = rec.read_bytes()
    rec.write_bytes(data[: len(data) // 3])  # rows logged before the checkpoint are gone
    with pytest.raises(checkpoint.CheckpointError) as e:
        Trainer(compose([*RUN, "buffer=per"]), run_dir).run()
    assert "the checkpoint recorded" in str(e.value) and "recording was altered" in str(e.value)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_complete_prefix_of_a_recording_cut_mid_message(tmp_path, references):
    import struct

    data = (references("uniform") / "recording.rrd").read_bytes()
    boundaries, offset = [], 12  # independent walk over the framing: (kind u64, length u64, payload)
    while offset + 16 <= len(data):
        kind, length = struct.unpack_from("<QQ", data, offset)
        if kind == 0:
            break
        offset += 16 + length
        boundaries.append(offset)
    whole = tmp_path / "whole.rrd"
    whole.write_bytes(data)
    assert complete_prefix_length(whole) == boundaries[-1] < len(data)  # stops before the end-of-stream
    full = read_recording(whole).scalars["loss/critic"][0]
    cut = tmp_path / "cut.rrd"
    for size in (boundaries[-1] - 1, (boundaries[-1] + boundaries[-2]) // 2, len(data) // 2, 200):
        cut.write_bytes(data[:size])
        n = complete_prefix_length(cut)
        assert n == max(b for b in [12, *boundaries] if b <= size)
        if size > 1000:
            part = tmp_path / "part.rrd"
            part.write_bytes(data[:n])
            steps = read_recording(part).scalars["loss/critic"][0]  # the prefix reads, a prefix of the rows
            np.testing.assert_array_equal(steps, full[: len(steps)])


def test_two_processes_never_train_into_one_directory(compose, tmp_path):
    from klperbench.errors import ConfigError
    from klperbench.run.rundir import RunLock
    from klperbench.run.train import Trainer

    with RunLock(tmp_path):
        with pytest.raises(ConfigError, match=f"another klperbench process \\(pid {os.getpid()}\\) is training in"):
            Trainer(compose(RUN), tmp_path).run()


@pytest.mark.parametrize(
    "arg, message",
    [
        ("resume=/no/such/dir", "resume=/no/such/dir: no such directory"),
        ("resume=a,b", "resume= takes one directory"),
        ("resume=.", "is neither a run directory"),
    ],
)
def test_bad_resume_arguments(tmp_path, arg, message):
    r = klperbench_cli([arg], cwd=tmp_path)
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "file, content, why",
    [
        (".hydra/overrides.yaml", "{a: 1}\n", "that is not a list of overrides (KEY=VALUE strings): {'a': 1}"),
        (".hydra/overrides.yaml", "- seed=0\n- [1, 2]\n", "that is not a list of overrides"),
        ("multirun.yaml", "hydra: [\n", "while parsing a flow node"),
        ("multirun.yaml", "hydra:\n  overrides: {}\n", "Missing key task"),
    ],
)
def test_resume_of_a_directory_whose_saved_command_is_damaged_names_the_file(tmp_path, file, content, why):
    from klperbench.cli.overrides import expand_resume

    (tmp_path / "d" / ".hydra").mkdir(parents=True)
    (tmp_path / "d" / file).write_text(content)
    with pytest.raises(KlperbenchError) as e:
        expand_resume([f"resume={tmp_path / 'd'}"])
    assert str(e.value).startswith(f"resume: {tmp_path / 'd' / file} cannot be read (")
    assert why in str(e.value) and str(e.value).endswith("the command that made this directory is not known")


def test_a_sweep_counts_a_finished_run_with_damaged_results_as_not_finished(tmp_path):
    """The sweep's own path (finished_status in the driver, the summary) says what a single run says."""
    from klperbench.launch.sweep import summarize
    from klperbench.run.rundir import finished_status, write_status

    run_dir = tmp_path / "sweep" / "0_td3_uniform_pendulum_seed0"
    (run_dir / ".hydra").mkdir(parents=True)
    write_status(run_dir, status="finished")
    (run_dir / "eval.csv").write_text("env_step,return_mean\n0,1.0\n1000,")
    with pytest.raises(
        checkpoint.CheckpointError, match=r"is marked finished but its results cannot be read \(.*eval\.csv, line 3: no return_mean\)"
    ):
        finished_status(run_dir, "seed: 0\n")
    summary = summarize(tmp_path / "sweep")
    (job,) = summary.jobs
    assert job.status == "finished, results unreadable" and "line 3: no return_mean" in job.error
    assert summary.exit_code == 1 and "0 of 1 jobs finished, 1 did not" in summary.text()
