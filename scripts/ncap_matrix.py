"""A Euro NCAP-style matrix of dart-outs (docs/scenarios.md, "The NCAP matrix"): the ego at 20, 30, 40, 50 and
60 km/h x a child walking at 5 km/h from behind two parked cars into the car's path at 25, 50 and 75 % of its width
(from the nearside) x an adult running at 8 km/h from the far side into its middle, each timed so that without
braking the car would hit the person there; per policy, whether it avoided the impact or the speed it hit at.

    python scripts/ncap_matrix.py --out ncap [--policies oracle,baseline,reach] [--speeds 20,30,40,50,60]

The test track is the script's own: the parking street's cross-section (a 3.5 m lane each way, a 2.4 m kerbside
parking lane and a 2 m sidewalk on both sides) on a 320 m straight with its crosswalk far beyond the test point,
built by netconvert once per test speed with that speed as its limit (the car cruises at the test speed, as the
protocol's driver holds it). Writes OUT/ncap.md and OUT/ncap.json, each complete or absent."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from occ_cosim.core.atomic import check_can_make, write_text
from occ_cosim.core.geometry import PathBox
from occ_cosim.core.params import EgoBody
from occ_cosim.evaluation.runner import simulate
from occ_cosim.sim.episode import LoopConfig
from occ_cosim.world import network
from occ_cosim.world.darting import DartingPedestrian
from occ_cosim.world.scenario import ParkedVehicle, Scenario
from occ_cosim.world.site import load_site
from policies.registry import make_policy, parse_policy_spec

IMPACT_S_M = 120.0   # the test point's station
LEAD_S = 5.0         # the car starts this long (at the test speed) before it would reach the test point
CASES = {            # name: (kind, side it comes from, speed m/s, impact point across the car's front from the right)
    "child 25 %": ("child", "right", 5 / 3.6, 0.25),
    "child 50 %": ("child", "right", 5 / 3.6, 0.50),
    "child 75 %": ("child", "right", 5 / 3.6, 0.75),
    "adult running, far side": ("adult", "left", 8 / 3.6, 0.50),
}
OBSTRUCTION_GAP_M = 1.0  # the child steps out between two parked cars this far apart (its station in the middle)

NODES = """<nodes>
    <node id="west"  x="-40.0" y="1.75" type="priority"/>
    <node id="xwalk" x="250.0" y="1.75" type="priority"/>
    <node id="east"  x="280.0" y="1.75" type="priority"/>
</nodes>"""
EDGE = """    <edge id="{id}" from="{a}" to="{b}" numLanes="3" speed="{v:.4f}">
        <lane index="0" allow="pedestrian" width="2.0"/>
        <lane index="1" allow="custom1" width="2.4"/>
        <lane index="2" allow="passenger" width="3.5"/>
    </edge>"""
CONNECTIONS = """<connections>
    <crossing node="xwalk" edges="eb_approach wb_exit" priority="true" width="3.0"/>
</connections>"""


def build_track(out_dir: Path, speed_mps: float):
    """The test track with ``speed_mps`` as its limit (its plain XML, the built network and its site file)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    name = "track"
    (out_dir / f"{name}.nod.xml").write_text(NODES)
    edges = [("eb_approach", "west", "xwalk"), ("eb_exit", "xwalk", "east"), ("wb_approach", "east", "xwalk"),
             ("wb_exit", "xwalk", "west")]
    (out_dir / f"{name}.edg.xml").write_text(
        "<edges>\n" + "\n".join(EDGE.format(id=i, a=a, b=b, v=speed_mps) for i, a, b in edges) + "\n</edges>")
    (out_dir / f"{name}.con.xml").write_text(CONNECTIONS)
    network.build(name, sources_dir=out_dir)
    site = {"description": f"The NCAP matrix's test track at {3.6 * speed_mps:.0f} km/h", "net_file": f"{name}.net.xml",
            "route": ["eb_approach", "eb_exit"], "frame": {"origin_en_m": [0.0, 0.0], "dir_en": [1.0, 0.0]},
            "goal_s_m": IMPACT_S_M + 30.0, "grid": {"n_ahead": 210, "n_lateral": 66, "tiles_per_m": 3.0}}
    (out_dir / f"{name}.site.json").write_text(json.dumps(site, indent=2))
    return load_site(out_dir / f"{name}.site.json")


def case_scenario(site, speed_mps: float, case: str) -> Scenario:
    """The car at ``speed_mps`` on its lane's centre, LEAD_S from the test point; the person timed to meet its front
    at the case's point across it."""
    kind, side, v_ped, at = CASES[case]
    m, body = site.map, EgoBody()
    size = 0.3 if kind == "child" else 0.5
    front0 = IMPACT_S_M - speed_mps * LEAD_S
    l_impact = -0.5 * body.width_m + at * body.width_m  # across the front, from its right (the nearside) corner
    right_row = next(ln.box for ln in m.parking_lanes if ln.side == "right")
    left_row = next(ln.box for ln in m.parking_lanes if ln.side == "left")
    parked = ()
    if side == "right":  # obstructed: between two parked cars at the kerb, its far side 0.3 m inside their outer side
        half_gap = 0.5 * OBSTRUCTION_GAP_M
        l_lo = right_row.l_min + 0.2
        parked = (ParkedVehicle("obstruction.0", PathBox(IMPACT_S_M - half_gap - 4.5, IMPACT_S_M - half_gap,
                                                         l_lo, l_lo + 1.8)),
                  ParkedVehicle("obstruction.1", PathBox(IMPACT_S_M + half_gap, IMPACT_S_M + half_gap + 4.5,
                                                         l_lo, l_lo + 1.8)))
        start_l, end_l, way = l_lo + 1.8 - 0.5 * size - 0.3, left_row.l_max, 1.0
    else:  # far side: unobstructed, from the left parking lane's middle
        start_l, end_l, way = 0.5 * (left_row.l_min + left_row.l_max), right_row.l_min, -1.0
    t_meet = (IMPACT_S_M - 0.5 * size - front0) / speed_mps  # the front bumper at the person's near edge
    start_s = t_meet - (l_impact - start_l) * way / v_ped
    if start_s < 0.0:
        raise ValueError(f"{case} at {3.6 * speed_mps:.0f} km/h: the person would have to set off before t = 0 "
                         f"(LEAD_S too short)")
    person = DartingPedestrian("ncap", IMPACT_S_M, round(start_l, 4), round(end_l, 4), round(start_s, 4), v_ped, kind)
    return Scenario("ncap", 0, parked=None, also_parked=parked, darting=(person,),
                    ego_start_s_m=front0 - body.cg_to_front_m, ego_start_speed_mps=speed_mps)


def run_matrix(out_dir: Path, policies: list[str], speeds_kmh: list[float]) -> dict:
    results = {}
    for v_kmh in speeds_kmh:
        v = v_kmh / 3.6
        site = build_track(out_dir / f"track_{v_kmh:g}kmh", v)
        for case in CASES:
            scenario = case_scenario(site, v, case)
            for policy in policies:
                _, m = simulate(scenario, policy, LoopConfig(duration_s=LEAD_S + 6.0), site=site)
                results.setdefault(policy, {}).setdefault(f"{v_kmh:g}", {})[case] = {
                    "collision": m["collision"], "avoidable_collision": m["avoidable_collision"],
                    "impact_speed_kmh": None if m["collision_speed_mps"] is None
                    else round(3.6 * m["collision_speed_mps"], 1),
                    "min_person_distance_m": None if m["min_person_distance_m"] is None
                    else round(m["min_person_distance_m"], 3)}
    return results


def markdown(results: dict) -> str:
    lines = ["# NCAP-style matrix", "", "Per policy: the ego's test speed (rows) x the case (columns); `avoided`, or the "
             "speed at first contact (km/h), with the speed reduction from the test speed.", ""]
    for policy, by_speed in results.items():
        lines += [f"## {policy}", "", "| km/h | " + " | ".join(CASES) + " |", "|---|" + "---|" * len(CASES)]
        for v_kmh, cases in by_speed.items():
            cells = []
            for case in CASES:
                r = cases[case]
                cells.append("avoided" if not r["collision"] else
                             f"**{r['impact_speed_kmh']:g}** (-{float(v_kmh) - r['impact_speed_kmh']:.0f})")
            lines.append(f"| {v_kmh} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--policies", default="oracle,baseline,reach")
    ap.add_argument("--speeds", default="20,30,40,50,60", help="test speeds, km/h, comma-separated")
    args = ap.parse_args(argv)
    try:
        speeds = [float(v) for v in args.speeds.split(",")]
    except ValueError:
        ap.error(f"--speeds must be comma-separated numbers in km/h (got {args.speeds!r})")
    if not all(10.0 <= v <= 80.0 for v in speeds):
        ap.error(f"--speeds must each be in [10, 80] km/h (got {args.speeds!r})")
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    for spec in policies:
        try:
            name, settings, _ = parse_policy_spec(spec)
            make_policy(name, **settings)
        except ValueError as exc:
            ap.error(f"--policies: {exc}")
    try:
        check_can_make(args.out, ValueError, "--out", folder=True)
    except ValueError as exc:
        ap.error(str(exc))
    results = run_matrix(args.out / "tracks", policies, speeds)
    write_text(args.out / "ncap.json", json.dumps(results, indent=2) + "\n")
    write_text(args.out / "ncap.md", markdown(results))
    print((args.out / "ncap.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
