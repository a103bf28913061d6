"""Sum tree, PER sampling distribution, importance weights and beta schedule against their formulas."""

import numpy as np
import pytest
import torch

from klperbench.replay.base import SampleContext
from klperbench.replay.per import PERConfig, PrioritizedReplay, beta_schedule, importance_weights
from klperbench.replay.storage import Storage
from klperbench.replay.sumtree import SumTree


@pytest.mark.parametrize("capacity", [1, 2, 5, 8, 1000, 1 << 12])
def test_sum_tree_totals_after_random_updates(capacity):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    ref = np.zeros(capacity)
    for _ in range(50):
        idx = rng.integers(0, capacity, size=rng.integers(1, 64))
        val = rng.random(idx.size) * 10
        tree.set_many(idx, val)
        # last write wins for repeated indices, as numpy fancy assignment does
        ref[idx] = val
        i = int(rng.integers(capacity))
        v = float(rng.random())
        tree.set_one(i, v)
        ref[i] = v
        assert tree.total == pytest.approx(ref.sum(), rel=1e-12)
        # every internal node equals the sum of its leaves
        leaves = np.zeros(tree.n_leaves)
        leaves[:capacity] = ref
        level = leaves
        node_start = tree.n_leaves
        while node_start >= 1:
            np.testing.assert_allclose(tree.tree[node_start : 2 * node_start], level, rtol=1e-12, atol=1e-12)
            level = level.reshape(-1, 2).sum(1) if level.size > 1 else level
            node_start //= 2


def test_find_matches_cumulative_sum_search():
    rng = np.random.default_rng(1)
    p = rng.random(1000)
    p[rng.integers(0, 1000, 100)] = 0.0
    tree = SumTree(1000)
    tree.set_many(np.arange(1000), p)
    mass = rng.random(5000) * p.sum()
    expected = np.searchsorted(np.cumsum(p), mass, side="right")
    np.testing.assert_array_equal(tree.find(mass), expected)


def test_per_sampling_frequencies_follow_p_alpha():
    """Chi-square goodness of fit of 200k draws against P(i) = p_i^alpha / sum p^alpha (fixed seed)."""
    n, alpha = 50, 0.6
    storage = Storage(64, 1, 1)
    for _ in range(n):
        storage.add([0.0], [0.0], 0.0, [0.0], False)
    per = PrioritizedReplay(PERConfig(alpha=alpha, capacity=64), storage, torch.Generator().manual_seed(0), seed=0)
    for i in range(n):
        per.on_add(i)
    td = torch.linspace(0.01, 5.0, n)
    per.update(torch.arange(n), td)
    p = (td.double().numpy() + per.cfg.eps) ** alpha
    expected = p / p.sum()
    ctx = SampleContext(lambda s: s, torch.ones(1), torch.ones(1), step=0, total_steps=100)
    counts = np.zeros(n)
    for _ in range(800):
        idx = per.sample(256, ctx).indices.numpy()
        counts += np.bincount(idx, minlength=n)
    total = counts.sum()
    chi2 = ((counts - total * expected) ** 2 / (total * expected)).sum()
    # 49 degrees of freedom: the 99.9% quantile is about 85.4
    assert chi2 < 85.4, chi2
    # and a wrong exponent is rejected by the same test
    p_wrong = td.double().numpy() ** 1.0
    e_wrong = p_wrong / p_wrong.sum()
    assert ((counts - total * e_wrong) ** 2 / (total * e_wrong)).sum() > 1000


def test_importance_weights_and_beta_match_formulas():
    probs = np.array([0.1, 0.2, 0.05, 0.65])
    w = importance_weights(probs, n=40, beta=0.7)
    raw = (40 * probs) ** -0.7
    np.testing.assert_allclose(w, raw / raw.max(), rtol=1e-12)
    assert w.max() == 1.0 and np.argmin(w) == 3
    assert beta_schedule(0.4, 0, 1000) == pytest.approx(0.4)
    assert beta_schedule(0.4, 500, 1000) == pytest.approx(0.7)
    assert beta_schedule(0.4, 1000, 1000) == pytest.approx(1.0)
    assert beta_schedule(0.4, 5000, 1000) == pytest.approx(1.0)


def test_batch_weights_use_sampled_probabilities():
    storage = Storage(16, 1, 1)
    for _ in range(10):
        storage.add([0.0], [0.0], 0.0, [0.0], False)
    per = PrioritizedReplay(PERConfig(capacity=16), storage, torch.Generator().manual_seed(0), seed=3)
    for i in range(10):
        per.on_add(i)
    per.update(torch.arange(10), torch.arange(10, dtype=torch.float32))
    ctx = SampleContext(lambda s: s, torch.ones(1), torch.ones(1), step=250, total_steps=1000)
    batch = per.sample(32, ctx)
    beta = 0.4 + 0.6 * 0.25
    prios = (np.arange(10) + per.cfg.eps) ** 0.6
    probs = prios[batch.indices.numpy()] / prios.sum()
    raw = (10 * probs) ** -beta
    np.testing.assert_allclose(batch.weights.numpy(), raw / raw.max(), rtol=1e-5)
    assert batch.info["per/beta"].item() == pytest.approx(beta)


def test_new_transitions_enter_at_running_max_priority():
    storage = Storage(16, 1, 1)
    per = PrioritizedReplay(PERConfig(capacity=16), storage, torch.Generator(), seed=0)
    for i in range(3):
        storage.add([0.0], [0.0], 0.0, [0.0], False)
        per.on_add(i)
    assert per.tree.leaves(np.arange(3)).tolist() == [1.0, 1.0, 1.0]
    per.update(torch.tensor([0, 1]), torch.tensor([4.0, 0.5]))
    storage.add([0.0], [0.0], 0.0, [0.0], False)
    per.on_add(3)
    assert per.max_priority == pytest.approx(4.0 + 1e-6)
    assert per.tree.leaves([3])[0] == pytest.approx((4.0 + 1e-6) ** 0.6)
    assert per.tree.leaves([1])[0] == pytest.approx((0.5 + 1e-6) ** 0.6)


def test_state_dict_restores_the_same_future_samples():
    storage = Storage(32, 1, 1)
    for _ in range(20):
        storage.add([0.0], [0.0], 0.0, [0.0], False)
    per = PrioritizedReplay(PERConfig(capacity=32), storage, torch.Generator(), seed=1)
    for i in range(20):
        per.on_add(i)
    per.update(torch.arange(20), torch.rand(20, generator=torch.Generator().manual_seed(0)))
    state = per.state_dict()
    ctx = SampleContext(lambda s: s, torch.ones(1), torch.ones(1), step=5, total_steps=10)
    first = per.sample(16, ctx).indices
    other = PrioritizedReplay(PERConfig(capacity=32), storage, torch.Generator(), seed=99)
    other.load_state_dict(state)
    assert torch.equal(other.sample(16, ctx).indices, first)


@pytest.mark.parametrize("field,value", [("alpha", -0.1), ("beta0", 1.5), ("eps", 0.0)])
def test_bad_per_parameters(field, value):
    from klperbench.errors import ConfigError

    with pytest.raises(ConfigError, match=f"buffer.{field}"):  # what the preflight and TrainingRun call, once each
        PrioritizedReplay.check_config(PERConfig(**{field: value}))
