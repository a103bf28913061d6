"""Drawing: curves with their seed spread (learning curves, the paper's Figs. 1 and 3; KL curves,
Figs. 2 and 4; a strategy's declared series, one panel per key) and ablation plots, each saved as PNG
and SVG. report/figures.py decides what is drawn."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, never a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

FIGSIZE, DPI = (8, 5), 100  # 800 x 500 pixel PNGs
FEW_POINTS = 12  # lines with at most this many points get markers
TITLE_WIDTH = 80  # characters of a title line that fit the figure's width at the default font


def save(fig, out: Path, stem: str) -> list[Path]:
    paths = [out / f"{stem}.png", out / f"{stem}.svg"]
    fig.savefig(paths[0], dpi=DPI)
    fig.savefig(paths[1])
    plt.close(fig)
    return paths


def mean_and_interval(curves: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Curves on the steps all of them share: (steps, mean over runs, half-width of the mean's 95%
    Student t interval, t_{0.975, n-1} s / sqrt(n)); zero width for one run."""
    from klperbench.report.compare import mean_half_width

    common = curves[0][0]
    for s, _ in curves[1:]:
        common = np.intersect1d(common, s)
    stacked = np.stack([v[np.searchsorted(s, common)] for s, v in curves])
    n = len(curves)
    if n < 2:
        return common, stacked.mean(0), np.zeros(common.shape)
    half = mean_half_width(stacked, axis=0)
    return common, stacked.mean(0), half


def curve_figure(task: str, series: dict[str, list[tuple[np.ndarray, np.ndarray]]], ylabel: str, title: str):
    fig, ax = plt.subplots(figsize=FIGSIZE)
    _draw(ax, series)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.set_title(textwrap.fill(title, TITLE_WIDTH))  # a long title wraps instead of running off the figure
    fig.tight_layout()
    return fig


def _draw(ax, series: dict[str, list[tuple[np.ndarray, np.ndarray]]]) -> None:
    """Each label's mean curve over its runs with the 95% t-band of the mean."""
    for label, curves in series.items():
        if not curves:
            continue
        steps, mean, half = mean_and_interval(curves)
        few = steps.size <= FEW_POINTS  # a line of a few points is drawn with markers, one point is visible
        (line,) = ax.plot(steps, mean, label=f"{label} (n={len(curves)})", marker="o" if few else None, markersize=4)
        ax.fill_between(steps, mean - half, mean + half, color=line.get_color(), alpha=0.2, linewidth=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def panels_figure(task: str, panels: dict[str, dict[str, list[tuple[np.ndarray, np.ndarray]]]], title: str):
    """One `curve_figure` panel per key (two columns), each line with its 95% t-band over seeds."""
    n = len(panels)
    cols = 1 if n == 1 else 2
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(FIGSIZE[0], max(FIGSIZE[1], 3 * rows)), squeeze=False)
    for ax, (key, series) in zip(axes.flat, panels.items()):
        _draw(ax, series)
        ax.set_title(key, fontsize=9)
        ax.set_xlabel("environment steps", fontsize=8)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(textwrap.fill(title, TITLE_WIDTH))
    fig.tight_layout()
    return fig


def binned(steps: np.ndarray, values: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of `values` within each [edges[i], edges[i+1]) bin, at the bin's right edge: a smoothed
    KL curve on the evaluation grid."""
    idx = np.searchsorted(edges, steps, side="right") - 1
    keep = (idx >= 0) & (idx < len(edges) - 1)
    sums = np.bincount(idx[keep], weights=values[keep], minlength=len(edges) - 1)
    counts = np.bincount(idx[keep], minlength=len(edges) - 1)
    ok = counts > 0
    return edges[1:][ok], sums[ok] / counts[ok]


def ablation_figure(task: str, param: str, points: dict[str, dict[float, list[float]]]):
    """Final return against an ablated parameter: mean and std over seeds, one line per group."""
    fig, ax = plt.subplots(figsize=FIGSIZE)
    for label, by_value in points.items():
        xs = sorted(by_value)
        means = [np.mean(by_value[x]) for x in xs]
        stds = [np.std(by_value[x], ddof=1) if len(by_value[x]) > 1 else 0.0 for x in xs]  # sample std
        ax.errorbar(xs, means, yerr=stds, marker="o", capsize=4, label=label)
    if param.endswith("n_candidates"):
        ax.set_xscale("log", base=2)
    ax.set_xlabel(param)
    ax.set_ylabel("final return (mean of the last evaluations)")
    ax.set_title(f"{task}: final return against {param}")
    ax.grid(alpha=0.3)
    if len(points) > 1:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
