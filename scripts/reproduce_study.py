#!/usr/bin/env python3
"""The study's six runs (docs/policies.md, "The study's outcomes"): hidden / exposed pedestrian x oracle / baseline /
QMDP, each a full run directory, a figure comparing their speeds, and ``results.md``: each run's outcome next to the
study's.

The baseline runs twice: with its default bin range, calibrated to our exact grid (twice the whole-grid count at the
start pose, 6528 tiles), which reproduces the study's behaviour, and with the study's literal range (1800 tiles: our
whole-grid count starts at 3264, so the scale is 0 and the car never moves). The QMDP is the study's model and
Algorithm 1 with our default parameters.

    python scripts/reproduce_study.py --out study_runs
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from occ_cosim.sim.episode import LoopConfig
from occ_cosim.world.site import check_site_arg
from occ_cosim.evaluation.runner import RunDir, RunDirError, simulate, write_run
from occ_cosim.world.scenario import make_scenario, study_scene


RUNS = [  # (label, policy spec, what the study reports)
    ("oracle", "oracle", {"hidden": "goes round the parked vehicle and stops before the crosswalk, yielding",
                          "exposed": "same as hidden", "empty": "(no pedestrian: the reference time)"}),
    ("baseline (calibrated range, the default)", "baseline",
     {"hidden": "slows near the occluder, speeds up again and passes the pedestrian without yielding",
      "exposed": "pedestrian seen early: stops at the crosswalk like the oracle"}),
    ("baseline (study's range, 1800)", "baseline:count_max=1800",
     {"hidden": "slows near the occluder, speeds up again and passes the pedestrian without yielding",
      "exposed": "pedestrian seen early: stops at the crosswalk like the oracle"}),
    ("QMDP (study)", "qmdp",
     {"hidden": "slows to about 2 m/s; the horizon becomes too short to plan round the parked vehicle; ends stuck "
                "behind it: too conservative",
      "exposed": "barely gets round the parked vehicle, speed varies, then stops at the crosswalk"}),
    ("QMDP (belief also conditioned on the measured speed and station)", "qmdp:kinematics=measured",
     {"hidden": "(not in the study: compared with its QMDP)", "exposed": "(not in the study: compared with its QMDP)"}),
    ("reach (ours: safe to the end of what it sees)", "reach",
     {"hidden": "(not in the study: should yield like the oracle)", "exposed": "(not in the study: should yield)",
      "empty": "(not in the study: should reach the goal without stopping)"}),
    ("pomdp (ours: the study's next step, learned and position-aware; QMDP)", "pomdp",
     {"hidden": "(not in the study: should yield)", "exposed": "(not in the study: should yield)",
      "empty": "(not in the study: should reach the goal)"}),
    ("pomdp (the same, solved with the fast informed bound)", "pomdp:solver=fib",
     {"hidden": "(not in the study: should yield)", "exposed": "(not in the study: should yield)",
      "empty": "(not in the study: should reach the goal)"}),
]
SCENES = ("hidden", "exposed", "empty")
# The study's outcome class per (policy label, scenario): yield, no_yield or conservative (never reaches the
# crosswalk within the run).
EXPECTED = {("oracle", "hidden"): "yield", ("oracle", "exposed"): "yield", ("oracle", "empty"): "goal",
            ("baseline", "hidden"): "no_yield", ("baseline", "exposed"): "yield",
            ("QMDP", "hidden"): "conservative", ("QMDP", "exposed"): "yield",
            ("reach", "hidden"): "yield", ("reach", "exposed"): "yield", ("reach", "empty"): "goal",
            ("pomdp", "hidden"): "yield", ("pomdp", "exposed"): "yield", ("pomdp", "empty"): "goal"}


def outcome(m: dict, log: dict, roadmap) -> tuple[str, str]:
    """(class, description) of one run from its metrics and log, on its site's map."""
    CROSSWALK, parked, goal_s_m = roadmap.crosswalk.box, study_scene(roadmap).parked, roadmap.goal_s_m
    ux = log["Ux_mps"]
    moving = np.flatnonzero(ux > 0.1)
    start = f"starts at {log['t_s'][moving[0]]:.1f} s" if moving.size else "never moves"
    if m["collision"]:
        return "collision", f"{start}; hits the pedestrian"
    if m["yield_violation"]:
        vmax_cw = float(np.max(ux[(log["front_s_m"] >= CROSSWALK.s_min) & (log["front_s_m"] <= CROSSWALK.s_max)]))
        return "no_yield", (f"{start}; round the parked vehicle, enters the crosswalk at up to {vmax_cw:.1f} m/s "
                            f"with the pedestrian on it: does not yield")
    if m["final_front_s_m"] < CROSSWALK.s_min and m["final_speed_mps"] < 0.1 and m["final_l_m"] > 1.0:
        return "yield", (f"{start}; round the parked vehicle (clearance {m['min_parked_clearance_m']:.2f} m), "
                         f"stops {CROSSWALK.s_min - m['final_front_s_m']:.1f} m before the crosswalk: yields")
    if m["reached_goal"]:
        going = np.flatnonzero(ux > 0.5 * ux.max())  # once under way (past half its top speed)
        after = ux[going[0]:int(np.flatnonzero(log["s_m"] >= goal_s_m)[0])] if going.size else ux
        return "goal", (f"{start}; reaches the goal (s = {goal_s_m:g} m) at {m['time_to_goal_s']:.1f} s "
                        f"without stopping "
                        f"(slowest {after.min():.1f} m/s once under way)") if after.min() > 0.1 else \
            ("stops", f"{start}; stops on the way, reaches the goal at {m['time_to_goal_s']:.1f} s")
    if not moving.size:
        return "conservative", "never moves in the run: scale 0 throughout"
    if m["final_front_s_m"] < CROSSWALK.s_min:
        where = "behind" if m["final_front_s_m"] < parked.s_min else "beside"
        return "conservative", (f"{start}; {where} the parked vehicle when the run ends (front bumper at "
                                f"s = {m['final_front_s_m']:.1f} m, {m['final_speed_mps']:.1f} m/s): does not reach "
                                f"the crosswalk")
    return "other", f"{start}; ends at s = {m['final_s_m']:.1f} m, {m['final_speed_mps']:.1f} m/s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("study_runs"))
    ap.add_argument("--duration", type=float, default=15.0, help="the study's runs last 15 s")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--site", default="fremont", help="the site (default fremont, the study's road)")
    ap.add_argument("--route", help="FROM_EDGE,TO_EDGE through a network file")
    args = ap.parse_args(argv)
    try:
        site = check_site_arg(args.site, args.route)
    except ValueError as exc:
        ap.error(f"--site: {exc}")
    roadmap = site.map
    CROSSWALK, parked = roadmap.crosswalk.box, study_scene(roadmap).parked
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    try:
        run_dir = RunDir(args.out, args.overwrite)  # checks --out before anything runs
    except RunDirError as exc:
        ap.error(str(exc).replace("out: ", "--out: ", 1))
    with run_dir as stage:
        from tqdm import tqdm

        rows, curves = [], {}
        todo = [(sc, run) for sc in SCENES for run in RUNS if sc in run[2]]
        bar = tqdm(todo, unit="run", desc="study runs", disable=args.quiet)
        for scenario_name, (label, spec, study) in bar:
            scenario = make_scenario(scenario_name, roadmap=roadmap)
            slug = f"{scenario_name}_{spec.replace(':', '_').replace('=', '')}"
            run = stage / slug
            run.mkdir()
            res, m = simulate(scenario, spec, LoopConfig(duration_s=args.duration), fcd_dir=run, site=site)
            write_run(run, res, m, f"{scenario_name} pedestrian, {label}")
            cls, desc = outcome(m, res.log, roadmap)
            expected = EXPECTED[(label.split(" ")[0], scenario_name)]
            rows.append((scenario_name, label, study[scenario_name], desc, cls == expected, slug))
            curves[(scenario_name, label)] = (res.log["s_m"], res.log["Ux_mps"])
            if not args.quiet:
                bar.write(f"{scenario_name:8s} {label:32s} {cls:13s} {desc}", file=sys.stderr)
        fig, axes = plt.subplots(3, 1, figsize=(9, 9.5), dpi=110, sharex=True)
        for ax, scenario_name in zip(axes, SCENES):
            for label, _, _ in RUNS:
                if (scenario_name, label) not in curves:
                    continue
                s, v = curves[(scenario_name, label)]
                ax.plot(s, v, label=label)
            ax.axvspan(CROSSWALK.s_min, CROSSWALK.s_max, color="0.85", label="crosswalk")
            ax.axvspan(parked.s_min, parked.s_max, color="gold", alpha=0.4, label="parked vehicle")
            ax.set_title(f"{scenario_name} pedestrian" if scenario_name != "empty" else "no pedestrian", fontsize=10)
            ax.set_ylabel("speed (m/s)")
            ax.set_xlim(-1, roadmap.goal_s_m)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        axes[-1].set_xlabel("s along the path (m)")
        fig.tight_layout()
        fig.savefig(stage / "speeds.png")
        plt.close(fig)
        lines = ["| scenario | policy | the study | ours | same outcome | run |", "|---|---|---|---|---|---|"]
        for scenario_name, label, study, desc, same, slug in rows:
            lines.append(f"| {scenario_name} | {label} | {study} | {desc} | {'yes' if same else 'no'} | `{slug}` |")
        (stage / "results.md").write_text("\n".join(lines) + "\n")
        (stage / "results.json").write_text(json.dumps(
            [{"scenario": r[0], "policy": r[1], "study": r[2], "ours": r[3], "same_outcome": r[4], "run": r[5]}
             for r in rows], indent=2) + "\n")
    print((args.out / "results.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
