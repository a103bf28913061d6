"""Eqs. 12, 13 and 15 against independent computations."""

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
    ref = torch.distributions.kl_divergence(MultivariateNormal(mu, cov), MultivariateNormal(torch.zeros(l, dtype=torch.float64), torch.diag(var)))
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
            MultivariateNormal(x.mean(0), torch.cov(x.T)), MultivariateNormal(torch.zeros(6, dtype=torch.float64), 0.2 * torch.eye(6, dtype=torch.float64))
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
