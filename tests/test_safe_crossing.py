"""Safe crossing: the car's own last line of defence (in real SUMO), the policies' stop lines and speed caps, and
the reachability policy ``reach`` (its arithmetic by hand, its logic on a scripted world, the study's scenes in
SUMO)."""

import math

import numpy as np
import pytest

from occ_cosim.sim.episode import Episode, LoopConfig
from occ_cosim.world.site import default_map
from occ_cosim.evaluation.runner import simulate
from occ_cosim.world.scenario import OccludedParams, Scenario, WalkingPedestrian, make_scenario
from occ_cosim.world.scripted_world import ScriptedActor, ScriptedWorld
from occ_cosim.vehicle.speed import time_to_cover
from policies.reach import ReachPolicy
from policies.registry import REGISTERED, parse_policy_spec
from policies.base import SpeedCommand, SpeedPolicy

CROSSWALK = default_map().crosswalk


class _Slow(SpeedPolicy):
    """A fifth of the desired speed (2 m/s), and no more."""

    name = "slow_test"

    def scale(self, obs) -> float:
        return 0.2


def test_a_pedestrian_walking_into_the_path_of_a_car_already_on_the_crosswalk_is_braked_for():
    """In SUMO: the car crosses at 2 m/s; a pedestrian from the right sidewalk steps onto the crosswalk after the
    car's front bumper is past the near edge (so the crosswalk stop no longer applies) and walks into its path. The
    car stops short of it; before the last line of defence it drove on and passed 0.16 m from the pedestrian (with
    a departure 0.5 s earlier, it hit it). (A departure 0.2 s earlier, and the car stops before the crosswalk.)"""
    REGISTERED[_Slow.name] = _Slow
    try:
        walker = WalkingPedestrian("w", depart_s=6.8, from_side="right", start_s_m=17.0, end_s_m=30.0,
                                   speed_mps=1.3)
        res, m = simulate(Scenario("walk_in", parked=None, walkers=(walker,)), _Slow.name, LoopConfig(duration_s=25.0))
    finally:
        del REGISTERED[_Slow.name]
    log, t = res.log, res.log["t_s"]
    t_front_on = t[np.flatnonzero(log["front_s_m"] >= CROSSWALK.near_s_m)[0]]
    t_step_on = next(tr["t_s"] for tr in res.person_tracks if (tr["crosswalk_idx"] >= 0).any())
    assert t_step_on > t_front_on                          # it stepped on with the car already on the crosswalk
    assert not m["collision"] and m["min_person_distance_m"] > 0.5
    on = t >= t_front_on
    assert log["Ux_mps"][on].min() < 0.05                  # stopped for it, on the crosswalk
    assert m["final_front_s_m"] > CROSSWALK.far_s_m + 2.0  # and drove on once it had crossed


class _CapAt(SpeedPolicy):
    name = "cap_at"

    def __init__(self, command: SpeedCommand) -> None:
        self.cmd = command

    def command(self, obs) -> SpeedCommand:
        return self.cmd


def test_a_policy_may_command_a_stop_line_and_a_speed_cap_from_a_station():
    world = ScriptedWorld([])
    stop = Episode(Scenario("s", parked=None), _CapAt(SpeedCommand(1.0, stop_s_m=30.0)), world,
                   LoopConfig(duration_s=15.0)).run().log
    assert stop["front_s_m"].max() < 30.0 and stop["front_s_m"][-1] > 28.5 and stop["Ux_mps"][-1] < 0.05
    cap = Episode(Scenario("c", parked=None), _CapAt(SpeedCommand(1.0, v_cap_mps=3.0, cap_s_m=25.0)),
                  ScriptedWorld([]), LoopConfig(duration_s=15.0)).run().log
    past = cap["front_s_m"] > 26.0
    assert cap["Ux_mps"][~past].max() > 6.0                 # free before the cap's station ...
    assert cap["Ux_mps"][past].max() < 3.0 + 0.05           # ... at most 3 m/s from it on
    with pytest.raises(ValueError, match="v_cap_mps must be >= 0"):
        SpeedCommand(1.0, v_cap_mps=-1.0)


# -- reach: arithmetic -------------------------------------------------------------------------------------------------
def test_time_to_cover_accelerates_to_the_limit_then_cruises():
    assert time_to_cover(0.0, 4.0, 2.0, 10.0) == pytest.approx(2.0)        # 4 = 2 t^2 / 2
    assert time_to_cover(10.0, 30.0, 2.0, 10.0) == pytest.approx(3.0)      # at the limit already
    # From 6 m/s: 2 s to reach 10 m/s over 16 m, then 14 m at 10 m/s.
    assert time_to_cover(6.0, 30.0, 2.0, 10.0) == pytest.approx(2.0 + 1.4)
    assert time_to_cover(5.0, 0.0, 2.0, 10.0) == 0.0


def test_a_speed_cap_from_a_station_is_approached_on_the_commanded_braking_curve():
    """reach's a_plan_mps2 is the deceleration of the curve down to its creep speed: a firmer one brakes later."""
    def first_slow(decel):
        cmd = SpeedCommand(1.0, v_cap_mps=2.0, cap_s_m=40.0, cap_decel_mps2=decel)
        log = Episode(Scenario("c", parked=None, ego_start_speed_mps=10.0), _CapAt(cmd), ScriptedWorld([]),
                      LoopConfig(duration_s=6.0)).run().log
        return log["front_s_m"][np.flatnonzero(log["v_ref_mps"] < 9.9)[0]]
    # The curve v^2 = 2^2 + 2 a d falls below 9.9 m/s at d = (9.9^2 - 4) / (2 a): 18.8 m before the station at
    # 2.5 m/s^2, 7.8 m at 6.
    assert first_slow(2.5) == pytest.approx(40.0 - 94.01 / 5.0, abs=0.15)
    assert first_slow(6.0) == pytest.approx(40.0 - 94.01 / 12.0, abs=0.15)


def test_reach_settings_are_set_in_the_spec_and_checked():
    name, settings, _ = parse_policy_spec("reach:v_ped_max_mps=1.5:t_react_s=0.3:a_plan_mps2=2.5")
    assert name == "reach" and settings == {"v_ped_max_mps": 1.5, "t_react_s": 0.3, "a_plan_mps2": 2.5}
    with pytest.raises(ValueError, match="v_ped_max_mps must be in"):
        parse_policy_spec("reach:v_ped_max_mps=-1")


# -- reach: logic on a scripted world ----------------------------------------------------------------------------------
def _reach_run(actors, duration_s=15.0, start_speed=0.0, parked=None):
    sc = Scenario("scripted", parked=None, ego_start_speed_mps=start_speed)
    return Episode(sc, ReachPolicy(), ScriptedWorld(actors), LoopConfig(duration_s=duration_s)).run()


def test_reach_does_not_slow_where_it_sees_the_crosswalk_clear():
    free = _reach_run([], start_speed=10.0).log
    assert free["Ux_mps"].min() > 9.9 and np.all(np.isnan(free["blocked_s_m"]))


def test_reach_waits_for_a_pedestrian_it_sees_at_the_kerb_and_goes_when_it_walks_away():
    # Stands at the right kerb beside the crosswalk for 9 s, then walks away along the sidewalk at 1.3 m/s.
    kerb = ScriptedActor("k", True, 21.0, -2.3, 0.5, 0.5, leave_s=9.0)
    away = ScriptedActor("a", True, 21.0, -2.3, 0.5, 0.5, v_s_mps=1.3, appear_s=9.0)
    res = _reach_run([kerb, away], duration_s=20.0)
    log, t = res.log, res.log["t_s"]
    waiting = t < 9.0
    assert log["front_s_m"][waiting].max() < CROSSWALK.near_s_m  # held before the crosswalk while it stood there
    assert log["Ux_mps"][(t > 7.0) & waiting].max() < 0.1        # at rest there
    assert log["front_s_m"][-1] > CROSSWALK.far_s_m + 5.0         # then went on (once it could not come back
    # onto the crosswalk before the car has cleared it, even at v_ped_max_mps: about 9 m away)


def _t_front_on(res) -> float:
    log = res.log
    on = np.flatnonzero(log["front_s_m"] >= CROSSWALK.near_s_m)
    return float(log["t_s"][on[0]]) if on.size else math.inf


def test_reach_takes_a_walking_pedestrian_at_its_own_pace_not_at_v_ped_max():
    # Walks along the right sidewalk towards the crosswalk at 0.4 m/s from 5 m before it: it steps on at 12.5 s.
    # At its own pace (0.5 m/s with the margin) it is no threat to a car that clears in about 5.5 s; taken at
    # v_ped_max (2 m/s: what a margin of 4 gives) it is, and the car waits for it.
    walker = ScriptedActor("w", True, CROSSWALK.near_s_m - 0.25 - 5.0, -2.3, 0.5, 0.5, v_s_mps=0.4)
    own = Episode(Scenario("scripted", parked=None), ReachPolicy(), ScriptedWorld([walker]),
                  LoopConfig(duration_s=12.0)).run()
    fast = Episode(Scenario("scripted", parked=None), ReachPolicy(ped_speed_margin=4.0), ScriptedWorld([walker]),
                   LoopConfig(duration_s=12.0)).run()
    assert _t_front_on(own) < 7.0 and own.log["front_s_m"][-1] - 4.6 > CROSSWALK.far_s_m  # cleared long before
    assert _t_front_on(fast) == math.inf and fast.log["Ux_mps"][-100:].max() < 0.05       # waits at the stop line


def test_reach_remembers_a_pedestrian_that_walks_out_of_view_towards_the_crosswalk():
    # Seen walking towards the crosswalk at 1.3 m/s for 1.5 s, 3.3 m from it when it vanishes (behind something
    # the scripted world does not draw): it is still coming, so the stop line holds until t_memory_s (3 s) after.
    walker = ScriptedActor("w", True, 14.0, -2.3, 0.5, 0.5, v_s_mps=1.3, leave_s=1.5)
    runs = {mem: Episode(Scenario("scripted", parked=None), ReachPolicy(t_memory_s=mem), ScriptedWorld([walker]),
                         LoopConfig(duration_s=15.0)).run() for mem in (3.0, 0.0)}
    t_mem, t_forget = _t_front_on(runs[3.0]), _t_front_on(runs[0.0])
    assert t_forget < 1.5 + 3.0 < t_mem < 1.5 + 3.0 + 2.0  # forgotten, the car goes at once; remembered, it waits


def test_reach_drives_on_for_a_far_side_walker_who_could_not_reach_its_way_in_time():
    # Walks along the far sidewalk (l = 6.4) towards the crosswalk at 1.3 m/s, 4.6 m past its far end, and on past
    # it. It could step onto the crosswalk (4.66 m) in 2.3 s at v_ped_max (as it counts when first seen, standing)
    # or 2.9 s at its pace plus the margin: after the car at 10 m/s is on it (2.24 s with the buffer) but before
    # its rear is past the far edge (3.0 s); the car's way, its own lane, is 6.7 m from the walker. So the car
    # drives on. With a corridor as wide as the road (the whole crosswalk as the car's way) it brakes for it.
    walker = ScriptedActor("w", True, CROSSWALK.far_s_m + 0.25 + 4.6, 6.4, 0.5, 0.5, v_s_mps=-1.3)
    runs = {margin: Episode(Scenario("scripted", parked=None, ego_start_speed_mps=10.0),
                            ReachPolicy(corridor_margin_m=margin), ScriptedWorld([walker]),
                            LoopConfig(duration_s=6.0)).run() for margin in (0.3, 5.0)}
    assert runs[0.3].log["Ux_mps"].min() > 9.9
    assert runs[5.0].log["Ux_mps"].min() < 5.0


class _Recording(ReachPolicy):
    """reach, its commands kept."""

    def reset(self) -> None:
        super().reset()
        self.commands = []

    def command(self, obs):
        cmd = super().command(obs)
        self.commands.append((obs.t_s, cmd))
        return cmd


def test_reach_yields_to_a_person_on_the_far_end_of_the_crosswalk_outside_its_way():
    # Stands on the crosswalk in the opposing lane (l = 4.5, 3.0 m from the car's way) for 8 s, then is gone
    # (remembered for 3 s): reach itself holds the stop line at the near edge (not only the loop's rule for a
    # pedestrian on the crosswalk), and releases it once the crosswalk is clear. (Standing, it could reach the
    # corridor too; the walker test below is the one only the first deadline stops for.)
    person = ScriptedActor("p", True, 21.0, 4.5, 0.5, 0.5, leave_s=8.0)
    policy = _Recording()
    res = Episode(Scenario("scripted", parked=None), policy, ScriptedWorld([person]), LoopConfig(duration_s=16.0)).run()
    stops = [cmd.stop_s_m for t, cmd in policy.commands if 1.0 <= t < 8.0]
    assert stops and all(s == CROSSWALK.near_s_m for s in stops)
    assert all(cmd.stop_s_m is None for t, cmd in policy.commands if t >= 11.2)  # remembered 3 s
    t = res.log["t_s"]
    assert res.log["front_s_m"][t < 8.0].max() < CROSSWALK.near_s_m and res.log["s_m"][-1] > 40.0


def test_reach_yields_to_a_person_walking_off_the_crosswalk_on_the_far_side():
    # On the crosswalk in the opposing lane, walking away from the car's way towards the far kerb at 1.3 m/s: it
    # can never be in the car's corridor (walking away, more than 1 m from it), so only the first deadline, nobody
    # on the crosswalk when the front bumper gets there, holds the car. It does, until the person is off it.
    person = ScriptedActor("p", True, 21.0, 3.3, 0.5, 0.5, v_l_mps=1.3, leave_s=3.0)
    policy = _Recording()
    Episode(Scenario("scripted", parked=None, ego_start_speed_mps=8.0), policy, ScriptedWorld([person]),
            LoopConfig(duration_s=6.0)).run()
    # reach's own stop line (not only the loop's rule for a person on the crosswalk) while it is on it: off it
    # (l > 5.4 + 0.25) from 1.8 s.
    on = [cmd.stop_s_m for t, cmd in policy.commands if 0.2 <= t <= 1.6]
    assert on and all(s == CROSSWALK.near_s_m for s in on)


def test_reach_creeps_up_to_a_crosswalk_hidden_behind_a_parked_vehicle_and_never_stops_there():
    parked = ScriptedActor("parked", False, 16.0, -0.2, 4.7, 2.17)
    res = _reach_run([parked], duration_s=20.0)
    log = res.log
    # Slowed to the creep speed before the near edge, the parked vehicle's shadow on the crosswalk (committed, and
    # speeding up, once it could no longer stop before it: 0.2 v + v^2 / 14, 0.7 m at 2 m/s) ...
    d_near, v = CROSSWALK.near_s_m - log["front_s_m"], log["Ux_mps"]
    committed = np.flatnonzero(d_near < 0.2 * v + v * v / 14.0)[0]
    assert v[committed] < 2.3 and d_near[committed] < 1.0
    moving = log["t_s"] > 2.0
    assert log["Ux_mps"][moving].min() > 1.0                          # ... without stopping (the speed controller
    # overshoots the cap's end by about half a metre per second)
    assert log["s_m"][-1] > 60.0


# -- reach: the study's scenes in SUMO ---------------------------------------------------------------------------------
@pytest.mark.parametrize("scene", ["hidden", "exposed"])
def test_reach_stops_before_the_crosswalk_for_the_studys_pedestrians(scene):
    res, m = simulate(make_scenario(scene), "reach", LoopConfig(duration_s=15.0))
    assert not m["collision"] and not m["yield_violation"] and not m["failed_to_yield"]
    assert CROSSWALK.near_s_m - 3.0 < m["final_front_s_m"] < CROSSWALK.near_s_m and m["final_speed_mps"] < 0.05
    assert m["min_parked_clearance_m"] > 0.3


def test_reach_drives_through_the_empty_scene_without_stopping():
    res, m = simulate(make_scenario("empty"), "reach", LoopConfig(duration_s=15.0))
    log = res.log
    assert m["reached_goal"] and not m["deadlock"]
    under_way = np.flatnonzero(log["Ux_mps"] > 1.0)[0]
    assert log["Ux_mps"][under_way:].min() > 1.0
    _, oracle = simulate(make_scenario("empty"), "oracle", LoopConfig(duration_s=15.0))
    assert m["time_to_goal_s"] < 1.5 * oracle["time_to_goal_s"]
    assert math.isfinite(m["time_to_goal_s"])


def test_the_car_never_sweeps_a_person_beside_it_returning_to_its_lane():
    # The traffic batch's hole (random seed 20340757 at 0.1 oncoming cars per second): reach, round the parked
    # vehicle in the opposing lane, crossed the crosswalk while a pedestrian walked across towards its right side,
    # and swept the pedestrian with that side returning to its lane. The persons beside the car now bound its lateral
    # plan (docs/design.md, "The last line of defence"). Since reach reaches its creep speed before it commits
    # where somebody may stand unseen on the crosswalk, it arrives a second later, waits for the crowd that follows
    # and crosses at 48 s.
    from occ_cosim.world.scenario import RandomFlowParams

    scenario = make_scenario("random", seed=20340757, flow_params=RandomFlowParams(oncoming_rate_per_s=0.1))
    res, m = simulate(scenario, "reach", LoopConfig(duration_s=60.0))
    assert not m["collision"] and m["min_person_distance_m"] > 0.2
    assert m["reached_goal"]



def test_a_car_under_way_on_the_crosswalk_clears_it_rather_than_stop_in_a_walking_persons_way():
    # The oracle's one person collision in the traffic batch (random seed 20440061 at 0.1 oncoming cars per second):
    # round the parked vehicle in the opposing lane and under way on the crosswalk at 1.8 m/s, it braked for a
    # pedestrian who stepped on from the right and walked towards its way, stopped short of the person but on the
    # crosswalk, and the pedestrian walked into its right side. It now clears the crosswalk.
    from occ_cosim.world.scenario import RandomFlowParams

    scenario = make_scenario("random", seed=20440061, flow_params=RandomFlowParams(oncoming_rate_per_s=0.1))
    res, m = simulate(scenario, "oracle", LoopConfig(duration_s=30.0))
    assert not m["collision"] and m["min_person_distance_m"] > 0.3
    assert m["reached_goal"] and not m["deadlock"]


def test_a_pedestrian_glimpsed_as_she_walks_off_behind_the_parked_vehicle_does_not_hold_the_car_for_ever():
    # Occluded seed 20700009: the car stands beside the parked vehicle, 1 m before the crosswalk, while a pedestrian
    # crosses from the left. She is lost behind the parked vehicle at 21.5 s, glimpsed for one SUMO step at 22.2 s
    # and lost again; remembered standing there (that glimpse's velocity), she would hold the car to the end.
    # Remembered walking on, she is forgotten at 22.7 s, and ``reach``'s own memory of her (t_memory_s, 3 s) lets
    # it go at 25.5 s.
    sc = make_scenario("occluded", 20700009, occluded_params=OccludedParams(oncoming_rate_per_s=0.0))
    res, m = simulate(sc, "reach")
    assert not m["deadlock"] and m["final_front_s_m"] > CROSSWALK.box.s_max
    assert not (m["failed_to_yield"] or m["collision"])
    t_s, ux = np.asarray(res.log["t_s"]), np.asarray(res.log["Ux_mps"])
    moving = t_s[(t_s > 22.0) & (ux > 0.5)]
    assert moving.size and moving[0] < 26.5
