"""The loop's logic on a scripted world (plain Python, no SUMO): which pedestrians the controller knows of, the MPC
pause while the car is held at rest, and the stop for an obstacle the lateral plan cannot clear. The same loop runs
in real SUMO in test_closed_loop.py."""

import numpy as np
import pytest

from occ_cosim.sim.episode import Episode, FixedScalePolicy, LoopConfig, Sensed
from occ_cosim.sim.metrics import episode_metrics
from occ_cosim.sim.tracking import GLIMPSE_GAP_S
from occ_cosim.perception.occupancy import Observation
from occ_cosim.world.scenario import HIDDEN_PED_SL, STUDY_PARKED, Scenario
from occ_cosim.world.scripted_world import ScriptedActor, ScriptedWorld
from occ_cosim.core.params import EgoBody
from occ_cosim.vehicle.speed import SpeedParams
from policies.base import CarLimits, PersonSeen, SpeedCommand, SpeedPolicy
from policies.oracle import OraclePolicy

PARKED = ScriptedActor("parked", False, *STUDY_PARKED.center, STUDY_PARKED.length_m, STUDY_PARKED.width_m)


def _episode(actors, policy, duration_s=15.0, **cfg):
    return Episode(Scenario("scripted", parked=None), policy, ScriptedWorld(actors),
                   LoopConfig(duration_s=duration_s, **cfg))


def _obs(*detected, visible=None):
    visible = tuple(detected) if visible is None else tuple(visible)
    return Observation(0, 0, 0, 0, 0, bool(detected), tuple(detected), visible)


def _seen(pid, s_m, l_m, v_l_mps=0.0):
    return PersonSeen(pid, s_m, l_m, 0.5, 0.5, 0.0, v_l_mps, True)


def test_a_detected_pedestrian_stays_known_until_seen_off_the_crosswalk_whatever_sumo_says():
    ep = _episode([], FixedScalePolicy(1.0))
    box = ep.map.crosswalks[0].box
    s_mid, l_mid = 0.5 * (box.s_min + box.s_max), 0.5 * (box.l_min + box.l_max)
    p = _seen("p", s_mid, l_mid)
    known = ep.know({}, Sensed(_obs(), (), {"p": 0}), 0.0)
    assert known == {}                                             # on the crosswalk but never seen: unknown
    known = ep.know(known, Sensed(_obs("p"), (), {"p": 0, "q": 0}, seen={"p": p}), 0.1)
    assert set(known) == {"p"} and known["p"].crosswalk == 0        # seen on it: known
    known = ep.know(known, Sensed(_obs(), (), {"p": 0, "q": 0}), 0.2)
    assert set(known) == {"p"}                                     # hidden again, standing: still known
    known = ep.know(known, Sensed(_obs(), (), {"q": 0}), 5.0)
    assert set(known) == {"p"}                                     # SUMO says it left, the car cannot tell: known
    known = ep.know(known, Sensed(_obs(visible=("p",)), (), {"q": 0}, seen={"p": _seen("p", s_mid, 9.0)}), 5.1)
    assert known == {}                                             # seen off the crosswalk: forgotten
    # A ground-truth policy knows everyone on the crosswalk, seen or not.
    oracle = _episode([], OraclePolicy())
    assert set(oracle.know({}, Sensed(_obs(), (), {"p": 0, "q": 0}), 0.0)) == {"p", "q"}


def test_a_hidden_pedestrian_is_forgotten_once_its_last_sighting_carried_on_has_left_the_crosswalk():
    ep = _episode([], FixedScalePolicy(1.0))
    box = ep.map.crosswalks[0].box
    s_mid = 0.5 * (box.s_min + box.s_max)
    walker = _seen("w", s_mid, box.l_max - 1.0, v_l_mps=1.0)       # 1 m from the far side, walking out at 1 m/s
    known = ep.know({}, Sensed(_obs("w"), (), {"w": 0}, seen={"w": walker}), 1.0)
    # Hidden from then on; its footprint (0.5 m) is predicted off the box 1.25 s after the sighting.
    assert set(ep.know(known, Sensed(_obs(), (), {"w": 0}), 2.2)) == {"w"}
    assert ep.know(known, Sensed(_obs(), (), {"w": 0}), 2.3) == {}


def test_a_pedestrian_glimpsed_for_one_step_is_remembered_walking_at_the_velocity_last_measured():
    box = _episode([], FixedScalePolicy(1.0)).map.crosswalks[0].box
    s_mid = 0.5 * (box.s_min + box.s_max)
    walker = _seen("w", s_mid, box.l_max - 2.0, v_l_mps=1.0)       # walking out at 1 m/s, 2 m from the far side
    # Lost, then seen again for one SUMO step 1 m on: a lone sighting, whose velocity (0) is no measurement.
    glimpse = PersonSeen("w", s_mid, box.l_max - 1.0, 0.5, 0.5, 0.0, 0.0, True, v_measured=False)

    def glimpsed(t_glimpse, forgotten_between=False):
        ep = _episode([], FixedScalePolicy(1.0))
        known = ep.know({}, Sensed(_obs("w"), (), {"w": 0}, seen={"w": walker}), 1.0)
        known = {} if forgotten_between else ep.know(known, Sensed(_obs(), (), {"w": 0}), 1.5)
        return ep, ep.know(known, Sensed(_obs("w"), (), {"w": 0}, seen={"w": glimpse}), t_glimpse)

    for forgotten_between in (False, True):  # known all along, or forgotten (predicted off) just before
        ep, known = glimpsed(2.0, forgotten_between)
        assert known["w"].last.v_l_mps == 1.0 and known["w"].last.l_m == box.l_max - 1.0
        # Hidden again: predicted off the box 1.25 s after the glimpse, as a walker is.
        assert set(ep.know(known, Sensed(_obs(), (), {"w": 0}), 3.2)) == {"w"}
        assert ep.know(known, Sensed(_obs(), (), {"w": 0}), 3.3) == {}
    # Glimpsed long after the last measurement: nothing is known of its motion, and it is remembered standing,
    # for as long as the car cannot see its place; so is a measured standstill.
    ep, known = glimpsed(1.0 + GLIMPSE_GAP_S + 0.1)
    assert known["w"].last.v_l_mps == 0.0 and set(ep.know(known, Sensed(_obs(), (), {"w": 0}), 30.0)) == {"w"}
    ep = _episode([], FixedScalePolicy(1.0))
    known = ep.know({}, Sensed(_obs("w"), (), {"w": 0}, seen={"w": walker}), 1.0)
    stood = PersonSeen("w", s_mid, box.l_max - 1.0, 0.5, 0.5, 0.0, 0.0, True)
    known = ep.know(known, Sensed(_obs("w"), (), {"w": 0}, seen={"w": stood}), 1.1)
    assert known["w"].last.v_l_mps == 0.0 and set(ep.know(known, Sensed(_obs(), (), {"w": 0}), 30.0)) == {"w"}


def test_the_car_stops_for_a_pedestrian_it_sees_and_goes_once_the_pedestrian_has_crossed():
    # Walks from l = 3 at 0.5 m/s: its footprint leaves the crosswalk (l > 5.4) after (5.4 + 0.25 - 3) / 0.5 = 5.3 s
    # of world time; the loop's step at t sees the world at t + 0.1 s (the snapshot after the step, as with SUMO).
    walker = ScriptedActor("w", True, 21.0, 3.0, 0.5, 0.5, v_l_mps=0.5)
    res = _episode([walker], FixedScalePolicy(1.0), duration_s=15.0).run()
    log, t = res.log, res.log["t_s"]
    known = log["known_ped"] > 0.5
    assert known[t < 5.15].all() and not known[t > 5.25].any()
    assert np.array_equal(known, log["ped_on_crosswalk"] > 0.5)    # in plain view: known exactly while on it
    crossing = res.roadmap.crosswalk
    assert np.all(log["front_s_m"][t < 5.2] < crossing.near_s_m)  # held before the crosswalk while it crossed
    # From the first plan on (a stop counts once inside the MPC's horizon) the profile holds it below the limit.
    assert log["v_ref_mps"][(t > 0.005) & (t < 5.2)].max() < 10.0
    assert log["s_m"][-1] > crossing.far_s_m                       # and drove on afterwards


def test_a_hidden_pedestrian_is_known_from_the_start_only_by_a_ground_truth_policy():
    hidden = ScriptedActor("hidden", True, *HIDDEN_PED_SL, 1.0, 1.0)
    gt = _episode([PARKED, hidden], OraclePolicy(), duration_s=1.0).run()
    seen = _episode([PARKED, hidden], FixedScalePolicy(0.0), duration_s=1.0).run()
    assert gt.log["known_ped"].all() and gt.log["ped_on_crosswalk"].all()
    assert not seen.log["known_ped"].any() and not seen.log["ped_detected"].any()


class _WaitThenGo(SpeedPolicy):
    """Scale 0 for the first ``n_wait`` decisions, then 1."""

    name = "wait_then_go"

    def __init__(self, n_wait: int) -> None:
        self.n_wait = n_wait
        self.calls = 0

    def scale(self, obs) -> float:
        self.calls += 1
        return 0.0 if self.calls <= self.n_wait else 1.0


def test_the_mpc_pauses_while_the_car_is_held_at_rest_and_resumes_when_it_may_go():
    res = _episode([], _WaitThenGo(4), duration_s=4.0).run()   # 4 decisions of 0.5 s: held for 2 s
    log, t = res.log, res.log["t_s"]
    held = t < 2.0
    assert log["mpc_solved"][held].sum() == 0 and np.all(log["delta_rad"][held] == 0.0)
    assert np.all(log["Ux_mps"][held] == 0.0)
    after = log["mpc_solved"][t >= 2.0]
    assert after.sum() == pytest.approx(20, abs=1)            # every 0.1 s from 2 s on
    assert log["Ux_mps"][-1] > 2.0


def test_an_obstacle_the_plan_cannot_clear_becomes_a_stop_before_it():
    # A truck across the whole road (l from -1.8 to 5.4) at s in [30, 34]: no way round.
    truck = ScriptedActor("truck", False, 32.0, 1.8, 4.0, 7.2)
    res = _episode([truck], FixedScalePolicy(1.0), duration_s=15.0).run()
    log = res.log
    blocked = log["blocked_s_m"][np.isfinite(log["blocked_s_m"])]
    assert blocked.size and np.allclose(blocked, 30.0, atol=1e-6)
    assert log["front_s_m"].max() < 30.0 and log["front_s_m"][-1] > 30.0 - 3.0
    assert log["Ux_mps"][-1] < 0.05
    m = episode_metrics(res)
    assert not m["reached_goal"] and m["mpc_failures"] == 0


# -- the steppable episode ----------------------------------------------------------------------------------------
def test_stepping_an_episode_decision_by_decision_gives_runs_log_bit_for_bit():
    walker = ScriptedActor("w", True, 21.0, 3.0, 0.5, 0.5, v_l_mps=0.5)
    whole = _episode([PARKED, walker], FixedScalePolicy(0.8), duration_s=6.0).run()
    ep = _episode([PARKED, walker], FixedScalePolicy(0.8), duration_s=6.0)
    seen, decisions = ep.reset(), 0
    while not ep.done:
        assert seen is not None and seen.t_s == pytest.approx(ep.t_s)  # what it sees, at the decision it is for
        seen = ep.step()
        decisions += 1
    stepped = ep.result()
    assert decisions == 12 and seen is None  # 6 s of the study's 0.5 s decisions
    for col in whole.log:
        assert np.array_equal(whole.log[col], stepped.log[col], equal_nan=True), col
    assert len(whole.person_tracks) == len(stepped.person_tracks) and len(whole.plans) == len(stepped.plans)


def test_a_command_given_from_outside_decides_and_a_result_midway_is_the_episode_so_far():
    ep = _episode([PARKED], FixedScalePolicy(1.0), duration_s=3.0)
    with pytest.raises(RuntimeError, match="call reset"):
        ep.step()
    ep.reset()
    ep.step(SpeedCommand(0.5))
    ep.step(SpeedCommand(0.25, stop_s_m=5.0))
    midway = ep.result()
    assert len(midway.log["t_s"]) == ep.k == 100  # two 0.5 s decisions of 0.01 s steps
    assert np.all(midway.log["scale"][:50] == 0.5) and np.all(midway.log["scale"][50:] == 0.25)
    assert all(tr["k"] < ep.k for tr in midway.vehicle_tracks) and all(p["t_s"] < 1.0 for p in midway.plans)
    rows, plans = midway.log["t_s"].copy(), len(midway.plans)
    while not ep.done:
        ep.step()
    assert np.array_equal(midway.log["t_s"], rows) and len(midway.plans) == plans  # a copy: the episode went on
    assert np.all(ep.result().log["scale"][100:] == 1.0)  # the policy's own decisions after the given ones
    with pytest.raises(RuntimeError, match="over"):
        ep.step()
    with pytest.raises(RuntimeError, match="runs once"):
        ep.reset()


class _Recorder(SpeedPolicy):
    """Keeps the car each decision tells it of."""

    name = "recorder"

    def __init__(self) -> None:
        self.cars = []

    def scale(self, obs) -> float:
        self.cars.append(obs.car)
        return 1.0


def test_a_policy_is_told_the_loops_own_body_and_limits():
    body = EgoBody(length_m=5.2, width_m=2.0, cg_to_front_m=2.6)
    policy = _Recorder()
    Episode(Scenario("scripted", parked=None), policy, ScriptedWorld([]), LoopConfig(duration_s=1.0), body=body,
            speed=SpeedParams(v_max_mps=8.0, a_accel_mps2=1.5, a_brake_mps2=6.0)).run()
    assert policy.cars and all(c == CarLimits(body, 8.0, 1.5, 6.0) for c in policy.cars)


def test_a_hidden_pedestrian_is_forgotten_only_where_the_car_sees_every_place_it_could_be_free():
    from occ_cosim.perception.occupancy import FREE, UNOBSERVABLE, GridResult
    from occ_cosim.sim.tracking import V_PERSON_MAX_MPS

    ep = _episode([], FixedScalePolicy(1.0))
    box, frame = ep.map.crosswalks[0].box, ep.map.frame
    # Velocity 0 (one sighting); placed off the tiles' edges (the sensor 10 m behind it).
    stander = _seen("p", 0.5 * (box.s_min + box.s_max) + 0.1, 0.5 * (box.l_min + box.l_max) + 0.1)
    known = ep.know({}, Sensed(_obs("p"), (), {"p": 0}, seen={"p": stander}), 0.0)
    e, n = frame.to_world(stander.s_m - 10.1, 0.0)
    spec, heading = ep.grid.spec, ep.grid.grid_heading(frame.heading_rad)

    def grid(tiles):
        return GridResult(tiles, _obs(), float(e), float(n), heading)

    # The tile under the stander: the one whose centre (the grid's own layout) is nearest.
    s_t, l_t = ep.grid.tile_path_coords(float(e), float(n), heading)
    i, j = np.unravel_index(np.argmin(np.hypot(s_t - stander.s_m, l_t - stander.l_m)), s_t.shape)
    one = np.full((spec.n_ahead, spec.n_lateral), UNOBSERVABLE, dtype=np.int8)
    one[i, j] = FREE
    assert ep.grid.state_at(grid(one), stander.s_m, stander.l_m) == FREE
    assert ep.grid.state_at(grid(one), stander.s_m + 0.34, stander.l_m) == UNOBSERVABLE  # the next row
    assert ep.grid.state_at(grid(one), stander.s_m, stander.l_m + 0.34) == UNOBSERVABLE  # the next column
    assert ep.grid.state_at(grid(one), stander.s_m + 500.0, stander.l_m) is None          # beyond the grid
    # Its own tile free but the places it could have walked to since hidden: still known.
    assert set(ep.know(known, Sensed(_obs(), (), {}, grid=grid(one)), 0.1)) == {"p"}
    # All of the crosswalk within its reach in view and free: gone. Within reach only: the rest may stay hidden.
    dt = 0.5
    reach = 0.5 * stander.width_m + V_PERSON_MAX_MPS * dt
    near = (np.abs(s_t - stander.s_m) <= reach + 0.4) & (np.abs(l_t - stander.l_m) <= reach + 0.4)
    seen_free = np.where(near, FREE, UNOBSERVABLE).astype(np.int8)
    assert ep.know(known, Sensed(_obs(), (), {}, grid=grid(seen_free)), dt) == {}
    all_hidden = np.full_like(one, UNOBSERVABLE)
    assert set(ep.know(known, Sensed(_obs(), (), {}, grid=grid(all_hidden)), dt)) == {"p"}


def test_the_persons_beside_the_car_bound_its_lateral_plan_towards_them_and_no_one_else_does():
    from occ_cosim.sim.safety import SafetyLayer
    from occ_cosim.vehicle.plant import VehicleState

    body = EgoBody()
    from occ_cosim.world.site import default_map

    layer = SafetyLayer(default_map(), body, 7.0)
    # The car's centre of gravity at s = 20 in the opposing lane (e = 2.5), 5 m/s: body from 17.515 to 22.115.
    x = VehicleState(ux_mps=5.0, s_m=20.0, lat_m=2.5)
    walker = PersonSeen("w", 21.0, 0.0, 0.5, 0.5, 0.0, 1.0, True)  # beside its right side, walking towards it
    (box,) = layer.beside(x, {"w": (1.0, walker)}, 1.0)
    t_pass = (21.25 - (22.115 - body.length_m)) / 5.0  # until the rear has passed it
    assert (box.s_min, box.s_max, box.l_min) == (20.75, 21.25, -0.25)
    assert box.l_max == pytest.approx(0.25 + 1.0 * t_pass)
    # Carried on to now at its velocity, and kept to its side: never past the car's centre.
    (later,) = layer.beside(x, {"w": (0.0, walker)}, 1.0)
    assert later.l_min == pytest.approx(0.75) and later.l_max <= 2.0 * 2.5 - later.l_min + 1e-12
    assert layer.beside(x, {"w": (0.0, walker)}, 2.5) == ()  # seen 2.5 s ago: forgotten
    off_road = PersonSeen("o", 21.0, -3.0, 0.5, 0.5, 0.0, 0.0, False)   # on the sidewalk
    in_way = PersonSeen("i", 21.0, 2.2, 0.5, 0.5, 0.0, 0.0, True)      # in the car's width: the stops' business
    ahead = PersonSeen("a", 23.5, 0.0, 0.5, 0.5, 0.0, 0.0, True)       # 1.1 m ahead of the front bumper
    assert layer.beside(x, {q.id: (1.0, q) for q in (off_road, in_way, ahead)}, 1.0) == ()
