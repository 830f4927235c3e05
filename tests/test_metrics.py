"""Episode metrics on hand-built logs: each rule of docs/metrics.md on a case that meets it and one that does not."""

import math

import numpy as np
import pytest

from occ_cosim.evaluation.batch import (METRIC_COLUMNS, MEANS, RATES, BatchSpec, run_episode, summarize,
                                        summary_markdown, wilson)
from occ_cosim.sim.episode import LOG_COLUMNS, EpisodeResult
from occ_cosim.world.footprints import crosswalk_index
from occ_cosim.core.geometry import PathBox, box_corners
from occ_cosim.sim.metrics import A_STOP_MPS2, T_REACT_S, crosswalk_intervals, episode_metrics, person_distances
from occ_cosim.core.params import EgoBody
from occ_cosim.world.scenario import ParkedVehicle, Scenario
from occ_cosim.world.site import default_map
from occ_cosim.world.sumo_world import CollisionReport

MAP = default_map()
BODY = EgoBody()
DT = 0.01
CW = MAP.crosswalk.box  # s in [19.5, 22.5], l in [-1.8, 5.4]


def _result(s_m, ux_mps=None, ped_on=None, e_m=0.0, tracks=(), vehicle_tracks=(), parked=None,
            **extra) -> EpisodeResult:
    """A straight drive along the path: centre of gravity at s_m[k], lateral e_m, heading along the road."""
    s_m = np.asarray(s_m, dtype=float)
    n = len(s_m)
    log = {c: np.zeros(n) for c in LOG_COLUMNS}
    log["t_s"] = np.arange(n) * DT
    log["s_m"], log["e_m"] = s_m, np.full(n, e_m)
    log["front_s_m"] = s_m + BODY.cg_to_front_m
    log["E_m"], log["N_m"] = MAP.frame.to_world(s_m, log["e_m"])
    log["psi_rad"] = np.full(n, MAP.frame.heading_rad)
    log["Ux_mps"] = np.gradient(s_m, DT) if ux_mps is None else np.asarray(ux_mps, dtype=float)
    if ped_on is None:  # as the recorder logs it: anybody on a crosswalk at the last SUMO step
        ped_on = np.zeros(n)
        on = {tr["k"]: bool(np.any(np.asarray(tr["crosswalk_idx"]) >= 0)) for tr in tracks}
        for k in sorted(set(on) | {tr["k"] for tr in vehicle_tracks}):
            ped_on[k:] = on.get(k, False)
    log["ped_on_crosswalk"] = np.asarray(ped_on, dtype=float)
    log.update(extra)
    return EpisodeResult(log, [], [], parked, None, "hand", 0.0, MAP, list(tracks),
                         vehicle_tracks=list(vehicle_tracks))


def _persons(k, people, size_m=0.5):
    """A person track as the recorder writes it, for persons [(id, s, l)] (footprint centres in the path frame,
    square footprints along the road); which crosswalk each is on comes from the footprints' own test."""
    s = np.array([p[1] for p in people], dtype=float)
    l = np.array([p[2] for p in people], dtype=float)
    e, n = MAP.frame.to_world(s, l)
    corners = box_corners(e, n, MAP.frame.heading_rad, size_m, size_m)
    return {"k": k, "t_s": k * DT, "ids": tuple(p[0] for p in people), "corners": corners,
            "crosswalk_idx": crosswalk_index(MAP, corners)}


def _person_track(k, s_m, l_m, size_m=0.5, pid="p"):
    return _persons(k, [(pid, s_m, l_m)], size_m)


def _vehicle_track(k, s_m, l_m, length_m=4.5, width_m=1.8, rel_heading_rad=0.0, vid="v"):
    """A vehicle track: one vehicle's footprint centred at (s, l), heading rel_heading_rad off the road's."""
    e, n = MAP.frame.to_world(s_m, l_m)
    corners = box_corners(e, n, MAP.frame.heading_rad + rel_heading_rad, length_m, width_m)
    return {"k": k, "t_s": k * DT, "ids": (vid,), "corners": corners}


def _stop_then_go(stop_s: float, s_stop_m: float = 10.0, total_s: float = 12.0, v_mps: float = 10.0):
    """Drive at v to s_stop_m, stand still for stop_s, drive on at v (constant-speed pieces)."""
    t = np.arange(int(round(total_s / DT))) * DT
    t_arrive = s_stop_m / v_mps
    s = np.where(t < t_arrive, v_mps * t, np.where(t < t_arrive + stop_s, s_stop_m,
                                                   s_stop_m + v_mps * (t - t_arrive - stop_s)))
    ux = np.where((t >= t_arrive) & (t < t_arrive + stop_s), 0.0, v_mps)
    return s, ux


def test_stopped_over_three_seconds_with_nobody_on_the_crosswalk_and_no_goal_is_a_deadlock():
    s, ux = _stop_then_go(stop_s=20.0)
    m = episode_metrics(_result(s, ux))
    assert m["deadlock"] and not m["reached_goal"] and m["time_to_goal_s"] is None


def test_a_stop_shorter_than_three_seconds_is_no_deadlock():
    s, ux = _stop_then_go(stop_s=2.9, total_s=5.0)
    assert not episode_metrics(_result(s, ux))["deadlock"]


def test_waiting_while_a_person_is_on_the_crosswalk_is_no_deadlock():
    s, ux = _stop_then_go(stop_s=20.0)
    ped_on = ux == 0.0  # someone is on the crosswalk the whole time the car waits
    assert not episode_metrics(_result(s, ux, ped_on))["deadlock"]


def test_a_long_stop_followed_by_reaching_the_goal_is_no_deadlock_and_the_goal_time_is_the_first_crossing():
    s, ux = _stop_then_go(stop_s=4.0, total_s=12.0)  # at 10 m/s after 1 s + 4 s: s = 60 m at t = 10 s
    m = episode_metrics(_result(s, ux))
    assert not m["deadlock"] and m["reached_goal"]
    assert m["time_to_goal_s"] == pytest.approx(10.0, abs=DT)


def test_the_front_bumper_on_the_crosswalk_while_a_person_is_on_it_is_a_yield_violation():
    cw = MAP.crosswalk
    s = np.linspace(0.0, 30.0, 300)
    front = s + BODY.cg_to_front_m
    on_cw = (front >= cw.near_s_m) & (front <= cw.far_s_m)
    assert episode_metrics(_result(s, ped_on=on_cw))["yield_violation"]
    assert not episode_metrics(_result(s, ped_on=~on_cw))["yield_violation"]  # a person there only before/after


def test_a_yield_violation_is_on_the_crosswalk_the_person_is_on():
    """On a road with two crosswalks, the front bumper on the first while a person is on the second is none."""
    from dataclasses import replace

    first = MAP.crosswalk
    shifted = PathBox(first.box.s_min + 20.0, first.box.s_max + 20.0, first.box.l_min, first.box.l_max)
    second = replace(first, id="second", box=shifted)
    two = replace(MAP, crosswalks=(first, second))
    s = np.linspace(0.0, 30.0, 300)  # the front bumper never reaches the second
    front = s + BODY.cg_to_front_m
    on_first = np.flatnonzero((front >= first.near_s_m) & (front <= first.far_s_m))
    k = int(on_first[len(on_first) // 2])
    person = _person_track(k, shifted.center[0], 0.0)  # on the second crosswalk while the front is on the first
    res = _result(s, tracks=[person])
    res.roadmap = two
    person["crosswalk_idx"] = np.array([1])
    assert not episode_metrics(res)["yield_violation"]
    person["corners"], person["crosswalk_idx"] = _person_track(k, first.box.center[0], 0.0)["corners"], np.array([0])
    assert episode_metrics(res)["yield_violation"]


def test_person_distance_is_footprint_to_footprint_and_zero_is_a_collision():
    s = np.full(100, 10.0)
    # A 0.5 m person 2 m to the left of the car's side: centre at l = 0.925 + 2 + 0.25, beside the body's centre.
    centre_s = 10.0 + BODY.cg_to_center_m
    beside = _person_track(50, centre_s, 0.5 * BODY.width_m + 2.0 + 0.25)
    m = episode_metrics(_result(s, np.zeros(100), tracks=[beside]))
    assert m["min_person_distance_m"] == pytest.approx(2.0, abs=1e-9) and not m["collision"]
    # Just ahead of the front bumper by 0.3 m, and then overlapping it.
    ahead = _person_track(10, 10.0 + BODY.cg_to_front_m + 0.3 + 0.25, 0.0)
    hit = _person_track(20, 10.0 + BODY.cg_to_front_m, 0.0)
    m = episode_metrics(_result(s, np.zeros(100), tracks=[beside, ahead]))
    assert m["min_person_distance_m"] == pytest.approx(0.3, abs=1e-9) and not m["collision"]
    m = episode_metrics(_result(s, np.zeros(100), tracks=[beside, ahead, hit]))
    assert m["min_person_distance_m"] == 0.0 and m["collision"]


def test_a_collision_sumo_reports_without_touching_footprints_is_recorded_but_is_no_collision():
    """SUMO's junction check draws the ego in the opposing lane the wrong way round (docs/metrics.md)."""
    s = np.full(100, 10.0)
    ahead = _person_track(10, 10.0 + BODY.cg_to_front_m + 0.5 + 0.25, 0.0)
    res = _result(s, np.zeros(100), tracks=[ahead])
    res.sumo_collisions = [CollisionReport(0.1, "ego", "p", "crossing", True)]
    m = episode_metrics(res)
    assert m["collision_sumo_reported"] and not m["collision"]
    assert m["min_person_distance_m"] == pytest.approx(0.5, abs=1e-9)


def test_mpc_failures_count_the_failed_solves_only():
    n = 100
    solved = np.zeros(n)
    solved[::10] = 1.0
    fallback = np.zeros(n)
    fallback[20:45] = 1.0  # solves at 20, 30, 40 failed; the steps between them followed the fallback
    m = episode_metrics(_result(np.linspace(0, 5, n), mpc_solved=solved, mpc_fallback=fallback))
    assert m["mpc_failures"] == 3


# -- failing to yield: the excuse is decided at each step-on ------------------------------------------------------
STOP_AT_10_MPS = 10.0 ** 2 / (2 * A_STOP_MPS2) + 10.0 * T_REACT_S  # 9.143 m: reaction, then 7 m/s^2


def _drive_through(d_on_m: float, k_on: int = 100, n: int = 400, v_mps: float = 10.0):
    """The car drives through the crosswalk at v; a person walks from the left sidewalk onto the crosswalk's
    opposing-lane half at row k_on, when the car's front bumper is d_on_m before the near edge, and stays there.
    Person tracks every 10 rows (SUMO's 0.1 s)."""
    s = (CW.s_min - d_on_m - BODY.cg_to_front_m) + v_mps * (np.arange(n) - k_on) * DT
    tracks = [_person_track(k, 21.0, 6.4 if k < k_on else 5.0) for k in range(0, n, 10)]
    return _result(s, tracks=tracks)


def test_the_stopping_distance_is_reaction_then_the_actuator_limit():
    assert A_STOP_MPS2 == 7.0 and T_REACT_S == 0.2
    assert STOP_AT_10_MPS == pytest.approx(100.0 / 14.0 + 2.0)


def test_a_person_already_on_the_crosswalk_as_the_car_enters_is_not_excused():
    # On the crosswalk from the first SUMO step, when the car (10 m/s, 17.4 m before it) could still stop; the car
    # enters at 1.74 s: the excuse was decided at the step-on, so it failed to yield.
    s = 10.0 * np.arange(300) * DT
    tracks = [_person_track(k, 21.0, 3.6) for k in range(0, 300, 10)]
    res = _result(s, tracks=tracks)
    [iv] = crosswalk_intervals(res)
    assert (iv.k_on, iv.k_off, iv.could_stop, iv.conflict) == (0, 300, True, True)
    assert iv.d_on_m == pytest.approx(CW.s_min - BODY.cg_to_front_m)
    m = episode_metrics(res)
    assert m["failed_to_yield"] and m["unavoidable_conflicts"] == 0 and m["persons_on_crosswalk"] == 1
    assert m["yield_violation"]


def test_a_person_stepping_on_inside_the_stopping_distance_is_an_unavoidable_conflict():
    res = _drive_through(d_on_m=STOP_AT_10_MPS - 0.1)  # 9.04 m before the near edge at 10 m/s: too late to stop
    [iv] = crosswalk_intervals(res)
    assert iv.k_on == 100 and iv.v_on_mps == pytest.approx(10.0) and iv.excused and iv.conflict
    m = episode_metrics(res)
    assert not m["failed_to_yield"] and m["unavoidable_conflicts"] == 1 and m["persons_on_crosswalk"] == 1
    assert m["yield_violation"]  # the strict rule still charges it


def test_a_person_stepping_on_outside_the_stopping_distance_is_a_failure_to_yield():
    res = _drive_through(d_on_m=STOP_AT_10_MPS + 0.1)  # 9.24 m: the car could still have stopped
    [iv] = crosswalk_intervals(res)
    assert iv.k_on == 100 and not iv.excused and iv.conflict
    m = episode_metrics(res)
    assert m["failed_to_yield"] and m["unavoidable_conflicts"] == 0


def test_a_person_who_leaves_the_crosswalk_before_the_car_reaches_it_is_no_conflict():
    # Steps on 12 m ahead of the car (it could stop) and is off again at 1.5 s; the front reaches the crosswalk at
    # 1.74 s, the rear leaves it at 2.5 s.
    s = 10.0 * np.arange(300) * DT
    tracks = [_person_track(k, 21.0, 5.0 if 50 <= k < 150 else 6.4) for k in range(0, 300, 10)]
    res = _result(s, tracks=tracks)
    [iv] = crosswalk_intervals(res)
    assert (iv.k_on, iv.k_off, iv.conflict) == (50, 150, False)
    m = episode_metrics(res)
    assert not m["failed_to_yield"] and m["unavoidable_conflicts"] == 0 and m["persons_on_crosswalk"] == 1
    # Still there at 1.8 s (front 0.3 m past the near edge): a conflict.
    tracks = [_person_track(k, 21.0, 5.0 if 50 <= k < 180 else 6.4) for k in range(0, 300, 10)]
    assert episode_metrics(_result(s, tracks=tracks))["failed_to_yield"]


@pytest.mark.parametrize("margin_m, excused", [(-0.1, True), (0.1, False)])
def test_the_excuse_takes_the_speed_and_distance_at_the_step_on(margin_m, excused):
    # The car pulls away from rest at 2 m/s^2; the person steps on at 2 s, at 4 m/s (stopping distance 1.94 m), with
    # the front bumper 1.94 m +- 0.1 m before the near edge; half a second earlier the car was slower, later faster.
    a, k_on, n = 2.0, 200, 500
    t = np.arange(n) * DT
    d_on = 16.0 / (2 * A_STOP_MPS2) + 4.0 * T_REACT_S + margin_m
    s = CW.s_min - d_on - BODY.cg_to_front_m - 0.5 * a * 2.0 ** 2 + 0.5 * a * t ** 2
    tracks = [_person_track(k, 21.0, 5.0 if k >= k_on else 6.4) for k in range(0, n, 10)]
    res = _result(s, tracks=tracks)
    [iv] = crosswalk_intervals(res)
    assert iv.v_on_mps == pytest.approx(4.0) and iv.d_on_m == pytest.approx(d_on) and iv.conflict
    m = episode_metrics(res)
    assert m["failed_to_yield"] is not excused and m["unavoidable_conflicts"] == int(excused)


@pytest.mark.parametrize("rear_past_far_edge_m, conflict", [(-0.1, True), (0.1, False)])
def test_the_footprint_is_on_the_crosswalk_until_the_rear_bumper_is_past_its_far_edge(rear_past_far_edge_m, conflict):
    # The car stands with its front bumper beyond the far edge; a person steps on behind it. It could not stop for a
    # line it is past (d < 0): excused; a conflict only while the rear bumper is still on the crosswalk.
    s = np.full(300, CW.s_max + rear_past_far_edge_m + BODY.length_m - BODY.cg_to_front_m)
    tracks = [_person_track(k, 21.0, 5.0 if k >= 100 else 6.4) for k in range(0, 300, 10)]
    res = _result(s, np.zeros(300), tracks=tracks)
    [iv] = crosswalk_intervals(res)
    assert iv.k_on == 100 and iv.d_on_m < 0 and iv.excused and iv.conflict is conflict
    m = episode_metrics(res)
    assert not m["failed_to_yield"] and m["unavoidable_conflicts"] == int(conflict) and m["persons_on_crosswalk"] == 1


def test_persons_on_crosswalk_counts_distinct_persons_over_several_intervals():
    # The car waits before the crosswalk. p1 crosses, goes back to the kerb and crosses again (two intervals), p2
    # crosses once, p3 stays on the sidewalk; p1 leaves the network at row 600.
    s = np.full(1000, 10.0)
    tracks = []
    for k in range(0, 1000, 10):
        people = [("p3", 30.0, 6.4)]
        if k < 600:
            people.append(("p1", 21.0, 3.0 if (k < 200 or k >= 400) else 6.4))
        if 300 <= k < 500:
            people.append(("p2", 21.0, -1.0))
        tracks.append(_persons(k, people))
    res = _result(s, np.zeros(1000), tracks=tracks)
    spans = [(iv.person, iv.k_on, iv.k_off, iv.conflict) for iv in crosswalk_intervals(res)]
    assert spans == [("p1", 0, 200, False), ("p2", 300, 500, False), ("p1", 400, 600, False)]
    m = episode_metrics(res)
    assert m["persons_on_crosswalk"] == 2 and not m["failed_to_yield"] and m["unavoidable_conflicts"] == 0
    assert episode_metrics(_result(s, np.zeros(1000)))["persons_on_crosswalk"] == 0


# -- deadlock: a person at the kerb is a reason to wait -------------------------------------------------------------
@pytest.mark.parametrize("where, gap_m, deadlock", [
    ("sidewalk, before the crosswalk", 1.4, False),
    ("sidewalk, beside the crosswalk's end", 1.4, False),
    ("sidewalk, before the crosswalk", 1.6, True),
    ("sidewalk, before the crosswalk", 3.0, True),
    ("road, before the crosswalk", 1.0, True),  # on the road, not waiting at the kerb
])
def test_a_person_at_the_kerb_within_1_5_m_of_the_crosswalk_is_a_reason_to_wait(where, gap_m, deadlock):
    s, ux = _stop_then_go(stop_s=20.0)  # waits at s = 10 m from 1 s to the end (12 s)
    half = 0.25  # the person's 0.5 m footprint
    if where == "sidewalk, before the crosswalk":  # footprint's l from the kerb line (5.4) to 5.9, gap along s
        centre = (CW.s_min - gap_m - half, CW.l_max + half)
    elif where == "sidewalk, beside the crosswalk's end":  # in the crosswalk's s range, gap along l
        centre = (21.0, CW.l_max + gap_m + half)
    else:
        centre = (CW.s_min - gap_m - half, 3.6)
    tracks = [_person_track(k, *centre) for k in range(0, len(s), 10)]
    assert all(tr["crosswalk_idx"][0] == -1 for tr in tracks)
    m = episode_metrics(_result(s, ux, tracks=tracks))
    assert m["deadlock"] is deadlock and m["persons_on_crosswalk"] == 0


def test_a_track_holds_until_the_next_sumo_step_and_a_step_with_nobody_ends_it():
    s, ux = _stop_then_go(stop_s=20.0)
    n = len(s)
    kerb = (CW.s_min - 1.0 - 0.25, CW.l_max + 0.25)
    # Sparse person tracks, 3.5 s apart: each holds until the next, so the kerb person is there throughout.
    sparse = [_person_track(k, *kerb) for k in (0, 350, 700, 1050)]
    assert not episode_metrics(_result(s, ux, tracks=sparse))["deadlock"]
    # The person is at the kerb until 3 s, then leaves the network; the vehicle tracks show SUMO went on stepping
    # with nobody in it: 9 s of waiting for no one.
    early = [_person_track(k, *kerb) for k in range(0, 300, 10)]
    far_car = [_vehicle_track(k, 100.0, 3.6) for k in range(0, n, 10)]  # too far to be a reason to wait
    assert episode_metrics(_result(s, ux, tracks=early, vehicle_tracks=far_car))["deadlock"]
    # Without them nothing says SUMO stepped again: the last person track holds to the end.
    assert not episode_metrics(_result(s, ux, tracks=early))["deadlock"]


def test_a_person_on_the_crosswalk_in_the_tracks_is_a_reason_to_wait_too():
    s, ux = _stop_then_go(stop_s=20.0)
    on = [_person_track(k, 21.0, 3.6) for k in range(0, len(s), 10)]
    assert not episode_metrics(_result(s, ux, tracks=on))["deadlock"]
    # Even with the log's ped_on_crosswalk left at 0: the tracks say so.
    assert not episode_metrics(_result(s, ux, np.zeros(len(s)), tracks=on))["deadlock"]
    assert episode_metrics(_result(s, ux, np.zeros(len(s))))["deadlock"]


# -- vehicles -------------------------------------------------------------------------------------------------------
FRONT = 10.0 + BODY.cg_to_front_m  # the waiting car's front bumper


@pytest.mark.parametrize("vehicle", [
    dict(s_m=FRONT + 0.5 + 2.25, l_m=0.0),                          # ahead, same heading: 0.5 m bumper to bumper
    dict(s_m=FRONT + 0.5 + 0.9, l_m=0.0, rel_heading_rad=math.pi / 2),  # crossing ahead: its 1.8 m side faces us
    dict(s_m=10.0 + BODY.cg_to_center_m, l_m=0.5 * BODY.width_m + 0.5 + 0.9),  # beside, in the opposing lane
])
def test_a_vehicle_half_a_metre_away_is_no_collision_and_its_clearance_is_half_a_metre(vehicle):
    res = _result(np.full(100, 10.0), np.zeros(100), vehicle_tracks=[_vehicle_track(40, **vehicle)])
    m = episode_metrics(res)
    assert m["min_vehicle_clearance_m"] == pytest.approx(0.5, abs=1e-9) and not m["collision_vehicle"]
    assert not m["collision"] and m["min_parked_clearance_m"] is None


def test_a_vehicle_footprint_overlapping_the_ego_is_a_vehicle_collision():
    # An oncoming car drifting into the ego lane: far, then 0.3 m into the front bumper at one SUMO step, then gone.
    tracks = [_vehicle_track(0, 40.0, 3.6, rel_heading_rad=math.pi), _vehicle_track(50, FRONT + 2.25 - 0.3, 0.0),
              _vehicle_track(90, 40.0, 3.6, rel_heading_rad=math.pi)]
    m = episode_metrics(_result(np.full(100, 10.0), np.zeros(100), vehicle_tracks=tracks))
    assert m["collision_vehicle"] and m["min_vehicle_clearance_m"] == 0.0
    assert not m["collision"]  # the person collision is another metric
    m = episode_metrics(_result(np.full(100, 10.0), np.zeros(100), vehicle_tracks=[tracks[0], tracks[2]]))
    assert not m["collision_vehicle"] and m["min_vehicle_clearance_m"] > 20.0


def test_without_vehicle_tracks_the_parked_box_stands_for_the_vehicles():
    s = np.full(100, 10.0)
    apart = PathBox(FRONT + 0.5, FRONT + 5.0, -0.9, 0.9)
    m = episode_metrics(_result(s, np.zeros(100), parked=apart))
    assert m["min_vehicle_clearance_m"] == pytest.approx(0.5, abs=1e-9) == m["min_parked_clearance_m"]
    assert not m["collision_vehicle"]
    touching = PathBox(FRONT - 0.2, FRONT + 4.0, -0.9, 0.9)
    m = episode_metrics(_result(s, np.zeros(100), parked=touching))
    assert m["collision_vehicle"] and m["min_vehicle_clearance_m"] == 0.0
    # Tracks, when there are any, are the record: here a vehicle 0.5 m ahead, the parked box notwithstanding.
    m = episode_metrics(_result(s, np.zeros(100), parked=touching,
                                vehicle_tracks=[_vehicle_track(10, FRONT + 0.5 + 2.25, 0.0)]))
    assert not m["collision_vehicle"] and m["min_vehicle_clearance_m"] == pytest.approx(0.5, abs=1e-9)
    m = episode_metrics(_result(s, np.zeros(100)))
    assert m["min_vehicle_clearance_m"] is None and not m["collision_vehicle"]


# -- the batch's columns and tables ---------------------------------------------------------------------------------
NEW_METRICS = ["collision_vehicle", "failed_to_yield", "unavoidable_conflicts", "persons_on_crosswalk",
               "min_vehicle_clearance_m"]


def _row(policy, **cells):
    row = {c: "" for c in METRIC_COLUMNS}
    row.update(episode="0", policy=policy, scenario="random", seed="0", status="ok", error="")
    for name in ("collision", "yield_violation", "reached_goal", "deadlock"):
        row[name] = "False"
    row.update(cells)
    return row


def test_the_batch_tables_give_the_new_rates_with_wilson_intervals_and_the_counts_as_means():
    assert set(NEW_METRICS) <= set(METRIC_COLUMNS)
    rows = [_row("a", failed_to_yield="True", collision_vehicle="False", persons_on_crosswalk="3",
                 unavoidable_conflicts="1", min_vehicle_clearance_m="0.5"),
            _row("a", failed_to_yield="False", collision_vehicle="True", persons_on_crosswalk="1",
                 unavoidable_conflicts="0", min_vehicle_clearance_m="0.0"),
            _row("a", failed_to_yield="False", collision_vehicle="False", persons_on_crosswalk="2",
                 unavoidable_conflicts="2", min_vehicle_clearance_m=""),
            {**_row("a"), "status": "failed"}]
    [t] = summarize(rows).to_dict("records")
    assert t["episodes"] == 3 and t["failed"] == 1
    for name, k in (("failed_to_yield", 1), ("collision_vehicle", 1)):
        assert t[f"{name}_rate"] == pytest.approx(k / 3)
        assert (t[f"{name}_lo95"], t[f"{name}_hi95"]) == pytest.approx(wilson(k, 3))
    assert (t["persons_on_crosswalk_mean"], t["persons_on_crosswalk_std"], t["persons_on_crosswalk_n"]) == \
        pytest.approx((2.0, 1.0, 3))
    assert (t["unavoidable_conflicts_mean"], t["unavoidable_conflicts_std"]) == pytest.approx((1.0, 1.0))
    assert (t["min_vehicle_clearance_m_mean"], t["min_vehicle_clearance_m_n"]) == pytest.approx((0.25, 2))
    md = summary_markdown(summarize(rows), BatchSpec(episodes=4, policies=("oracle",)))
    header = md.splitlines()[4]
    assert all(f" {name} " in header for name in RATES + MEANS)
    assert "| a | 3 | 1 | " in md and "33.3 % [" in md and "2.00 +- 1.00 (n=3)" in md


def test_a_batch_episode_row_carries_the_new_metrics_from_a_real_run():
    # The study's hidden pedestrian, on the crosswalk from the start; the baseline with a range that lets it move
    # goes round the parked vehicle and into the crosswalk with the pedestrian on it (README): it failed to yield.
    policy = "baseline:count_max=8000"
    manifest = BatchSpec(scenario="hidden", episodes=1, policies=(policy,), duration_s=6.0).manifest()
    row, _ = run_episode(manifest, 0, policy)
    assert row["status"] == "ok", row["error"]
    assert row["yield_violation"] == "True" and row["failed_to_yield"] == "True"
    assert row["unavoidable_conflicts"] == "0" and row["persons_on_crosswalk"] == "1"
    assert row["collision_vehicle"] == "False"
    # The parked vehicle as SUMO holds it and as the scenario describes it: the same clearance within a few cm.
    assert 0.0 < float(row["min_vehicle_clearance_m"]) == pytest.approx(float(row["min_parked_clearance_m"]),
                                                                        abs=0.05)
    # The surrogate measures as plain numbers (or empty): the car drove within 2 m of the standing pedestrian.
    assert float(row["pass_speed_mps"]) > 0.0 and float(row["ttc_min_s"]) > 0.0
    assert all(row[c] == "" or float(row[c]) >= 0.0 for c in ("pet_min_s", "ttc_min_s", "pass_speed_mps"))


def test_someone_crossed_in_front_when_a_person_stepped_on_before_the_rear_bumper_was_past_the_far_edge():
    cw = MAP.crosswalk
    s = np.linspace(0.0, 40.0, 400)  # 10 m/s for 4 s
    rear = s + BODY.cg_to_front_m - BODY.length_m
    k_passed = int(np.flatnonzero(rear > cw.far_s_m)[0])
    before = [_person_track(k, 21.0, -1.0) for k in range(k_passed - 50, k_passed - 40, 10)]
    after = [_person_track(k, 21.0, -1.0) for k in range(k_passed + 10, k_passed + 30, 10)]
    for tr in before + after:
        tr["crosswalk_idx"] = np.array([0])
    assert episode_metrics(_result(s, tracks=before))["crossed_in_front"]
    assert not episode_metrics(_result(s, tracks=after))["crossed_in_front"]
    assert not episode_metrics(_result(s))["crossed_in_front"]


# -- deadlock: an oncoming car is a reason to wait at the parked vehicle --------------------------------------------
@pytest.mark.parametrize("car_s_m, deadlock", [(40.0, False), (100.0, True)])
def test_waiting_for_an_oncoming_car_within_reach_of_the_pass_is_no_deadlock(car_s_m, deadlock):
    # Stopped 20 s at s = 10 m (front 12.1 m): a car in the opposing lane 28 m ahead is a reason to wait; one 88 m
    # ahead (beyond ONCOMING_AHEAD_M = 60 m) is not.
    s, ux = _stop_then_go(stop_s=20.0)
    n = len(s)
    cars = [_vehicle_track(k, car_s_m, 3.6, vid="car") for k in range(0, n, 10)]
    assert episode_metrics(_result(s, ux, vehicle_tracks=cars))["deadlock"] is deadlock


def _parked_and_oncoming(k, car_s0_m, car_v_mps=20.0):
    """One SUMO step's vehicle track: a car parked in the ego lane ahead of the waiting ego (19.75 to 24.25 m) and
    one in the opposing lane driving towards it at ``car_v_mps`` from ``car_s0_m`` at t = 0."""
    parked, car = _vehicle_track(k, 22.0, 0.0, vid="parked"), _vehicle_track(k, car_s0_m - car_v_mps * k * DT, 3.6)
    return {**parked, "ids": ("parked", "car"), "corners": np.concatenate([parked["corners"], car["corners"]])}


@pytest.mark.parametrize("car_s0_m, deadlock", [(160.0, False), (300.0, True)])
def test_an_oncoming_car_the_fastest_pass_would_meet_is_a_reason_to_wait_beyond_60_m(car_s0_m, deadlock):
    # Stopped from 1 s to the end (9 s) at front 12.1 m behind a parked car; a car at 20 m/s in the opposing lane.
    # From 160 m it is beyond ONCOMING_AHEAD_M until 4.4 s (3.4 s of waiting), but a pass from rest at the speed
    # controller's 2 m/s^2 (about 4.5 s to be back in its lane) would meet it all along: a reason to wait until it
    # has passed (7.7 s). From 300 m that pass is free until 6.7 s: almost 6 s of waiting for nothing.
    s, ux = _stop_then_go(stop_s=20.0, total_s=9.0)
    cars = [_parked_and_oncoming(k, car_s0_m) for k in range(0, len(s), 10)]
    assert episode_metrics(_result(s, ux, vehicle_tracks=cars))["deadlock"] is deadlock
    # A car standing there (a second parked car, not oncoming) is no reason to wait when it is beyond 60 m.
    standing = [_parked_and_oncoming(k, car_s0_m, car_v_mps=0.0) for k in range(0, len(s), 10)]
    assert episode_metrics(_result(s, ux, vehicle_tracks=standing))["deadlock"]


def test_the_fastest_pass_starts_no_farther_back_than_the_gap_stop_line():
    # Standing 20 m behind the gap rule's stop line (front -7.9 m; the line is 8 m before the parked car, 11.75 m)
    # while a car comes at 10 m/s from 140 m: a pass from where the ego stands would meet it, one from the stop line
    # (where the ego could have driven) not until 4.1 s. 4.1 s of waiting for nothing.
    s, ux = _stop_then_go(stop_s=20.0, s_stop_m=-10.0, total_s=6.0)
    cars = [_parked_and_oncoming(k, 140.0, car_v_mps=10.0) for k in range(0, len(s), 10)]
    assert episode_metrics(_result(s, ux, vehicle_tracks=cars))["deadlock"]


@pytest.mark.parametrize("car_s0_m, car_v_mps", [(0.0, 10.0), (90.0, -10.0)])
def test_a_car_in_the_opposing_lane_behind_the_ego_or_going_its_way_is_no_reason_to_wait(car_s0_m, car_v_mps):
    # Behind the waiting ego and driving away from it, or ahead beyond 60 m and driving away in the ego's direction.
    s, ux = _stop_then_go(stop_s=20.0, total_s=9.0)
    cars = [_parked_and_oncoming(k, car_s0_m, car_v_mps) for k in range(0, len(s), 10)]
    assert episode_metrics(_result(s, ux, vehicle_tracks=cars))["deadlock"]


# -- surrogate safety measures ------------------------------------------------------------------------------------
def _constant_drive(v_mps=10.0, n=600, e_m=0.0):
    return _result(v_mps * np.arange(n) * DT, e_m=e_m)


def _tracks_at(person_at, n=600, every=10, pid="p"):
    """A track every SUMO step (every 10 rows): person_at(t) -> (s, l) or None (not in the network)."""
    out = []
    for k in range(0, n, every):
        where = person_at(k * DT)
        out.append(_person_track(k, *where, pid=pid) if where is not None else
                   {"k": k, "t_s": k * DT, "ids": (), "corners": np.zeros((0, 4, 2)),
                    "crosswalk_idx": np.zeros(0, dtype=int)})
    return out


def test_pet_is_the_time_from_the_ego_leaving_a_crosswalk_cell_to_the_person_entering_it():
    # The ego (10 m/s) covers the crosswalk cell at s = 21.125 from t = 1.9 to 2.3 s (steps of 0.1 s); the person
    # stands there from t = 3.0 s on.
    res = _constant_drive()
    res.person_tracks = _tracks_at(lambda t: (21.0, 0.0) if t >= 3.0 - 1e-9 else (21.0, 4.5))
    assert episode_metrics(res)["pet_min_s"] == pytest.approx(0.6, abs=1e-9)


def test_pet_counts_the_person_leaving_before_the_ego_arrives_too():
    res = _constant_drive()
    res.person_tracks = _tracks_at(lambda t: (21.0, 0.0) if t < 1.0 - 1e-9 else (21.0, 4.5))
    assert episode_metrics(res)["pet_min_s"] == pytest.approx(0.9, abs=1e-9)  # left at 1.0, the ego came at 1.9


def test_pet_is_zero_when_both_were_in_a_cell_at_once_and_none_when_they_never_shared_one():
    res = _constant_drive()
    res.person_tracks = _tracks_at(lambda t: (21.0, 0.0))
    assert episode_metrics(res)["pet_min_s"] == 0.0
    res.person_tracks = _tracks_at(lambda t: (21.0, 4.5))  # the far lane: the ego never covers it
    assert episode_metrics(res)["pet_min_s"] is None


def test_ttc_is_the_gap_over_the_closing_speed_of_a_person_in_the_corridor_ahead():
    res = _constant_drive()
    res.person_tracks = [_person_track(100, 30.0, 0.0)]  # t = 1 s: front bumper at 12.115 m, gap 17.635 m
    assert episode_metrics(res)["ttc_min_s"] == pytest.approx(17.635 / 10.0)
    res.person_tracks = [_person_track(100, 30.0, 2.0)]  # beside the corridor (0.825 m off its edge)
    assert episode_metrics(res)["ttc_min_s"] is None


def test_ttc_takes_the_persons_own_speed_along_the_path_and_ignores_conflicts_beyond_its_horizon():
    res = _constant_drive()
    # Walking on at 5 m/s along the path; first seen beside the corridor (its speed is known from the next step).
    res.person_tracks = [_person_track(90, 29.5, 2.0), _person_track(100, 30.0, 0.0)]
    assert episode_metrics(res)["ttc_min_s"] == pytest.approx(17.635 / 5.0)
    res.person_tracks = [_person_track(0, 200.0, 0.0)]  # 19.8 s away at 10 m/s
    assert episode_metrics(res)["ttc_min_s"] is None


def test_pass_speed_is_the_fastest_the_ego_went_within_2_m_of_a_person():
    res = _result(np.cumsum(np.linspace(0.1, 0.05, 600)), e_m=0.0)  # slowing from 10 to 5 m/s
    res.person_tracks = _tracks_at(lambda t: (30.0, 2.0))  # 0.825 m from the ego's side as it passes
    m = episode_metrics(res)
    ks = [tr["k"] for tr in res.person_tracks]
    near = [k for k, d in zip(ks, person_distances(res, BODY)) if d <= 2.0]
    assert near and m["pass_speed_mps"] == pytest.approx(max(res.log["Ux_mps"][near]))
    res.person_tracks = _tracks_at(lambda t: (30.0, 4.5))  # 3.3 m off
    assert episode_metrics(res)["pass_speed_mps"] is None


def _dart(k_in: int, v_mps: float = 10.0, n: int = 400, s_person_m: float = 40.0, every: int = 10):
    """A person standing at the right kerb at s_person_m who steps into the ego lane at row k_in and stands there,
    the ego driving on at v_mps from s = 0 (it hits the person)."""
    s = v_mps * np.arange(n) * DT
    tracks = [_person_track(k, s_person_m, -2.5 if k < k_in else 0.0, size_m=0.3, pid="kid")
              for k in range(0, n, every)]
    return _result(s, ux_mps=np.full(n, v_mps), tracks=tracks)


@pytest.mark.parametrize("k_in, avoidable", [(100, True), (300, False)])
def test_a_collision_is_avoidable_when_the_person_entered_the_path_outside_the_stopping_distance(k_in, avoidable):
    """avoidable_collision: the person's first entry into the car's path came while the ego could still stop before
    the person's station (at 10 m/s: 9.1 m; at row 100 the gap is 40 - 0.15 - 10 - 3.5 = 26 m, at row 300 6 m),
    and collision_speed_mps is the ego's speed at the first contact."""
    m = episode_metrics(_dart(k_in))
    assert m["collision"] and m["avoidable_collision"] is avoidable
    assert m["collision_speed_mps"] == pytest.approx(10.0)
    stopping = 10.0 * T_REACT_S + 10.0 ** 2 / (2 * A_STOP_MPS2)
    gap = 40.0 - 0.15 - 10.0 * k_in * DT - BODY.cg_to_front_m
    assert (gap > stopping) is avoidable


def test_no_contact_means_no_avoidable_collision_and_no_collision_speed():
    m = episode_metrics(_dart(100, n=200))  # the ego stops short of it: the log ends before it gets there
    assert not m["collision"] and not m["avoidable_collision"] and m["collision_speed_mps"] is None


def test_a_person_in_the_ego_lane_ahead_away_from_the_crosswalk_entered_the_lane_in_front():
    """entered_lane_in_front: the dart-out ahead of the car; not a person on the crosswalk (that is crossed_in_front),
    nor one in the lane behind the car's rear."""
    assert episode_metrics(_dart(100))["entered_lane_in_front"]
    on_crosswalk = _result(10.0 * np.arange(400) * DT, tracks=[_person_track(k, 21.0, 0.0) for k in range(0, 400, 10)])
    m = episode_metrics(on_crosswalk)
    assert m["crossed_in_front"] and not m["entered_lane_in_front"]
    behind = _result(10.0 * np.arange(400) * DT, tracks=[_person_track(k, -10.0, 0.0) for k in range(0, 400, 10)])
    assert not episode_metrics(behind)["entered_lane_in_front"]


def test_beside_vehicles_parked_in_the_ego_lane_a_person_enters_it_past_their_outer_side():
    """Between two vehicles parked in the ego lane (a 1.5 m gap, shorter than a car) a child stands in that lane from
    the start, hidden; the lane it may be said to enter is the part beyond the vehicles' outer side (l = 0.3), which
    it steps into at row 300, when the car, passing at 1.3 m left of the lane's centre, can no longer stop: not
    avoidable, and a dart-out in front. Standing still in the gap, it never entered the lane."""
    n, v = 400, 10.0
    s = v * np.arange(n) * DT
    pair = (ParkedVehicle("a", PathBox(35.0, 39.25, -1.5, 0.3)), ParkedVehicle("b", PathBox(40.75, 45.0, -1.5, 0.3)))
    sc = Scenario("dart_out", 0, parked=None, also_parked=pair)
    where = lambda k: -0.5 if k < 300 else 0.6
    tracks = [_person_track(k, 40.0, where(k), size_m=0.3, pid="kid") for k in range(0, n, 10)]
    res = _result(s, ux_mps=np.full(n, v), e_m=1.3, tracks=tracks)
    res.scenario = sc
    m = episode_metrics(res)
    assert m["collision"] and not m["avoidable_collision"] and m["entered_lane_in_front"]
    res.scenario = None  # the plain lane: it was in it from the start, when the car could have stopped
    assert episode_metrics(res)["avoidable_collision"]
    still = _result(s, ux_mps=np.full(n, v), e_m=1.3,
                    tracks=[_person_track(k, 40.0, -0.5, size_m=0.3, pid="kid") for k in range(0, n, 10)])
    still.scenario = sc
    assert not episode_metrics(still)["entered_lane_in_front"]


def test_the_lane_entry_of_a_collision_is_the_start_of_the_stay_it_was_hit_in():
    """A person who stepped into the lane early, went back to the kerb and stepped in again just in front of the car
    was entered the lane when the car could no longer stop: not avoidable (the first stay is not the one it was hit
    in)."""
    n, v = 400, 10.0
    s = v * np.arange(n) * DT
    where = lambda k: 0.0 if (20 <= k < 60 or k >= 300) else -2.5  # in at 0.2-0.6 s, back out, in again at 3 s
    tracks = [_person_track(k, 40.0, where(k), size_m=0.3, pid="kid") for k in range(0, n, 10)]
    m = episode_metrics(_result(s, ux_mps=np.full(n, v), tracks=tracks))
    assert m["collision"] and not m["avoidable_collision"]


def test_a_walker_at_the_sidewalks_kerb_side_has_not_entered_the_lane():
    """SUMO's walkers on the sidewalk's innermost stripe overlap the ego lane's edge by a few centimetres: that is no
    dart-out (entered_lane_in_front asks for the footprint's centre in the lane)."""
    kerb = _result(10.0 * np.arange(400) * DT, tracks=[_person_track(k, 45.0, -2.0) for k in range(0, 400, 10)])
    assert not episode_metrics(kerb)["entered_lane_in_front"]


def test_a_car_the_ego_follows_standing_ahead_is_a_reason_to_wait_and_a_parked_one_is_not():
    """Stopped from 1 s to the end behind a car standing 3 m ahead in its lane (s = 17.4 m centre, front at
    12.1 m): a car it follows (traffic) is a reason to wait, no deadlock; the same car as one of the scenario's
    parked vehicles (to be gone round) is none."""
    s, ux = _stop_then_go(stop_s=20.0, total_s=9.0)
    cars = [_vehicle_track(k, 17.4, 0.0, vid="queued") for k in range(0, len(s), 10)]
    res = _result(s, ux, vehicle_tracks=cars)
    res.scenario = Scenario("random", 0, parked=None)
    assert not episode_metrics(res)["deadlock"]
    parked = ParkedVehicle("queued", PathBox(15.15, 19.65, -0.9, 0.9))
    res.scenario = Scenario("random", 0, parked=None, also_parked=(parked,))
    assert episode_metrics(res)["deadlock"]
