"""What the trained batches looked like, phase by phase: the KL diagnostic, its mean and spread
terms, the off-policy measure, and for KLPER-family runs the chosen candidate against the candidates'
true median (the mean of the middle two of 8): its off-policy measure as a ratio, and the age (env steps
since stored) and warm-up (random-action) fraction of both, which say whether the rule picks batches
that are less off-policy or only younger. Each is averaged within windows of env steps, per task and
strategy (mean ± std over seeds, ddof=1).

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


# The KLPER diagnostics logged per update as name/selected and name/median (replay/klper.py): the
# table's name -> (series, what of it, decimals).
CHOICE = {
    "chosen / median candidate": ("klper/offpolicy", "ratio", 2),
    "chosen - median candidate: off-policy measure": ("klper/offpolicy", "difference", 2),
    "of which fewer warm-up rows explain at most": ("klper/warmup", "warm-up bound", 2),
    "age, chosen candidate (env steps)": ("klper/age", "selected", 0),
    "age, median candidate (env steps)": ("klper/age", "median", 0),
    "warm-up fraction, chosen candidate": ("klper/warmup", "selected", 3),
    "warm-up fraction, median candidate": ("klper/warmup", "median", 3),
}
DECIMALS = {name: decimals for name, (_, _, decimals) in CHOICE.items()}
# A warm-up action is uniform on [-1, 1] (in the agent's normalised units) whatever the policy's mu in
# [-1, 1], so a warm-up row's expected A_dot^2 is 1/3 + mu^2 <= 4/3 per dimension: 4/3 / s^2 in the
# off-policy measure's units (s: the exploration std). A candidate with d fewer warm-up rows (as a
# fraction) is at most d * 4/3 / s^2 less off-policy for that reason alone.
WARMUP_ROW_BOUND = 4.0 / 3.0


def run_phases(run: Path, edges: list[int], exploration_std: float | None) -> dict[str, list[float]]:
    from klperbench.recording.read import read_recording

    scalars = read_recording(run / "recording.rrd").scalars
    out = {name: window_means(*scalars[key], edges) for name, key in SERIES.items() if key in scalars}
    for name, (key, which, _) in CHOICE.items():
        sel, med = scalars.get(f"{key}/selected"), scalars.get(f"{key}/median")
        if sel is None or med is None or not np.array_equal(sel[0], med[0]):
            continue
        if which == "warm-up bound":
            if not exploration_std:
                continue
            values = (sel[1] - med[1]) * WARMUP_ROW_BOUND / exploration_std**2
        else:
            values = {"ratio": sel[1] / med[1], "difference": sel[1] - med[1], "selected": sel[1], "median": med[1]}[which]
        out[name] = window_means(sel[0], values, edges)
    return out


def fmt(values: list[float], decimals: int = 2) -> str:
    v = np.array([x for x in values if np.isfinite(x)])
    if v.size == 0:
        return "n/a"
    return f"{v.mean():.{decimals}f} ± {v.std(ddof=1):.{decimals}f}" if v.size > 1 else f"{v[0]:.{decimals}f}"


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
        table[(cfg.env.name, cfg.buffer.name)].append(run_phases(status.parent, edges, cfg.agent.get("expl_noise")))
    windows = [f"{lo // 1000}k-{hi // 1000}k" for lo, hi in zip(edges, edges[1:])]
    names = [*SERIES, *CHOICE]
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
                cells = [fmt([h[i] for h in have], DECIMALS.get(name, 2)) for i in range(len(windows))]
                print(f"| {strategy} | {len(have)} | " + " | ".join(cells) + " |")
            print()


if __name__ == "__main__":
    main()
