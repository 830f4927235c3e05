"""Waiting for a gap in the oncoming traffic before going round a parked vehicle (docs/model.md, "Oncoming traffic").

To pass a vehicle parked in its lane the ego drives in the opposing lane. Its body is there, roughly, from when its
front bumper is ``pull_out_m`` before the parked vehicle until its rear bumper is ``merge_m`` past it: a zone of the
road along s. An oncoming car is predicted at constant speed along its lane, the ego driving on as fast as the
speed controller lets it (accelerating at ``a_go_mps2``, under the policy's speed cap where and while it holds,
``occ_cosim.vehicle.speed.capped_front_track``): if their fronts would meet inside that
zone, or within ``t_margin_s`` of it at their closing speed, the way round is not free: the ego
waits behind the parked vehicle, a stop line ``wait_behind_m`` before it (room to pull out from rest), or where it
is if it is already closer; it goes as soon as the gap is long enough for the pass at the speed it will have. Once
it is pulling out (past its stop line with its centre of gravity ``committed_lat_m`` left of its lane's centre, or
its front bumper ``pull_out_m`` from the parked vehicle) it is committed and passes; the MPC's envelope, which
predicts the oncoming cars at every node, keeps it clear of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from occ_cosim.core.geometry import PathBox
from occ_cosim.core.params import check_ranges
from occ_cosim.vehicle.speed import capped_front_track

HORIZON_S = 20.0  # how far ahead the meetings are looked for
STEP_S = 0.05


@dataclass(frozen=True)
class GapParams:
    pull_out_m: float = 6.0        # the front bumper this far before the parked vehicle: the ego is pulling out
    merge_m: float = 3.0           # the rear bumper this far past it: back in its lane
    t_margin_s: float = 0.5        # between the meeting and the ego being in the opposing lane, at either end
    wait_behind_m: float = 8.0     # the stop line this far before the parked vehicle: room to pull out from rest
    committed_lat_m: float = 1.0   # past the stop line, the centre of gravity this far left: pulling out
    a_go_mps2: float = 2.0         # the speed controller's acceleration cap (SpeedParams.a_accel_mps2)
    v_max_mps: float = 10.0        # its desired speed

    def __post_init__(self) -> None:
        check_ranges(self, (("pull_out_m", 0.0, 50.0), ("merge_m", 0.0, 50.0), ("t_margin_s", 0.0, 30.0),
                            ("wait_behind_m", 0.0, 50.0), ("committed_lat_m", 0.0, 5.0),
                            ("a_go_mps2", 0.1, 10.0), ("v_max_mps", 0.5, 60.0)))


def gap_stop(front_s_m: float, lat_m: float, speed_mps: float, length_m: float, obstacles, ego_lane: PathBox,
             opposing_lane: PathBox, cap=None, params: GapParams | None = None,
             same_way: bool = False) -> float | None:
    """The stop line that makes the ego wait for a gap before going round the nearest vehicle parked in its lane
    ahead, or None when the way round is free (or the ego is past waiting). ``cap`` is the policy's speed cap, if
    any: anything with a ``SpeedCommand``'s ``v_cap_mps``, ``cap_s_m``, ``cap_decel_mps2`` and ``cap_end_s_m``.
    ``opposing_lane`` is the lane it goes round in; ``same_way``: the next lane of its own direction (a multi-lane
    road; ``RoadMap.pass_lane``)."""
    p = params or GapParams()
    pv = parked_ahead(front_s_m, length_m, obstacles, ego_lane, p)
    if pv is None:
        return None
    centre = 0.5 * (ego_lane.l_min + ego_lane.l_max)
    if front_s_m > pv.s_min - p.pull_out_m or (front_s_m > pv.s_min - p.wait_behind_m
                                                and lat_m - centre > p.committed_lat_m):
        return None  # past its stop line and pulling out, or about to pass it: committed
    if not pass_conflict(front_s_m, speed_mps, length_m, pv, obstacles, opposing_lane, cap, p, same_way):
        return None
    return max(pv.s_min - p.wait_behind_m, front_s_m)  # or where it is, if already closer


def parked_ahead(front_s_m: float, length_m: float, obstacles, ego_lane: PathBox,
                 params: GapParams | None = None) -> PathBox | None:
    """The nearest standing vehicle in the ego's lane that the ego has not yet passed (its rear ``merge_m`` past
    it), or None."""
    p = params or GapParams()
    parked = [ob for ob in obstacles if ob.v_s_mps == 0.0 and ob.l_max > ego_lane.l_min and ob.l_min < ego_lane.l_max
              and ob.s_max + p.merge_m > front_s_m - length_m]
    return min(parked, key=lambda ob: ob.s_min) if parked else None


def pass_conflict(front_s_m: float, speed_mps: float, length_m: float, parked: PathBox, obstacles,
                  opposing_lane: PathBox, cap=None, params: GapParams | None = None, same_way: bool = False) -> bool:
    """Would an oncoming car meet the ego going round ``parked``, the ego driving on from here as fast as the speed
    controller lets it (under ``cap``, as in ``gap_stop``)? Without a cap, the fastest pass the car can make: a
    conflict then is a reason for any policy to wait (``occ_cosim.sim.metrics``, deadlock). With ``same_way`` the
    lane it passes in (``opposing_lane`` then) is the next one of its own direction, and the cars to let by are
    those driving its way there (``same_way_conflict``)."""
    p = params or GapParams()
    if same_way:
        return same_way_conflict(front_s_m, speed_mps, length_m, parked, obstacles, opposing_lane, cap, p)
    oncoming = [ob for ob in obstacles if ob.v_s_mps < 0.0 and ob.l_max > opposing_lane.l_min
                and ob.l_min < opposing_lane.l_max]
    if not oncoming:
        return False
    # Where would the ego's front meet each oncoming car's front, driving on? A meeting where the ego is in the
    # opposing lane (its front between the pull-out point and the merge-back point), or closer to it than
    # t_margin_s at their closing speed, is a conflict.
    t = np.arange(0.0, HORIZON_S, STEP_S)
    s_ego, v_ego = _ego_track(front_s_m, speed_mps, t, cap, p)
    band_lo, band_hi = parked.s_min - p.pull_out_m, parked.s_max + p.merge_m + length_m
    for car in oncoming:
        s_car = car.s_min + car.v_s_mps * t  # its front: it drives towards -s
        met = np.flatnonzero(s_car <= s_ego)
        if not met.size or met[0] == 0:
            continue  # never within the horizon, or already met (beside or past the ego's front)
        k = met[0]
        margin = p.t_margin_s * (v_ego[k] - car.v_s_mps)
        if band_lo - margin <= s_ego[k] <= band_hi + margin:
            return True
    return False


def _ego_track(front_s_m: float, speed_mps: float, t: np.ndarray, cap, p: GapParams):
    return capped_front_track(front_s_m, speed_mps, p.a_go_mps2, p.v_max_mps, t,
                              *((cap.v_cap_mps, cap.cap_s_m, cap.cap_decel_mps2, cap.cap_end_s_m)
                                if cap is not None else ()))


def same_way_conflict(front_s_m: float, speed_mps: float, length_m: float, parked: PathBox, obstacles,
                      next_lane: PathBox, cap=None, params: GapParams | None = None) -> bool:
    """On a road with two lanes the ego's way: would a car in the next lane be where the ego is while the ego is in
    that lane going round ``parked`` (its front from ``pull_out_m`` before it to its rear ``merge_m`` past it)? Each
    car (driving at constant speed, or standing) is predicted along the lane; a conflict is its footprint within
    ``t_margin_s`` at its own speed of the ego's, front or rear, at any moment the ego is in the lane."""
    p = params or GapParams()
    # Every car in the lane, however far back (a capped ego's pass lasts long); not the parked vehicle itself, which
    # may reach over the lane line by a few millimetres.
    cars = [ob for ob in obstacles if ob is not parked and ob.v_s_mps >= 0.0 and ob.l_max > next_lane.l_min
            and ob.l_min < next_lane.l_max]
    if not cars:
        return False
    t = np.arange(0.0, HORIZON_S, STEP_S)
    s_ego, _ = _ego_track(front_s_m, speed_mps, t, cap, p)
    in_lane = (s_ego >= parked.s_min - p.pull_out_m) & (s_ego - length_m <= parked.s_max + p.merge_m)
    if not in_lane.any():
        return False
    for car in cars:
        gap = p.t_margin_s * max(car.v_s_mps, 0.0)
        front, rear = car.s_max + car.v_s_mps * t, car.s_min + car.v_s_mps * t
        if np.any(in_lane & (front + gap >= s_ego - length_m) & (rear <= s_ego + gap)):
            return True
    return False
