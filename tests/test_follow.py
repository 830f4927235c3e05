"""Following a car ahead in the ego's lane (docs/model.md, "A car ahead"): the loop keeps behind it instead of going
round it, and the families can start one ahead of the ego (``lead_probability``)."""

import dataclasses

import numpy as np
import pytest

from occ_cosim.core.geometry import PathBox
from occ_cosim.evaluation.runner import simulate
from occ_cosim.sim.episode import LoopConfig
from occ_cosim.vehicle.follow import FollowParams, follow_stop_s_m, lead_vehicle
from occ_cosim.world.scenario import OccludedParams, RandomFlowParams, ScenarioError, TrafficCar, make_scenario
from occ_cosim.world.site import load_site

# The ego's direction's two lanes, each cut at a crosswalk (s 19.5 to 22.5), as a network's lanes are.
LANES = (PathBox(-40.0, 19.5, -1.75, 1.75), PathBox(22.5, 100.0, -1.75, 1.75), PathBox(-40.0, 19.5, 1.75, 5.25),
         PathBox(22.5, 100.0, 1.75, 5.25))


def test_the_car_to_follow_is_the_nearest_ahead_in_the_cars_way_not_coming_towards_it():
    ahead = PathBox(20.0, 24.5, -0.9, 0.9, v_s_mps=3.0)
    farther = PathBox(40.0, 44.5, -0.9, 0.9, v_s_mps=3.0)
    beside = PathBox(10.0, 14.5, 2.6, 4.4, v_s_mps=3.0)      # the next lane: not in its way
    oncoming = PathBox(12.0, 16.5, -0.9, 0.9, v_s_mps=-8.0)  # coming towards it
    behind = PathBox(-10.0, -5.5, -0.9, 0.9, v_s_mps=3.0)
    assert lead_vehicle(5.0, 0.0, 1.85, (farther, beside, oncoming, behind, ahead), LANES) is ahead
    assert lead_vehicle(5.0, 0.0, 1.85, (beside, oncoming, behind), LANES) is None
    # Going round a parked vehicle in the next lane, it follows the car ahead there.
    assert lead_vehicle(5.0, 3.5, 1.85, (ahead, beside), LANES) is beside
    # On the crosswalk, between two lanes' ends, it is still the car ahead.
    crossing = PathBox(18.0, 22.5, -0.9, 0.9, v_s_mps=3.0)
    assert lead_vehicle(5.0, 0.0, 1.85, (crossing,), LANES) is crossing
    # Off the road's car lanes (a car on no lane of the ego's way) it follows nothing.
    assert lead_vehicle(5.0, 7.0, 1.85, (PathBox(10.0, 14.5, 6.1, 7.9, v_s_mps=3.0),), LANES) is None


def test_the_stop_line_behind_a_car_ahead_allows_for_its_braking_a_standstill_gap_and_a_time_gap():
    p = FollowParams()
    standing = PathBox(30.0, 34.5, -0.9, 0.9, v_s_mps=0.0)
    assert follow_stop_s_m(standing, 10.0, 0.0, p) == pytest.approx(30.0 - p.standstill_m)
    moving = dataclasses.replace(standing, v_s_mps=5.0)
    must = 30.0 + 25.0 / (2 * p.lead_decel_mps2) - p.standstill_m
    assert follow_stop_s_m(moving, 10.0, 5.0, p) == pytest.approx(must - p.time_gap_s * 5.0)
    # Closer than the time gap: where it must be able to stop; closer than that: at the bumper (its hardest
    # braking), never behind it, where the speed profile would drop it.
    assert follow_stop_s_m(moving, 26.0, 9.0, p) == pytest.approx(must)
    assert follow_stop_s_m(standing, 29.0, 0.3, p) == pytest.approx(29.0)


def test_the_ego_follows_a_slow_car_in_its_lane_instead_of_going_round_it():
    """A car at 2 m/s starts 12 m ahead of the ego on the parking street: the ego keeps its lane behind it at its
    speed, at least the standstill gap back; before this loop went round it into the opposing lane (l = 2.3 m) and
    drove beside it there."""
    site = load_site("parking")
    sc = make_scenario("random", seed=5, roadmap=site.map)
    lead = TrafficCar("lead.0", 0.0, 2.0, lane="ego", depart_pos_m=sc.ego_start_s_m - site.map.road.s_min + 12.0,
                      keep_lane=True, max_speed_mps=2.0)
    sc = dataclasses.replace(sc, traffic=tuple(sc.traffic) + (lead,))
    res, m = simulate(sc, "oracle", LoopConfig(duration_s=9.0), site=site)
    log = res.log
    assert np.max(np.abs(log["e_m"])) < 0.3 and not m["collision_vehicle"]
    gaps = []
    for tr in res.vehicle_tracks:
        if "lead.0" in tr["ids"]:
            c = np.asarray(tr["corners"][list(tr["ids"]).index("lead.0")])
            s, _ = site.map.frame.to_path(c[:, 0], c[:, 1])
            gaps.append(float(np.min(s)) - float(log["front_s_m"][tr["k"]]))
    assert min(gaps) > FollowParams().standstill_m
    assert log["Ux_mps"][-1] == pytest.approx(2.0, abs=0.3)


def test_the_ego_brakes_for_a_slow_car_it_comes_up_on_fast():
    """The ego at 10 m/s, a car at 2 m/s 8 m ahead: inside the time gap from the start, it brakes (before, the stop
    line fell behind its bumper, was dropped, and the ego drove into the car)."""
    site = load_site("parking")
    sc = dataclasses.replace(make_scenario("random", seed=5, roadmap=site.map), ego_start_speed_mps=8.0)
    lead = TrafficCar("lead.0", 0.0, 2.0, lane="ego", depart_pos_m=sc.ego_start_s_m - site.map.road.s_min + 14.5,
                      keep_lane=True, max_speed_mps=2.0)
    sc = dataclasses.replace(sc, traffic=tuple(sc.traffic) + (lead,))
    _, m = simulate(sc, "oracle", LoopConfig(duration_s=6.0), site=site)
    assert not m["collision_vehicle"] and m["min_vehicle_clearance_m"] > 0.5


def test_the_families_start_a_car_ahead_with_lead_probability_past_the_parked_vehicle_and_off_the_crosswalk():
    for site in ("fremont", "parking"):
        m = load_site(site).map
        cw = m.crosswalk
        for seed in range(30):
            sc = make_scenario("occluded", seed=seed, roadmap=m, occluded_params=OccludedParams(lead_probability=1.0))
            lead = next(c for c in sc.traffic if c.id == "lead.0")
            front = m.road.s_min + lead.depart_pos_m
            in_lane = sc.parked.l_max > m.ego_lane.l_min + 0.5  # Fremont's: in the ego lane; parking's: beside it
            assert (front - 5.0 > sc.parked.s_max or not in_lane) and not (cw.near_s_m - 1.0 < front < cw.far_s_m + 6.0)
            assert lead.lane == "ego" and lead.keep_lane and lead.speed_mps <= lead.max_speed_mps
    plain = make_scenario("random", seed=3, roadmap=m)
    assert plain == make_scenario("random", seed=3, roadmap=m, flow_params=RandomFlowParams(lead_probability=0.0))
    with pytest.raises(ScenarioError, match=r"lead_probability must be in \[0, 1\]"):
        RandomFlowParams(lead_probability=1.5)
    on_crosswalk = TrafficCar("c", 0.0, 3.0, lane="ego", depart_pos_m=cw.near_s_m + 1.0 - m.road.s_min)
    with pytest.raises(ScenarioError, match="depart_pos_m must put it on a lane of the ego's way"):
        on_crosswalk.check_on(m)
