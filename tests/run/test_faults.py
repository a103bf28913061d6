"""Faults a researcher meets in a long sweep, each kept to the run it hits: a member of an ensemble
group that cannot be built or that fails while training fails alone, and the group trains on as if it
had never been there; a full disk stops a run with one line, its checkpoint and results intact, and
the run resumes exactly once there is space; a plugin's exception during a solo run is one line, its
traceback in the run's log."""

import json
import shutil
from pathlib import Path

import pytest
from conftest import TINY, klperbench_cli

PLUGIN = Path(__file__).parent / "plugins" / "faulty_plugin.py"
# one worker for the module: its solo and uninterrupted runs (module fixtures) are made once, not once per worker
pytestmark = pytest.mark.xdist_group("faults")

BASE = [*TINY, "threads=1", "train.checkpoint_every=200"]  # fp32 at one thread: a member equals its solo run bit for bit


@pytest.fixture
def faulty_site(tmp_path):
    """A distribution 'faulty-plugin 0.1' with the strategy `faulty` (tests/run/plugins/faulty_plugin.py)."""
    site = tmp_path / "site"
    dist = site / "faulty_plugin-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: faulty-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[klperbench.strategies]\nfaulty = faulty_plugin:Faulty\n")
    shutil.copy(PLUGIN, site / PLUGIN.name)
    return {"PYTHONPATH": str(site)}


def status(run_dir: Path) -> dict:
    return json.loads((run_dir / "status.json").read_text())


def by_seed(sweep: Path) -> dict[int, Path]:
    return {int(d.name.split("_seed")[1].split("_")[0]): d for d in sweep.iterdir() if (d / ".hydra").is_dir()}


@pytest.mark.minutes
@pytest.mark.slow
def test_bad_members_fail_alone_under_the_ensemble_launcher_in_groups_of_1_2_and_8(faulty_site, tmp_path):
    """Seed 1's strategy cannot be built, seed 2's raises at step 400. In groups of 1, 2 and 8 each
    fails alone, with its error in status.json and one line on stderr; every other run finishes with
    the eval.csv it has in the groups of 1 (its solo run), byte for byte."""
    faults = ["buffer=faulty", "buffer.build_fails_for=1", "buffer.fails_at=400", "buffer.fails_for=2"]
    evals = {}
    for size, seeds in ((1, "0-3"), (2, "0-3"), (8, "0-7")):
        sweep = tmp_path / f"groups_of_{size}"
        args = ["-m", *BASE, *faults, f"seed={seeds}", f"hydra.launcher.max_members={size}", f"hydra.sweep.dir={sweep}"]
        p = klperbench_cli(args, tmp_path, env=faulty_site)
        assert p.returncode == 1, p.stderr[-3000:]
        assert "Traceback" not in p.stderr, p.stderr[-3000:]
        runs = by_seed(sweep)
        assert status(runs[1])["status"] == "failed" and "RuntimeError: faulty plugin: cannot build seed 1" in status(runs[1])["error"]
        assert status(runs[2])["status"] == "failed" and status(runs[2])["env_step"] == 400
        assert "RuntimeError: faulty plugin: bug at step 400" in status(runs[2])["error"]
        for seed in (1, 2):
            lines = [line for line in p.stderr.splitlines() if line.startswith("klperbench: error:") and runs[seed].name in line]
            assert len(lines) == 1, (size, seed, p.stderr[-3000:])
            assert "Traceback" in (runs[seed] / "klperbench.log").read_text()  # the traceback is in the run's log
        good = [s for s in runs if s not in (1, 2)]
        assert all(status(runs[s])["status"] == "finished" for s in good), size
        evals[size] = {s: (runs[s] / "eval.csv").read_text() for s in good}
        assert f"{len(good)} of {len(runs)} jobs finished, 2 did not" in p.stderr
    for size in (2, 8):
        for seed in (0, 3):
            assert evals[size][seed] == evals[1][seed], (size, seed)
    assert len(set(evals[8].values())) == len(evals[8])  # the seeds did differ


@pytest.fixture(scope="module")
def solo(tmp_path_factory):
    """Seeds 0-7 trained alone: in fp32 at one thread a member's eval.csv is its solo run's, byte for byte."""
    from klperbench.cli.compose import compose
    from klperbench.run.train import Trainer

    where = tmp_path_factory.mktemp("solo")
    return {s: (Trainer(compose([*BASE, f"seed={s}"]), where / f"s{s}").run().run_dir / "eval.csv").read_text() for s in range(8)}


def _broken_plugin(cfg):
    cfg.buffer.name = "no_such_strategy"


def _bad_config(cfg):
    cfg.agent.gamma = 1.5


def _storage_too_large(cfg):
    cfg.buffer.capacity = 10**14  # rows of ~40 bytes: more memory than any machine has


@pytest.mark.slow
@pytest.mark.parametrize("size", [2, 8])
@pytest.mark.parametrize(
    ("break_member", "error"),
    [
        (_broken_plugin, "PluginError: unknown buffer 'no_such_strategy'"),
        (_bad_config, "agent.gamma"),
        (_storage_too_large, "RuntimeError"),
    ],
    ids=["broken plugin", "bad config", "storage out of memory"],
)
def test_a_member_that_cannot_be_built_fails_alone_and_the_group_is_as_without_it(compose, tmp_path, solo, break_member, error, size):
    """The job configs a group's child reads (.job-config.yaml) may hold what the preflight did not
    see (a plugin broken since, a hand-edited config, a storage that does not fit): in a group of 2 or
    8, that member (seed 1) fails alone and every other member trains its solo run, byte for byte."""
    from omegaconf import open_dict

    from klperbench.run.train import Trainer

    cfgs = [compose([*BASE, f"seed={s}"]) for s in range(size)]
    with open_dict(cfgs[1]):
        break_member(cfgs[1])
    results = Trainer.group([(c, tmp_path / f"m{s}") for s, c in enumerate(cfgs)]).run_all()
    assert results[1].error is not None and all(r.error is None for k, r in enumerate(results) if k != 1)
    assert status(tmp_path / "m1")["status"] == "failed" and error in status(tmp_path / "m1")["error"], status(tmp_path / "m1")
    for s in (k for k in range(size) if k != 1):
        assert (tmp_path / f"m{s}" / "eval.csv").read_text() == solo[s], (size, s)


def test_a_plugin_error_during_a_solo_run_is_one_line(faulty_site, tmp_path):
    run_dir = tmp_path / "run"
    p = klperbench_cli([*BASE, "buffer=faulty", "buffer.fails_at=300", f"hydra.run.dir={run_dir}"], tmp_path, env=faulty_site)
    assert p.returncode == 1
    lines = p.stderr.strip().splitlines()
    assert "Traceback" not in p.stderr and lines[-1].startswith(
        "klperbench: error: td3/faulty/inverted_pendulum/seed0 stopped at env step 300: RuntimeError: faulty plugin: bug at step 300, "
        "raised in sample ("
    ), p.stderr[-3000:]
    assert "buffer faulty from faulty-plugin 0.1" in lines[-1] and f"the traceback is in {run_dir / 'klperbench.log'}" in lines[-1]
    assert 'raise RuntimeError(f"faulty plugin: bug at step {ctx.step}")' in (run_dir / "klperbench.log").read_text()
    assert status(run_dir)["status"] == "failed"


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    from klperbench.cli.compose import compose
    from klperbench.run.train import Trainer

    run_dir = tmp_path_factory.mktemp("whole") / "run"
    Trainer(compose(BASE), run_dir).run()
    return run_dir


@pytest.mark.parametrize("where", ["eval@300", "checkpoint@400", "recording@500"])
def test_a_full_disk_stops_the_run_with_its_results_intact_and_it_resumes_exactly(compose, tmp_path, monkeypatch, uninterrupted, where):
    """ENOSPC injected as eval.csv's row of step 300, the checkpoint of step 400 or the recording's
    flush at step 500 is written: DiskFullError names the file and the checkpoint to resume from; the
    checkpoint at 200 (or 400) is whole, eval.csv holds whole rows only, no temporary file is left; run
    again, the run finishes with the eval.csv and recording of a run that never stopped."""
    from klperbench.errors import DiskFullError
    from klperbench.recording.read import read_recording
    from klperbench.recording.table import read_eval_table
    from klperbench.run import checkpoint
    from klperbench.run.train import Trainer

    run_dir = tmp_path / "run"
    monkeypatch.setenv("KLPERBENCH_FAULT", f"enospc:{where}")
    with pytest.raises(DiskFullError) as stopped:
        Trainer(compose(BASE), run_dir).run()
    step = int(where.split("@")[1])
    newest = 400 if step == 500 else 200
    assert f"after env step {step}" in str(stopped.value) and f"its newest checkpoint is at env step {newest}" in str(stopped.value)
    assert status(run_dir)["status"] == "failed" and "no space left" in status(run_dir)["error"]
    state, info = checkpoint.load(run_dir)  # checks its sha256
    assert info["env_step"] == newest == state["env_step"]
    assert not list(run_dir.rglob("*.tmp"))
    rows = read_eval_table(run_dir / "eval.csv")  # whole rows: a torn one would not parse
    assert [r["env_step"] for r in rows] == [0, 300][: 1 + (step > 300)]
    Trainer(compose(BASE), run_dir).run()  # the same command again, the disk freed
    assert (run_dir / "eval.csv").read_text() == (uninterrupted / "eval.csv").read_text()
    resumed, whole = read_recording(run_dir / "recording.rrd").scalars, read_recording(uninterrupted / "recording.rrd").scalars
    for name, (steps, values) in whole.items():
        if not name.startswith("perf/"):
            assert list(resumed[name][0]) == list(steps) and list(resumed[name][1]) == list(values), name


def test_a_full_disk_is_one_line_and_exit_74_on_the_command_line(tmp_path):
    """In the run directory klperbench names (it holds `=` and `,`), and resumed with the command the line gives."""
    p = klperbench_cli(BASE, tmp_path, env={"KLPERBENCH_FAULT": "enospc:eval@300"})
    (run_dir,) = (tmp_path / "outputs" / "runs").iterdir()
    assert "=" in run_dir.name and "," in run_dir.name
    assert p.returncode == 74 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1] == (
        f"klperbench: error: no space left on the disk while writing {run_dir / 'eval.csv'} after env step 300: the run stopped; "
        "its newest checkpoint is at env step 200, and the results written before it are intact; free some space, then run the "
        f"same command again or: klperbench resume={run_dir}"
    )
    p = klperbench_cli([f"resume={run_dir}"], tmp_path)
    assert p.returncode == 0 and "resumed from env step 200" in p.stdout, p.stderr[-2000:]


@pytest.mark.skipif(shutil.which("srun") is not None, reason="this machine has SLURM")
@pytest.mark.parametrize("launcher", ["slurm", "submitit_slurm"])
def test_a_slurm_launcher_without_slurm_is_one_line_and_writes_nothing(tmp_path, launcher):
    p = klperbench_cli(["-m", f"hydra/launcher={launcher}", "seed=0,1", *TINY], tmp_path)
    assert p.returncode == 2 and not (tmp_path / "outputs").exists()
    assert p.stderr.strip().splitlines() == [
        "klperbench: error: a SLURM launcher (hydra/launcher=slurm or submitit_slurm) submits the jobs to SLURM, and this machine "
        "has no srun: submit from a node of the cluster (its login node), or leave hydra/launcher out to train the sweep here"
    ]


@pytest.mark.parametrize("sweep", [False, True])
def test_a_storage_no_machine_could_allocate_is_refused_up_front(tmp_path, sweep):
    args = [*TINY, "buffer.capacity=10000000000", *(["-m", "seed=0,1"] if sweep else [])]
    p = klperbench_cli(args, tmp_path)
    assert p.returncode == 2 and not (tmp_path / "outputs").exists()
    (line,) = p.stderr.strip().splitlines()
    assert "buffer.capacity=10000000000 needs at least 320 GB for its storage, more than this machine's" in line
    assert line.startswith("klperbench: error: sweep job 0 (seed=0): " if sweep else "klperbench: error: buffer.capacity=")
