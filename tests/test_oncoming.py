"""Oncoming traffic: vehicles predicted over the MPC's horizon, the wait for a gap before going round the parked
vehicle (its rule by hand, then a scripted scene in real SUMO), and SUMO's oncoming cars braking for the ego."""

import numpy as np
import pytest

from occ_cosim.sim.episode import LoopConfig
from occ_cosim.vehicle.gap import GapParams, gap_stop
from occ_cosim.core.geometry import PathBox
from occ_cosim.vehicle.mpc import LateralMpc
from occ_cosim.world.site import default_map
from occ_cosim.evaluation.runner import simulate
from occ_cosim.world.scenario import STUDY_PARKED, make_scenario
from occ_cosim.vehicle.speed import capped_front_track, front_track
from policies.base import SpeedCommand

MAP = default_map()
P = GapParams()
L = 4.6


def _car(front_s_m: float, v_s_mps: float = -10.0) -> PathBox:
    """An oncoming car in the opposing lane, its front (lowest s) at ``front_s_m``."""
    return PathBox(front_s_m, front_s_m + 4.5, 2.7, 4.5, v_s_mps)


def _stop(front_s_m, cars, lat_m=0.0, speed_mps=8.0, **kw):
    return gap_stop(front_s_m, lat_m, speed_mps, L, (STUDY_PARKED, *cars), MAP.ego_lane, MAP.opposing_lane, **kw)


def test_the_way_round_is_free_without_oncoming_cars_or_when_they_meet_the_ego_past_the_parked_vehicle():
    assert _stop(-20.0, ()) is None
    assert _stop(-20.0, (_car(300.0),)) is None                     # it meets the ego far beyond: free
    assert _stop(-20.0, (_car(-30.0),)) is None                     # already past the ego
    assert _stop(-20.0, (PathBox(40.0, 44.5, 2.7, 4.5, 0.0),)) is None  # standing: the MPC steers round it


def test_an_oncoming_car_that_would_meet_the_ego_going_round_makes_it_wait_behind_the_parked_vehicle():
    # Ego front at -20 m at 8 m/s, the car's front at 60 m at 10 m/s: they would meet near s = 20 m, beside the
    # parked vehicle (13.65 to 18.35).
    s_ego, _ = front_track(-20.0, 8.0, P.a_go_mps2, P.v_max_mps, np.arange(0.0, 10.0, 0.05))
    k = np.flatnonzero(60.0 - 10.0 * np.arange(0.0, 10.0, 0.05) <= s_ego)[0]
    assert STUDY_PARKED.s_min - P.pull_out_m < s_ego[k] < STUDY_PARKED.s_max + P.merge_m + L
    assert _stop(-20.0, (_car(60.0),)) == pytest.approx(STUDY_PARKED.s_min - P.wait_behind_m)
    # Closer than its stop line and still in its lane: it holds where it is.
    assert _stop(7.0, (_car(40.0),), speed_mps=0.0) == pytest.approx(7.0)
    # Past its stop line and pulling out, or about to pass: committed, no wait.
    assert _stop(7.0, (_car(40.0),), lat_m=1.2) is None
    assert _stop(STUDY_PARKED.s_min - 3.0, (_car(40.0),)) is None


def test_a_speed_cap_ahead_makes_the_pass_slower_and_the_wait_longer():
    # The ego at rest 8 m behind the parked vehicle, a car 110 m away: at full acceleration it passes first, at a
    # 2 m/s cap from the parked vehicle on it would still be beside it when they meet.
    front = STUDY_PARKED.s_min - P.wait_behind_m
    assert _stop(front, (_car(110.0),), speed_mps=0.0) is None
    cap = SpeedCommand(v_cap_mps=2.0, cap_s_m=STUDY_PARKED.s_min, cap_decel_mps2=4.0)
    assert _stop(front, (_car(110.0),), speed_mps=0.0, cap=cap) is not None
    # A cap that ends beside the parked vehicle (as reach's ends at the crosswalk) is over sooner: free again.
    cap = SpeedCommand(v_cap_mps=2.0, cap_s_m=STUDY_PARKED.s_min, cap_decel_mps2=4.0, cap_end_s_m=STUDY_PARKED.s_min + 1)
    assert _stop(front, (_car(110.0),), speed_mps=0.0, cap=cap) is None


def _track_by_small_steps(front, v, a, v_max, t_end, v_cap, cap_s, decel, cap_end, dt=1e-4):
    """The same car by brute force: each small step at the highest speed it may have by the next station."""
    s_out, v_out, t = [], [], 0.0
    while t < t_end + 1e-9:
        s_out.append(front)
        v_out.append(v)
        lim = v_max
        if front < cap_s:
            lim = min(lim, np.sqrt(v_cap ** 2 + 2 * decel * (cap_s - front)))
        elif front <= cap_end:
            lim = min(lim, v_cap)
        v_new = min(v + a * dt, lim)
        front += 0.5 * (v + v_new) * dt
        v, t = v_new, t + dt
    return np.array(s_out), np.array(v_out)


@pytest.mark.parametrize("v0, cap_end", [(0.0, 30.0), (8.0, 26.0), (3.0, None)])
def test_the_capped_track_accelerates_brakes_onto_the_cap_creeps_and_speeds_up_again(v0, cap_end):
    t = np.arange(0.0, 12.0, 0.5)
    s, v = capped_front_track(0.0, v0, 2.0, 10.0, t, 2.0, 25.0, 4.0, cap_end)
    s_ref, v_ref = _track_by_small_steps(0.0, v0, 2.0, 10.0, 12.0, 2.0, 25.0, 4.0, np.inf if cap_end is None else cap_end)
    k = np.round(t / 1e-4).astype(int)
    assert np.allclose(s, s_ref[k], atol=0.05) and np.allclose(v, v_ref[k], atol=0.05)
    assert v.max() > 2.5 and (v[(s > 25.1) & (s < (cap_end or 1e9) - 0.1)] <= 2.0 + 1e-9).all()
    if cap_end is not None:
        assert v[-1] > 2.5  # it speeds up past the cap's end


def test_the_mpc_envelope_closes_where_an_oncoming_car_will_be_not_where_it_is():
    mpc = LateralMpc(road=MAP.road)
    s_nodes = np.linspace(0.0, 40.0, 21)   # the ego at 10 m/s for 4 s
    t_rel = np.linspace(0.0, 4.0, 21)
    car = PathBox(60.0, 64.5, 2.0, 3.8, -10.0)  # meets the ego's nodes near s = 30 m, at t = 3 s
    e_min, e_max = mpc.envelope(s_nodes, 0.0, [car], t_rel)
    _, e_max_frozen = mpc.envelope(s_nodes, 0.0, [car])
    assert np.all(e_max_frozen == e_max_frozen[0])            # frozen at 60 m, out of the horizon's reach
    closed = np.flatnonzero(e_max < e_max_frozen)
    assert closed.size and 25.0 <= s_nodes[closed].min() <= 32.0 and s_nodes[closed].max() <= 36.0


def test_in_sumo_the_ego_waits_behind_the_parked_vehicle_lets_the_oncoming_car_pass_then_goes_round():
    res, m = simulate(make_scenario("oncoming"), "oracle", LoopConfig(duration_s=20.0))
    log, frame = res.log, MAP.frame
    assert not m["collision_vehicle"] and m["min_vehicle_clearance_m"] > 0.3
    passing = []  # log rows where the car is beside the parked vehicle
    for tr in res.vehicle_tracks:
        if "car.0" in tr["ids"]:
            s, _ = frame.to_path(*tr["corners"][tr["ids"].index("car.0")].mean(axis=0))
            if STUDY_PARKED.s_min - 5.0 <= s <= STUDY_PARKED.s_max + 5.0:
                passing.append(tr["k"])
    assert passing
    k = np.array(passing)
    assert log["front_s_m"][k].max() < STUDY_PARKED.s_min - 5.0   # waiting behind it, in its own lane
    assert log["e_m"][k].max() < 1.0 and log["Ux_mps"][k].max() < 0.5
    after = np.arange(len(log["t_s"])) > k.max()
    assert log["s_m"][after].max() > STUDY_PARKED.s_max + 10.0     # then went round
    assert m["min_parked_clearance_m"] > 0.3


def test_the_ego_footprint_of_one_pose_is_four_corners():
    from occ_cosim.core.params import EgoBody

    body = EgoBody()
    one = body.corners(1.0, 2.0, 0.3)
    many = body.corners(np.array([1.0, 5.0]), np.array([2.0, 6.0]), np.array([0.3, -0.1]))
    assert one.shape == (4, 2) and many.shape == (2, 4, 2)
    np.testing.assert_array_equal(one, many[0])
    # The corners span the body: length along the heading, width across it.
    assert np.hypot(*(one[0] - one[1])) == pytest.approx(body.length_m)
    assert np.hypot(*(one[1] - one[2])) == pytest.approx(body.width_m)


@pytest.mark.parametrize("seed", [20280033, 20280161])
def test_oncoming_cars_do_not_drive_into_the_ego_waiting_in_their_lane(seed):
    """Two random-flow episodes with traffic where SUMO's oncoming cars once drove into the ego standing in their
    lane at the crosswalk: the yield check read the ego's footprint with the wrong shape and never held them."""
    from occ_cosim.world.scenario import RandomFlowParams

    sc = make_scenario("random", seed=seed, flow_params=RandomFlowParams(oncoming_rate_per_s=0.1))
    _, summary = simulate(sc, "reach", LoopConfig(duration_s=30.0))
    assert summary["collision_vehicle"] is False
    assert summary["min_vehicle_clearance_m"] > 0.3


def test_an_oncoming_car_that_stood_beside_the_parked_vehicle_does_not_drive_into_the_ego_pulling_out():
    """Seed 20300863 (random, 0.1 oncoming cars/s): a car stands in the opposing lane beside the parked vehicle's
    far end, waiting for pedestrians, while the ego pulls out; it then sets off towards the ego. It was released to
    SUMO's own driving because it was already past the point the ego keeps free, and hit the ego; it now stops
    short of the ego."""
    from occ_cosim.world.scenario import RandomFlowParams

    sc = make_scenario("random", seed=20300863, flow_params=RandomFlowParams(oncoming_rate_per_s=0.1))
    _, summary = simulate(sc, "reach", LoopConfig(duration_s=22.0))
    assert summary["collision_vehicle"] is False
    assert summary["min_vehicle_clearance_m"] > 0.3
