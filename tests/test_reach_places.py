"""reach's places off the crosswalks (docs/policies.md, "Places off the crosswalks"): it slows for a person it sees
by the road and for the edge of what it cannot see next to its way, never below its creep speed, in closed-loop
episodes on the shipped sites."""

import numpy as np
import pytest

from occ_cosim.evaluation.runner import simulate
from occ_cosim.sim.episode import LoopConfig
from occ_cosim.world.darting import DartingPedestrian
from occ_cosim.world.scenario import Scenario, make_scenario
from occ_cosim.world.site import load_site

PARKING = load_site("parking")
FREMONT = load_site("fremont")


def _speed_at(log, s_m: float) -> float:
    """The ego's speed as its front bumper reaches station s."""
    return float(log["Ux_mps"][np.searchsorted(log["front_s_m"], s_m)])


def test_reach_creeps_past_a_child_standing_at_the_kerb_and_does_not_stop():
    # A child standing in the parking lane, 0.55 m from the ego lane, in plain view (no parked cars), never moving.
    kid = DartingPedestrian("kid", s_m=15.0, start_l_m=-2.3, end_l_m=-4.5, start_s=100.0, speed_mps=1.0)
    sc = Scenario("kerb", parked=None, darting=(kid,), ego_start_s_m=-30.0, ego_start_speed_mps=8.0)
    sc.check_on(PARKING.map)
    runs = {pol: simulate(sc, pol, LoopConfig(duration_s=15.0), site=PARKING)
            for pol in ("reach", "reach:places=0")}
    (res, m), (res0, m0) = runs["reach"], runs["reach:places=0"]
    front_at_kid = kid.s_m - 0.15  # the child's near side
    assert _speed_at(res0.log, front_at_kid) > 8.0  # crosswalks only: it drives by at the limit
    # It can stop for her, or pass first, whatever she does: 2.6 m/s (creep speed 2, reached on its braking curve).
    assert _speed_at(res.log, front_at_kid) < 3.0
    assert m["min_speed_after_start_mps"] > 2.0 and m["reached_goal"] and not m["collision"]


def test_reach_stops_for_a_person_it_sees_step_out_where_the_crosswalks_only_policy_hits_her():
    # Parking street seed 24200959 (the miss of the evaluation before the places): an adult runs out between a bus
    # and a car at 2.1 m/s and is first seen 7.4 m ahead of the car at 8.1 m/s, when it could still stop (6.3 m).
    sc = make_scenario("dart_out", seed=24200959, roadmap=PARKING.map)
    _, m0 = simulate(sc, "reach:places=0", LoopConfig(duration_s=6.0), site=PARKING)
    assert m0["collision"] and m0["avoidable_collision"]  # it brakes only once she is in its path
    _, m = simulate(sc, "reach", LoopConfig(duration_s=6.0), site=PARKING)
    assert not m["collision"] and m["min_person_distance_m"] > 0.3


def test_reach_slows_passing_the_unobservable_space_in_front_of_a_parked_vehicle():
    """The study's empty scene: the space between the parked vehicle's front and the crosswalk is hidden until the
    car is alongside; somebody there could step out 0.5 m from the car's side."""
    sc = make_scenario("empty", roadmap=FREMONT.map)
    runs = {pol: simulate(sc, pol, site=FREMONT) for pol in ("reach", "reach:v_hidden_mps=0")}
    alongside = {}
    for pol, (res, m) in runs.items():
        log = res.log
        sel = (log["front_s_m"] > sc.parked.s_min) & (log["front_s_m"] < sc.parked.s_max)
        alongside[pol] = float(log["Ux_mps"][sel].min())
        assert m["reached_goal"] and not m["collision"] and not m["deadlock"]
    assert alongside["reach"] < alongside["reach:v_hidden_mps=0"] - 0.5
    assert alongside["reach"] > 1.0  # never waits for what it cannot see
    assert runs["reach"][1]["time_to_goal_s"] > runs["reach:v_hidden_mps=0"][1]["time_to_goal_s"]


@pytest.mark.parametrize("setting", ["places=2", "v_dart_mps=0", "v_hidden_mps=-1", "v_hidden_mps=11"])
def test_the_places_settings_are_range_checked(setting):
    from policies.registry import parse_policy_spec

    key = setting.split("=")[0]
    with pytest.raises(ValueError, match=rf"reach: {key} must be in \["):
        parse_policy_spec(f"reach:{setting}")
