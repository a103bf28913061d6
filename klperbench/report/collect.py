"""Finding runs on disk and grouping them by what differs in their saved configs.

A run is a directory with `.hydra/config.yaml` (written before the job starts), `status.json`
(running / finished / failed) and `eval.csv`. Grouping reads each run's saved config, never its
directory name: keys whose values differ between runs (other than the seed and the keys that do not
change results, IGNORED) define the lines of the report.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from klperbench.config import register_resolvers
from klperbench.recording.table import read_eval_table

log = logging.getLogger("klperbench")

UNREADABLE_STATUS, UNREADABLE_EVAL = "unreadable status", "unreadable eval.csv"  # a run's status when its file is damaged
DAMAGED = (UNREADABLE_STATUS, UNREADABLE_EVAL)
UNREADABLE_CONFIG = (OSError, ValueError, yaml.YAMLError, OmegaConfBaseException)  # what a broken config.yaml raises

# Keys that never separate lines: the seed is what a line averages over; the rest do not change
# results (threads, progress display, logging cadence, checkpoint cadence: a resumed run is the same
# run, tests/run/test_resume.py) or are paths.
IGNORED_PREFIXES = ("seed", "device", "threads", "deterministic", "log.", "hydra.", "train.checkpoint_", "resume")


@dataclass
class SavedRun:
    """A run as the report reads it back from its directory: config.yaml, status.json and eval.csv."""

    path: Path
    config: dict[str, Any]  # flattened, resolved: {"buffer.n_candidates": 8, ...}
    status: str  # finished, failed, running, or "no status" (the job never started training)
    error: str | None = None
    evaluations: list[dict] = field(default_factory=list)
    provenance: dict[str, dict] = field(default_factory=dict)  # status.json's "versions" and "machine", where it has them
    overrides: tuple[str, ...] = ()  # .hydra/overrides.yaml: what the command line set (experiment=claim_klper, ...)

    @property
    def seed(self) -> int:
        return int(self.config.get("seed", 0))

    @property
    def task(self) -> str:
        return str(self.config.get("env.name"))

    @property
    def finished(self) -> bool:
        return self.status == "finished" and bool(self.evaluations)

    @property
    def steps(self) -> np.ndarray:
        return np.array([e["env_step"] for e in self.evaluations], dtype=np.int64)

    @property
    def returns(self) -> np.ndarray:
        return np.array([e["return_mean"] for e in self.evaluations], dtype=np.float64)

    @property
    def recording(self) -> Path:
        return self.path / "recording.rrd"


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, list):
            out[key] = tuple(v)
        else:
            out[key] = v
    return out


def saved_overrides(path: Path) -> tuple[str, ...]:
    """The run's command-line overrides as Hydra saved them; () where the file is missing or not a list."""
    try:
        saved = OmegaConf.load(path / ".hydra" / "overrides.yaml")
    except (OSError, yaml.YAMLError, OmegaConfBaseException):
        return ()
    return tuple(str(o) for o in saved) if isinstance(saved, ListConfig) else ()


def load_run(path: Path) -> SavedRun:
    register_resolvers()  # the saved config's interpolations use them
    cfg = OmegaConf.load(path / ".hydra" / "config.yaml")
    if not isinstance(cfg, DictConfig):
        raise ValueError(f"it holds a {type(cfg).__name__}, not a mapping of settings")
    try:
        config = flatten(OmegaConf.to_container(cfg, resolve=True))
    except Exception:  # an unresolvable interpolation: keep what resolves
        config = flatten(OmegaConf.to_container(cfg, resolve=False))
    status_file = path / "status.json"
    status, error, provenance = "no status", None, {}
    if status_file.exists():
        try:
            s = json.loads(status_file.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            s = None
        if isinstance(s, dict):
            status, error = s.get("status", "no status"), s.get("error")
            provenance = {k: s[k] for k in ("versions", "machine") if isinstance(s.get(k), dict)}
        else:
            status, error = UNREADABLE_STATUS, f"{status_file} is not a JSON object"
    evaluations = []
    if (path / "eval.csv").exists():
        try:
            evaluations = read_eval_table(path / "eval.csv")
        except (ValueError, UnicodeDecodeError) as e:  # truncated, corrupt or foreign: not a result
            status, error = UNREADABLE_EVAL, str(e)
    return SavedRun(path, config, status, error, evaluations, provenance, saved_overrides(path))


def find_runs(paths: list[Path], unreadable: list[str] | None = None) -> list[SavedRun]:
    """Every run directory at or below `paths` (sweep directories or run directories). A run whose saved
    config cannot be read is left out, said in `unreadable` (and logged)."""
    seen, runs = set(), []
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise FileNotFoundError(f"{p} does not exist")
        if not p.is_dir():
            raise FileNotFoundError(
                f"{p} is a file; name a run directory (with .hydra/) or a folder of runs (a sweep)"
                + (f": {p.parent}" if (p.parent / ".hydra" / "config.yaml").exists() else "")
            )
        candidates = [p] if (p / ".hydra" / "config.yaml").exists() else sorted(c.parent.parent for c in p.rglob(".hydra/config.yaml"))
        for c in candidates:
            c = c.resolve()
            if c not in seen:
                seen.add(c)
                try:
                    runs.append(load_run(c))
                except UNREADABLE_CONFIG as e:  # a corrupt .hydra/config.yaml: the run's line is unknown
                    said = f"{c / '.hydra' / 'config.yaml'} cannot be read: {(str(e).splitlines() or [type(e).__name__])[0]}"
                    log.warning("left out: %s", said)
                    if unreadable is not None:
                        unreadable.append(said)
    return runs


def varying_keys(runs: list[SavedRun]) -> list[str]:
    """Config keys whose values differ between the runs, the ignored ones left out."""
    keys = sorted(set().union(*(r.config for r in runs))) if runs else []
    out = []
    for k in keys:
        if k.startswith(IGNORED_PREFIXES) or k in ("env.name",):
            continue
        # a key only some runs have (a strategy's own parameter) varies only if those runs differ in
        # it: the strategy's name already tells the runs with and without it apart
        if len({repr(r.config[k]) for r in runs if k in r.config}) > 1:
            out.append(k)
    return out


@dataclass
class Line:
    """Runs of one task that differ only in their seed: one line of a figure, one row of a table."""

    task: str
    label: str
    settings: dict[str, Any]  # the varying keys' values; env keys only where they vary within the task
    runs: list[SavedRun]  # one per seed
    repeats: list[SavedRun] = field(default_factory=list)  # runs of a seed the line has already: in no number

    @property
    def finished(self) -> list[SavedRun]:
        return [r for r in self.runs if r.finished]

    @property
    def incomplete(self) -> list[SavedRun]:
        return [r for r in self.runs if not r.finished]


def label_of(settings: dict[str, Any]) -> str:
    """'td3 klper' plus the other settings that differ: 'td3 klper n_candidates=4'; a relabeller by its
    name ('td3 klper her'; none is left out)."""
    parts = [str(settings[k]) for k in ("agent.name", "buffer.name") if k in settings]
    for k, v in settings.items():
        if k in ("agent.name", "buffer.name"):
            continue
        if k == "relabel.name":
            parts += [] if v == "none" else [str(v)]
            continue
        short = k.split(".", 1)[1] if k.startswith(("buffer.", "agent.", "relabel.")) else k
        parts.append(f"{short}={v}")
    return " ".join(parts) if parts else "all runs"


NAMED = ("agent.name", "buffer.name", "relabel.name")  # every label says these (relabel only where not none)


def family(r: SavedRun) -> tuple:
    """The agent, strategy and relabeller a run trains with: a label names them, and names a setting only
    where two lines of one family differ in it, so a line is called the same in every report that
    holds it (adding LAP's line to a report renames no other)."""
    return tuple(str(r.config.get(k, "none")) for k in NAMED)


def group(runs: list[SavedRun]) -> list[Line]:
    """Lines: a task's runs that differ only in their seed. The env keys that differ between tasks
    (env.id, env.family, ...) say which task, not which line; those that differ within one task
    (env.action_repeat=1,2,4 on walker-walk) separate its lines as any other setting does. A line's
    label is its agent, strategy and relabeller, and the settings in which it differs from the lines
    of the same three (`family`).

    A seed counts once per line. A second run of it (the same sweep reported twice from two
    directories, or runs that differ only in an ignored key such as `threads`) would count one
    experiment twice, narrowing every interval; it goes to `repeats`, and the line keeps the first
    finished run of that seed (by path), else the first."""
    varying = [k for k in varying_keys(runs) if not k.startswith("env.")]
    always = [k for k in NAMED if k not in varying]
    tasks = {r.task for r in runs}
    env_varying = {t: [k for k in varying_keys([r for r in runs if r.task == t]) if k.startswith("env.")] for t in tasks}
    families: dict[tuple, list[SavedRun]] = {}
    for r in runs:
        families.setdefault(family(r), []).append(r)
    telling = {f: [k for k in varying_keys(rs) if not k.startswith("env.") and k not in NAMED] for f, rs in families.items()}
    lines: dict[tuple, Line] = {}
    for r in sorted(runs, key=lambda r: (not r.finished, str(r.path))):
        settings = {k: r.config[k] for k in always + varying + env_varying[r.task] if k in r.config}
        key = (r.task, tuple((k, repr(v)) for k, v in settings.items()))
        if key not in lines:
            named = {k: r.config[k] for k in (*NAMED, *telling[family(r)], *env_varying[r.task]) if k in r.config}
            lines[key] = Line(r.task, label_of(named), settings, [])
        line = lines[key]
        (line.repeats if r.seed in {k.seed for k in line.runs} else line.runs).append(r)
    for line in lines.values():
        line.runs.sort(key=lambda r: r.seed)
    return sorted(lines.values(), key=lambda l: (l.task, l.label))
