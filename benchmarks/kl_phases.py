"""What the trained batches looked like, phase by phase: the KL diagnostic, its mean and spread
terms, the off-policy measure, and for KLPER-family runs the chosen candidate's off-policy measure
over the candidates' median, each averaged within windows of env steps, per task and strategy
(mean ± std over seeds, ddof=1).

    python benchmarks/kl_phases.py SWEEP_DIR [--windows 25000,50000,75000,100000]

Reads each finished run's recording.rrd (klperbench.recording.read) and .hydra/config.yaml; prints
markdown tables. docs/study_td3 was made with it.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

SERIES = {
    "KL to N(0, 0.1 I)": "kl/trained_batch",
    "mean term": "kl/trained_batch_mean_term",
    "spread term": "kl/trained_batch_spread_term",
    "off-policy measure": "offpolicy/trained_batch",
}


def window_means(at: np.ndarray, values: np.ndarray, edges: list[int]) -> list[float]:
    """Mean of the values logged at steps in [edges[i], edges[i+1]) for each window (nan if none)."""
    out = []
    for lo, hi in zip(edges, edges[1:]):
        keep = (at >= lo) & (at < hi)
        out.append(float(values[keep].mean()) if keep.any() else float("nan"))
    return out


def run_phases(run: Path, edges: list[int]) -> dict[str, list[float]]:
    from klperbench.recording.read import read_recording

    scalars = read_recording(run / "recording.rrd").scalars
    out = {name: window_means(*scalars[key], edges) for name, key in SERIES.items() if key in scalars}
    sel, med = scalars.get("klper/offpolicy/selected"), scalars.get("klper/offpolicy/median")
    if sel is not None and med is not None and np.array_equal(sel[0], med[0]):
        out["chosen / median candidate"] = window_means(sel[0], sel[1] / med[1], edges)
    return out


def fmt(values: list[float]) -> str:
    v = np.array([x for x in values if np.isfinite(x)])
    if v.size == 0:
        return "n/a"
    return f"{v.mean():.2f} ± {v.std(ddof=1):.2f}" if v.size > 1 else f"{v[0]:.2f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sweep", type=Path)
    p.add_argument("--windows", default="25000,50000,75000,100000", help="window edges in env steps")
    args = p.parse_args()
    edges = [int(x) for x in args.windows.split(",")]
    table: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for status in sorted(args.sweep.glob("*/status.json")):
        if json.loads(status.read_text()).get("status") != "finished":
            continue
        cfg = OmegaConf.load(status.parent / ".hydra" / "config.yaml")
        table[(cfg.env.name, cfg.buffer.name)].append(run_phases(status.parent, edges))
    windows = [f"{lo // 1000}k-{hi // 1000}k" for lo, hi in zip(edges, edges[1:])]
    names = [*SERIES, "chosen / median candidate"]
    for task in sorted({t for t, _ in table}):
        print(f"\n### {task}\n")
        for name in names:
            rows = [(strategy, runs) for (t, strategy), runs in sorted(table.items()) if t == task and any(name in r for r in runs)]
            if not rows:
                continue
            print(f"{name} (mean ± std over seeds)\n")
            print("| strategy | seeds | " + " | ".join(windows) + " |")
            print("|---|---|" + "---|" * len(windows))
            for strategy, runs in rows:
                have = [r[name] for r in runs if name in r]
                cells = [fmt([h[i] for h in have]) for i in range(len(windows))]
                print(f"| {strategy} | {len(have)} | " + " | ".join(cells) + " |")
            print()


if __name__ == "__main__":
    main()
