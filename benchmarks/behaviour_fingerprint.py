"""A fingerprint of what the runs record: the proof that a refactor changed no behaviour.

    python benchmarks/behaviour_fingerprint.py [--agents td3,sac] [--steps 600] [--out fp.json]
    python benchmarks/behaviour_fingerprint.py --compare before.json after.json

Every registered strategy runs once under each agent (seed 0, Pendulum, `--steps` env steps of which
a third are random, evaluations every third) as one `klperbench -m` sweep per agent, the way a user
types it. For each run it prints, and writes to `--out`, the SHA-256 of `eval.csv` and of every
recorded series and histogram (their steps and values as float64 bytes), leaving out the wall-clock
series (`perf/...`), which no two runs share. `--compare` names every run and series that differ
between two such files and exits 1 if any does; run it on a checkout before a change and after it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from klperbench.recording.read import read_recording
from klperbench.registry import discover


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return h.hexdigest()[:16]


def fingerprint_run(run_dir: Path) -> dict[str, str]:
    rec = read_recording(run_dir / "recording.rrd")
    out = {"eval.csv": hashlib.sha256((run_dir / "eval.csv").read_bytes()).hexdigest()[:16]}
    for entity, (steps, values) in sorted(rec.scalars.items()):
        if not entity.startswith("perf/"):
            out[entity] = digest(steps, values)
    for entity, charts in sorted(rec.bar_charts.items()):
        out[entity] = digest(*[np.concatenate([[s], v, a]) for s, v, a in charts])
    return out


def sweep(agent: str, strategies: list[str], steps: int, where: Path) -> dict[str, dict[str, str]]:
    cmd = [
        str(Path(sys.executable).with_name("klperbench")),
        "-m",
        f"agent={agent}",
        f"buffer={','.join(strategies)}",
        "env=pendulum",
        "seed=0",
        f"train.total_steps={steps}",
        f"train.start_steps={steps // 3}",
        f"train.eval_every={steps // 3}",
        "train.eval_episodes=1",
        "log.progress=none",
        f"hydra.sweep.dir={where}",
    ]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"the {agent} sweep failed ({p.returncode}):\n{p.stderr[-3000:]}")
    runs = {}
    for status in sorted(where.glob("*/status.json")):
        strategy = OmegaConf.load(status.parent / "config.yaml").buffer.name
        runs[f"{agent}/{strategy}"] = fingerprint_run(status.parent)
    return runs


def compare(before: dict, after: dict) -> int:
    differ = 0
    for run in sorted(set(before) | set(after)):
        a, b = before.get(run), after.get(run)
        if a is None or b is None:
            print(f"{run}: only in {'after' if a is None else 'before'}")
            differ += 1
            continue
        bad = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        print(f"{run}: {'identical' if not bad else 'DIFFERS in ' + ', '.join(bad)} ({len(a)} series)")
        differ += bool(bad)
    print(f"{len(set(before) | set(after)) - differ} of {len(set(before) | set(after))} runs identical")
    return 1 if differ else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", default="td3,sac")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = ap.parse_args()
    if args.compare:
        sys.exit(compare(*(json.loads(p.read_text()) for p in args.compare)))
    runs = {}
    with tempfile.TemporaryDirectory() as d:
        for agent in args.agents.split(","):
            runs.update(sweep(agent, sorted(discover()["strategies"]), args.steps, Path(d) / agent))
    for run, series in runs.items():
        print(run, series["eval.csv"], f"{len(series)} series")
    if args.out:
        args.out.write_text(json.dumps(runs, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
