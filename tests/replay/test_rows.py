"""n-step returns and hindsight relabelling over the storage (replay/rows.py, replay/her.py), each
checked against an independent computation over the list of transitions as the env gave them."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from scipy import stats

from klperbench.agents.base import td_target
from klperbench.envs.goals import GoalSpec
from klperbench.errors import ConfigError
from klperbench.replay.her import HERConfig, HindsightRelabeller
from klperbench.replay.rows import ReplayRows
from klperbench.replay.storage import Storage, stack_transitions

GAMMA = 0.9


def episodes_of(lengths_and_ends):
    """Transitions of episodes given as (length, how it ends: 'terminated', 'truncated' or None for
    the one in progress): obs = [t], reward = t + 1 (all distinct), next_obs = [t + 0.5]."""
    out, t = [], 0
    for e, (length, end) in enumerate(lengths_and_ends):
        for j in range(length):
            last = j == length - 1
            out.append(
                dict(
                    t=t,
                    episode=e,
                    reward=float(t + 1),
                    obs=[float(t)],
                    next_obs=[t + 0.5],
                    terminated=last and end == "terminated",
                    truncated=last and end == "truncated",
                )
            )
            t += 1
    return out


def filled(transitions, capacity, goal_dim=0):
    s = Storage(capacity, 1, 1, goal_dim=goal_dim)
    for x in transitions:
        ag = np.full(goal_dim, x["t"], dtype=np.float32) if goal_dim else None
        s.add(x["obs"], [0.0], x["reward"], x["next_obs"], x["terminated"], x["truncated"], ag)
    return s


def hand_n_step(transitions, t, n):
    """The n-step target's parts of transition t from the plain list: sum gamma^j r over the rows of
    its episode that exist, stopping after the episode's last one."""
    total, k = 0.0, 0
    for j in range(n):
        if t + j >= len(transitions) or transitions[t + j]["episode"] != transitions[t]["episode"]:
            break
        x = transitions[t + j]
        total += GAMMA**j * x["reward"]
        k += 1
        if x["terminated"] or x["truncated"]:
            break
    last = transitions[t + k - 1]
    return total, k, last["next_obs"][0], float(last["terminated"])


# episodes: 3 steps terminated, 4 truncated, 2 terminated, and 3 in progress: 12 transitions in a ring
# of 8, so the first 4 are overwritten and the ring wraps inside the truncated episode
EPISODES = [(3, "terminated"), (4, "truncated"), (2, "terminated"), (3, None)]


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_n_step_returns_match_a_hand_computation_across_episode_ends_and_the_wrap(n):
    transitions = episodes_of(EPISODES)
    s = filled(transitions, capacity=8)
    rows = ReplayRows(s, n_step=n, gamma=GAMMA)
    stored = list(range(len(transitions) - 8, len(transitions)))  # the transitions the ring still holds
    idx = torch.tensor([t % 8 for t in stored])
    batch = rows.get(idx)
    for b, t in enumerate(stored):
        total, k, next_obs, term = hand_n_step(transitions, t, n)
        assert batch.reward[b].item() == pytest.approx(total, rel=1e-6), (t, n)
        assert batch.next_obs[b, 0].item() == next_obs and batch.terminated[b].item() == term, (t, n)
        assert (batch.n_steps is None and n == 1) or batch.n_steps[b].item() == k
    assert batch.obs[:, 0].tolist() == [float(t) for t in stored]  # s and a stay the row's own


def test_one_step_rows_are_the_storage_itself():
    s = filled(episodes_of(EPISODES), capacity=8)
    idx = torch.arange(8)
    a, b = ReplayRows(s, n_step=1).get(idx), s.get(idx)
    for f in ("obs", "action", "reward", "next_obs", "terminated"):
        assert torch.equal(getattr(a, f), getattr(b, f))
    assert a.n_steps is None


def test_td_target_bootstraps_with_gamma_to_the_rows_summed():
    r, term, q = torch.tensor([1.0, 2.0, 3.0]), torch.tensor([0.0, 1.0, 0.0]), torch.tensor([10.0, 10.0, 10.0])
    k = torch.tensor([3.0, 2.0, 1.0])
    y = td_target(r, term, q, 0.99, k)
    assert torch.allclose(y, torch.tensor([1.0 + 0.99**3 * 10, 2.0, 3.0 + 0.99 * 10]))
    assert torch.equal(td_target(r, term, q, 0.99, torch.ones(3)), td_target(r, term, q, 0.99))
    # a member without n-step rows stacks beside one with: ones, i.e. gamma^1
    one, three = filled(episodes_of(EPISODES), 8).get(torch.arange(4)), ReplayRows(filled(episodes_of(EPISODES), 8), 3).get(torch.arange(4))
    assert stack_transitions([one, three]).n_steps[0].tolist() == [1.0] * 4


def test_episode_bookkeeping_survives_a_checkpoint():
    s = filled(episodes_of(EPISODES), capacity=8, goal_dim=2)
    t = Storage(8, 1, 1, goal_dim=2)
    t.load_state_dict(s.state_dict())
    for k in ("episode", "step", "episode_end", "next_achieved_goal"):
        assert torch.equal(t.episode_field(k), s.episode_field(k))
    assert (t.episode_count, t.episode_step) == (s.episode_count, s.episode_step) == (3, 3)
    # a checkpoint written before episodes were recorded loads, its episodes unknown
    old = {k: v for k, v in Storage(8, 1, 1).state_dict().items() if k not in ("episodes", "episode_count", "episode_step")}
    Storage(8, 1, 1).load_state_dict(old)


class Reach:
    """A goal task's functions as Fetch has them: -1 unless the achieved goal is within 0.05 of the goal."""

    def compute_reward(self, achieved, desired, info):
        return -(np.linalg.norm(achieved - desired, axis=-1) > 0.05).astype(np.float32)

    def compute_terminated(self, achieved, desired, info):
        return False


def goal_rows(transitions, capacity, selection, fraction=1.0, seed=0):
    s = filled(transitions, capacity, goal_dim=1)
    her = HindsightRelabeller(HERConfig(goal_selection=selection, fraction=fraction), s, torch.Generator().manual_seed(seed))
    return s, her


def drawn_goal_steps(transitions, capacity, selection, t, draws=20_000):
    """The transitions whose achieved goal (= their own t, `filled`) became the goal of transition t."""
    s, her = goal_rows(transitions, capacity, selection)
    mask, goals = her.relabel(torch.full((draws,), t % capacity))
    assert mask.all()
    return goals[:, 0].numpy().astype(int)


@pytest.mark.parametrize("t", [3, 5, 6])  # the episode of steps 3-6 (truncated): its first, a middle and its last row
def test_future_draws_uniformly_from_the_current_to_the_last_step_of_the_episode(t):
    transitions = episodes_of(EPISODES)
    got = drawn_goal_steps(transitions, 16, "future", t)
    support = list(range(t, 7))  # next_achieved_goal of rows t..6 = achieved goals of s_{t+1}..s_T
    assert set(got) == set(support)
    counts = [int((got == j).sum()) for j in support]
    if len(support) > 1:
        assert stats.chisquare(counts).pvalue > 1e-3, counts


def test_final_and_episode_and_the_episode_in_progress():
    transitions = episodes_of(EPISODES)
    assert set(drawn_goal_steps(transitions, 16, "final", 4)) == {6}
    got = drawn_goal_steps(transitions, 16, "episode", 4)
    assert set(got) == {3, 4, 5, 6} and stats.chisquare([int((got == j).sum()) for j in (3, 4, 5, 6)]).pvalue > 1e-3
    # the episode in progress (steps 9-11): goals from the rows stored so far
    assert set(drawn_goal_steps(transitions, 16, "future", 9)) == {9, 10, 11}
    assert set(drawn_goal_steps(transitions, 16, "final", 10)) == {11}


def test_episode_selection_keeps_to_the_rows_the_ring_still_holds():
    transitions = episodes_of(EPISODES)  # capacity 8: steps 0-3 overwritten, so the episode 3-6 has 4-6 left
    got = drawn_goal_steps(transitions, 8, "episode", 5)
    assert set(got) == {4, 5, 6}


def test_the_relabelled_fraction_is_bernoulli():
    s, her = goal_rows(episodes_of(EPISODES), 16, "future", fraction=0.8, seed=3)
    mask, _ = her.relabel(torch.randint(0, 12, (10_000,), generator=torch.Generator().manual_seed(1)))
    assert stats.binomtest(int(mask.sum()), 10_000, 0.8).pvalue > 1e-3


@pytest.mark.parametrize("bad", [dict(goal_selection="past"), dict(fraction=1.5), dict(fraction=-0.1)])
def test_impossible_her_settings_are_refused(bad):
    with pytest.raises(ConfigError, match="future, final, episode|in \\[0, 1\\]"):
        HindsightRelabeller.check_config(HERConfig(**bad))


def relabelling_rows(n_step=1, fraction=1.0):
    """Two Fetch-like episodes: the flat obs [x, g] with x = t and a stored goal g = 100 (never reached),
    the achieved goal of s' = t + 1."""
    s = Storage(16, 2, 1, goal_dim=1)
    for t in range(10):
        s.add([t, 100.0], [0.0], -1.0, [t + 1, 100.0], False, t in (4, 9), [t + 1.0])
    spec = GoalSpec(slice(1, 2), 1, Reach())
    her = HindsightRelabeller(HERConfig(fraction=fraction), s, torch.Generator().manual_seed(0))
    return s, ReplayRows(s, n_step, GAMMA, her, spec)


def test_relabelled_rows_carry_their_goal_and_its_reward():
    s, rows = relabelling_rows()
    idx = torch.arange(10).repeat(50)
    batch = rows.get(idx)
    g = batch.obs[:, 1]
    assert torch.equal(batch.next_obs[:, 1], g)  # s' gets the same goal
    expect = -(torch.abs(s.episode_field("next_achieved_goal")[idx, 0] - g) > 0.05).float()
    assert torch.equal(batch.reward, expect)
    assert (batch.reward == 0).any() and (batch.reward == -1).any()
    # a goal passed in with the states (as KLPER passes the ones it scored) is the one trained on
    given = s.field("obs")[idx].clone()
    given[:, 1] = s.episode_field("next_achieved_goal")[idx, 0]  # each row's own next achieved goal
    again = rows.get(idx, obs=given)
    assert torch.equal(again.reward, torch.zeros(len(idx))) and torch.equal(again.next_obs[:, 1], given[:, 1])


def test_rows_without_a_new_goal_keep_their_stored_reward():
    s, rows = relabelling_rows(fraction=0.0)
    batch = rows.get(torch.arange(10))
    assert torch.equal(batch.reward, s.get(torch.arange(10)).reward) and torch.equal(batch.obs, s.get(torch.arange(10)).obs)


def test_relabelled_n_step_rewards_are_recomputed_for_every_row_of_the_window():
    s, rows = relabelling_rows(n_step=3)
    idx = torch.tensor([0, 3, 4, 7] * 200)
    batch = rows.get(idx)
    ag = s.episode_field("next_achieved_goal")[:, 0]
    for b, i in enumerate(idx.tolist()):
        g = batch.obs[b, 1].item()
        end = 4 if i <= 4 else 9
        k = min(3, end - i + 1)
        total = sum(GAMMA**j * (0.0 if abs(ag[i + j].item() - g) <= 0.05 else -1.0) for j in range(k))
        assert batch.reward[b].item() == pytest.approx(total, rel=1e-6) and batch.n_steps[b].item() == k


class Terminating(Reach):
    """A goal task that ends its episode when the goal is reached (a maze with continuing_task=False),
    whose compute_terminated is not vectorised."""

    def compute_terminated(self, achieved, desired, info):
        return bool(np.linalg.norm(achieved - desired) <= 0.05)


def test_a_relabelled_goal_reached_terminates_the_row_and_ends_the_n_step_window():
    s = Storage(16, 2, 1, goal_dim=1)
    for t in range(6):
        s.add([t, 100.0], [0.0], -1.0, [t + 1, 100.0], False, t == 5, [t + 1.0])
    rows = ReplayRows(
        s, 4, GAMMA, HindsightRelabeller(HERConfig(goal_selection="final"), s, torch.Generator()), GoalSpec(slice(1, 2), 1, Terminating())
    )
    given = s.field("obs")[:3].clone()
    given[:, 1] = 2.0  # the goal s_2 achieved, reached at row 1
    batch = rows.get(torch.arange(3), obs=given)
    assert batch.terminated.tolist() == [1.0, 1.0, 0.0]
    assert batch.n_steps.tolist() == [2.0, 1.0, 4.0]
    assert batch.reward[0].item() == pytest.approx(-1.0 + GAMMA * 0.0)


def test_goal_spec_rewards_reject_a_reward_of_the_wrong_shape():
    bad = SimpleNamespace(compute_reward=lambda a, d, i: 0.0)
    with pytest.raises(ValueError, match="compute_reward gave shape"):
        GoalSpec(slice(0, 1), 1, bad).rewards(np.zeros((3, 1)), np.zeros((3, 1)))


def test_a_strategy_that_hands_back_stored_goals_is_told_once(caplog):
    s, rows = relabelling_rows()
    idx = torch.arange(10).repeat(4)
    with caplog.at_level("WARNING", logger="klperbench.replay"):
        rows.get(idx, obs=s.field("obs")[idx])  # states read from field("obs"): the stored goals
        rows.get(idx, obs=s.field("obs")[idx])
        rows.get(idx)  # relabelled: nothing to say
    (record,) = caplog.records
    assert "storage.states(indices) gives them relabelled" in record.getMessage()
