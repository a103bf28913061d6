"""KLPER candidate selection (Algorithm 1) and its variants."""

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from klperbench.errors import ConfigError
from klperbench.replay.base import SampleContext
from klperbench.replay.klper import KLPER, KLPERConfig, KLPERMax, KLPERRandom, KLPERTrueNoise, KLPERYoungest, select_candidate
from klperbench.replay.storage import Storage
from klperbench.replay.uniform import Uniform
from klperbench.rl import diagnostics_of

OBS_DIM, ACT_DIM = 4, 2


def numpy_kl(a_dot, var):
    """Independent Eq. 14: KL(N(mu, S) || N(0, diag(var))) with numpy."""
    mu = a_dot.mean(0)
    cov = np.cov(a_dot, rowvar=False, ddof=1).reshape(ACT_DIM, ACT_DIM)
    return 0.5 * (np.trace(cov / var) + (mu**2 / var).sum() - ACT_DIM + np.log(var).sum() - np.linalg.slogdet(cov)[1])


def make_storage(n=500, seed=0):
    rng = np.random.default_rng(seed)
    s = Storage(1000, OBS_DIM, ACT_DIM)
    for i in range(n):
        # actions drift away from the policy (which returns 0) with the row index
        s.add(rng.normal(size=OBS_DIM), rng.normal(scale=0.05 + i / n, size=ACT_DIM), 0.0, rng.normal(size=OBS_DIM), False)
    return s


def cfg(n, sigma=0.2, cls=KLPER):
    return OmegaConf.structured(cls.Config(n_candidates=n, sigma=sigma, capacity=1000))


def ctx(policy=lambda s: torch.zeros(s.shape[0], ACT_DIM)):
    return SampleContext(policy, torch.full((ACT_DIM,), 0.1), torch.full((ACT_DIM,), 0.2, dtype=torch.float64), step=0, total_steps=10)


def test_selects_the_argmin_of_independently_computed_scores():
    storage = make_storage()
    strategy = KLPER(cfg(8), storage, torch.Generator().manual_seed(7), seed=0)
    replay = torch.Generator().manual_seed(7)
    actions = storage.field("action").numpy()
    for _ in range(20):
        batch = strategy.sample(32, ctx())
        candidates = torch.randint(0, len(storage), (8 * 32,), generator=replay).view(8, 32).numpy()
        scores = np.array([numpy_kl(0 - actions[c], np.full(ACT_DIM, 0.2)) for c in candidates])
        best = int(np.argmin(scores))
        assert batch.indices.tolist() == candidates[best].tolist()
        np.testing.assert_allclose(batch.info["klper/candidate_kl"].numpy(), scores, rtol=1e-4)
        assert batch.info["klper/selected_kl"].item() == pytest.approx(scores.min(), rel=1e-4)


def test_uses_the_current_actor_on_stored_states():
    storage = make_storage()
    policy = lambda s: s[:, :ACT_DIM] * 0.5  # noqa: E731
    strategy = KLPER(cfg(4), storage, torch.Generator().manual_seed(1), seed=0)
    batch = strategy.sample(16, ctx(policy))
    s, a = storage.field("obs")[batch.indices], storage.field("action")[batch.indices]
    expected = numpy_kl((policy(s) - a).numpy().astype(np.float64), np.full(ACT_DIM, 0.2))
    assert batch.info["klper/selected_kl"].item() == pytest.approx(expected, rel=1e-4)


def test_the_kept_policy_actions_are_the_chosen_candidates_alone():
    """The loop keeps each update's policy actions until the next flush (up to 256 updates): they must
    hold the trained batch's b x l values, not the N x b x l of all candidates under a view."""
    storage = make_storage()
    policy = lambda s: s[:, :ACT_DIM] * 0.5  # noqa: E731
    batch = KLPER(cfg(8), storage, torch.Generator().manual_seed(3), seed=0).sample(16, ctx(policy))
    s = storage.field("obs")[batch.indices]
    torch.testing.assert_close(batch.policy_actions, policy(s), rtol=0, atol=0)
    assert batch.policy_actions._base is None
    assert batch.policy_actions.untyped_storage().nbytes() == 16 * ACT_DIM * batch.policy_actions.element_size()


def test_select_candidate_rules_on_constructed_scores():
    scores = torch.tensor([3.0, 0.5, 9.0, 1.0])
    g = torch.Generator().manual_seed(0)
    assert select_candidate(scores, "min", g).item() == 1
    assert select_candidate(scores, "max", g).item() == 2
    picks = np.bincount([select_candidate(scores, "random", g).item() for _ in range(4000)], minlength=4)
    assert picks.min() > 900 and picks.max() < 1100  # uniform over the 4 candidates


def test_n_equal_one_trains_on_the_uniform_batches():
    storage = make_storage()
    uniform = Uniform(OmegaConf.structured(KLPERConfig(name="uniform")), storage, torch.Generator().manual_seed(42), seed=0)
    variants = [
        cls(cfg(1, cls=cls), storage, torch.Generator().manual_seed(42), seed=0)
        for cls in (KLPER, KLPERMax, KLPERRandom, KLPERTrueNoise, KLPERYoungest)
    ]
    for _ in range(25):
        expected = uniform.sample(64, ctx()).indices
        for v in variants:
            assert torch.equal(v.sample(64, ctx()).indices, expected), type(v).__name__


def test_max_trains_on_the_largest_kl_and_random_on_any():
    storage = make_storage()
    mx = KLPERMax(cfg(8, cls=KLPERMax), storage, torch.Generator().manual_seed(3), seed=0)
    mn = KLPER(cfg(8), storage, torch.Generator().manual_seed(3), seed=0)
    b_max, b_min = mx.sample(32, ctx()), mn.sample(32, ctx())
    assert torch.equal(b_max.info["klper/candidate_kl"], b_min.info["klper/candidate_kl"])
    assert b_max.info["klper/selected_kl"] == b_max.info["klper/candidate_kl"].max()
    assert b_min.info["klper/selected_kl"] == b_min.info["klper/candidate_kl"].min()


def test_youngest_trains_on_the_candidate_of_the_newest_rows_by_the_env_steps_they_were_stored_at():
    """A 100-row ring written one row per env step, sampled at steps 80, 129 and 175 (before, after one
    and after two wraps): klper_youngest trains on the candidate with the smallest mean of (step - the
    step each row was stored at), scores every candidate as KLPER does, and draws the same candidates."""
    storage, stored_at = Storage(100, OBS_DIM, ACT_DIM), np.zeros(100, dtype=np.int64)
    rng = np.random.default_rng(5)
    youngest = KLPERYoungest(cfg(8, cls=KLPERYoungest), storage, torch.Generator().manual_seed(3), seed=0)
    klper = KLPER(cfg(8), storage, torch.Generator().manual_seed(3), seed=0)
    draw = torch.Generator().manual_seed(3)
    picked_other = 0
    for step in range(176):
        stored_at[storage.add(rng.normal(size=OBS_DIM), rng.normal(size=ACT_DIM), 0.0, rng.normal(size=OBS_DIM), False)] = step
        if step not in (80, 129, 175):
            continue
        b, k = youngest.sample(16, ctx()), klper.sample(16, ctx())
        rows = torch.randint(0, len(storage), (8 * 16,), generator=draw).view(8, 16).numpy()
        ages = (step - stored_at[rows]).mean(1)
        assert b.indices.tolist() == rows[int(np.argmin(ages))].tolist(), step
        assert torch.equal(b.info["klper/candidate_kl"], k.info["klper/candidate_kl"])
        picked_other += not torch.equal(b.indices, k.indices)
    assert picked_other > 0  # the age rule and the KL rule are not the same rule here
    assert cfg(4, cls=KLPERYoungest).select == "youngest"


def test_true_noise_reference_is_the_exploration_variance():
    storage = make_storage()
    s = KLPERTrueNoise(cfg(2, cls=KLPERTrueNoise), storage, torch.Generator().manual_seed(0), seed=0)
    c = SampleContext(
        lambda x: torch.zeros(x.shape[0], ACT_DIM), torch.tensor([0.1, 0.3]), torch.full((ACT_DIM,), 0.2, dtype=torch.float64), 0, 1
    )
    torch.testing.assert_close(s.reference_variance(c), torch.tensor([0.01, 0.09], dtype=torch.float64))
    batch = s.sample(32, c)
    a = storage.field("action")[batch.indices].numpy().astype(np.float64)
    # its own scores use diag(0.01, 0.09); the logged trained-batch KL uses the diagnostic 0.2 I
    assert batch.info["klper/selected_kl"].item() == pytest.approx(numpy_kl(-a, np.array([0.01, 0.09])), rel=1e-4)
    a_dot = batch.policy_actions - storage.field("action")[batch.indices]
    kl = diagnostics_of([(a_dot, c.exploration_std)], c.diagnostic_var)["kl/trained_batch"]
    assert kl.item() == pytest.approx(numpy_kl(-a, np.full(ACT_DIM, 0.2)), rel=1e-4)


def test_klper_prefers_on_policy_batches_over_uniform():
    """Rows with small |A_dot| are oversampled by KLPER relative to uniform."""
    storage = make_storage()
    strategy = KLPER(cfg(8), storage, torch.Generator().manual_seed(0), seed=0)
    uniform = KLPERRandom(cfg(8, cls=KLPERRandom), storage, torch.Generator().manual_seed(0), seed=0)
    idx = torch.cat([strategy.sample(64, ctx()).indices for _ in range(200)]).numpy()
    idx_u = torch.cat([uniform.sample(64, ctx()).indices for _ in range(200)]).numpy()
    centre = (len(storage) - 1) / 2  # uniform's expected index; the std of a mean of 12,800 is ~1.3
    assert abs(idx_u.mean() - centre) < 5
    assert idx.mean() < centre - 5


def test_clipped_actions_give_finite_scores():
    s = Storage(100, OBS_DIM, 1)
    for _ in range(100):
        s.add(np.zeros(OBS_DIM), [1.0], 0.0, np.zeros(OBS_DIM), False)  # every action at the bound
    strategy = KLPER(OmegaConf.structured(KLPERConfig(n_candidates=4, sigma=0.1)), s, torch.Generator(), seed=0)
    c = SampleContext(lambda x: torch.ones(x.shape[0], 1), torch.full((1,), 0.1), torch.full((1,), 0.1, dtype=torch.float64), 0, 1)
    batch = strategy.sample(8, c)
    assert torch.isfinite(batch.info["klper/candidate_kl"]).all()


@pytest.mark.parametrize("n,sigma,match", [(0, 0.2, "n_candidates"), (-3, 0.2, "n_candidates"), (4, 0.0, "sigma"), (4, -1.0, "sigma")])
def test_bad_parameters(n, sigma, match):
    with pytest.raises(ConfigError, match=f"buffer.{match}"):
        KLPER.check_config(cfg(n, sigma))  # what the preflight and TrainingRun call, once each


@pytest.mark.parametrize("field,value", [("select", "median"), ("reference", "laplace")])
def test_bad_rules(field, value):
    c = cfg(4)
    c[field] = value
    with pytest.raises(ConfigError, match=f"buffer.{field}='{value}'"):
        KLPER.check_config(c)


def test_variants_are_klper_with_other_defaults():
    assert (cfg(4, cls=KLPERRandom).select, cfg(4, cls=KLPERMax).select) == ("random", "max")
    assert cfg(4, cls=KLPERTrueNoise).reference == "exploration_noise"
    # klper with buffer.select=random draws exactly what klper_random draws
    storage = make_storage()
    c = cfg(8)
    c.select = "random"
    a = KLPER(c, storage, torch.Generator().manual_seed(9), seed=0)
    b = KLPERRandom(cfg(8, cls=KLPERRandom), storage, torch.Generator().manual_seed(9), seed=0)
    for _ in range(10):
        assert torch.equal(a.sample(16, ctx()).indices, b.sample(16, ctx()).indices)


def test_normalized_action_units_score_a_dot_over_the_action_scale():
    """buffer.action_units=normalized: kappa of A_dot / scale against N(0, sigma I) equals kappa of the
    raw A_dot against N(0, sigma scale^2 I) (an independent identity of Eq. 14), so the choice does too."""
    scale = torch.tensor([3.0, 0.5])
    storage = make_storage()
    policy = lambda s: torch.tanh(s[:, :ACT_DIM])  # noqa: E731
    c = SampleContext(policy, 0.1 * scale, torch.full((ACT_DIM,), 0.2, dtype=torch.float64), 0, 10, action_scale=scale)
    normalized = cfg(8, sigma=0.2)
    normalized.action_units = "normalized"
    a = KLPER(normalized, storage, torch.Generator().manual_seed(5), seed=0).sample(32, c)
    raw = KLPER(cfg(8), storage, torch.Generator().manual_seed(5), seed=0)
    raw.reference_variance = lambda ctx: 0.2 * scale.double() ** 2  # sigma in raw units: sigma * scale^2
    b = raw.sample(32, c)
    np.testing.assert_allclose(a.info["klper/candidate_kl"].numpy(), b.info["klper/candidate_kl"].numpy(), rtol=1e-6)
    assert torch.equal(a.indices, b.indices)
    # the diagnostic stays in raw units against log.kl_sigma: this score is not one, so the loop computes it
    a_dot = a.policy_actions - storage.field("action")[a.indices]
    kl = diagnostics_of([(a_dot, c.exploration_std)], c.diagnostic_var)["kl/trained_batch"]
    assert kl.item() == pytest.approx(numpy_kl(a_dot.double().numpy(), np.full(ACT_DIM, 0.2)), rel=1e-6)


def test_bad_action_units():
    c = cfg(4)
    c.action_units = "percent"
    with pytest.raises(ConfigError, match="buffer.action_units='percent'; choose one of raw, normalized"):
        KLPER.check_config(c)


def test_candidate_ages_warmup_and_offpolicy_batched_against_the_insertion_steps():
    """A 100-row ring written one row per env step, sampled at steps 129, 140 and 175 (after one and
    two wraps): each candidate's mean age and warm-up fraction from the env step each row was stored
    at, and its off-policy measure from its stored actions, for the chosen and the true median
    candidate, as KLPER.batched_info computes them for the three updates at once at the flush; the
    median of an even N is the mean of the two middle values, not torch's lower one."""
    from klperbench.replay.klper import true_median

    storage, stored_at = Storage(100, OBS_DIM, ACT_DIM), np.zeros(100, dtype=np.int64)
    rng = np.random.default_rng(2)
    strategy = KLPER(cfg(8), storage, torch.Generator().manual_seed(3), seed=0)
    draw = torch.Generator().manual_seed(3)
    expected, deferred = [], []
    for step in range(176):
        i = storage.add(rng.normal(size=OBS_DIM), rng.normal(size=ACT_DIM), 0.0, rng.normal(size=OBS_DIM), False)
        stored_at[i] = step
        if step not in (129, 140, 175):
            continue
        c = SampleContext(
            lambda s: torch.zeros(s.shape[0], ACT_DIM),
            torch.full((ACT_DIM,), 0.1),
            torch.full((ACT_DIM,), 0.2, dtype=torch.float64),
            step=step,
            total_steps=1000,
            warmup_steps=60 + step - 129,  # a later warm-up boundary at each draw: the per-update value is used
        )
        batch = strategy.sample(16, c)
        deferred.append(batch.deferred)
        rows = torch.randint(0, len(storage), (8 * 16,), generator=draw).view(8, 16).numpy()  # the candidates drawn
        chosen = int(np.flatnonzero((rows == batch.indices.numpy()).all(1))[0])
        # the policy acts 0, so A_dot = -A: the off-policy measure is each candidate's mean of A^2 / s^2,
        # s the exploration std 0.1 as the float32 the agent gives
        offpolicy = (storage.field("action").numpy()[rows].astype(np.float64) ** 2 / float(np.float32(0.1)) ** 2).mean((1, 2))
        per = {"age": (step - stored_at[rows]).mean(1), "warmup": (stored_at[rows] < c.warmup_steps).mean(1), "offpolicy": offpolicy}
        selected = {f"klper/{k}/selected": v[chosen] for k, v in per.items()}
        expected.append(selected | {f"klper/{k}/median": np.median(v) for k, v in per.items()})
        assert not any(k.startswith(("klper/age", "klper/warmup", "klper/offpolicy")) for k in batch.info)  # computed later
    info = KLPER.batched_info(deferred)
    assert set(info) == set(expected[0])
    for name, values in info.items():
        assert values.shape == (3,)
        assert values.numpy() == pytest.approx([e[name] for e in expected], rel=1e-9), name
    assert true_median(torch.tensor([1.0, 2.0, 3.0, 10.0])).item() == 2.5  # torch.median: 2.0
    assert true_median(torch.tensor([3.0, 1.0, 2.0])).item() == 2.0
    rows = torch.tensor(np.random.default_rng(4).normal(size=(5, 8)))
    assert true_median(rows).numpy() == pytest.approx(np.median(rows.numpy(), axis=1), abs=0)  # per row, as numpy
