"""Which jobs train together (launch/grouping.py): groups by task and agent config, processes at once
by cores and threads, groups that would not fit in memory refused, and the note for sweeps that
would leave cores idle."""

import json

import pytest


def test_grouping_by_task_and_agent_config(compose):
    from klperbench.launch.grouping import groups

    jobs = [(compose(["env=pendulum", f"buffer={b}", f"seed={s}"]), f"{b}{s}") for b in ("klper", "per") for s in range(3)]
    jobs += [
        (compose(["env=hopper", "seed=0"]), "hopper"),
        (compose(["env=pendulum", "agent=ddpg", "seed=0"]), "ddpg"),
        (compose(["env=pendulum", "agent.actor_lr=3e-4", "seed=0"]), "lr"),
    ]
    planned = groups(jobs, max_members=4, at_once=1)  # 6 pendulum jobs need 2 groups, dealt 0, 1, 1, 0, 0, 1
    assert [[d for _, d in g] for g in planned] == [["klper0", "per0", "per1"], ["klper1", "klper2", "per2"], ["hopper"], ["ddpg"], ["lr"]]
    automatic = groups(jobs, max_members=None, at_once=2)  # each task's jobs split evenly over 2 processes
    assert [[d for _, d in g] for g in automatic] == [
        ["klper0", "per0", "per1"],
        ["klper1", "klper2", "per2"],
        ["hopper"],
        ["ddpg"],
        ["lr"],
    ]
    assert [[d for _, d in g] for g in groups(jobs, max_members=2, at_once=1)][:3] == [
        ["klper0", "per2"],
        ["klper1", "per1"],
        ["klper2", "per0"],
    ]
    mission = [(compose(["env=walker2d", f"buffer={b}", f"seed={s}"]), f"{b}{s}") for b in ("klper", "per", "uniform") for s in range(5)]
    planned = [[d for _, d in g] for g in groups(mission, None, 2)]
    assert [len(g) for g in planned] == [7, 8]
    assert sorted(d for g in planned for d in g) == sorted(d for _, d in mission)  # every job once
    for strategy in ("klper", "per", "uniform"):  # each strategy's seeds spread over both groups, not one group's
        assert sorted(sum(d.startswith(strategy) for d in g) for g in planned) == [2, 3]
    from klperbench.errors import ConfigError

    with pytest.raises(ConfigError, match="max_members must be >= 1"):
        groups(jobs, 0, 1)


def test_processes_at_once_follow_the_cores_and_threads(compose, monkeypatch):
    from klperbench.launch import grouping

    monkeypatch.setattr(grouping.os, "cpu_count", lambda: 8)
    assert grouping.processes_at_once(None, compose([])) == 8
    assert grouping.processes_at_once(None, compose(["threads=2"])) == 4
    assert grouping.processes_at_once(3, compose([])) == 3


def test_groups_that_would_not_fit_in_memory_are_refused_with_the_size_that_fits(compose, monkeypatch):
    from klperbench.cli import preflight
    from klperbench.errors import ConfigError
    from klperbench.launch.grouping import replay_bytes
    from klperbench.replay.storage import Storage

    def held(storage) -> int:  # every tensor the storage allocates: its rows, their episodes, achieved goals
        return sum(t.numel() * t.element_size() for t in (*storage._host.values(), *storage._episodes.values()))

    # InvertedPendulum-v5's sizes, and FetchReach's (3-d goals): what replay_bytes counts is what Storage holds
    assert replay_bytes(compose(["buffer.capacity=1000", "train.total_steps=5000"]), 4, 1) == held(Storage(1000, 4, 1))
    assert replay_bytes(compose(["buffer.capacity=1000", "train.total_steps=5000"]), 13, 4, 3) == held(Storage(1000, 13, 4, goal_dim=3))
    assert replay_bytes(compose(["buffer.capacity=1000", "train.total_steps=400"]), 4, 1) == 400 * 4 * (2 * 4 + 1 + 2 + 3)

    monkeypatch.setattr(preflight, "available_memory", lambda: 4 * 10**9)
    argv = [
        "-m",
        "hydra/launcher=ensemble",
        "env=inverted_pendulum",
        "buffer=uniform,per",
        "seed=0,1,2,3",
        "train.total_steps=10000000",
        "buffer.capacity=10000000",
        "hydra.launcher.groups_at_once=1",
    ]
    # 8 runs x 1e7 rows x 56 bytes (44 of transition, 12 of episode bookkeeping) = 4.48 GB + one process
    # (0.5 GB) > 90% of 4 GB; (3.6 - 0.52) / 0.56 -> 5 runs fit
    with pytest.raises(
        ConfigError,
        match=r"about 5\.0 GB .* the largest 8 runs x 0\.56 GB on inverted_pendulum.*"
        r"4\.0 GB available; set hydra\.launcher\.max_members=5$",
    ):
        preflight.check_command(argv)
    assert preflight.check_command([*argv, "hydra.launcher.max_members=5"]) == 8
    assert preflight.check_command([*argv, "hydra.launcher.cluster=local"]) == 8  # a cluster's nodes are not this machine


@pytest.mark.parametrize(
    "cores,extra,note",
    [
        (
            2,
            [],
            "the basic launcher trains these 4 jobs one after another with 1 torch thread(s) each, so the sweep "
            "uses 1 of this machine's 2 cores. hydra/launcher=ensemble trains them in batched groups on every core",
        ),
        (4, ["threads=2"], "with 2 torch thread(s) each, so the sweep uses 2 of this machine's 4 cores. "),
        (4, [], "hydra/launcher=joblib hydra.launcher.n_jobs=4 runs 4 jobs at once"),
        (1, [], None),  # one core: nothing idles
        (2, ["threads=2"], None),  # each job takes every core
        (2, ["threads=null"], None),  # torch's default: one thread per core
        (2, ["hydra/launcher=ensemble"], None),
        (2, ["hydra/launcher=joblib"], None),
        (2, ["buffer=uniform", "seed=0"], None),  # one job
        (
            2,
            ["threads=4"],
            "threads=4 is more than this machine's 2 cores: torch's threads would share cores and wait "
            "for each other; threads=2 (or threads=null: one per core) uses every core once",
        ),
        (2, ["buffer=uniform", "seed=0", "threads=3"], "threads=3 is more than this machine's 2 cores"),  # a single run too
        (8, ["threads=4"], "with 4 torch thread(s) each, so the sweep uses 4 of this machine's 8 cores"),
    ],
)
def test_a_sweep_that_would_leave_cores_idle_gets_a_note_naming_the_launchers_that_use_them(
    compose, monkeypatch, capsys, cores, extra, note
):
    from klperbench.cli import preflight

    monkeypatch.setattr(preflight.os, "cpu_count", lambda: cores)
    named = any(e.startswith("hydra/launcher=") for e in extra)  # the basic launcher, asked for, where none is named
    argv = ["-m", "env=inverted_pendulum", "buffer=uniform,per", "seed=0,1", *([] if named else ["hydra/launcher=basic"]), *extra]
    assert preflight.check_command(argv) == (1 if "seed=0" in extra else 4)
    err = capsys.readouterr().err
    if note is None:
        assert err == ""
    else:
        assert err.startswith("klperbench: note: ") and note in err and err.count("\n") == 1, err


def test_a_multirun_as_typed_takes_the_ensemble_launcher_and_gets_no_note(compose, monkeypatch, capsys):
    """Issue 39: the project's config makes the ensemble launcher the default for -m, so the mission
    command as typed groups its jobs over the cores; nothing idles, so nothing is said."""
    from klperbench.cli import preflight

    monkeypatch.setattr(preflight.os, "cpu_count", lambda: 2)
    assert preflight.check_command(["-m", "env=walker2d", "buffer=klper,per,uniform", "seed=range(0,5)"]) == 15
    assert capsys.readouterr().err == ""
    cfg = compose(["buffer=uniform"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith("EnsembleLauncher")
    assert compose(["buffer=uniform", "hydra/launcher=basic"], return_hydra_config=True).hydra.launcher._target_.endswith("BasicLauncher")


@pytest.mark.parametrize(
    "finished, note",
    [
        (0, "trains these 4 jobs one after another"),
        (2, "trains these 2 jobs (the other 2 have finished) one after another"),
        (3, None),  # one job left: nothing idles
    ],
)
def test_the_idle_core_note_counts_only_the_jobs_left_to_train(compose, monkeypatch, capsys, tmp_path, finished, note):
    """A sweep resumed (or run again into its directory) skips its finished runs, so the note counts
    the others. A failed run and a directory without status.json are trained again: they count."""
    from klperbench.cli import preflight

    monkeypatch.setattr(preflight.os, "cpu_count", lambda: 2)
    for i, status in enumerate(["finished"] * finished + ["failed"]):
        (tmp_path / f"{i}_run").mkdir()
        (tmp_path / f"{i}_run" / "status.json").write_text(json.dumps({"status": status}))
    (tmp_path / "9_fresh").mkdir()
    argv = ["-m", "env=inverted_pendulum", "buffer=uniform,per", "seed=0,1", "hydra/launcher=basic", f"hydra.sweep.dir={tmp_path}"]
    assert preflight.check_command(argv) == 4
    err = capsys.readouterr().err
    if note is None:
        assert err == ""
    else:
        assert err.startswith("klperbench: note: the basic launcher " + note), err
