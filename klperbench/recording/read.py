"""Reading a run's recording back with Rerun's own reader (for tests, reports and scripts)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from klperbench.errors import RecordingError
from klperbench.recording.rerun_sink import TIMELINE


@dataclass
class Recording:
    application_id: str
    recording_id: str
    scalars: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # entity -> (steps, values)
    bar_charts: dict[str, list[tuple[int, np.ndarray, np.ndarray]]] = field(default_factory=dict)  # (step, values, abscissa)
    has_blueprint: bool = False


def read_recording(path: str | Path) -> Recording:
    """All scalar series and bar charts of a klperbench .rrd, sorted by env_step. RecordingError if the
    file is missing, truncated or corrupt, or holds no recording."""
    try:
        return _read(path)
    except RecordingError:
        raise
    except (OSError, RuntimeError, ValueError) as e:  # what Rerun's reader raises for a broken file
        why = (str(e).splitlines() or [type(e).__name__])[0].replace(f"Failed to read RRD file at {path}: ", "")
        raise RecordingError(f"{path} cannot be read: {why}") from e


def _read(path: str | Path) -> Recording:
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():  # a run that was killed left no footer: Rerun scans the file instead
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        reader = RrdReader(str(path))
    stores = reader.recordings()
    if not stores:
        raise RecordingError(f"{path} holds no recording")
    store = stores[0]
    rec = Recording(store.application_id, store.recording_id, has_blueprint=bool(reader.blueprints()))
    raw: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in reader.stream(store=store):
        names = chunk.timeline_names
        if TIMELINE not in names:
            continue
        batch = chunk.to_record_batch()
        cols = batch.schema.names
        steps = np.asarray(batch.column(TIMELINE).to_numpy(zero_copy_only=False), dtype=np.int64)
        entity = chunk.entity_path.lstrip("/")
        if "Scalars:scalars" in cols:
            values = np.array([v[0] if v else np.nan for v in batch.column("Scalars:scalars").to_pylist()], dtype=np.float64)
            raw.setdefault(entity, []).append((steps, values))
        elif "BarChart:values" in cols:
            vals = batch.column("BarChart:values").to_pylist()
            absc = batch.column("BarChart:abscissa").to_pylist() if "BarChart:abscissa" in cols else [None] * len(vals)
            for s, v, a in zip(steps, vals, absc):
                rec.bar_charts.setdefault(entity, []).append((int(s), _tensor(v), _tensor(a)))
    for entity, parts in raw.items():
        steps = np.concatenate([p[0] for p in parts])
        values = np.concatenate([p[1] for p in parts])
        order = np.argsort(steps, kind="stable")
        rec.scalars[entity] = (steps[order], values[order])
    for charts in rec.bar_charts.values():
        charts.sort(key=lambda c: c[0])
    return rec


def _tensor(value) -> np.ndarray:
    """A Rerun TensorData cell (a list holding {'shape': ..., 'buffer': ...}) as a flat array."""
    if value is None:
        return np.array([])
    cell = value[0] if isinstance(value, list) else value
    buf = cell.get("buffer") if isinstance(cell, dict) else cell
    if isinstance(buf, tuple):  # union (type, values)
        buf = buf[1]
    return np.asarray(buf, dtype=np.float64).reshape(-1)
