"""Checkpoints: everything a run's future depends on, written atomically, read back safely.

Layout inside a run directory:

    checkpoints/step_000050000.pt   torch.save of one dict of tensors and plain Python values
    checkpoints/latest.json         {"file", "env_step", "bytes", "sha256", ...}: the one to resume

A checkpoint is written to a temporary file in the same directory, fsynced and renamed; only then is
`latest.json` replaced the same way, and only then are older checkpoints deleted. A crash at any point
leaves `latest.json` naming a complete checkpoint (the new one or the previous one). Reading verifies the
size and SHA-256 recorded in `latest.json` before `torch.load(weights_only=True)`, so a truncated or
altered file gets a CheckpointError naming it, never an unpickling traceback or a silently wrong
resume, and loading never executes code from the file.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import torch
import yaml

from klperbench import __version__, faults
from klperbench.errors import CheckpointError
from klperbench.files import fsync_dir, write_text_atomic

FORMAT = 2  # bump when the dict layout changes; older checkpoints are then refused by name (2: members)
DIRECTORY = "checkpoints"
MANIFEST = "latest.json"

# Keys added since checkpoints were first written, with the value that computes what a checkpoint
# without them computed: absent in the checkpoint and at this value now is the run it was.
ADDED_KEYS = {"buffer.n_step": 1, "relabel.name": "none"}

# Keys that may differ between a checkpoint and the resuming run: they change where and how fast a
# run goes, or how it reports, not what it computes.
RESUMABLE_DIFFERENCES = (
    "threads",
    "resume",
    "log.progress",
    "log.progress_every_s",
    "train.checkpoint_every",
    "train.checkpoint_every_minutes",
    "train.checkpoint_keep",
)


def checkpoint_dir(run_dir: str | Path) -> Path:
    return Path(run_dir) / DIRECTORY


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


def write_json_atomic(path: Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=2), durable=True)


def save(run_dir: str | Path, state: dict, env_step: int, keep: int = 1) -> dict:
    """Write `state` as the run's newest checkpoint; keep the newest `keep`; returns the manifest."""
    directory = checkpoint_dir(run_dir)
    directory.mkdir(parents=True, exist_ok=True)
    name = f"step_{env_step:09d}.pt"
    final, tmp = directory / name, directory / f".{name}.tmp"
    t0 = time.perf_counter()
    try:
        with open(tmp, "wb") as f:
            torch.save(state, f)
            faults.disk_full("checkpoint", env_step, tmp)  # tests: the disk fills during the write
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full disk: the previous checkpoint stays the newest, and the space is freed
        raise
    faults.point("checkpoint-written", env_step)  # tests: a kill between the write and the rename
    os.replace(tmp, final)
    fsync_dir(directory)
    faults.point("checkpoint-renamed", env_step)  # tests: a kill before latest.json names it
    manifest = {
        "file": name,
        "env_step": int(env_step),
        "bytes": final.stat().st_size,
        "sha256": _sha256(final),
        "format": FORMAT,
        "klperbench_version": __version__,
        "seconds_to_write": round(time.perf_counter() - t0, 3),
    }
    write_json_atomic(directory / MANIFEST, manifest)
    newest = sorted(directory.glob("step_*.pt"))
    for old in newest[: max(0, len(newest) - max(1, keep))]:
        old.unlink(missing_ok=True)
    for stale in directory.glob(".step_*.pt.tmp"):  # left by a crash during an earlier write
        stale.unlink(missing_ok=True)
    return manifest


def manifest(run_dir: str | Path) -> dict | None:
    """The newest complete checkpoint's manifest, None if the run has none."""
    path = checkpoint_dir(run_dir) / MANIFEST
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
        for key in ("file", "env_step", "bytes", "sha256"):
            data[key]
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(
            f"{path} is corrupt ({type(e).__name__}: {e}); delete {checkpoint_dir(run_dir)} to start the run over"
        ) from None
    return data


def load(run_dir: str | Path) -> tuple[dict, dict] | None:
    """(state, manifest) of the newest checkpoint after verifying it, or None if there is none."""
    info = manifest(run_dir)
    if info is None:
        return None
    path = checkpoint_dir(run_dir) / info["file"]
    advice = f"delete {checkpoint_dir(run_dir)} to start the run over"
    if not path.exists():
        raise CheckpointError(f"checkpoint {path} named by {MANIFEST} is missing; {advice}")
    size = path.stat().st_size
    if size != info["bytes"]:
        raise CheckpointError(f"checkpoint {path} is truncated or altered: {size} bytes, {info['bytes']} were written; {advice}")
    if _sha256(path) != info["sha256"]:
        raise CheckpointError(f"checkpoint {path} is corrupt: its SHA-256 differs from the one recorded when it was written; {advice}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure to read is one message, not a traceback
        reason = str(e).splitlines()[0][:200] if str(e) else type(e).__name__
        raise CheckpointError(f"checkpoint {path} cannot be read safely ({reason}); {advice}") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(f"checkpoint {path} has format {found!r}, this klperbench reads format {FORMAT}; {advice}")
    return state, info


def _flatten(node, prefix: str = "") -> dict:
    if isinstance(node, dict):
        out = {}
        for k, v in node.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out or {prefix[:-1]: {}}
    return {prefix[:-1]: node}


def config_differences(saved_yaml: str, current_yaml: str) -> list[str]:
    """'key: saved -> current' for every resolved config value that differs and matters."""
    saved, current = _flatten(yaml.safe_load(saved_yaml) or {}), _flatten(yaml.safe_load(current_yaml) or {})
    out = []
    for key in sorted(set(saved) | set(current)):
        if key in RESUMABLE_DIFFERENCES:
            continue
        a, b = saved.get(key, "<absent>"), current.get(key, "<absent>")
        if a != b and not (a == "<absent>" and b == ADDED_KEYS.get(key)):  # a key added since, left unset: the run it was
            out.append(f"{key}: {a!r} in the checkpoint, {b!r} now")
    return out


def check_compatible(state: dict, current_yaml: str, code_versions: dict, where: Path) -> None:
    """Refuse a checkpoint of another run, naming every difference."""
    problems = []
    if state.get("klperbench_version") != __version__:
        problems.append(f"klperbench version: {state.get('klperbench_version')} in the checkpoint, {__version__} now")
    for part, version in code_versions.items():
        saved = state.get("code_versions", {}).get(part)
        if saved != version:
            problems.append(f"{part} code: {saved} in the checkpoint, {version} now")
    problems += config_differences(state.get("config_yaml", ""), current_yaml)
    if problems:
        listed = "; ".join(problems[:12]) + (f"; and {len(problems) - 12} more" if len(problems) > 12 else "")
        raise CheckpointError(
            f"the checkpoint in {where} belongs to a different run, so resuming would not give the run you "
            f"started: {listed}. Run the original command to resume it, or choose a new output directory"
        )
