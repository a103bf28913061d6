"""MetricBuffer's batched values: the KL diagnostic computed at flush over many updates, as the loop
records it, against an independent per-step computation."""

import numpy as np
import pytest
import torch

from klperbench.errors import DivergenceError
from klperbench.recording.metrics import MetricBuffer
from klperbench.rl import diagnostics_of


class Sink:
    def __init__(self):
        self.written = {}

    def scalars(self, name, steps, values):
        at, v = self.written.setdefault(name, ([], []))
        at.extend(np.asarray(steps).tolist())
        v.extend(np.asarray(values).tolist())


def numpy_kl(a_dot: np.ndarray, var: np.ndarray) -> float:
    """KL(N(mu, Sigma) || N(0, diag(var))) of one batch, straight from the formula (Eq. 14)."""
    mu, cov, l = a_dot.mean(0), np.cov(a_dot, rowvar=False, ddof=1), a_dot.shape[1]
    return 0.5 * (np.trace(cov / var) + mu @ (mu / var) - l + np.log(var).sum() - np.linalg.slogdet(cov)[1])


STD = torch.tensor([0.1, 0.2, 0.3])


def buffer(batch_limit: int) -> tuple[MetricBuffer, Sink]:
    var = torch.full((3,), 0.2, dtype=torch.float64)
    sink = Sink()
    return MetricBuffer(sink, 50, 20, batched={"diagnosis": lambda inputs: diagnostics_of(inputs, var)}, batch_limit=batch_limit), sink


def test_batched_diagnostics_equal_the_per_step_formula_at_their_steps():
    g = torch.Generator().manual_seed(0)
    a_dots = [0.3 * torch.randn(64, 3, generator=g) + 0.05 * i / 300 for i in range(300)]
    metrics, sink = buffer(batch_limit=128)  # two chunks computed on the way, the rest at the flush
    for i, a in enumerate(a_dots):
        metrics.record(i, {"loss/critic": torch.tensor(float(i))})
        metrics.record_batched(i, "diagnosis", a, STD)
        if i == 200:
            assert sink.written == {}  # nothing written before the flush, whatever was computed
    metrics.flush()
    steps, kl = sink.written["kl/trained_batch"]
    assert steps == list(range(300)) == sink.written["offpolicy/trained_batch"][0]
    expected = [numpy_kl(a.double().numpy(), np.full(3, 0.2)) for a in a_dots]
    np.testing.assert_allclose(kl, expected, rtol=1e-9)
    second = [float((a.double() ** 2).mean(0).div(torch.tensor([0.1, 0.2, 0.3]).double() ** 2).mean()) for a in a_dots]
    np.testing.assert_allclose(sink.written["offpolicy/trained_batch"][1], second, rtol=1e-9)
    mean, spread = sink.written["kl/trained_batch_mean_term"][1], sink.written["kl/trained_batch_spread_term"][1]
    np.testing.assert_allclose(np.add(mean, spread), expected, rtol=1e-9)
    metrics.flush()  # nothing waits any more: nothing is written twice
    assert len(sink.written["kl/trained_batch"][0]) == 300


def test_a_nan_stops_at_its_step_and_the_values_before_it_are_kept():
    metrics, sink = buffer(batch_limit=256)
    g = torch.Generator().manual_seed(1)
    a_dots = [0.3 * torch.randn(64, 3, generator=g) for _ in range(40)]
    a_dots[25][3, 1] = float("nan")
    for i, a in enumerate(a_dots):
        metrics.record_batched(i, "diagnosis", a, STD)
    with pytest.raises(DivergenceError, match="at env step 25"):
        metrics.flush()
    steps, kl = sink.written["kl/trained_batch"]
    assert steps == list(range(25))  # the values up to the bad step
    np.testing.assert_allclose(kl, [numpy_kl(a.double().numpy(), np.full(3, 0.2)) for a in a_dots[:25]], rtol=1e-9)
