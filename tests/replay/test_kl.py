"""Eqs. 11, 12 and 14 against independent computations."""

import math

import numpy as np
import pytest
import torch
from torch.distributions import MultivariateNormal

from klperbench.replay.kl import (
    batch_covariance,
    batch_mean,
    gaussian_kl_to_diagonal,
    isotropic_variance,
    kl_score,
)


def random_spd(l, gen):
    a = torch.randn(l, l, generator=gen, dtype=torch.float64)
    return a @ a.T / l + 0.05 * torch.eye(l, dtype=torch.float64)


@pytest.mark.parametrize("l", list(range(1, 18)))
def test_closed_form_matches_torch_distributions(l):
    gen = torch.Generator().manual_seed(l)
    for sigma in (0.1, 0.2, 1.7):
        mu = torch.randn(l, generator=gen, dtype=torch.float64)
        cov = random_spd(l, gen)
        ref = torch.distributions.kl_divergence(
            MultivariateNormal(mu, cov), MultivariateNormal(torch.zeros(l, dtype=torch.float64), sigma * torch.eye(l, dtype=torch.float64))
        )
        ours = gaussian_kl_to_diagonal(mu, cov, isotropic_variance(sigma, l))
        assert ours.item() == pytest.approx(ref.item(), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("l", [1, 3, 6, 17])
def test_closed_form_diagonal_reference(l):
    gen = torch.Generator().manual_seed(100 + l)
    mu = torch.randn(l, generator=gen, dtype=torch.float64)
    cov = random_spd(l, gen)
    var = torch.rand(l, generator=gen, dtype=torch.float64) + 0.01
    ref = torch.distributions.kl_divergence(
        MultivariateNormal(mu, cov), MultivariateNormal(torch.zeros(l, dtype=torch.float64), torch.diag(var))
    )
    assert gaussian_kl_to_diagonal(mu, cov, var).item() == pytest.approx(ref.item(), rel=1e-9)


def test_mean_and_covariance_are_eqs_12_and_13():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 64, 3))
    t = torch.from_numpy(a)
    np.testing.assert_allclose(batch_mean(t).numpy(), a.mean(axis=1), rtol=1e-12)
    for n in range(5):
        np.testing.assert_allclose(batch_covariance(t)[n].numpy(), np.cov(a[n], rowvar=False, ddof=1), rtol=1e-10)


def test_batched_scores_equal_one_at_a_time():
    gen = torch.Generator().manual_seed(3)
    a_dot = torch.randn(8, 256, 6, generator=gen) * 0.3
    var = isotropic_variance(0.2, 6)
    batched = kl_score(a_dot, var)
    single = torch.stack([kl_score(a_dot[i : i + 1], var)[0] for i in range(8)])
    torch.testing.assert_close(batched, single)
    # and each one against torch.distributions on the batch's own mean and covariance
    for i in range(8):
        x = a_dot[i].double()
        ref = torch.distributions.kl_divergence(
            MultivariateNormal(x.mean(0), torch.cov(x.T)),
            MultivariateNormal(torch.zeros(6, dtype=torch.float64), 0.2 * torch.eye(6, dtype=torch.float64)),
        )
        assert batched[i].item() == pytest.approx(ref.item(), rel=1e-6)


@pytest.mark.parametrize(
    "a_dot",
    [
        torch.zeros(2, 16, 3),  # all actions equal the policy's: Sigma = 0
        torch.ones(2, 16, 1),  # 1-D actions, constant
        torch.randn(2, 2, 6, generator=torch.Generator().manual_seed(0)),  # b = 2 < l: rank 1
        torch.cat([torch.randn(1, 32, 2, generator=torch.Generator().manual_seed(1)), torch.zeros(1, 32, 2)], -1),  # clipped dims
    ],
)
def test_singular_covariance_gives_a_finite_score(a_dot):
    scores = kl_score(a_dot, isotropic_variance(0.1, a_dot.shape[-1]))
    assert torch.isfinite(scores).all()
    assert (scores > 0).all()


def test_closer_to_reference_scores_lower():
    gen = torch.Generator().manual_seed(5)
    on_policy = torch.randn(1, 256, 3, generator=gen) * 0.2**0.5  # A_dot ~ N(0, 0.2 I)
    off_policy = on_policy + 0.5
    var = isotropic_variance(0.2, 3)
    assert kl_score(on_policy, var).item() < 0.05
    assert kl_score(off_policy, var).item() > kl_score(on_policy, var).item() + 1


def test_covariance_needs_two_samples():
    with pytest.raises(ValueError, match="two samples"):
        batch_covariance(torch.zeros(1, 1, 2))
    with pytest.raises(ValueError, match="sigma"):
        isotropic_variance(0.0, 2)


def constructed_batch(std: float) -> torch.Tensor:
    """A_dot of 4 transitions in l = 3 dimensions with mean exactly 0 and sample covariance (1/(b-1),
    Eq. 12) exactly std^2 I: the columns of a 4 x 4 Hadamard matrix, scaled."""
    h = torch.tensor([[1.0, 1.0, 1.0], [-1.0, 1.0, -1.0], [1.0, -1.0, -1.0], [-1.0, -1.0, 1.0]], dtype=torch.float64)
    return h * std * (3 / 4) ** 0.5


@pytest.mark.parametrize(
    "sigma,expected,chosen_std",
    [
        (0.2, [3.07, 1.21, 0.37], 0.3),  # sigma above the batches' variances: the rule picks the WIDEST spread
        (0.1, [2.10, 0.47, 0.01], 0.3),  # still the widest
        (0.01, [0.00, 2.42, 8.70], 0.1),  # sigma = the exploration variance: the narrowest, as the paper intends
    ],
)
def test_the_rule_is_not_monotone_in_how_off_policy_a_batch_is(sigma, expected, chosen_std):
    """docs/strategies.md, "What the KL rule prefers": with zero-mean A_dot of std 0.1, 0.2 and 0.3 per dimension
    (0.1 is on-policy data's, the exploration noise's), the minimum-KL candidate is the most
    off-policy one whenever sigma is above the batches' variances."""
    stds = (0.1, 0.2, 0.3)
    a_dot = torch.stack([constructed_batch(s) for s in stds])
    for s, batch in zip(stds, a_dot):  # the construction is exact
        assert torch.allclose(batch_mean(batch.unsqueeze(0))[0], torch.zeros(3, dtype=torch.float64), atol=1e-15)
        assert torch.allclose(batch_covariance(batch.unsqueeze(0))[0], s**2 * torch.eye(3, dtype=torch.float64))
    scores = kl_score(a_dot, torch.full((3,), sigma, dtype=torch.float64))
    closed_form = [1.5 * (s**2 / sigma - 1 - math.log(s**2 / sigma)) for s in stds]  # l/2 (r - 1 - ln r)
    assert scores.tolist() == pytest.approx(closed_form, rel=1e-12)
    assert [round(x, 2) for x in scores.tolist()] == expected
    assert stds[int(torch.argmin(scores))] == chosen_std
    # an exactly on-policy batch (A_dot = 0) has a singular covariance: the largest score, never chosen
    zero = torch.zeros(1, 4, 3, dtype=torch.float64)
    assert kl_score(zero, torch.full((3,), sigma, dtype=torch.float64))[0] > scores.max()


def test_sync_free_logdet_matches_the_eigenvalue_form():
    """The GPU form (Cholesky of Sigma + floor I, no error check) against eigvalsh with the floor, on
    covariances of A_dot-sized batches; and finite on a singular one."""
    from klperbench.replay.kl import EIGENVALUE_FLOOR, batch_covariance, floored_logdet

    g = torch.Generator().manual_seed(3)
    a = 0.1 * torch.randn(16, 256, 6, generator=g, dtype=torch.float64) * torch.linspace(0.2, 2, 6, dtype=torch.float64)
    cov = batch_covariance(a)
    exact = floored_logdet(cov)
    assert torch.allclose(floored_logdet(cov, sync_free=True), exact, rtol=0, atol=1e-4)
    assert torch.allclose(exact, torch.logdet(cov), rtol=0, atol=1e-10)  # the floor is far below these eigenvalues
    singular = batch_covariance(torch.zeros(1, 8, 3, dtype=torch.float64))
    value = floored_logdet(singular, sync_free=True)
    assert torch.isfinite(value).all() and abs(float(value[0]) - 3 * math.log(EIGENVALUE_FLOOR)) < 1e-6


def test_a_nan_in_one_batch_gives_that_batch_nan_and_the_others_their_value():
    """A diverged actor's A_dot (NaN) must reach the metric buffer as NaN (a divergence at its step),
    not stop the run inside eigvalsh with a LinAlgError."""
    g = torch.Generator().manual_seed(4)
    a = 0.1 * torch.randn(3, 64, 4, generator=g, dtype=torch.float64)
    var = torch.full((4,), 0.2, dtype=torch.float64)
    clean = kl_score(a, var)
    a[1, 5, 2] = float("nan")
    scores = kl_score(a, var)
    assert torch.isnan(scores[1]) and torch.equal(scores[[0, 2]], clean[[0, 2]])
