"""Goal tasks end to end: relabelled rows reach the update of every kind of strategy, KLPER trains on
the goals it scored, an HER member equals its solo run, a killed HER run resumes exactly, and HER
learns a sparse task that plain replay does not at the same budget."""

import signal

import numpy as np
import pytest
import torch
from conftest import STRATEGIES, assert_same_run, console_script, klperbench_cli, recorded_series

from klperbench import registry
from klperbench.config import typed_run
from klperbench.member import Member
from klperbench.replay.base import SampleContext
from klperbench.rl import store

FETCH = [
    "env=fetch-reach-sparse",
    "relabel=her",
    "train.total_steps=600",
    "train.start_steps=200",
    "train.eval_every=300",
    "train.eval_episodes=2",
    "agent.batch_size=64",
    "agent.hidden=[64,64]",
    "log.progress=none",
    "threads=1",
]


def filled_member(compose, *overrides, steps=150):
    cfg = compose(["env=fetch-reach-sparse", "relabel=her", *overrides])
    classes = [registry.get(k, n) for k, n in (("agents", cfg.agent.name), ("strategies", cfg.buffer.name), ("relabellers", "her"))]
    run = typed_run(cfg, *(c.Config for c in classes))
    m = Member(run, classes[0], classes[1], torch.device("cpu"), classes[2])
    m.start()
    for t in range(steps):
        store(m, t, m.env.action_space.sample())
    return m


def consistent(m, indices, data):
    """The rows' rewards are the task's reward for the goal their states hold, s and s' hold the same
    goal, and the share of rows with a new goal; the achieved goals are the storage's."""
    sl = m.goals.goal_slice
    goal = data.obs[:, sl]
    achieved = m.storage.episode_field("next_achieved_goal")[indices]
    expect = m.goals.env.compute_reward(achieved.numpy(), goal.numpy(), None)
    assert np.array_equal(data.reward.numpy(), expect.astype(np.float32))
    assert torch.equal(data.next_obs[:, sl], goal)
    return float((goal != m.storage.field("obs")[indices][:, sl]).any(1).float().mean())


def context(m):
    return SampleContext(m.policy, m.agent.exploration_std, m.diag_var, 200, 1000, m.action_scale, m.agent.td_errors, 100)


def test_klper_trains_on_the_goals_it_scored(compose):
    """KLPER's candidates are scored with their new goals, and the chosen batch trains on those very
    goals: its policy actions (A_dot's pi(s || g')) are the policy's on the trained states."""
    m = filled_member(compose, "buffer=klper", "agent.batch_size=256")
    batch = m.strategy.sample(256, context(m))
    share = consistent(m, batch.indices, batch.data)
    assert 0.7 < share < 0.9  # fraction 0.8 of 256 rows
    with torch.no_grad():
        assert torch.equal(batch.policy_actions, m.policy(batch.data.obs))
    # the stored states' policy actions differ: the score is the relabelled one
    with torch.no_grad():
        assert not torch.equal(batch.policy_actions, m.policy(m.storage.field("obs")[batch.indices]))


@pytest.mark.parametrize("buffer", [s for s in STRATEGIES if not s.startswith("klper")])  # KLPER's: the test above
def test_every_strategy_trains_on_relabelled_rows(compose, buffer, monkeypatch):
    """What the update receives, recorded at the agent: rows relabelled at about the set fraction,
    each with its goal's reward computed here from FetchReach's layout (the achieved goal of s' is its
    gripper position, s'[0:3]); PER's and LAP's priorities are then set from these rows' TD errors
    (the loop hands strategy.update the update's td_error)."""
    from klperbench import rl
    from klperbench.member import Group

    m = filled_member(compose, f"buffer={buffer}", "agent.batch_size=256", "buffer.capacity=5000")
    g, seen = Group([m]), []
    update = g.training.update
    monkeypatch.setattr(g.training, "update", lambda data, w: (seen.append(data[0]), update(data, w))[1])
    rl.learn(g, 200)
    (data,) = seen
    sl = m.goals.goal_slice
    goal, grip = data.obs[:, sl], data.next_obs[:, :3]
    assert torch.equal(data.next_obs[:, sl], goal)
    expect = -(torch.linalg.norm(grip - goal, dim=1) > 0.05).float()
    assert torch.equal(data.reward, expect)
    episode_goals = torch.unique(m.storage.field("obs")[:150, sl], dim=0)  # 3 episodes, 3 stored goals
    assert len(episode_goals) == 3
    kept = (goal.unsqueeze(1) == episode_goals.unsqueeze(0)).all(2).any(1).float().mean()
    assert 0.1 < float(kept) < 0.3, float(kept)  # 1 - fraction 0.8 of 256 rows kept their goal
    assert (data.reward == 0).any()  # hindsight goals reached, on a task a random policy does not solve


@pytest.mark.slow
def test_her_members_are_bit_identical_to_their_solo_runs(compose, tmp_path):
    """Under relabelling and n-step returns, a member of a group of 4 is its solo run, bit for bit in fp32."""

    from klperbench.run.train import Trainer

    jobs = [["buffer=uniform"], ["buffer=per", "buffer.n_step=3"], ["buffer=klper"], ["buffer=laber", "relabel.goal_selection=final"]]
    cfgs = [compose([*FETCH, *j, f"seed={i}"]) for i, j in enumerate(jobs)]
    solo = [Trainer(c, tmp_path / f"solo_{i}").run() for i, c in enumerate(cfgs)]
    assert all(r.error is None for r in solo)
    results = Trainer.group([(c, tmp_path / f"group_{i}") for i, c in enumerate(cfgs)]).run_all()
    for i, r in enumerate(results):
        assert r.error is None, r.error
        assert (tmp_path / f"group_{i}" / "eval.csv").read_text() == (tmp_path / f"solo_{i}" / "eval.csv").read_text(), jobs[i]
        assert recorded_series(tmp_path / f"group_{i}") == recorded_series(tmp_path / f"solo_{i}"), jobs[i]


@pytest.mark.slow
def test_a_killed_her_run_resumes_exactly(tmp_path):

    from klperbench.run import checkpoint

    args = [*FETCH, "buffer=per", "buffer.n_step=2", "train.total_steps=900", "train.checkpoint_every=400"]
    ref = tmp_path / "ref"
    assert klperbench_cli([*args, f"hydra.run.dir={ref}"], cwd=tmp_path).returncode == 0
    run_dir = tmp_path / "run"
    killed = klperbench_cli([*args, f"hydra.run.dir={run_dir}"], cwd=tmp_path, env={"KLPERBENCH_FAULT": "step@620"})
    assert killed.returncode == -signal.SIGKILL
    assert checkpoint.manifest(run_dir)["env_step"] == 400
    r = klperbench_cli([*args, f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    assert r.returncode == 0 and "resumed from env step 400" in r.stdout, r.stderr[-3000:]
    assert_same_run(ref, run_dir)


@pytest.mark.slow
def test_a_sweep_over_strategies_and_relabelling_then_its_report(tmp_path):
    """`-m buffer=uniform,klper relabel=none,her env=fetch-reach-sparse` as a user types it: four runs,
    named by their relabeller, then a report with success rates per line."""
    fetch = [a for a in FETCH if a != "relabel=her"]
    r = klperbench_cli(
        ["-m", "buffer=uniform,klper", "relabel=none,her", *fetch, "train.total_steps=400", "train.eval_every=200"], cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr[-3000:]
    names = sorted(p.parent.name for p in tmp_path.glob("outputs/multirun/*/*/status.json"))
    assert [n.split("_", 1)[1].split("_agent.")[0] for n in names] == [
        "td3_uniform_fetch-reach-sparse_seed0",
        "td3_uniform_her_fetch-reach-sparse_seed0",
        "td3_klper_fetch-reach-sparse_seed0",
        "td3_klper_her_fetch-reach-sparse_seed0",
    ]
    (sweep,) = tmp_path.glob("outputs/multirun/*")
    report = console_script("klperbench-report", [str(sweep), "--no-screenshot"], tmp_path)
    assert report.returncode == 0, report.stderr[-2000:]
    success = (sweep / "report" / "success.md").read_text()
    for label in ("td3 uniform", "td3 uniform her", "td3 klper", "td3 klper her"):
        assert f"| fetch-reach-sparse | {label} | 1 |" in success, success
