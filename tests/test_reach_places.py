"""reach's places off the crosswalks (docs/policies.md, "Places off the crosswalks"): it slows for a person it sees
by the road and for the edge of what it cannot see next to its way, never below its creep speed, in closed-loop
episodes on the shipped sites."""

import math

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
    (res, m), (res0, _) = runs["reach"], runs["reach:places=0"]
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


# -- the pieces, on data of their own --------------------------------------------------------------------------------
def _walker_on_crosswalk(l_m: float, v_l_mps: float):
    from policies.base import PersonSeen

    return PersonSeen("w", s_m=45.0, l_m=l_m, length_m=0.5, width_m=0.5, v_l_mps=v_l_mps, on_crosswalk=True)


def test_a_walker_lost_on_a_wide_crosswalk_is_kept_on_it_at_three_quarters_of_her_measured_pace():
    from occ_cosim.core.geometry import PathBox
    from policies.reach import LOST_PACE, ReachPolicy, _still_crossing

    box = PathBox(43.5, 46.5, -5.0, 15.0)  # a 20 m crossing
    crosswalks = [type("Crosswalk", (), {"box": box})()]
    q = _walker_on_crosswalk(l_m=5.0, v_l_mps=1.2)  # lost in the middle; her measured 1.2 m/s may be 15 % fast
    # At her measured pace she is off it (and 1 m past) at 9.4 s; at 75 % of it, 11.4 s.
    t_full, t_kept = (15.0 + 0.25 + 1.0 - 5.0) / 1.2, (15.0 + 0.25 - 5.0) / (LOST_PACE * 1.2)
    assert _still_crossing(q, t_kept - 0.1, crosswalks) and not _still_crossing(q, t_kept + 0.1, crosswalks)
    policy = ReachPolicy()
    assert policy._seen_reach_s([(t_full + 0.5, q)], box) == 0.0  # still on it, as far as the car knows
    assert policy._seen_reach_s([(t_kept + 2.0, q)], box) == math.inf  # gone, at any pace
    standing = _walker_on_crosswalk(l_m=5.0, v_l_mps=0.0)
    assert not _still_crossing(standing, 1.0, crosswalks)  # no pace to carry her on: t_memory_s decides
    # One who may stand still on it first (t_pause_s) is kept that much longer, and is where she paused.
    assert _still_crossing(q, t_kept + 3.9, crosswalks, pause_s=4.0)
    assert not _still_crossing(q, t_kept + 4.1, crosswalks, pause_s=4.0)
    pausing = ReachPolicy(t_pause_s=4.0)
    assert pausing._seen_reach_s([(t_kept + 2.0, q)], box) == 0.0
    assert pausing._seen_reach_s([(t_kept + 6.0, q)], box) == math.inf


def test_the_places_cap_replaces_a_crosswalk_cap_only_where_it_allows_less_and_keeps_the_stop_line():
    from occ_cosim.core.params import EgoBody
    from policies.base import CarLimits, PolicyInput, SpeedCommand
    from policies.reach import ReachPolicy

    body = EgoBody()
    obs = PolicyInput(speed_mps=8.0, s_m=10.0 - body.cg_to_front_m, n_unobservable=0, ped_detected=False,
                      car=CarLimits(body, 8.33, 2.0, 7.0))  # front bumper at s = 10
    crosswalk = SpeedCommand(1.0, stop_s_m=30.0, v_cap_mps=2.0, cap_s_m=25.0, cap_decel_mps2=4.0, cap_end_s_m=30.0)
    nearer = (3.0, 12.0, 4.0, 14.0)   # allows sqrt(9 + 16) = 5 m/s now, the crosswalk's sqrt(4 + 120) = 11.1
    farther = (3.0, 40.0, 4.0, 42.0)
    merged = ReachPolicy._slower(obs, crosswalk, nearer)
    assert (merged.v_cap_mps, merged.cap_s_m, merged.cap_decel_mps2, merged.cap_end_s_m) == nearer
    assert merged.stop_s_m == 30.0
    assert ReachPolicy._slower(obs, crosswalk, farther) == crosswalk
    assert ReachPolicy._slower(obs, SpeedCommand(1.0), None) == SpeedCommand(1.0)


def test_the_time_to_cover_under_a_cap_is_where_the_capped_track_gets_to():
    from occ_cosim.vehicle.speed import capped_front_track, capped_time_to_cover, time_to_cover

    cap = (2.0, 12.0, 4.0, 16.0)  # 2 m/s from s = 12 to 16, on a 4 m/s^2 curve
    for front, v0, d in ((0.0, 8.0, 10.0), (0.0, 8.0, 25.0), (13.0, 2.0, 6.0), (20.0, 0.0, 3.0)):
        t = capped_time_to_cover(front, v0, d, 2.0, 8.33, *cap)
        s_t, _ = capped_front_track(front, v0, 2.0, 8.33, np.array([t]), *cap)
        assert abs(s_t[0] - (front + d)) < 1e-6
        assert t >= time_to_cover(v0, d, 2.0, 8.33) - 1e-9  # never sooner than without the cap
    assert capped_time_to_cover(0.0, 8.0, 25.0, 2.0, 8.33, *cap) > time_to_cover(8.0, 25.0, 2.0, 8.33) + 1.0
    assert capped_time_to_cover(0.0, 5.0, 7.0, 2.0, 8.33) == time_to_cover(5.0, 7.0, 2.0, 8.33)


def test_a_walker_pausing_unseen_on_the_crosswalk_is_waited_for_with_t_pause_s():
    # The parking street's random seed 20760088 (docs/policies.md, "A walker who pauses unseen"): she stands 6.5 s
    # in the crosswalk's part a parked car hides. The default forgets her once she would have walked off it and
    # fails to yield; remembered for the families' longest pause, she is waited for.
    sc = make_scenario("random", seed=20760088, roadmap=PARKING.map)
    runs = {pol: simulate(sc, pol, LoopConfig(duration_s=25.0), site=PARKING)[1]
            for pol in ("reach", "reach:t_pause_s=8")}
    assert runs["reach"]["failed_to_yield"]
    assert not runs["reach:t_pause_s=8"]["failed_to_yield"]
    assert not runs["reach:t_pause_s=8"]["collision"] and not runs["reach:t_pause_s=8"]["deadlock"]


def test_a_pausing_walker_is_kept_only_while_her_way_on_the_crosswalk_is_hidden():
    from occ_cosim.core.geometry import PathBox
    from policies.reach import _may_pause_unseen

    box = PathBox(43.5, 46.5, -5.0, 15.0)
    crosswalks = [type("Crosswalk", (), {"box": box})()]
    q = _walker_on_crosswalk(l_m=5.0, v_l_mps=1.2)  # walking to +l: at 75 % of 1.2 m/s she is at l = 9.5 after 5 s

    def tiles(*centres):  # unobservable tiles of a tenth of a metre at these (s, l)
        return np.array([c[0] for c in centres], float), np.array([c[1] for c in centres], float), 0.05

    assert not _may_pause_unseen(q, 5.0, tiles(), crosswalks)  # all in view: she would be seen standing
    assert _may_pause_unseen(q, 5.0, tiles((45.0, 8.0)), crosswalks)  # on her way, hidden
    assert not _may_pause_unseen(q, 5.0, tiles((45.0, 12.0)), crosswalks)  # beyond where she could have got
    assert not _may_pause_unseen(q, 5.0, tiles((45.0, 2.0)), crosswalks)  # behind her last sighting
    assert not _may_pause_unseen(q, 5.0, tiles((50.0, 8.0)), crosswalks)  # off the crosswalk
