#!/usr/bin/env python3
"""The robustness study (docs/perception.md, "Imperfect perception"): the policies over a grid of perception faults,
on paired seeds: episode i of every setting runs the scenario drawn with seed S + i for every policy, and the oracle
(whose ground truth is never degraded) runs once, fault-free, as every setting's reference. Each setting is one
resumable batch directory (``OUT/none``, ``OUT/latency=0.1``, ...); the script then writes, complete or not at all:

- ``robustness.md`` / ``robustness.csv``: per setting and policy failed_to_yield, collision and deadlock with Wilson
  95 % intervals, reached_goal, and the mean time to goal against the fault-free oracle's (paired, nobody crossed in
  front of either car), with example seeds of every failure;
- ``robustness.png``: one heat map per policy, the settings down, those four measures across.

The default grid varies one fault at a time (latency 0.1 and 0.3 s, dropout 0.1 and 0.3, noise 0.1 and 0.3 m) and
adds them together at 0.1 / 0.1 / 0.1 m; ``--grid full`` runs all 27 combinations of 0, 0.1 and 0.3.

    python scripts/robustness.py --episodes 200 --seed 20420000 --out robustness
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from pathlib import Path

from occ_cosim.core.atomic import atomic_path, write_text
from occ_cosim.evaluation.batch import BatchError, BatchSpec, prepare_out, run_batches
from occ_cosim.evaluation.pairing import paired_times
from occ_cosim.evaluation.workers import Interrupted
from occ_cosim.perception.faults import PerceptionFaults
from occ_cosim.viz.batch_figures import rate
from occ_cosim.world.scenario import OccludedParams, RandomFlowParams

POLICIES = ("baseline", "qmdp", "reach")
LEVELS = (0.0, 0.1, 0.3)
MEASURES = ("failed_to_yield", "collision", "deadlock")


def grid(kind: str) -> list[PerceptionFaults]:
    if kind == "full":
        return [PerceptionFaults(*v) for v in itertools.product(LEVELS, LEVELS, LEVELS)]
    one_at_a_time = [PerceptionFaults()]
    for field in ("latency_s", "dropout", "noise_m"):
        one_at_a_time += [PerceptionFaults(**{field: v}) for v in LEVELS[1:]]
    return one_at_a_time + [PerceptionFaults(0.1, 0.1, 0.1)]


def table(rows_of: dict[str, list[dict]], policies: tuple[str, ...]) -> list[dict]:
    """One record per (setting, policy): the measures' rates and intervals, reached_goal, the paired time ratio."""
    oracle = [r for r in rows_of["none"] if r["policy"] == "oracle"]
    out = []
    for setting, rows in rows_of.items():
        for policy in policies:
            rec = {"perception": setting, "policy": policy}
            for m in MEASURES + ("reached_goal",):
                r = rate(rows, policy, m)
                rec.update({m: r["rate"], f"{m}_lo95": r["lo"], f"{m}_hi95": r["hi"], f"{m}_k": r["k"],
                            f"{m}_seeds": " ".join(map(str, r["seeds"]))})
            rec["episodes"] = rate(rows, policy, "collision")["n"]
            mine = [r for r in rows if r["policy"] == policy]
            t = paired_times(mine + oracle, policy)
            lo, hi = t.get("ci95", (math.nan, math.nan))
            rec.update(pairs=t["n"], time_ratio=t.get("mean_ratio", math.nan), time_ratio_lo95=lo,
                       time_ratio_hi95=hi, not_reached=t["not_reached"])
            out.append(rec)
    return out


def markdown(records: list[dict], spec: BatchSpec) -> str:
    episodes = spec.episodes
    lines = [f"# Robustness: `{spec.scenario}`, {episodes} episodes per setting, seeds {spec.seed} to "
             f"{spec.seed + episodes - 1}", "",
             f"{spec.duration_s:g} s each, {spec.flow.oncoming_rate_per_s:g} oncoming cars per second. Rates with "
             "Wilson 95 % intervals (example seeds of the failures in brackets); time ratio: mean time to goal "
             "against the fault-free oracle's, paired, on the episodes nobody crossed in front of either car.", "",
             "| perception | policy | failed_to_yield | collision | deadlock | reached_goal | time ratio [95 %] "
             "(pairs) |", "|---|---|---|---|---|---|---|"]

    def cell(r, m):
        s = f"{100 * r[m]:.1f} % [{100 * r[m + '_lo95']:.1f}, {100 * r[m + '_hi95']:.1f}]"
        return s + (f" ({r[m + '_seeds']})" if r[m + "_k"] and m != "reached_goal" else "")

    for r in records:
        ratio = (f"{r['time_ratio']:.3f} [{r['time_ratio_lo95']:.3f}, {r['time_ratio_hi95']:.3f}] ({r['pairs']})"
                 if r["pairs"] else "-")
        lines.append(f"| {r['perception']} | {r['policy']} | " + " | ".join(cell(r, m) for m in MEASURES)
                     + f" | {cell(r, 'reached_goal')} | {ratio} |")
    return "\n".join(lines) + "\n"


def figure(path: Path, records: list[dict], policies: tuple[str, ...]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    settings = list(dict.fromkeys(r["perception"] for r in records))
    cols = MEASURES + ("time_ratio",)
    fig, axes = plt.subplots(1, len(policies), figsize=(3.2 * len(policies) + 1.0, 0.42 * len(settings) + 1.6),
                             squeeze=False)
    for ax, policy in zip(axes[0], policies):
        by = {r["perception"]: r for r in records if r["policy"] == policy}
        vals = np.array([[by[s][c] for c in cols] for s in settings], dtype=float)
        # Colour: the rates on 0 to 5 %, the time ratio on 1 to 2 (each column its own scale, one colour map).
        scaled = np.column_stack([np.clip(vals[:, :3] / 0.05, 0, 1), np.clip(vals[:, 3] - 1.0, 0, 1)])
        ax.imshow(np.nan_to_num(scaled, nan=0.0), cmap="Reds", vmin=0, vmax=1, aspect="auto")
        for i, j in itertools.product(range(len(settings)), range(len(cols))):
            v = vals[i, j]
            text = "-" if not math.isfinite(v) else (f"{v:.2f}" if j == 3 else f"{100 * v:.1f}%")
            ax.text(j, i, text, ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(cols)), ["fail. to yield", "collision", "deadlock", "time ratio"], fontsize=7,
                      rotation=20)
        ax.set_yticks(range(len(settings)), settings, fontsize=7)
        ax.set_title(policy, fontsize=10)
    fig.suptitle("Perception faults: rates (red at 5 %) and time against the fault-free oracle (red at 2x)",
                 fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, required=True, help="episodes per setting")
    ap.add_argument("--seed", type=int, required=True, help="episode i uses scenario seed SEED + i")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--family", default="occluded", help="scenario family (default occluded)")
    ap.add_argument("--grid", choices=("axes", "full"), default="axes",
                    help="axes (default): one fault at a time and all three at 0.1; full: every combination")
    ap.add_argument("--policies", default=",".join(POLICIES), help=f"default {','.join(POLICIES)}")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--oncoming-rate", type=float, default=0.05)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--executor", default="local", choices=("local", "ray"))
    ap.add_argument("--ray-address", default=None)
    ap.add_argument("--resume", action="store_true", help="continue the settings' batches of an earlier run")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    policies = tuple(p for p in args.policies.split(",") if p and p != "oracle")
    try:
        traffic = dict(flow=RandomFlowParams(oncoming_rate_per_s=args.oncoming_rate),
                       occluded=OccludedParams(oncoming_rate_per_s=args.oncoming_rate))
        specs = {}
        for faults in grid(args.grid):
            pols = ("oracle",) + policies if not faults.active else policies
            specs[faults.spec] = BatchSpec(args.family, args.episodes, pols, args.seed, args.duration, **traffic,
                                           perception=faults.spec)
        for setting, spec in specs.items():
            prepare_out(spec, args.out / setting, args.resume)
    except (ValueError, BatchError) as exc:
        print(f"robustness.py: error: {exc}", file=sys.stderr)
        return 2
    try:
        rows_of = run_batches(specs, args.out, args.workers, args.executor, args.ray_address, args.resume,
                              progress=not args.quiet)
    except Interrupted as stop:  # SIGINT or SIGTERM: one line, 130 or 143
        print(f"robustness.py: {stop.batch}: {stop}", file=sys.stderr)
        return stop.exit_status
    records = table(rows_of, policies)
    import pandas as pd

    write_text(args.out / "robustness.csv", pd.DataFrame(records).to_csv(index=False))
    text = markdown(records, specs["none"])
    figure(args.out / "robustness.png", records, policies)
    write_text(args.out / "robustness.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
