"""The goal-selection plugin of docs/goals.md, built from that page verbatim, installed and trained with."""

import json

import pytest
from conftest import ROOT, install_page_plugin, klperbench_cli, page_plugin_files

pytestmark = pytest.mark.xdist_group("goal_plugin")  # one worker: the plugin is installed once

FETCH = [
    "env=fetch-reach-sparse",
    "train.total_steps=400",
    "train.start_steps=200",
    "train.eval_every=400",
    "train.eval_episodes=1",
    "agent.batch_size=32",
    "buffer=uniform",
    "log.progress=none",
]


def page_files() -> dict[str, str]:
    return page_plugin_files(ROOT / "docs" / "goals.md", "my-goals")


def test_the_page_has_the_whole_plugin():
    assert set(page_files()) == {"pyproject.toml", "my_goals/__init__.py"}


@pytest.fixture(scope="module")
def goal_plugin(tmp_path_factory):
    return install_page_plugin(tmp_path_factory, page_files(), "my-goals")


def test_its_goals_come_from_the_horizon(goal_plugin, monkeypatch):
    """Its selection, drawn many times for one row: uniform over the next `horizon` rows of the episode."""
    import numpy as np
    import torch

    monkeypatch.syspath_prepend(goal_plugin["PYTHONPATH"])
    from my_goals import NearFutureConfig, NearFutureRelabeller

    from klperbench.replay.storage import Storage

    s = Storage(32, 1, 1, goal_dim=1)
    for t in range(20):
        s.add([t], [0.0], -1.0, [t + 1], False, t == 19, [float(t)])
    her = NearFutureRelabeller(NearFutureConfig(horizon=3), s, torch.Generator().manual_seed(0))
    _, goals = her.relabel(torch.full((3000,), 5))
    assert set(np.unique(goals.numpy()).tolist()) == {5.0, 6.0, 7.0}
    _, goals = her.relabel(torch.full((300,), 19))  # the episode's last row: its own next state's goal
    assert set(goals[:, 0].tolist()) == {19.0}


@pytest.mark.slow
def test_it_is_listed_and_trains(goal_plugin, tmp_path):
    help_text = klperbench_cli(["--help"], cwd=tmp_path, env=goal_plugin).stdout
    assert "== Relabellers (relabel=NAME, entry-point group klperbench.relabellers) ==" in help_text
    (line,) = [ln for ln in help_text.splitlines() if ln.strip().startswith("near_future ")]
    assert "HER with goals achieved within `horizon` steps after the transition." in line and "my-goals 0.1.0" in line
    r = klperbench_cli([*FETCH, "relabel=near_future", "relabel.horizon=3"], cwd=tmp_path, env=goal_plugin)
    assert r.returncode == 0, r.stderr[-3000:]
    (run,) = tmp_path.glob("outputs/runs/*")
    status = json.loads((run / "status.json").read_text())
    assert status["status"] == "finished" and status["env_step"] == 400
    assert "relabel:\n  name: near_future\n  goal_selection: near\n  fraction: 0.8\n  horizon: 3" in (run / "config.yaml").read_text()


@pytest.mark.parametrize(
    "args,message",
    [
        (["relabel.horizon=0"], "relabel.horizon must be >= 1, got 0"),
        (
            ["relabel.goal_selection=nearr"],
            "relabel.goal_selection='nearr' is not a goal selection; choose one of future, final, episode, near",
        ),
    ],
)
def test_it_refuses_bad_parameters(goal_plugin, tmp_path, args, message):
    r = klperbench_cli([*FETCH, "relabel=near_future", *args], cwd=tmp_path, env=goal_plugin)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1] == f"klperbench: error: {message}", r.stderr
    assert not (tmp_path / "outputs").exists()
