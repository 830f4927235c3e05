"""Batch figures (docs/replay.md, "Batch figures"): a batch's ``summary.png`` and a report's ``report.png``.

A figure has two panels: the rates per policy with their Wilson 95 % intervals (bars and whiskers; a symmetric log
scale, so that 0 %, 0.3 % and 90 % all read), and the distributions of time to goal per policy (boxes: quartiles
and median, whiskers to 1.5 interquartile ranges, the mean as a dot; the episodes that did not reach the goal are
counted in the label, not drawn). Drawn from a batch's rows (``episodes.csv`` read as dicts of strings).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from occ_cosim.core.stats import wilson

FIGURE_RATES = ("collision", "collision_vehicle", "failed_to_yield", "yield_violation", "deadlock", "reached_goal")


def rate(rows: list[dict], policy: str, metric: str) -> dict:
    """A rate over a policy's finished episodes, with its Wilson 95 % interval and the first seeds that count."""
    ok = [r for r in rows if r["policy"] == policy and r["status"] != "failed"]
    hits = [r for r in ok if r[metric] == "True"]
    lo, hi = wilson(len(hits), len(ok)) if ok else (math.nan, math.nan)
    return {"k": len(hits), "n": len(ok), "rate": len(hits) / len(ok) if ok else math.nan, "lo": lo, "hi": hi,
            "seeds": [int(r["seed"]) for r in hits[:5]]}


def _policies(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(r["policy"] for r in rows))


def draw_rates(ax, groups: list[tuple[str, list[dict]]], metrics=FIGURE_RATES) -> None:
    """Grouped bars: for each metric, one bar per (group, policy) with its Wilson interval."""
    series = [(f"{label}: {p}" if label else p, rows, p) for label, rows in groups for p in _policies(rows)]
    width = 0.8 / max(len(series), 1)
    for i, (name, rows, p) in enumerate(series):
        r = [rate(rows, p, m) for m in metrics]
        x = np.arange(len(metrics)) + (i - (len(series) - 1) / 2) * width
        val = np.array([100 * q["rate"] for q in r])
        err = np.array([[100 * (q["rate"] - q["lo"]) for q in r], [100 * (q["hi"] - q["rate"]) for q in r]])
        ax.bar(x, val, width, yerr=err, capsize=2, label=name)
    ax.set_xticks(np.arange(len(metrics)), metrics, fontsize=8)
    ax.set_ylabel("% of episodes (Wilson 95 %)")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_ylim(0.0, 150.0)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3, axis="y")


def draw_times(ax, groups: list[tuple[str, list[dict]]]) -> None:
    """Time to goal per (group, policy), over the episodes that reached it."""
    data, labels = [], []
    for label, rows in groups:
        for p in _policies(rows):
            ok = [r for r in rows if r["policy"] == p and r["status"] != "failed"]
            t = np.array([float(r["time_to_goal_s"]) for r in ok if r["time_to_goal_s"] not in ("", None)])
            data.append(t if t.size else np.array([np.nan]))
            labels.append(f"{label + ': ' if label else ''}{p}\n{t.size} of {len(ok)} reached")
    ax.boxplot(data, tick_labels=labels, showfliers=True, showmeans=True,
               meanprops=dict(marker="o", markerfacecolor="k", markeredgecolor="k", markersize=3))
    ax.tick_params(axis="x", labelsize=7)
    ax.set_ylabel("time to goal (s)")
    ax.grid(alpha=0.3, axis="y")


def save_figure(path: Path, groups: list[tuple[str, list[dict]]], title: str) -> None:
    import matplotlib.pyplot as plt

    from occ_cosim.viz.plots import save_fig  # sets the headless backend

    n = sum(len(_policies(rows)) for _, rows in groups)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(max(8.0, 1.6 * n + 3.0), 8), dpi=110)
    draw_rates(ax1, groups)
    ax1.set_title(title, fontsize=10)
    draw_times(ax2, groups)
    fig.tight_layout()
    save_fig(fig, path)
