"""Batch figures and reports (docs/replay.md, "Batch figures"): a batch's ``summary.png`` beside its
``summary.md``, and ``occ-cosim report DIR...``, several batch directories compared in one table and one figure.

A figure has two panels: the rates per policy with their Wilson 95 % intervals (bars and whiskers; a symmetric log
scale, so that 0 %, 0.3 % and 90 % all read), and the distributions of time to goal per policy (boxes: quartiles
and median, whiskers to 1.5 interquartile ranges, the mean as a dot; the episodes that did not reach the goal are
counted in the label, not drawn).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from occ_cosim.atomic import write_text

FIGURE_RATES = ("collision", "collision_vehicle", "failed_to_yield", "yield_violation", "deadlock", "reached_goal")


class ReportError(ValueError):
    pass


def rate(rows: list[dict], policy: str, metric: str) -> dict:
    """A rate over a policy's finished episodes, with its Wilson 95 % interval and the first seeds that count."""
    from occ_cosim.batch import wilson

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

    from occ_cosim.plots import save_fig  # sets the headless backend

    n = sum(len(_policies(rows)) for _, rows in groups)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(max(8.0, 1.6 * n + 3.0), 8), dpi=110)
    draw_rates(ax1, groups)
    ax1.set_title(title, fontsize=10)
    draw_times(ax2, groups)
    fig.tight_layout()
    save_fig(fig, path)


# -- occ-cosim report --------------------------------------------------------------------------------------------------
def _load(batch_dir: Path) -> tuple[dict, list[dict]]:
    from occ_cosim.batch import read_rows

    for name in ("batch.json", "episodes.csv"):
        if not (batch_dir / name).is_file():
            raise ReportError(f"DIR: {batch_dir} is not a batch directory (no {name}; 'occ-cosim batch' writes one)")
    return json.loads((batch_dir / "batch.json").read_text()), read_rows(batch_dir / "episodes.csv")


def _labels(dirs: list[Path]) -> list[str]:
    """Each directory by its name, or by its path where two names are alike."""
    names = [d.name or str(d) for d in dirs]
    return [str(d) if names.count(n) > 1 else n for d, n in zip(dirs, names)]


def report(dirs: list[Path], out: Path) -> str:
    """Compare batch directories: ``out/report.md``, ``report.csv`` and ``report.png``; returns the Markdown."""
    from occ_cosim.batch import MEANS, RATES, summarize, table_cells

    if not dirs:
        raise ReportError("DIR: name at least one batch directory")
    dirs = [Path(d) for d in dirs]
    loaded = [_load(d) for d in dirs]
    labels = _labels(dirs)
    tables = []
    for label, (manifest, rows) in zip(labels, loaded):
        t = summarize(rows)
        t.insert(0, "batch", label)
        t.insert(2, "seed", manifest.get("seed"))
        t.insert(3, "duration_s", manifest.get("duration_s"))
        tables.append(t)
    import pandas as pd

    table = pd.concat(tables, ignore_index=True)
    md = ["# Report: " + ", ".join(f"`{lab}`" for lab in labels), "",
          "Rates with Wilson 95 % intervals; means +- standard deviation over the episodes where the value exists "
          "(n). Within a batch the policies are paired by seed; between batches they are not unless the seeds and "
          "settings agree.", "",
          "| batch | scenario | seed | policy | episodes | failed | " + " | ".join(RATES) + " | "
          + " | ".join(MEANS) + " |", "|---|---|---|---|---|---|" + "---|" * (len(RATES) + len(MEANS))]
    for _, r in table.iterrows():
        md.append(f"| {r['batch']} | {r['scenario']} | {r['seed']} | {r['policy']} | {r['episodes']} | "
                  f"{r['failed']} | " + " | ".join(table_cells(r)) + " |")
    text = "\n".join(md) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "report.md", text)
    write_text(out / "report.csv", table.to_csv(index=False))
    save_figure(out / "report.png", [(lab, rows) for lab, (_, rows) in zip(labels, loaded)],
                "batches compared: " + ", ".join(labels))
    return text
