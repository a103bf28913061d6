"""Buffering of per-update metrics between writes, with the divergence check.

Update metrics arrive as 0-d tensors (no host sync per update); each flush stacks a series into one
array (one device-to-host copy) and writes it as one column. A NaN or inf stops the run: the values
logged before the first bad step are still written, and DivergenceError names the series and step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from klperbench.errors import DivergenceError
from klperbench.recording.rerun_sink import QUANTILES, RerunSink


class MetricBuffer:
    """`record` keeps per-step values; `record_batched(step, source, *inputs)` keeps the inputs of
    values that `batched[source]` computes later for many steps in one call (list of input tuples ->
    {name: (n,) tensor}): at the next flush, or once `batch_limit` steps of a source wait. The loop's
    sources: "diagnosis" (the trained batch's KL, rl.diagnostics_of) and "strategy" (a strategy's
    `batched_info` of its `Batch.deferred`). After a heavy update the CPU runs each small tensor op
    several times slower than alone (cold caches), so a statistic of a few dozen small ops per update
    costs far less computed once over a few hundred updates."""

    def __init__(
        self,
        sink: RerunSink,
        histogram_every: int,
        histogram_bins: int,
        batched: dict[str, Callable[[list[tuple]], dict]] | None = None,
        batch_limit: int = 256,
    ):
        self.sink = sink
        self.histogram_every = histogram_every
        self.histogram_bins = histogram_bins
        self.batched, self.batch_limit = batched or {}, batch_limit
        self._series: dict[str, tuple[list[int], list]] = {}
        self._waiting: dict[str, tuple[list[int], list[tuple]]] = {}  # record_batched's steps and inputs, by source
        self._computed: dict[str, tuple[list[int], list[torch.Tensor]]] = {}  # batched's (n,) outputs
        self._pooled: dict[str, tuple[list[int], list[torch.Tensor]]] = {}  # a declared histogram's values since its last one
        self._histograms: list[tuple[str, int, torch.Tensor]] = []  # (key, step, pooled values) ready to write

    def record(self, step: int, values: dict) -> None:
        """Append one value per named series at `step` (0-d tensors or Python numbers)."""
        for name, value in values.items():
            steps, vals = self._series.setdefault(name, ([], []))
            steps.append(step)
            vals.append(value)

    def record_batched(self, step: int, source: str, *inputs) -> None:
        """Inputs at `step` of the values `batched[source]` computes (see the class doc)."""
        steps, waiting = self._waiting.setdefault(source, ([], []))
        steps.append(step)
        waiting.append(inputs)
        if len(steps) >= self.batch_limit:
            self._compute_batched(source)

    def _compute_batched(self, source: str) -> None:
        steps, inputs = self._waiting.pop(source, ([], []))
        if not steps:
            return
        for name, values in self.batched[source](inputs).items():
            at, vals = self._computed.setdefault(name, ([], []))
            at.extend(steps)
            vals.append(values)

    def record_histogram(self, key: str, step: int, values: torch.Tensor) -> None:
        """A declared histogram's 1-D values at `step` (KLPER's candidate scores), pooled over histogram_every updates."""
        steps, pooled = self._pooled.setdefault(key, ([], []))
        steps.append(step)
        pooled.append(values)
        if len(pooled) >= self.histogram_every:
            self._histograms.append((key, step, torch.cat(pooled)))
            self._pooled[key] = ([], [])

    def pending(self) -> dict:
        """What a checkpoint must carry after a flush: the values pooled for each histogram's next one."""
        return {
            "histograms": {
                key: {"values": [v.detach().cpu() for v in pooled], "steps": list(steps)} for key, (steps, pooled) in self._pooled.items()
            }
        }

    def restore_pending(self, state: dict, device: torch.device) -> None:
        if "candidates" in state:  # a checkpoint written before histograms were declared: KLPER's scores
            state = {"histograms": {"klper/candidate_kl": {"values": state["candidates"], "steps": state["steps"]}}}
        self._pooled = {key: ([int(s) for s in h["steps"]], [v.to(device) for v in h["values"]]) for key, h in state["histograms"].items()}

    def flush(self) -> None:
        """Write everything buffered; raise DivergenceError after writing the finite prefix."""
        for source in list(self._waiting):
            self._compute_batched(source)
        arrays = {
            name: (np.asarray(steps, dtype=np.int64), torch.cat(vals).double().cpu().numpy())
            for name, (steps, vals) in self._computed.items()
            if steps
        }
        self._computed = {}
        for name, (steps, vals) in self._series.items():
            if not steps:
                continue
            if isinstance(vals[0], torch.Tensor):
                v = torch.stack(vals).double().cpu().numpy().reshape(-1)
            else:
                v = np.asarray(vals, dtype=np.float64)
            arrays[name] = (np.asarray(steps, dtype=np.int64), v)
        hists = [(key, s, h.double().cpu().numpy()) for key, s, h in self._histograms]
        self._series = {k: ([], []) for k in self._series}
        self._histograms = []

        # The first non-finite value across all series bounds what is written.
        bad_step, bad_name = None, None
        for name, (steps, v) in arrays.items():
            bad = ~np.isfinite(v)
            if bad.any():
                s = int(steps[np.argmax(bad)])
                if bad_step is None or s < bad_step:
                    bad_step, bad_name = s, name
        for key, step, h in hists:
            if not np.isfinite(h).all() and (bad_step is None or step < bad_step):
                bad_step, bad_name = step, key

        for name, (steps, v) in arrays.items():
            keep = steps < bad_step if bad_step is not None else slice(None)
            self.sink.scalars(name, steps[keep], v[keep])
        for key, step, h in hists:
            if bad_step is not None and step >= bad_step:
                continue
            self.sink.histogram(f"{key}_hist", step, h, self.histogram_bins)
            qs = np.quantile(h, QUANTILES)
            for q, value in zip(QUANTILES, qs):
                self.sink.scalars(f"{key}_quantiles/q{round(q * 100):02d}", np.array([step]), np.array([value]))
        if bad_step is not None:
            what = "a NaN or inf"
            raise DivergenceError(
                f"training diverged: {bad_name} became {what} at env step {bad_step}; "
                "the recording and eval.csv keep everything logged before that step"
            )
