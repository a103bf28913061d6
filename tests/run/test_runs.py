"""Whole runs in-process: determinism, the recording's contents, launchers."""

import json

import numpy as np
import pytest
from conftest import TINY, klperbench_cli

from klperbench.recording.read import read_recording
from klperbench.recording.rerun_sink import recording_id
from klperbench.recording.table import read_eval_table
from klperbench.run.train import Trainer

BUDGET = [*TINY, "train.total_steps=900", "train.eval_every=300", "train.eval_episodes=3", "threads=1"]


@pytest.mark.parametrize("buffer", ["uniform", "per", "klper"])
def test_same_seed_same_run(compose, tmp_path, buffer):
    runs = []
    for i, seed in enumerate((3, 3, 4)):
        cfg = compose([*BUDGET, f"buffer={buffer}", f"seed={seed}"])
        result = Trainer(cfg, tmp_path / f"run{i}").run()
        rec = read_recording(result.recording)
        runs.append(([e["return_mean"] for e in result.evaluations], rec.scalars["loss/critic"][1], rec.scalars["kl/trained_batch"][1]))
    (ev_a, loss_a, kl_a), (ev_b, loss_b, kl_b), (ev_c, loss_c, _) = runs
    assert ev_a == ev_b
    np.testing.assert_array_equal(loss_a, loss_b)
    np.testing.assert_array_equal(kl_a, kl_b)
    assert not np.array_equal(loss_a, loss_c)


def test_deterministic_mode_without_the_nan_fill(compose, tmp_path):
    """deterministic=true (the default) turns torch's deterministic algorithms on, but not its NaN fill
    of every torch.empty, which cost KLPER's scoring pass two (N*b, 256) fills per update (train.py)."""
    import torch

    Trainer(compose([*BUDGET, "buffer=klper"]), tmp_path / "a")
    assert torch.are_deterministic_algorithms_enabled()
    assert torch.utils.deterministic.fill_uninitialized_memory is False
    assert not torch.isnan(torch.empty(4096)).all()  # with the fill, every element of it is NaN
    Trainer(compose([*BUDGET, "buffer=klper", "deterministic=false"]), tmp_path / "b")
    assert not torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)  # as the other tests' Trainers leave it


def test_recording_ids_are_deterministic_and_unique(tmp_path):
    a = recording_id(tmp_path / "a", "seed: 0\n")
    assert a == recording_id(tmp_path / "a", "seed: 0\n")
    assert a != recording_id(tmp_path / "b", "seed: 0\n")
    assert a != recording_id(tmp_path / "a", "seed: 1\n")


def test_ddpg_run_records_its_metrics(compose, tmp_path):
    cfg = compose([*(a for a in BUDGET if not a.startswith("agent.hidden=")), "agent=ddpg", "buffer=per"])  # DDPG's own widths
    assert (cfg.agent.batch_size, cfg.agent.actor_lr, cfg.agent.critic_lr, list(cfg.agent.hidden)) == (32, 1e-4, 3e-4, [400, 300])
    result = Trainer(cfg, tmp_path).run()
    rec = read_recording(result.recording)
    assert rec.scalars["loss/actor"][0].size == 700  # DDPG updates the actor every update
    assert read_eval_table(tmp_path / "eval.csv") == result.evaluations
    status = json.loads((tmp_path / "status.json").read_text())
    assert status["status"] == "finished" and status["final_return"] == np.mean([e["return_mean"] for e in result.evaluations[-3:]])


def test_klper_defaults_follow_the_agent(compose):
    td3, ddpg = compose(["buffer=klper"]), compose(["buffer=klper", "agent=ddpg"])
    assert (td3.buffer.n_candidates, td3.buffer.sigma, td3.train.start_steps) == (8, 0.2, 25_000)
    assert (ddpg.buffer.n_candidates, ddpg.buffer.sigma, ddpg.train.start_steps) == (4, 0.1, 10_000)
    own = compose(["buffer=klper", "agent=ddpg", "buffer.n_candidates=16", "buffer.sigma=0.05", "train.start_steps=7"])
    assert (own.buffer.n_candidates, own.buffer.sigma, own.train.start_steps) == (16, 0.05, 7)


def test_schema_types_are_enforced(compose):
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException):
        compose(["agent.batch_size=lots"])
    with pytest.raises(ConfigCompositionException):
        compose(["train.total_steps=1e3x"])


@pytest.mark.slow
def test_joblib_launcher_runs_jobs_in_parallel_with_one_thread_each(tmp_path):
    r = klperbench_cli(
        [
            "-m",
            "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2",
            "buffer=uniform,klper",
            *TINY,
            "train.total_steps=400",
            "train.eval_every=400",
        ],
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    statuses = [json.loads(p.read_text()) for p in tmp_path.glob("outputs/multirun/*/*/status.json")]
    assert len(statuses) == 2
    assert all(s["status"] == "finished" and s["torch_threads"] == 1 for s in statuses)
    # a plain sweep gives the same numbers as the parallel one
    r = klperbench_cli(
        ["-m", "buffer=uniform,klper", *TINY, "train.total_steps=400", "train.eval_every=400", "threads=1", "hydra.sweep.dir=plain"],
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    for name in ("0_td3_uniform", "1_td3_klper"):
        (par,) = tmp_path.glob(f"outputs/multirun/*/{name}*/recording.rrd")
        (seq,) = tmp_path.glob(f"plain/{name}*/recording.rrd")
        np.testing.assert_array_equal(read_recording(par).scalars["loss/critic"][1], read_recording(seq).scalars["loss/critic"][1])


def test_default_experiment_is_td3_klper_on_hopper(compose):
    cfg = compose([])
    assert (cfg.agent.name, cfg.buffer.name, cfg.env.id, cfg.train.total_steps, cfg.seed, cfg.device) == (
        "td3",
        "klper",
        "Hopper-v5",
        1_000_000,
        0,
        "cpu",
    )
    assert (cfg.train.eval_every, cfg.train.eval_episodes, cfg.buffer.capacity) == (5000, 5, 1_000_000)


def test_a_trainer_flushes_subnormal_floats(tmp_path):
    """Subnormals (below 1.2e-38) are flushed to zero once a Trainer is built (train.py: they made the
    update about 25% slower); a fresh process keeps them until then."""
    import subprocess
    import sys

    code = (
        "import sys, torch\n"
        "from klperbench.cli.compose import compose\n"
        "from klperbench.run.train import Trainer\n"
        "before = (torch.tensor([1e-30]) * 1e-10).item()\n"
        "Trainer(compose(sys.argv[2:]), sys.argv[1])\n"
        "print(before, (torch.tensor([1e-30]) * 1e-10).item())\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "run"), *BUDGET], capture_output=True, text=True, check=True)
    before, after = (float(x) for x in out.stdout.split())
    assert before == pytest.approx(1e-40, rel=1e-2) and after == 0.0
