"""One Rerun recording (.rrd) per run: application id `klperbench`, timeline `env_step`.

Scalars are buffered by MetricBuffer and written as one `send_columns` call per series per flush, so
logging stays a small fraction of a step (one `log` call per series per step would cost more than the
step: benchmarks/README.md, "Logging"). Entity paths:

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

import os
import uuid
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from klperbench.errors import CheckpointError

if TYPE_CHECKING:
    import rerun.blueprint as rrb

# rerun-sdk (with pyarrow) is imported where a recording is written, not with this module: a command
# that records nothing (a refused one, a sweep's driver, klperbench-tasks) starts sooner (benchmarks/README.md,
# "Start-up imports").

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
    import rerun.blueprint as rrb

    whole = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    return rrb.TimeSeriesView(origin=origin, name=name, time_ranges=[whole])


def declared_views(diagnostics: list) -> list:
    """Rerun views for a strategy's declared diagnostics (replay/base.py: Series, Histogram)."""
    import rerun.blueprint as rrb

    views = []
    for d in diagnostics:
        if hasattr(d, "quantiles_title"):  # a Histogram
            views += [rrb.BarChartView(origin=f"/{d.key}_hist", name=d.title), series_view(f"/{d.key}_quantiles", d.quantiles_title)]
        else:
            views.append(series_view(f"/{d.path}", d.title))
    return views


def default_blueprint(strategy_views: list) -> rrb.Blueprint:
    """The layout stored in every recording: returns, losses, KL, then the strategy's own views
    (`Strategy.views()`). auto_views adds a view for any series no view covers (a plugin's, say)."""
    import rerun.blueprint as rrb

    views: list = [
        series_view("/eval", "Evaluation return"),
        series_view("/train", "Training episodes"),
        series_view("/kl", "KL of the trained batch (and its mean and spread terms)"),
        series_view("/offpolicy", "Off-policy measure of the trained batch (1: on-policy)"),
        series_view("/loss", "Losses"),
        series_view("/q", "Mean Q"),
        series_view("/perf", "Steps per second"),
        *strategy_views,
    ]
    return rrb.Blueprint(rrb.Grid(*views), auto_views=True, collapse_panels=True)


_MAGIC = b"RRF2"  # rerun-sdk 0.41's .rrd: a 12-byte header, then messages of (kind u64, length u64, payload)
_DATA_KINDS = (1, 2, 3)  # store info, Arrow data, blueprint activation; 0 ends the stream (a footer follows)


def complete_prefix_length(path: str | Path) -> int:
    """Bytes of `path` up to the end of its last complete data message.

    A process killed while writing leaves a partial message at the end, which Rerun's reader refuses
    as a whole file; the prefix reads. For a file of an unknown layout the whole size is returned and
    the reader decides.
    """
    import struct

    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if f.read(12)[:4] != _MAGIC:
            return size
        offset = 12
        while True:
            f.seek(offset)
            header = f.read(16)
            if len(header) < 16:
                return offset
            kind, length = struct.unpack("<QQ", header)
            if kind not in _DATA_KINDS or offset + 16 + length > size:
                return offset
            offset += 16 + length


class RerunSink:
    def __init__(self, path: str | Path, rec_id: str, name: str, blueprint: rrb.Blueprint):
        import rerun as rr

        self.path = Path(path)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=rec_id, send_properties=True)
        self.rec.save(str(self.path), default_blueprint=blueprint)
        self.rec.send_recording_name(name)
        self.rec.set_log_time_enabled(False)
        self.rows = 0  # rows on the env_step timeline sent so far (a checkpoint records it)

    def scalars(self, entity: str, steps: np.ndarray, values: np.ndarray) -> None:
        """One column write of a scalar series."""
        import rerun as rr

        if len(steps) == 0:
            return
        self.rows += len(steps)
        self.rec.send_columns(
            entity,
            indexes=[rr.TimeColumn(TIMELINE, sequence=np.asarray(steps, dtype=np.int64))],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
        )

    def histogram(self, entity: str, step: int, values: np.ndarray, bins: int) -> None:
        """A histogram of `values` as a BarChart whose abscissa is the bin centres."""
        import rerun as rr

        values = values[np.isfinite(values)]
        if values.size == 0:
            return
        counts, edges = np.histogram(values, bins=bins)
        centres = (edges[:-1] + edges[1:]) / 2
        self.rows += 1
        self.rec.set_time(TIMELINE, sequence=int(step))
        self.rec.log(entity, rr.BarChart(counts.astype(np.float64), abscissa=centres))

    @classmethod
    def resumed(cls, path: str | Path, rec_id: str, name: str, blueprint: rrb.Blueprint, rows: int, last_step: int) -> RerunSink:
        """Continue a recording from a checkpoint: the same recording id, holding exactly what was
        logged up to `last_step`, then whatever the resumed run logs.

        The recording is read back up to its last complete message (a killed run may leave half a
        message at the end), its rows up to `last_step` are sent into a new file, and the new file
        replaces the old one. Rows a killed run logged after its checkpoint are dropped, so nothing is
        duplicated; the kept rows must number `rows`, the count the checkpoint recorded, so nothing
        is missing either.
        """
        path = Path(path)
        advice = "delete the run's checkpoints/ to start the run over"
        if not path.exists():
            raise CheckpointError(f"{path} is missing, so the run's recording cannot be continued; {advice}")
        prefix = path.with_name(f".{path.name}.prefix")
        _copy_bytes(path, prefix, complete_prefix_length(path))
        try:
            kept, found = _chunks_up_to(prefix, last_step)
        except Exception as e:  # noqa: BLE001 - one message, whatever the reader raised
            raise CheckpointError(f"{path} could not be read back ({str(e)[:200]}); {advice}") from None
        finally:
            prefix.unlink(missing_ok=True)
        if found != rows:
            raise CheckpointError(
                f"{path} holds {found} rows up to env step {last_step}, the checkpoint recorded {rows}: the "
                f"recording was altered or replaced since; {advice}"
            )
        fresh = path.with_name(f".{path.name}.resumed")
        sink = cls(fresh, rec_id, name, blueprint)
        if kept:
            sink.rec.send_chunks(kept)
        sink.rows = found
        sink.rec.flush()
        os.replace(fresh, path)  # the stream keeps writing to the same (renamed) file
        sink.path = path
        return sink

    def flush(self) -> int:
        """Write everything sent so far to the file; returns the number of rows logged."""
        self.rec.flush()
        return self.rows

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def _copy_bytes(src_path: Path, dst_path: Path, length: int) -> None:
    """The first `length` bytes of src_path into dst_path, 4 MiB at a time."""
    with open(src_path, "rb") as src, open(dst_path, "wb") as dst:
        while length > 0:
            block = src.read(min(length, 1 << 22))
            dst.write(block)
            length -= len(block)


def _chunks_up_to(path: Path, last_step: int) -> tuple[list, int]:
    """The timeline chunks of a recording file cut to rows at env steps <= last_step, and their row count."""
    import pyarrow.compute as pc
    from rerun.chunk import Chunk, RrdReader

    kept, found = [], 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": the file of a run that was killed
        reader = RrdReader(str(path))
        for chunk in reader.stream(store=reader.recordings()[0]):
            if TIMELINE not in chunk.timeline_names:
                continue  # properties and the recording name: the new stream sends its own
            batch = chunk.to_record_batch()
            batch = batch.filter(pc.less_equal(batch.column(TIMELINE), last_step))
            if batch.num_rows:
                found += batch.num_rows
                kept += Chunk.from_record_batch(batch)
    return kept, found
