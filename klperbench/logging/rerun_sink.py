"""One Rerun recording (.rrd) per run: application id `klperbench`, timeline `env_step`.

Scalars are buffered by MetricBuffer and written as one `send_columns` call per series per flush, so
logging stays a small fraction of a step (one `log` call costs about 30 us; a per-step log of ten series
would cost seconds per 10,000 steps). Entity paths:

    eval/return, eval/return_std, eval/return_min, eval/return_max   every train.eval_every steps
    train/episode_return, train/episode_length                        at each episode end
    loss/critic, loss/actor, q/mean, kl/trained_batch                 every update
    perf/steps_per_second                                             every flush
    per/beta, per/priority_max, per/priority_total, per/weight_min    PER, every update
    klper/selected_kl                                                 KLPER, every update
    klper/candidate_kl_hist (BarChart, bin centres as abscissa)       KLPER, every log.histogram_every updates
    klper/candidate_kl_quantiles/q05 ... q95                          with each histogram
"""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

TIMELINE = "env_step"
APPLICATION_ID = "klperbench"
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
_NAMESPACE = uuid.UUID("6c5526c9-4f65-2907-8b1e-6b6c70657231")


def recording_id(run_dir: str | Path, config_yaml: str) -> str:
    """Deterministic per job (same directory and config: same id, so a resumed run continues its
    recording) and unique across jobs (the viewer silently drops a second file with the same id)."""
    return str(uuid.uuid5(_NAMESPACE, f"{Path(run_dir).resolve()}\n{config_yaml}"))


def series_view(origin: str, name: str) -> rrb.TimeSeriesView:
    """A time-series view that shows the whole run, not a window around the time cursor."""
    whole = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    return rrb.TimeSeriesView(origin=origin, name=name, time_ranges=[whole])


def default_blueprint(strategy_views: list) -> rrb.Blueprint:
    """The layout stored in every recording: returns, losses, KL, then the strategy's own views
    (`Strategy.views()`). auto_views adds a view for any series no view covers (a plugin's, say)."""
    views: list = [
        series_view("/eval", "Evaluation return"),
        series_view("/train", "Training episodes"),
        series_view("/kl", "KL of the trained batch"),
        series_view("/loss", "Losses"),
        series_view("/q", "Mean Q"),
        series_view("/perf", "Steps per second"),
        *strategy_views,
    ]
    return rrb.Blueprint(rrb.Grid(*views), auto_views=True, collapse_panels=True)


class RerunSink:
    def __init__(self, path: str | Path, rec_id: str, name: str, blueprint: rrb.Blueprint):
        self.path = Path(path)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=rec_id, send_properties=True)
        self.rec.save(str(self.path), default_blueprint=blueprint)
        self.rec.send_recording_name(name)
        self.rec.set_log_time_enabled(False)

    def scalars(self, entity: str, steps: np.ndarray, values: np.ndarray) -> None:
        """One column write of a scalar series."""
        if len(steps) == 0:
            return
        self.rec.send_columns(
            entity,
            indexes=[rr.TimeColumn(TIMELINE, sequence=np.asarray(steps, dtype=np.int64))],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
        )

    def histogram(self, entity: str, step: int, values: np.ndarray, bins: int) -> None:
        """A histogram of `values` as a BarChart whose abscissa is the bin centres."""
        values = values[np.isfinite(values)]
        if values.size == 0:
            return
        counts, edges = np.histogram(values, bins=bins)
        centres = (edges[:-1] + edges[1:]) / 2
        self.rec.set_time(TIMELINE, sequence=int(step))
        self.rec.log(entity, rr.BarChart(counts.astype(np.float64), abscissa=centres))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
