"""The dart_out family (docs/scenarios.md, "The dart_out family"): persons who step into the road between parked
vehicles, away from any crosswalk, held by SUMO on their scripted paths, and the metrics about them."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from occ_cosim.core.params import EgoBody
from occ_cosim.evaluation.runner import simulate
from occ_cosim.sim.episode import LoopConfig
from occ_cosim.world.darting import DartingPedestrian, DartOutParams, sample_dart_out
from occ_cosim.world.scenario import ScenarioError, make_scenario, nominal_time_to_travel_s
from occ_cosim.world.site import default_map, load_site
from occ_cosim.world.sumo_world import SumoWorld, start_pose

PARKING = load_site("parking")


def cli(*args):
    return subprocess.run([sys.executable, "-m", "occ_cosim.cli", *map(str, args)], capture_output=True, text=True)


def _with_person(crossing: bool, seeds=range(100, 200)):
    m = PARKING.map
    for seed in seeds:
        sc = make_scenario("dart_out", seed=seed, roadmap=m)
        if sc.darting and (sc.darting[0].back_after_s is None) == crossing and sc.darting[0].start_s > 1.0:
            return sc
    raise AssertionError("no such scenario in the seeds")


def test_the_family_is_reproducible_and_times_its_persons_on_the_egos_approach():
    """Same seed, same scenario; about one in five with nobody; away from the crosswalk, in a gap of the right
    parking row; each who crosses enters the ego lane while the nominal ego is 0 to 4 s from its station."""
    m, body = PARKING.map, EgoBody()
    assert make_scenario("dart_out", seed=7, roadmap=m) == make_scenario("dart_out", seed=7, roadmap=m)
    scenarios = [make_scenario("dart_out", seed=s, roadmap=m) for s in range(150)]
    persons = [(sc, d) for sc in scenarios for d in sc.darting]
    assert 0.1 < 1 - len(persons) / len(scenarios) < 0.3
    kinds = {d.kind for _, d in persons}
    assert kinds == {"child", "adult"} and any(d.back_after_s is not None for _, d in persons)
    assert any(d.speed_mps > 2.0 for _, d in persons)  # some run
    for sc, d in persons:
        cw = m.crosswalk
        assert d.s_m < cw.near_s_m - 5.0 or d.s_m > cw.far_s_m + 5.0
        right_row = [pv.box for pv in sc.also_parked if pv.box.l_max < m.ego_lane.l_min]
        assert not any(b.s_min < d.s_m < b.s_max for b in right_row)  # in a gap of the row
        if d.back_after_s is None:
            t_in = d.enters_lane_s(m.ego_lane.l_min, m.ego_lane.l_max)
            t_ego = nominal_time_to_travel_s(d.s_m - (sc.ego_start_s_m + body.cg_to_front_m),
                                             sc.ego_start_speed_mps, 2.0, m.speed_limit_mps)
            assert -1e-6 <= t_ego - t_in <= 4.0 + 1e-6


def test_on_a_road_without_a_parking_lane_the_person_steps_out_between_two_vehicles_parked_in_the_ego_lane():
    """Fremont Road has no parking lane: the family parks two vehicles at the ego lane's kerb (a van first for an
    adult) with a gap between them, clear of the crosswalk, and times the person stepping out of the gap (past the
    vehicles' outer side) on the nominal ego's approach, 0 to 4 s from its station."""
    m, body = default_map(), EgoBody()
    assert make_scenario("dart_out", seed=3, roadmap=m) == make_scenario("dart_out", seed=3, roadmap=m)
    lane, cw = m.ego_lane, m.crosswalk
    persons = 0
    for seed in range(120):
        sc = make_scenario("dart_out", seed=seed, roadmap=m)
        first, second = (pv.box for pv in sc.also_parked)
        assert lane.l_min < first.l_min < first.l_max < lane.l_max and first.s_max < second.s_min
        assert all(b.s_max < cw.near_s_m - 1.0 or b.s_min > cw.far_s_m + 1.0 for b in (first, second))
        assert sc.ego_start_s_m + body.cg_to_front_m < first.s_min
        for d in sc.darting:
            persons += 1
            assert first.s_max < d.s_m < second.s_min and (d.s_m < cw.near_s_m - 5.0 or d.s_m > cw.far_s_m + 5.0)
            assert sc.also_parked[0].kind == ("van" if d.kind == "adult" else "car")
            assert d.start_l_m + 0.5 * d.size_m < first.l_max  # hidden in the gap
            if d.back_after_s is None:
                side = max(first.l_max, second.l_max)
                t_out = d.start_s + (side - d.start_l_m - 0.5 * d.size_m) / d.speed_mps
                t_ego = nominal_time_to_travel_s(d.s_m - (sc.ego_start_s_m + body.cg_to_front_m),
                                                 sc.ego_start_speed_mps, 2.0, m.speed_limit_mps)
                assert -0.06 <= t_ego - t_out <= 4.06 or d.start_s == 0.0  # start_s is rounded to 0.1 s
    assert 80 < persons < 110


def test_on_a_long_road_the_dart_out_stands_near_enough_the_goal_for_the_episode():
    """The arterial's road starts 240 m before its goal: the dart-out stands 5 to 80 m before the goal
    (``GOAL_WITHIN_M``), so the ego starts at most 130 m from it, and the oracle and ``reach`` reach it within the
    family's 20 s (before, the pair could stand 200 m back and ``reach`` missed the goal in 15 of 40)."""
    from occ_cosim.world.darting import GOAL_WITHIN_M

    m, body = load_site("arterial").map, EgoBody()
    starts = []
    for seed in range(60):
        sc = make_scenario("dart_out", seed=seed, roadmap=m)
        first, second = (pv.box for pv in sc.also_parked)
        station = 0.5 * (first.s_max + second.s_min)
        assert m.goal_s_m - GOAL_WITHIN_M <= station <= m.goal_s_m - 5.0
        starts.append(m.goal_s_m - sc.ego_start_s_m - body.cg_to_front_m)
    assert max(starts) <= GOAL_WITHIN_M + 50.0 and min(starts) < 60.0 < max(starts)
    far = max(range(60), key=lambda k: starts[k])
    sc = make_scenario("dart_out", seed=far, roadmap=m)
    for policy in ("oracle", "reach"):
        _, summary = simulate(sc, policy, LoopConfig(duration_s=20.0), site=load_site("arterial"))
        assert summary["reached_goal"], (policy, summary["final_s_m"])  # (the oracle may hit the person: it knows
        assert policy == "oracle" or not summary["collision"]           # the crosswalks' rules only)


def test_weaving_round_the_pair_the_mpc_stops_for_its_front_corner_before_it_scrapes_the_second_vehicle():
    """Arterial seed 27200333 with ``pomdp`` (docs/model.md, "What the envelope does not hold"): the car overshoots
    round the first parked vehicle and steers back at its slew limit, heading towards the second. Its centre kept
    near the envelope, the front corner passed the second vehicle at 0.012 m; the MPC now counts the planned
    corner as blocked, and the car brakes and passes it with most of the buffer."""
    site = load_site("arterial")
    sc = make_scenario("dart_out", seed=27200333, roadmap=site.map)
    _, m = simulate(sc, "pomdp", LoopConfig(duration_s=20.0), site=site)
    assert m["min_vehicle_clearance_m"] > 0.25 and not m["collision_vehicle"] and m["reached_goal"], m


def test_beside_the_first_vehicle_the_mpc_still_brakes_for_the_second():
    """Fremont seed 25100190 with ``pomdp``: the car has gone wide round the first vehicle and, steering back, its
    plan cannot keep the buffer where its body is alongside the end of the first and the start of the second. The
    stop the MPC asked for was the near edge of the first, already behind the bumper, so nothing braked and the car
    passed the second at 0.09 m; it is now the second's, and the car brakes, replans and passes with most of the
    buffer."""
    site = load_site("fremont")
    sc = make_scenario("dart_out", seed=25100190, roadmap=site.map)
    res, m = simulate(sc, "pomdp", LoopConfig(duration_s=20.0), site=site)
    first, second = sorted((pv.box for pv in sc.also_parked), key=lambda b: b.s_min)[:2]
    log = res.log
    # Beside the first and still 2 m or more before the second, the stop is the second's (it was the first's).
    front = log["front_s_m"]
    beside = (front > first.s_min + 0.5) & (front < second.s_min - 2.0) & (np.abs(log["blocked_s_m"] - second.s_min) < 0.01)
    assert beside.any()
    assert m["min_vehicle_clearance_m"] > 0.25 and not m["collision_vehicle"] and m["reached_goal"], m


def test_reach_meets_a_fremont_dart_out_and_a_hit_from_the_gap_is_judged_from_its_stepping_out():
    """On Fremont the child in the gap stands in the ego lane from the start, hidden; the oracle, driving on at the
    limit, is hit by the child stepping past the parked cars' side when it can no longer stop (unavoidable);
    reach, slowing for the hidden gap, is not. ``scenario --describe`` times its entry from that side."""
    site = load_site("fremont")
    sc = make_scenario("dart_out", seed=25000023, roadmap=site.map)
    _, m = simulate(sc, "oracle", LoopConfig(duration_s=10.0), site=site)
    assert m["collision"] and not m["avoidable_collision"] and m["collision_speed_mps"] > 8.0
    _, m = simulate(sc, "reach", LoopConfig(duration_s=10.0), site=site)
    assert not m["collision"] and m["min_person_distance_m"] > 0.0
    proc = cli("scenario", "dart_out", "--site", "fremont", "--seed", sc.seed, "--describe")
    assert proc.returncode == 0, proc.stderr
    d, side = sc.darting[0], max(pv.box.l_max for pv in sc.also_parked)
    expected = d.start_s + (side - d.start_l_m - 0.5 * d.size_m) / d.speed_mps
    assert json.loads(proc.stdout)["darting"][0]["enters_ego_lane_s"] == pytest.approx(expected, abs=1e-3)


def test_sumo_holds_a_dart_out_on_its_scripted_path():
    sc = _with_person(crossing=True)
    d, m = sc.darting[0], PARKING.map
    pose = start_pose(m.frame, sc.ego_start_s_m, 0.0, 0.0)
    seen = []
    with SumoWorld(sc, pose, roadmap=m) as world:
        for k in range(int((d.start_s + 3.0) / 0.1)):
            fp = world.step(pose).footprints
            i = fp.ids.index(d.id)
            s, l = m.frame.to_path(fp.center_e_m[i], fp.center_n_m[i])
            seen.append((s, l, d.l_at(0.1 * k)[0], fp.length_m[i], fp.crosswalk_idx[i]))
    s, l, l_plan, size, cw = map(np.array, zip(*seen))
    assert np.allclose(s, d.s_m, atol=1e-9) and np.allclose(l, l_plan, atol=1e-9)
    assert l[-1] > l[0] + 2.0 and np.all(size == d.size_m) and np.all(cw == -1)  # it walked, off the crosswalk


def test_a_stopping_child_turns_back_at_the_kerb_line():
    sc = _with_person(crossing=False)
    d = sc.darting[0]
    t_out = d.start_s + abs(d.end_l_m - d.start_l_m) / d.speed_mps
    assert d.l_at(t_out + d.back_after_s + 10.0) == (d.start_l_m, -1.0)
    assert d.enters_lane_s(PARKING.map.ego_lane.l_min, PARKING.map.ego_lane.l_max) is None


def test_a_policy_meets_a_dart_out_in_a_closed_loop_episode_and_its_metrics_are_recorded():
    sc = _with_person(crossing=True)
    res, m = simulate(sc, "reach", LoopConfig(duration_s=12.0), site=PARKING)
    assert sc.darting[0].id in {pid for tr in res.person_tracks for pid in tr["ids"]}
    assert m["min_person_distance_m"] is not None and m["min_person_distance_m"] > 0.0
    assert not m["collision"] and not m["avoidable_collision"] and m["collision_speed_mps"] is None


def test_dart_out_input_is_checked_with_one_line_errors():
    m = PARKING.map
    with pytest.raises(ScenarioError, match="no station on this site's ego lane holds a parked pair"):
        sample_dart_out(1, DartOutParams(ego_distance_m=(110.0, 120.0)), default_map())
    with pytest.raises(ScenarioError, match=r"ego_distance_m must be in \[11, 120\] on a site without a parking"):
        sample_dart_out(1, DartOutParams(ego_distance_m=(5.0, 8.0)), default_map())  # it would start in the pair
    with pytest.raises(ScenarioError, match=r"gap_min_m must be in \[0.4, 4.6\) on a site without a parking"):
        sample_dart_out(1, DartOutParams(gap_min_m=5.0), default_map())
    with pytest.raises(ScenarioError, match=r"darting d: s_m must be outside \[25, 38\]"):
        DartingPedestrian("d", 31.0, -2.5, 8.0, 1.0, 1.5).check_on(m)
    with pytest.raises(ScenarioError, match=r"darting d: speed_mps must be in \[0.3, 3.5\]"):
        DartingPedestrian("d", 10.0, -2.5, 8.0, 1.0, 5.0)
    with pytest.raises(ScenarioError, match="kind must be one of child, adult"):
        DartingPedestrian("d", 10.0, -2.5, 8.0, 1.0, 1.5, kind="dog")
    with pytest.raises(ScenarioError, match=r"run_mps"):
        sample_dart_out(1, DartOutParams(run_mps=(2.0, 9.0)), m)


def test_scenario_describe_prints_the_dart_out_plan(tmp_path):
    sc = _with_person(crossing=True)
    proc = cli("scenario", "dart_out", "--site", "parking", "--seed", sc.seed, "--describe")
    assert proc.returncode == 0, proc.stderr
    plan = json.loads(proc.stdout)["darting"][0]
    d = sc.darting[0]
    assert plan["id"] == d.id and plan["s"] == d.s_m and plan["start_s"] == d.start_s and plan["kind"] == d.kind
    assert plan["enters_ego_lane_s"] > d.start_s


def test_the_ncap_matrix_times_each_case_to_meet_the_car_and_tells_avoided_from_impact_speed(tmp_path):
    """scripts/ncap_matrix.py on its own test track: at 20 km/h every case is avoided (the child steps out of the
    gap 1.2 s before the impact point, the car stops in 3.3 m); at 60 km/h the nearside child at 25 % is hit, and
    more slowly than the test speed (the loop brakes as soon as it sees it)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    import ncap_matrix

    assert ncap_matrix.main(["--out", str(tmp_path / "ncap"), "--speeds", "20,60", "--policies", "oracle"]) == 0
    table = json.loads((tmp_path / "ncap" / "ncap.json").read_text())["oracle"]
    assert not any(r["collision"] for r in table["20"].values())
    hit = table["60"]["child 25 %"]
    assert hit["collision"] and 0.0 < hit["impact_speed_kmh"] < 60.0
    assert "| 60 | **" in (tmp_path / "ncap" / "ncap.md").read_text()
    sys.path.pop(0)
