"""Time told before and while a command trains: the work and its estimate from this machine's measured
rates (cli/estimate.py, run/rates.py), a progress line every log.progress_every_s whatever the flush
cadence, the sweep's own line (launch/clock.py), and a bar that ends where its run stopped."""

import json
import re
import time

import pytest
from conftest import TINY, klperbench_cli


@pytest.fixture
def rates_file(tmp_path, monkeypatch):
    path = tmp_path / "rates.json"
    monkeypatch.setenv("KLPERBENCH_RATES", str(path))
    return path


def test_rates_fold_and_scale_to_other_group_sizes(rates_file):
    from klperbench.run import rates

    key = "CPU|cpu|hopper|td3|klper|none|fp32|threads=1|members=2"
    rates.record(key, 100.0)
    rates.record(key, 200.0)  # the newest weighs half
    known = rates.read()
    assert known[key]["steps_per_second"] == 150.0 and known[key]["runs"] == 2
    assert rates.member_seconds(key, known) == 1 / (2 * 150.0)  # a member's step in a group of 2
    solo = key.replace("members=2", "members=1")
    assert rates.member_seconds(solo, known) == 1 / (2 * 150.0)  # the nearest size measured, per member
    assert rates.member_seconds(key.replace("klper", "per"), known) is None
    rates_file.write_text("{not json")
    assert rates.read() == {}  # a damaged cache is an empty one


def test_the_rate_is_measured_over_learning_steps_only(rates_file):
    """A run of 100 warm-up steps (random actions, fast) from t=0, learning from t=40: the first minute's
    rate is (400 - 100) / (101 - 40) steps/s, recorded at its first tick past t=100, none before; at the
    end, the rate over every learning step folds in. A run resumed past its warm-up measures from its
    start; one that ends in it records nothing."""
    from klperbench.run import rates

    m = rates.Measured("k", 0.0, 0, learns_from=100)
    m.tick(70.0, 60)  # a minute of warm-up: not a learning rate
    m.learning_began(40.0, 100)
    m.tick(90.0, 200)  # 50 s of learning: too early
    assert rates.read() == {}
    m.tick(101.0, 400)
    assert rates.read()["k"]["steps_per_second"] == 300 / 61
    m.finish(161.0, 1000)
    assert rates.read()["k"]["steps_per_second"] == 0.5 * (300 / 61 + 900 / 121) and rates.read()["k"]["runs"] == 2
    resumed = rates.Measured("r", 10.0, 500, learns_from=100)
    resumed.finish(20.0, 1500)
    assert rates.read()["r"]["steps_per_second"] == 100.0
    rates.Measured("w", 0.0, 0, learns_from=100).finish(5.0, 100)  # it never learned: nothing to say
    assert "w" not in rates.read()


def test_the_estimate_follows_the_launcher(compose, rates_file):
    """Four 600-step jobs measured at 50 loop steps/s in groups of 2: as two groups of two at once, 600 x
    2 x 1/(2 x 50) = 12 s; one after another under the basic launcher, 4 x 600 / 50 = 48 s (the solo
    rate scaled from the group's: 100 member-steps/s); joblib with 2 workers, 24 s."""
    from omegaconf import OmegaConf

    from klperbench.cli.estimate import estimate, makespan
    from klperbench.run import rates

    cfgs = [compose([*TINY, f"seed={s}", f"buffer={b}"]) for s in (0, 1) for b in ("klper", "uniform")]
    for c in cfgs:
        rates.record(rates.kind(c, 2), 50.0)
    ensemble = OmegaConf.create({"_target_": "x.EnsembleLauncher", "max_members": 2, "groups_at_once": 2, "cluster": None})
    seconds, said = estimate(cfgs, [600] * 4, ensemble)
    assert seconds == pytest.approx(12.0) and said.startswith("estimate: about 12 s on this machine")
    basic = OmegaConf.create({"_target_": "hydra._internal.core_plugins.basic_launcher.BasicLauncher"})
    assert estimate(cfgs, [600] * 4, basic)[0] == pytest.approx(4 * 600 / 100)
    joblib = OmegaConf.create({"_target_": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher", "n_jobs": 2})
    assert estimate(cfgs, [600] * 4, joblib)[0] == pytest.approx(2 * 600 / 100)
    seconds, said = estimate([compose([*TINY, "buffer=per"])], [600], basic)
    assert seconds is None and "no run of the kind td3 per on inverted_pendulum has been measured on this machine" in said
    assert makespan([5, 1, 1, 1], 2) == 5 and makespan([1, 1, 1], 1) == 3


def test_a_command_says_its_work_before_it_trains(tmp_path, rates_file):
    from klperbench.cli.compose import compose
    from klperbench.run import rates

    rates.record(rates.kind(compose(TINY), 1), 60.0)
    p = klperbench_cli([*TINY, f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, env={"KLPERBENCH_RATES": str(rates_file)})
    assert p.returncode == 0, p.stderr[-2000:]
    work = [line for line in p.stderr.splitlines() if line.startswith("klperbench: work:")]
    assert work == [
        "klperbench: work: 1 run x 600 env steps; estimate: about 10 s on this machine, from the rates measured here "
        "(td3 klper on inverted_pendulum: 60 steps/s); the progress lines refine it"
    ]
    assert rates.read()[rates.kind(compose(TINY), 1)]["runs"] == 2  # the run recorded its own rate
    p = klperbench_cli(["-m", *TINY, "seed=0,1", "buffer=per", f"hydra.sweep.dir={tmp_path / 'sweep'}", "--cfg", "job"], tmp_path)
    assert "klperbench: work:" not in p.stderr  # nothing trains


def test_progress_lines_come_on_time_not_on_the_flush(tmp_path):
    """log.flush_every beyond the run's budget: the lines still come every log.progress_every_s, with
    the time left; the sweep's own line says the sweep's steps, rate and time left."""
    p = klperbench_cli(
        [
            "-m",
            *[a for a in TINY if not a.startswith(("log.progress=", "log.flush_every=", "train.total_steps="))],
            "train.total_steps=1500",
            "log.flush_every=100000",
            "log.progress=lines",
            "log.progress_every_s=0.25",
            "seed=0,1",
            f"hydra.sweep.dir={tmp_path / 'sweep'}",
        ],
        tmp_path,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    said = p.stdout + p.stderr
    lines = re.findall(r"seed0: step (\d+)/1500, \d+ steps/s(?: \(its group of 2: \d+ env steps/s\))?, ([^,]+) left", said)
    assert len(lines) >= 2 and int(lines[0][0]) < 1500, said[-3000:]  # before the end, not only at it
    assert re.search(r"sweep: [\d,]+ of 3,000 env steps \(\d+%\), \d+ env steps/s, (about .* left|the time left follows)", said), said[
        -3000:
    ]


def test_the_sweep_line_adds_up_the_runs_status(tmp_path, monkeypatch):
    from klperbench.launch.clock import PLAN_VARIABLE, SweepClock

    started = time.time() - 100
    monkeypatch.setenv(PLAN_VARIABLE, json.dumps({"steps": 4000, "estimate_s": 300.0, "started": started}))
    for name, step, resumed in (("0_a", 1000, None), ("1_b", 700, 200)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "status.json").write_text(json.dumps({"status": "running", "env_step": step, "resumed_from": resumed}))
    line = SweepClock(tmp_path).line()
    rate = 1500 / (time.time() - started)
    assert line.startswith("sweep: 1,500 of 4,000 env steps (38%), ")  # 1000 + (700 - 200)
    assert f"{rate:.0f} env steps/s" in line and line.endswith("left (estimated before it began: 5 min)")


def test_a_bar_ends_where_its_run_stopped():
    from klperbench.recording.progress import Progress

    bar = Progress(6000, "bar", 30.0, "run")
    bar.update(3000, 100.0)
    bar.close(3540)
    assert bar._bar.n == 3540
