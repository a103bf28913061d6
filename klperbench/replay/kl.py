"""The KL score of a batch (KLPER, Eqs. 11, 12 and 14), batched over candidate batches.

Notation follows the paper: for a batch of b transitions with stored actions A (b x l) and states S,
A_dot = actor(S) - A (Eq. 10), mu = mean of A_dot over the batch (Eq. 11), Sigma = its covariance with
the 1/(b-1) normalisation (Eq. 12), and kappa = KL(N(mu, Sigma) || N(0, V)) (Eq. 14), where the paper's
reference is V = sigma * I and the true-noise variant uses V = diag(v).

All functions take a leading candidate axis: A_dot of shape (N, b, l) gives N scores at once.
"""

from __future__ import annotations

import torch

# Eigenvalues of Sigma are floored here before the log-determinant, so that a singular or near-singular
# covariance (actions clipped at the bounds, identical stored actions, b <= l) gives a large but
# finite score instead of inf/NaN. 1e-8 is far below any variance that matters for actions in [-1, 1]
# (exploration noise variance 1e-2) and far above float32's resolution of Sigma's small entries.
EIGENVALUE_FLOOR = 1e-8


def batch_mean(a_dot: torch.Tensor) -> torch.Tensor:
    """Eq. 11: mu_omega = (1/b) sum_i A_dot_i, over the batch axis. (N, b, l) -> (N, l)."""
    return a_dot.mean(dim=-2)


def batch_covariance(a_dot: torch.Tensor, mu: torch.Tensor | None = None) -> torch.Tensor:
    """Eq. 12: Sigma_omega = 1/(b-1) sum_k (a_k - mu)^T (a_k - mu). (N, b, l) -> (N, l, l)."""
    b = a_dot.shape[-2]
    if b < 2:
        raise ValueError(f"a covariance needs at least two samples per batch, got b={b}")
    if mu is None:
        mu = batch_mean(a_dot)
    centred = a_dot - mu.unsqueeze(-2)
    return centred.transpose(-1, -2) @ centred / (b - 1)


def gaussian_kl_to_diagonal(mu: torch.Tensor, sigma_cov: torch.Tensor, ref_var: torch.Tensor) -> torch.Tensor:
    """Eq. 14 in closed form: KL(N(mu, Sigma) || N(0, diag(ref_var))), batched over leading axes.

    KL = 1/2 [ tr(V^-1 Sigma) + mu^T V^-1 mu - l + ln det V - ln det Sigma ],
    with the first two terms summed as one: sum_j (Sigma_jj + mu_j^2) / V_jj.

    mu: (..., l); sigma_cov: (..., l, l); ref_var: (l,) or broadcastable, all positive.
    ln det Sigma uses eigenvalues floored at EIGENVALUE_FLOOR, so the result is always finite.
    Computed in float64: the difference of log-determinants loses precision in float32.
    """
    mu64, cov64 = mu.double(), sigma_cov.double()
    var64 = ref_var.double().expand(mu64.shape[-1:])
    quadratic = ((torch.diagonal(cov64, dim1=-2, dim2=-1) + mu64 * mu64) / var64).sum(-1)  # tr(V^-1 Sigma) + mu^T V^-1 mu
    logdet_sigma = floored_logdet(cov64, sync_free=cov64.device.type != "cpu")
    return 0.5 * (quadratic - logdet_sigma + (var64.log().sum() - mu64.shape[-1]))


def floored_logdet(cov: torch.Tensor, sync_free: bool = False) -> torch.Tensor:
    """ln det Sigma with Sigma's eigenvalues floored at EIGENVALUE_FLOOR (always finite), batched.

    On the CPU: eigvalsh, the floor exact. On a GPU, eigvalsh's error check makes the host wait for the
    device at every call; `sync_free` uses the Cholesky factor of Sigma + floor * I instead
    (cholesky_ex, which checks nothing): the same value wherever every eigenvalue is well above the
    floor (tests/replay/test_kl.py), a finite one where Sigma is singular. A Sigma with a NaN or inf gets NaN,
    which the metric buffer reports as a divergence at its step.
    """
    if not sync_free:  # eigvalsh raises on a NaN (a diverged actor's A_dot): such a batch gets NaN instead
        if bool(torch.isfinite(cov).all()):  # the usual case, in one check (on the CPU a read costs no wait)
            return torch.linalg.eigvalsh(cov).clamp_min(EIGENVALUE_FLOOR).log().sum(-1)
        finite = torch.isfinite(cov).all(-1).all(-1)
        safe = torch.where(finite[..., None, None], cov, torch.eye(cov.shape[-1], dtype=cov.dtype))
        logdet = torch.linalg.eigvalsh(safe).clamp_min(EIGENVALUE_FLOOR).log().sum(-1)
        return torch.where(finite, logdet, torch.nan)
    eye = torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device)
    factor, _ = torch.linalg.cholesky_ex(cov + EIGENVALUE_FLOOR * eye)
    return 2 * torch.diagonal(factor, dim1=-2, dim2=-1).log().sum(-1)


def moments(a_dot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eqs. 11 and 12 in float64: (mu (N, l), Sigma (N, l, l)) of A_dot (N, b, l)."""
    a64 = a_dot.double()
    mu = batch_mean(a64)
    return mu, batch_covariance(a64, mu)


def kl_score(a_dot: torch.Tensor, ref_var: torch.Tensor) -> torch.Tensor:
    """kappa for each candidate batch: Eqs. 11, 12 and 14 chained. (N, b, l) -> (N,) in float64."""
    return gaussian_kl_to_diagonal(*moments(a_dot), ref_var)


def mean_term(a_dot: torch.Tensor, ref_var: torch.Tensor) -> torch.Tensor:
    """The part of Eq. 14 that the mean alone makes: mu^T V^-1 mu / 2. (N, b, l) -> (N,) in float64.
    The rest of kappa (the spread term) depends on Sigma only and is smallest at Sigma = V."""
    mu = batch_mean(a_dot.double())
    return 0.5 * (mu * mu / ref_var.double()).sum(-1)


def offpolicy_measure(a_dot: torch.Tensor, exploration_std: torch.Tensor) -> torch.Tensor:
    """How far the stored actions are from the current policy, in units of the exploration variance:
    mean over the batch and the l dimensions of A_dot_ij^2 / s_j^2 (s: the exploration std). 1 in
    expectation for data the current policy explored itself; it grows with any mismatch (policy drift,
    random warm-up actions), unlike kappa. (N, b, l) -> (N,) in float64."""
    return (a_dot.double() ** 2 / exploration_std.double() ** 2).mean(dim=(-2, -1))


def offpolicy_from_moments(mu: torch.Tensor, var: torch.Tensor, b: int, exploration_std: torch.Tensor) -> torch.Tensor:
    """`offpolicy_measure` from A_dot's moments (Eqs. 11, 12) instead of A_dot itself: the mean of
    A_dot_ij^2 over the b rows is ((b-1)/b) Sigma_jj + mu_j^2. mu and var (Sigma's diagonal): (..., l);
    exploration_std: (l,) or broadcasting -> (...,) in float64 (tests/test_structure.py checks it
    against offpolicy_measure)."""
    second_moment = var * ((b - 1) / b) + mu * mu
    return (second_moment / exploration_std.double() ** 2).mean(-1)


def trained_batch_diagnostics(a_dot: torch.Tensor, ref_var: torch.Tensor, exploration_std: torch.Tensor | None) -> dict[str, torch.Tensor]:
    """The diagnostics of the batches an update trains on, for K members at once: A_dot (K, b, l) =
    policy(S) - A (Eq. 10) with the actor before the update, as KLPER scores its candidates. kappa
    under N(0, diag(ref_var)) (the paper's Figs. 2 and 4), its mean and spread terms, and the
    off-policy measure, each of shape (K,).

    The loop calls this at each flush, for all updates since the last at once (rl.diagnostics_of).
    All four come from A_dot's float64 moments, computed once (`moments`, as for KLPER's scores): the
    mean term is mu^T V^-1 mu / 2, and the off-policy measure is `offpolicy_from_moments`
    (tests/test_structure.py checks them against the functions above).
    exploration_std: (l,) or one (K, l) per batch; None (an agent that declares none): no off-policy measure."""
    mu, cov = moments(a_dot)
    var, b = ref_var.double(), a_dot.shape[-2]
    kl = gaussian_kl_to_diagonal(mu, cov, var)
    mean = 0.5 * (mu * mu / var).sum(-1)
    out = {"kl/trained_batch": kl, "kl/trained_batch_mean_term": mean, "kl/trained_batch_spread_term": kl - mean}
    if exploration_std is not None:
        out["offpolicy/trained_batch"] = offpolicy_from_moments(mu, torch.diagonal(cov, dim1=-2, dim2=-1), b, exploration_std)
    return out


def isotropic_variance(sigma: float, action_dim: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """The paper's reference covariance sigma * I, as its diagonal (sigma is a variance, Eq. 14)."""
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    return torch.full((action_dim,), float(sigma), dtype=torch.float64, device=device)
