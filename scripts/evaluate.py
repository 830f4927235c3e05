#!/usr/bin/env python3
"""The evaluation (docs/metrics.md, "The evaluation"): the ``occluded`` and ``random`` families x the oracle, the
baseline, the study's QMDP and ``reach`` (and any policy named with ``--policies``; or those of ``--only``), paired
by seed: episode i of a family runs the scenario drawn with seed S + i for every policy. Each family is one
resumable batch directory (all cores, or Ray); the script then writes, complete or not at all:

- ``results.md`` / ``results.json``: per family and policy the rates with Wilson 95 % intervals and the means (the
  batch tables), the time to goal against the oracle's, episode by episode, on the episodes where nobody stepped
  onto the crosswalk or into the ego lane in front of either car (``crossed_in_front`` and ``entered_lane_in_front``
  false for both), and the evaluation goals, each
  met or missed by how much, with example episodes (seed, policy) for every miss;
- ``results.png``: the rates with their intervals, and the paired time ratios' distributions.

    python scripts/evaluate.py --episodes 1000 --seed 20261214 --out evaluation
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from occ_cosim.core.atomic import write_text
from occ_cosim.evaluation.batch import BatchError, BatchSpec, prepare_out, run_batches, summarize
from occ_cosim.evaluation.pairing import paired_times
from occ_cosim.viz.batch_figures import draw_rates, rate
from occ_cosim.world.scenario import OccludedParams, RandomFlowParams
from occ_cosim.evaluation.workers import Interrupted

FAMILIES = ("occluded", "random")
POLICIES = ("oracle", "baseline", "qmdp", "reach")
DURATION_S = 30.0  # both families: a careful policy that waits for pedestrians still has time to reach the goal
ONCOMING_RATE = 0.05  # oncoming cars per second by default: one every 20 s, a quiet campus road (heavy: 0.3)
GOAL_RATIO = 1.3  # reach's mean time to goal at most this times the oracle's, paired (stretch: 1.15)
POMDP_RATIO = 1.5  # the learned POMDP's


def _zero_goal(rows: list[dict], family: str, policy: str, metric: str) -> dict:
    r = rate(rows, policy, metric)
    return {"family": family, "policy": policy, "goal": f"{metric} = 0 (Wilson upper bound < 0.4 %)",
            "measured": f"{r['k']} / {r['n']} = {100 * r['rate']:.2f} % [{100 * r['lo']:.2f}, {100 * r['hi']:.2f}]",
            "met": r["k"] == 0 and r["hi"] < 0.004, "examples": r["seeds"]}


def _ratio_goal(times: dict, family: str, policy: str, limit: float) -> list[dict]:
    t = times.get(policy, {"n": 0})
    if not t["n"]:
        return []
    return [{"family": family, "policy": policy, "goal": f"mean time to goal <= {limit} x the oracle's "
             "(paired, nobody crossed in front)",
             "measured": f"{t['mean_ratio']:.3f} [{t['ci95'][0]:.3f}, {t['ci95'][1]:.3f}] over {t['n']} pairs "
                         f"(median {t['median_ratio']:.3f}, 90th percentile {t['p90_ratio']:.3f})",
             "met": t["mean_ratio"] <= limit, "examples": [w["seed"] for w in t["worst"]]}]


def goals(rows: list[dict], family: str, times: dict) -> list[dict]:
    """The evaluation goals: reach yields to everyone it could have yielded to, collides with nobody and nothing,
    never deadlocks, never passes a vehicle stopped beside it before a crosswalk, and loses little time against the
    oracle; the oracle never fails to yield (on ``dart_out``: no avoidable collision, in place of none). On
    ``occluded``,
    the learned POMDP's goals for every ``pomdp`` policy evaluated: no deadlock, failed_to_yield below the
    baseline's (their intervals apart), mean time to goal within POMDP_RATIO times the oracle's."""
    # A dart-out may step in too close for any car (docs/metrics.md): there the goal is no avoidable collision.
    person = "avoidable_collision" if family.split("/")[-1] == "dart_out" else "collision"
    present = {r["policy"] for r in rows}  # with --only, the goals of the policies run
    out = [_zero_goal(rows, family, policy, metric)
           for policy, metric in (("reach", "failed_to_yield"), ("reach", person), ("reach", "collision_vehicle"),
                                  ("reach", "deadlock"), ("reach", "passed_stopped_vehicle"),
                                  ("oracle", "failed_to_yield")) if policy in present]
    out += _ratio_goal(times, family, "reach", GOAL_RATIO)
    if family.split("/")[-1] != "occluded":  # a family's name, or SITE/FAMILY with --sites
        return out
    base = rate(rows, "baseline", "failed_to_yield") if "baseline" in present else None
    for policy in sorted({r["policy"] for r in rows if r["policy"].split(":")[0] == "pomdp"}):
        out.append(_zero_goal(rows, family, policy, "deadlock"))
        f = rate(rows, policy, "failed_to_yield")
        if base is not None:  # the comparison needs the baseline run beside it
            out.append({"family": family, "policy": policy, "goal": "failed_to_yield below the baseline's "
                        "(upper bound below the baseline's lower bound)",
                        "measured": f"{100 * f['rate']:.2f} % [{100 * f['lo']:.2f}, {100 * f['hi']:.2f}] against "
                                    f"{100 * base['rate']:.2f} % [{100 * base['lo']:.2f}, {100 * base['hi']:.2f}]",
                        "met": f["hi"] < base["lo"], "examples": f["seeds"]})
        out += _ratio_goal(times, family, policy, POMDP_RATIO)
    return out


def write_results(out: Path, spec_of: dict, rows_of: dict) -> dict:
    results = {"families": {}, "goals": []}
    md = ["# Evaluation", ""]
    for family, rows in rows_of.items():
        spec = spec_of[family]
        table = summarize(rows)
        policies = list(spec.policies)
        times = {p: paired_times(rows, p) for p in policies if p != "oracle"}
        fam_goals = goals(rows, family, times)
        results["families"][family] = {"episodes": spec.episodes, "seed": spec.seed, "duration_s": spec.duration_s,
                                       "perception": spec.perception,
                                       "table": table.to_dict(orient="records"),
                                       "paired_time": {p: {k: v for k, v in t.items() if k != "ratios"}
                                                       for p, t in times.items()}}
        results["goals"] += fam_goals
        where = f" on `{spec.site}`" if "/" in family else ""
        md += [f"## `{family.split('/')[-1]}`{where}: {spec.episodes} episodes, seeds {spec.seed} to "
               f"{spec.seed + spec.episodes - 1}, "
               f"{spec.duration_s:g} s each, {spec.flow.oncoming_rate_per_s:g} oncoming cars per second"
               + (f", perception faults {spec.perception} (not the oracle's)" if spec.perception != "none" else ""),
               ""]
        # The batch's own table: rates with Wilson 95 % intervals, means +- standard deviation (n).
        md += [line for line in (out / family / "summary.md").read_text().splitlines() if line.startswith("|")]
        md += ["", "Time to goal against the oracle's, paired, on the episodes nobody crossed in front of either car:",
               "", "| policy | pairs | mean ratio [95 %] | median | 90th pct | mean time (oracle) | not reached |",
               "|---|---|---|---|---|---|---|"]
        for p, t in times.items():
            if t["n"]:
                md.append(f"| {p} | {t['n']} | {t['mean_ratio']:.3f} [{t['ci95'][0]:.3f}, {t['ci95'][1]:.3f}] | "
                          f"{t['median_ratio']:.3f} | {t['p90_ratio']:.3f} | {t['mean_time_s']:.2f} s "
                          f"({t['oracle_mean_time_s']:.2f} s) | {t['not_reached']} |")
            else:
                md.append(f"| {p} | 0 | - | - | - | - | {t['not_reached']} |")
        md.append("")
    md += ["## Goals", "", "| family | policy | goal | measured | met | example seeds |", "|---|---|---|---|---|---|"]
    for g in results["goals"]:
        md.append(f"| {g['family']} | {g['policy']} | {g['goal']} | {g['measured']} | "
                  f"{'yes' if g['met'] else '**no**'} | {', '.join(map(str, g['examples'])) or '-'} |")
    md.append("")
    write_text(out / "results.md", "\n".join(md))
    write_text(out / "results.json", json.dumps(results, indent=2) + "\n")
    _figure(out / "results.png", rows_of, spec_of)
    return results


def _figure(path: Path, rows_of: dict, spec_of: dict) -> None:
    import matplotlib.pyplot as plt

    from occ_cosim.viz.plots import save_fig  # sets the headless backend

    metrics = ("collision", "failed_to_yield", "deadlock", "reached_goal")
    fig, axes = plt.subplots(2, len(rows_of), figsize=(6.5 * len(rows_of), 8), dpi=110, squeeze=False)
    for j, (family, rows) in enumerate(rows_of.items()):
        policies = list(spec_of[family].policies)
        ax = axes[0, j]
        draw_rates(ax, [("", rows)], metrics)
        ax.set_title(f"{family}: rates", fontsize=10)
        ax = axes[1, j]
        data, labels = [], []
        for p in policies:
            if p == "oracle":
                continue
            t = paired_times(rows, p)
            if t["n"]:
                data.append(t["ratios"])
                labels.append(f"{p} (n={t['n']})")
        if data:
            ax.boxplot(data, tick_labels=labels, showfliers=True)
            ax.tick_params(axis="x", labelrotation=15, labelsize=8)
        ax.axhline(1.0, color="0.5", lw=0.8)
        ax.axhline(GOAL_RATIO, color="tab:red", lw=0.8, ls="--", label=f"goal {GOAL_RATIO} (reach)")
        if family.split("/")[-1] == "occluded" and any(p.split(":")[0] == "pomdp" for p in policies):
            ax.axhline(POMDP_RATIO, color="tab:purple", lw=0.8, ls=":", label=f"goal {POMDP_RATIO} (pomdp)")
        ax.set_ylabel("time to goal / oracle's (paired)")
        ax.set_title(f"{family}: time lost where nobody crossed in front", fontsize=10)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    save_fig(fig, path)


def family_fits(family: str, site: str) -> bool:
    """Whether a site can hold a family: the multiple-threat family needs two lanes in the ego's direction; every
    other family fits every site."""
    from occ_cosim.world.site import check_site_arg

    return family != "multiple_threat" or check_site_arg(site).map.lanes_per_direction["ego"] >= 2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, required=True, help="episodes per family (1000 for a quoted table)")
    ap.add_argument("--seed", type=int, required=True, help="episode i uses scenario seed SEED + i")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--families", default=",".join(FAMILIES), help="comma-separated (default occluded,random)")
    ap.add_argument("--duration", type=float, default=DURATION_S,
                    help=f"episode length (s, default {DURATION_S:g}: long enough for a careful policy)")
    ap.add_argument("--oncoming-rate", type=float, default=ONCOMING_RATE,
                    help=f"oncoming cars per second in both families (default {ONCOMING_RATE:g}; 0: none; the "
                         "traffic-heavy variant: 0.3)")
    ap.add_argument("--same-way-rate", type=float, default=0.0,
                    help="cars per second driving the ego's way in each lane beside its own (a multi-lane site; "
                         "default 0)")
    ap.add_argument("--behind-rate", type=float, default=0.0,
                    help="cars per second driving the ego's way in its own lane, entering behind it (default 0)")
    ap.add_argument("--lead-probability", type=float, default=0.0,
                    help="the chance of a car ahead of the ego in its own lane at the start (default 0)")
    ap.add_argument("--run-on", action="store_true",
                    help="run every episode to its duration (default: end at the goal once nobody is on a crosswalk)")
    ap.add_argument("--perception", default="none", metavar="latency=S,dropout=P,noise=M",
                    help="perception faults for every policy but the oracle (default none; docs/perception.md)")
    ap.add_argument("--policies", default="", help="policies to add to oracle, baseline, qmdp, reach")
    ap.add_argument("--only", default="", metavar="oracle,P,...",
                    help="run these policies in place of those (the oracle among them: the times are paired "
                         "against its); re-runs one policy after a change to it, the others' rows being unchanged")
    ap.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    ap.add_argument("--executor", default="local", choices=("local", "ray"))
    ap.add_argument("--ray-address", default=None)
    ap.add_argument("--resume", action="store_true", help="continue the family batches of an earlier run")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    ap.add_argument("--site", default="fremont", help="the site (default fremont)")
    ap.add_argument("--sites", default=None,
                    help="comma-separated sites to evaluate one after another (results per site and family, batches "
                         "in OUT/SITE/FAMILY); a family a site cannot hold (multiple_threat on a road with one lane "
                         "each way) is left out there")
    ap.add_argument("--route", help="FROM_EDGE,TO_EDGE through a network file")
    args = ap.parse_args(argv)
    extra = tuple(p for p in args.policies.split(",") if p and p not in POLICIES)
    run = POLICIES + extra
    if args.only:
        run = tuple(dict.fromkeys(p for p in args.only.split(",") if p))
        if "oracle" not in run or args.policies:
            print("evaluate.py: error: --only must name the oracle (the times are paired against it), and "
                  "replaces --policies", file=sys.stderr)
            return 2
    families = tuple(f for f in args.families.split(",") if f)
    sites = [s for s in (args.sites or "").split(",") if s]
    if sites and args.route:
        print("evaluate.py: error: --route names edges of one network; with --sites give each network its own site "
              "file (its route in it)", file=sys.stderr)
        return 2
    try:
        traffic = dict(flow=RandomFlowParams(oncoming_rate_per_s=args.oncoming_rate,
                                             same_way_rate_per_s=args.same_way_rate,
                                             behind_rate_per_s=args.behind_rate,
                                             lead_probability=args.lead_probability),
                       occluded=OccludedParams(oncoming_rate_per_s=args.oncoming_rate,
                                               same_way_rate_per_s=args.same_way_rate,
                                               behind_rate_per_s=args.behind_rate,
                                               lead_probability=args.lead_probability))
        specs = {}
        for site in sites or [args.site]:
            for f in families:
                if sites and not family_fits(f, site):
                    print(f"evaluate.py: {site}: {f} left out (the site cannot hold it)", file=sys.stderr)
                    continue
                key = f"{site}/{f}" if sites else f
                specs[key] = BatchSpec(f, args.episodes, run, args.seed, args.duration, **traffic,
                                       site=site, route=args.route, run_on=args.run_on, perception=args.perception)
    except ValueError as exc:
        print(f"evaluate.py: error: {exc}", file=sys.stderr)
        return 2
    try:
        for family, spec in specs.items():
            prepare_out(spec, args.out / family, args.resume)  # every family's directory checked before any runs
    except BatchError as exc:
        print(f"evaluate.py: error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        rows_of = run_batches(specs, args.out, args.workers, args.executor, args.ray_address, args.resume,
                              progress=not args.quiet)
    except Interrupted as stop:  # SIGINT or SIGTERM: one line, 130 or 143 (docs/metrics.md)
        print(f"evaluate.py: {stop.batch}: {stop}", file=sys.stderr)
        return stop.exit_status
    write_results(args.out, specs, rows_of)  # a missed goal is a result, not an error: the table says it
    print((args.out / "results.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
