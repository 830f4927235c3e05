"""Policies against the oracle, episode by episode (docs/metrics.md, "The evaluation"): the time to goal of a policy
over the oracle's on the same seed, on the episodes where nobody stepped onto a crosswalk in front of either car
(where a policy may rightly lose time, the times are not compared). Used by ``scripts/evaluate.py`` and
``scripts/robustness.py`` on a batch's rows (``episodes.csv`` read as dicts of strings)."""

from __future__ import annotations

import math

import numpy as np


def _b(v: str) -> bool:
    return v == "True"


def _f(v: str) -> float:
    return float(v) if v not in ("", None) else math.nan


def _in_front(row: dict) -> bool:
    return _b(row["crossed_in_front"]) or _b(row.get("entered_lane_in_front", ""))


def paired_times(rows: list[dict], policy: str) -> dict:
    """Time to goal of ``policy`` against the oracle's on the episodes nobody crossed in front of either car (on a
    crosswalk, or into the ego lane off one: a batch from before that metric has no column for it)."""
    by = {(r["episode"], r["policy"]): r for r in rows if r["status"] != "failed"}
    ratios, missed = [], []
    for (ep, pol), r in by.items():
        if pol != policy or (ep, "oracle") not in by:
            continue
        o = by[(ep, "oracle")]
        if _in_front(r) or _in_front(o) or not _b(o["reached_goal"]):
            continue
        if not _b(r["reached_goal"]):
            missed.append(int(r["seed"]))
            continue
        ratios.append((_f(r["time_to_goal_s"]) / _f(o["time_to_goal_s"]), int(r["seed"]),
                       _f(r["time_to_goal_s"]), _f(o["time_to_goal_s"])))
    if not ratios:
        return {"n": 0, "not_reached": len(missed), "not_reached_seeds": missed[:5]}
    q = np.array([x[0] for x in ratios])
    t_p, t_o = np.array([x[2] for x in ratios]), np.array([x[3] for x in ratios])
    half = 1.96 * q.std(ddof=1) / math.sqrt(len(q)) if len(q) > 1 else math.nan
    worst = sorted(ratios, reverse=True)[:3]
    return {"n": len(q), "mean_ratio": float(q.mean()), "ci95": [float(q.mean() - half), float(q.mean() + half)],
            "median_ratio": float(np.median(q)), "p90_ratio": float(np.percentile(q, 90)),
            "ratio_of_means": float(t_p.mean() / t_o.mean()), "mean_time_s": float(t_p.mean()),
            "oracle_mean_time_s": float(t_o.mean()), "not_reached": len(missed), "not_reached_seeds": missed[:5],
            "worst": [{"seed": s, "ratio": round(r, 3), "time_s": tp, "oracle_s": to} for r, s, tp, to in worst],
            "ratios": q.tolist()}
