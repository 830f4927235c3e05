"""Per-episode metrics (docs/metrics.md), computed after the run from the episode's log, the persons' and vehicles'
tracks and SUMO's collision reports; the geometry (crosswalks, sidewalks, road, goal) is the map's."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occ_cosim.core import compiled
from occ_cosim.sim.episode import EpisodeResult
from occ_cosim.vehicle.follow import lead_vehicle
from occ_cosim.vehicle.gap import GapParams, parked_ahead, pass_conflict
from occ_cosim.core.geometry import box_distance_to_polygons, boxes_distance_to_polygons, path_boxes
from occ_cosim.core.params import EgoBody
from occ_cosim.world.roadmap import STANDING_MPS, STOPPED_BESIDE_M
from occ_cosim.world.scenario import lane_free_from_l
from occ_cosim.world.sumo_world import EGO_ID

DEADLOCK_S = 3.0         # stopped this long with no reason to wait and the goal not reached
STOPPED_MPS = 0.1
AWAY_FROM_CROSSWALK_M = 2.0  # entered_lane_in_front: a person this far from every crosswalk's box, off its corners
KERB_M = 1.5             # a person off the road this close to a crosswalk is waiting at its kerb: a reason to wait
ONCOMING_AHEAD_M = 60.0  # a car in the opposing lane this close ahead (6 s at the limit) is a reason to wait too
FOLLOW_WAIT_M = 20.0     # the car the ego follows, its rear this close ahead of the front: the ego waits behind it
A_STOP_MPS2 = 7.0        # the hardest braking the actuator gives (a_x >= -7 m/s^2)
T_REACT_S = 0.2          # reaction time charged before the brakes act
_GAP = GapParams()       # the loop's gap rule under the default speed controller (deadlock: the fastest pass)


def _num(v):
    """JSON-friendly float: None for NaN or infinity."""
    v = float(v)
    return v if math.isfinite(v) else None


def _opt(v):
    """A plain float, or None."""
    return None if v is None else _num(v)


def _ego_box(log: dict, body: EgoBody, k) -> tuple:
    """Centre (E, N) and heading of the ego's footprint at log row(s) ``k``."""
    psi = log["psi_rad"][k]
    return (*body.center(log["E_m"][k], log["N_m"][k], psi), psi)


def ego_corners(log: dict, body: EgoBody) -> np.ndarray:
    return body.corners(log["E_m"], log["N_m"], log["psi_rad"])


def footprint_distances(res: EpisodeResult, body: EgoBody, tracks: list[dict]) -> np.ndarray:
    """Footprint-to-footprint distance from the ego to every footprint of the tracks, in their order (0 when they
    overlap), the ego taken at each track's log row. All of them in one vectorised call."""
    if not tracks:
        return np.empty(0)
    ks = np.array([int(tr["k"]) for tr in tracks])
    e, n, psi = _ego_box(res.log, body, ks)
    counts = np.array([len(tr["corners"]) for tr in tracks])
    rows = np.repeat(np.arange(len(tracks)), counts)
    fwd = np.array([(-math.sin(p), math.cos(p)) for p in psi.tolist()])  # as for one box (math, not numpy)
    polys = np.concatenate([np.asarray(tr["corners"], dtype=float) for tr in tracks])
    return boxes_distance_to_polygons(e[rows], n[rows], fwd[rows, 0], fwd[rows, 1], body.length_m, body.width_m, polys)


def ego_distances(res: EpisodeResult, body: EgoBody, tracks: list[dict]) -> np.ndarray:
    """Footprint-to-footprint distance from the ego to the nearest footprint of each track (0 when they overlap),
    the ego taken at the track's log row."""
    if not tracks:
        return np.empty(0)
    counts = np.array([len(tr["corners"]) for tr in tracks])
    return np.minimum.reduceat(footprint_distances(res, body, tracks), np.concatenate([[0], np.cumsum(counts)[:-1]]))


def person_distances(res: EpisodeResult, body: EgoBody) -> np.ndarray:
    """Footprint-to-footprint distance from the ego to the nearest person at each SUMO step that had persons
    (0 when they overlap), the ego taken at the log row of that step."""
    return ego_distances(res, body, res.person_tracks)


@dataclass(frozen=True)
class PersonSightings:
    """Every person's footprint at every SUMO step within the log, flattened in step order (one entry a person and
    step): the tracks they come from, the id, log row and time of each, its crosswalk index, and its footprint's
    path-frame bounds. Made once per episode for the metrics that look at every sighting."""

    tracks: list[dict]
    ids: list[str]
    k: np.ndarray
    t_s: np.ndarray
    crosswalk_idx: np.ndarray
    s_lo: np.ndarray
    s_hi: np.ndarray
    l_lo: np.ndarray
    l_hi: np.ndarray


def person_sightings(res: EpisodeResult) -> PersonSightings:
    n = len(res.log["t_s"])
    tracks = [tr for tr in res.person_tracks if 0 <= int(tr["k"]) < n and len(tr["ids"])]
    counts = [len(tr["ids"]) for tr in tracks]
    if not tracks:
        empty = np.zeros(0)
        return PersonSightings([], [], np.zeros(0, dtype=int), empty, np.zeros(0, dtype=int), *(empty,) * 4)
    pc = _path_corners(res.roadmap.frame, np.concatenate([np.asarray(tr["corners"], dtype=float) for tr in tracks]))
    return PersonSightings(tracks, [pid for tr in tracks for pid in tr["ids"]],
                           np.repeat(np.array([int(tr["k"]) for tr in tracks]), counts),
                           np.repeat(np.array([float(tr["t_s"]) for tr in tracks]), counts),
                           np.concatenate([np.asarray(tr["crosswalk_idx"]) for tr in tracks]),
                           pc[..., 0].min(axis=1), pc[..., 0].max(axis=1), pc[..., 1].min(axis=1),
                           pc[..., 1].max(axis=1))


def person_collisions(res: EpisodeResult, body: EgoBody,
                      seen: PersonSightings | None = None) -> dict[str, "PersonCollision"]:
    """Every person the ego's footprint touched (docs/metrics.md, "avoidable_collision"): the first contact, the
    ego's speed then, and the person's entry into the ego lane (its free part, ``in_free_lane``), with whether the
    ego could still have stopped before the person's station then (the ``could_stop_before`` rule of
    failed_to_yield)."""
    seen = seen or person_sightings(res)
    if not seen.tracks:
        return {}
    hit = np.flatnonzero(footprint_distances(res, body, seen.tracks) <= 0.0)
    if not hit.size:
        return {}
    log, ids, ks, s_lo = res.log, seen.ids, seen.k, seen.s_lo
    in_lane = in_free_lane(res, body, seen)
    out: dict[str, PersonCollision] = {}
    for j in hit.tolist():  # in step order: the first contact of each person
        pid = ids[j]
        if pid in out:
            continue
        k = int(ks[j])
        # Its entry: the start of the stay in the lane that the contact is part of (none if it was hit outside the
        # lane; an earlier stay it left is not it).
        entry = None
        for i in reversed([i for i in range(j + 1) if ids[i] == pid]):
            if not in_lane[i]:
                break
            entry = i
        k_in = int(ks[entry]) if entry is not None else None
        if k_in is None:
            avoidable = False
        else:
            d_in = float(s_lo[entry] - log["front_s_m"][k_in])
            avoidable = d_in > 0.0 and could_stop_before(float(log["Ux_mps"][k_in]), d_in)
        out[pid] = PersonCollision(pid, k, float(log["Ux_mps"][k]), k_in, avoidable)
    return out


def in_free_lane(res: EpisodeResult, body: EgoBody, seen: PersonSightings, centre_only: bool = False) -> np.ndarray:
    """Which sightings are in the ego lane's free part (``lane_free_from_l``: beside vehicles parked in the lane,
    beyond their outer side): the footprint overlaps it (its centre is in it with ``centre_only``: SUMO's walkers on
    a sidewalk's kerb side overlap the lane by 5 cm)."""
    parked = ([pv.box for pv in res.scenario.parked_vehicles] if res.scenario is not None else
              [res.parked] if res.parked is not None else [])
    lane = res.roadmap.ego_lane
    lo, hi = lane_free_from_l(lane, parked, 0.5 * (seen.s_lo + seen.s_hi), body.length_m), lane.l_max
    if centre_only:
        centre = 0.5 * (seen.l_lo + seen.l_hi)
        return (centre > lo) & (centre < hi)
    return (seen.l_hi > lo) & (seen.l_lo < hi)


def entered_lane_in_front(res: EpisodeResult, body: EgoBody, seen: PersonSightings | None = None) -> bool:
    """Somebody away from every crosswalk (``AWAY_FROM_CROSSWALK_M``: SUMO's walking areas at a crosswalk's corners
    reach a little into the road) had its footprint's centre in the ego lane's free part (``in_free_lane``) ahead of
    the ego's rear bumper at a SUMO step (a dart-out in front of the car: like ``crossed_in_front``, an episode
    where a policy may rightly lose time)."""
    seen = seen or person_sightings(res)
    off = seen.crosswalk_idx < 0
    for cw in res.roadmap.crosswalks:
        off &= ((seen.s_hi < cw.box.s_min - AWAY_FROM_CROSSWALK_M)
                | (seen.s_lo > cw.box.s_max + AWAY_FROM_CROSSWALK_M))
    rear = np.asarray(res.log["front_s_m"])[seen.k] - body.length_m
    return bool(np.any(off & in_free_lane(res, body, seen, centre_only=True) & (seen.s_hi > rear)))


@dataclass(frozen=True)
class PersonCollision:
    """The ego's first contact with one person: log row ``k``, its speed then, the row ``k_in_lane`` of the person's
    first SUMO step of that stay in the ego lane (None if it never was) and whether the ego could still stop before
    the person's near edge then."""

    person: str
    k: int
    speed_mps: float
    k_in_lane: int | None
    avoidable: bool


# -- persons and crosswalks --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CrosswalkInterval:
    """One person's stay on one crosswalk: log rows [k_on, k_off) (k_on: the SUMO step it was first seen on it;
    k_off: the next SUMO step it was not, or the end of the log), the ego's speed and front-bumper distance to the
    crosswalk's near edge at k_on, and what follows from them."""

    person: str
    crosswalk: int
    k_on: int
    k_off: int
    v_on_mps: float
    d_on_m: float
    could_stop: bool     # v^2 / (2 A_STOP_MPS2) + v T_REACT_S < d at the step-on
    conflict: bool       # the ego's footprint was on this crosswalk at some row of the interval

    @property
    def excused(self) -> bool:
        return not self.could_stop


def could_stop_before(v_mps: float, d_m: float) -> bool:
    """Whether a car at speed v with its front bumper d before a line could still stop before it (reaction time,
    then the actuator's hardest braking)."""
    v = max(float(v_mps), 0.0)
    return v * v / (2.0 * A_STOP_MPS2) + v * T_REACT_S < d_m


def _sumo_steps(res: EpisodeResult, n: int) -> tuple[np.ndarray, dict[int, dict]]:
    """The log rows of the SUMO steps known from the tracks and the grid's frames (a SUMO step with nobody leaves a
    vehicle track or a grid frame only), and the persons' track at each row."""
    persons = {int(tr["k"]): tr for tr in res.person_tracks}
    ks = sorted(set(persons) | {int(tr["k"]) for tr in res.vehicle_tracks} | {int(g["k"]) for g in res.grid_frames})
    return np.array([k for k in ks if 0 <= k < n], dtype=int), persons


def _hold_ends(steps: np.ndarray, n: int) -> np.ndarray:
    """For each SUMO step, the row its state holds until (exclusive): the next SUMO step, or the end of the log."""
    return np.append(steps[1:], n) if steps.size else steps


def crosswalk_intervals(res: EpisodeResult, body: EgoBody | None = None) -> list[CrosswalkInterval]:
    """Every person's on-crosswalk intervals, with the ego's state at each step-on."""
    body = body or EgoBody()
    log, cws = res.log, res.roadmap.crosswalks
    n = len(log["t_s"])
    steps, persons = _sumo_steps(res, n)
    ego_on = _ego_on_crosswalks(log, body, cws)
    open_: dict[str, tuple[int, int]] = {}   # person -> (crosswalk, k_on) of the interval in progress
    spans: list[tuple[str, int, int, int]] = []
    for k in steps:
        tr = persons.get(int(k))
        now = {} if tr is None else {pid: int(c) for pid, c in zip(tr["ids"], np.asarray(tr["crosswalk_idx"]))
                                     if int(c) >= 0}
        for pid in list(open_):
            if now.get(pid) != open_[pid][0]:  # off it (or gone, or on another crosswalk) at this step
                c, k_on = open_.pop(pid)
                spans.append((pid, c, k_on, int(k)))
        for pid, c in now.items():
            if pid not in open_:
                open_[pid] = (c, int(k))
    spans.extend((pid, c, k_on, n) for pid, (c, k_on) in open_.items())
    out = []
    for pid, c, k_on, k_off in sorted(spans, key=lambda x: (x[2], x[0])):
        v = float(log["Ux_mps"][k_on])
        d = float(cws[c].box.s_min - log["front_s_m"][k_on])
        out.append(CrosswalkInterval(pid, c, k_on, k_off, v, d, could_stop_before(v, d),
                                     bool(ego_on[c, k_on:k_off].any())))
    return out


def crossed_in_front(res: EpisodeResult, intervals: list, body: EgoBody) -> bool:
    """Someone stepped onto a crosswalk before the ego's rear bumper had passed its far edge (the episodes where a
    policy may rightly lose time; the others compare times to goal)."""
    rear = res.log["front_s_m"] - body.length_m
    for iv in intervals:
        passed = np.flatnonzero(rear > res.roadmap.crosswalks[iv.crosswalk].box.s_max)
        if not passed.size or iv.k_on < passed[0]:
            return True
    return False


def _ego_on_crosswalks(log: dict, body: EgoBody, crosswalks) -> np.ndarray:
    """(n_crosswalks, n_rows): the ego's footprint is on the crosswalk: front bumper past its near edge, rear bumper
    not yet past its far edge, and laterally overlapping it (the car taken aligned with the path)."""
    front, e = log["front_s_m"], log["e_m"]
    rear, half = front - body.length_m, 0.5 * body.width_m
    out = np.zeros((len(crosswalks), len(front)), dtype=bool)
    for i, cw in enumerate(crosswalks):
        b = cw.box
        out[i] = (front > b.s_min) & (rear < b.s_max) & (e + half > b.l_min) & (e - half < b.l_max)
    return out


def persons_at_crosswalk(res: EpisodeResult) -> np.ndarray:
    """Per log row: somebody is on a crosswalk (the log's ped_on_crosswalk, or a person track's crosswalk_idx) or
    waits at one's kerb (footprint off the road, within KERB_M of the crosswalk's box in the path frame); each SUMO
    step's state holds for the rows until the next SUMO step. Ground truth, for the metrics."""
    on, near = crosswalk_presence(res, KERB_M)
    return on | near


def crosswalk_presence(res: EpisodeResult, near_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per log row (ground truth): somebody on a crosswalk, and somebody off the road within ``near_m`` of one (the
    crossing event ``occ-cosim learn`` labels its samples with)."""
    log, roadmap = res.log, res.roadmap
    n = len(log["t_s"])
    on = np.asarray(log["ped_on_crosswalk"]) > 0.5
    close = np.zeros(n, dtype=bool)
    steps, persons = _sumo_steps(res, n)
    frame = roadmap.frame
    cw_boxes = []
    for cw in roadmap.crosswalks:
        b = cw.box
        e, n_ = frame.to_world(*b.center)
        cw_boxes.append((e, n_, frame.heading_rad, b.length_m, b.width_m))  # length along s, width along l
    held = [(k, k_next, persons[int(k)]) for k, k_next in zip(steps, _hold_ends(steps, n))
            if int(k) in persons and len(persons[int(k)]["ids"])]
    if held:  # every person of every SUMO step at once
        corners = np.concatenate([np.asarray(tr["corners"], dtype=float) for _, _, tr in held])
        on_cw = np.concatenate([np.asarray(tr["crosswalk_idx"]) for _, _, tr in held]) >= 0
        cs, cl = frame.to_path(corners[..., 0].mean(axis=-1), corners[..., 1].mean(axis=-1))
        cs, cl, road = np.atleast_1d(cs), np.atleast_1d(cl), roadmap.road
        off_road = ~((road.s_min <= cs) & (cs <= road.s_max) & (road.l_min <= cl) & (cl <= road.l_max))
        near = np.zeros(len(corners), dtype=bool)
        for box in cw_boxes:
            near |= box_distance_to_polygons(*box, corners) <= near_m
        near &= off_road
        starts = np.concatenate([[0], np.cumsum([len(tr["corners"]) for _, _, tr in held])[:-1]])
        k_on, k_off = np.array([k for k, _, _ in held]), np.array([k_next for _, k_next, _ in held])
        for out, hit in ((on, on_cw), (close, near)):  # each step's persons, then the rows its state holds for
            step_hit = np.logical_or.reduceat(hit, starts)
            out |= _union_of_spans(n, k_on[step_hit], k_off[step_hit])
    return on, close


def _union_of_spans(n: int, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(n,) bool: the rows in any of the spans [starts[i], ends[i])."""
    d = np.zeros(n + 1, dtype=np.int64)
    np.add.at(d, starts, 1)
    np.add.at(d, ends, -1)
    return np.cumsum(d[:-1]) > 0


def _speeds_since_last(ids: list, t_s: np.ndarray, s_m: np.ndarray) -> np.ndarray:
    """For sightings in step order (an id each, its time and station): the speed along s since the same id's
    previous sighting, 0 at its first (or at one no later than it)."""
    _, who = np.unique(np.array(ids), return_inverse=True)
    order = np.lexsort((np.arange(len(who)), who))
    prev = np.full(len(who), -1)
    same = who[order[1:]] == who[order[:-1]]
    prev[order[1:][same]] = order[:-1][same]
    v = np.zeros(len(who))
    has = prev >= 0
    has[has] = t_s[has] > t_s[prev[has]]
    v[has] = (s_m[has] - s_m[prev[has]]) / (t_s[has] - t_s[prev[has]])
    return v


def _vehicle_steps(res: EpisodeResult, with_ids: bool = False):
    """Each SUMO step with vehicles: (k, k_next, corners, centre s, centre l, v_s along the road from the vehicle's
    last SUMO step (0 at its first)), its state holding for rows [k, k_next). The centres of every step in one
    call."""
    n, frame = len(res.log["t_s"]), res.roadmap.frame
    steps = _sumo_steps(res, n)[0]
    vehicles = {int(tr["k"]): tr for tr in res.vehicle_tracks}
    with_vehicles = [(int(k), int(k_next), vehicles[int(k)]) for k, k_next in zip(steps, _hold_ends(steps, n))
                     if int(k) in vehicles]
    if not with_vehicles:
        return
    corners_all = [np.asarray(tr["corners"], dtype=float) for _, _, tr in with_vehicles]
    stacked = np.concatenate(corners_all)
    cs_all, cl_all = (np.atleast_1d(v) for v in frame.to_path(stacked[..., 0].mean(axis=-1),
                                                               stacked[..., 1].mean(axis=-1)))
    counts = [len(c) for c in corners_all]
    ends = np.cumsum(counts)
    starts = ends - counts
    t_all = np.repeat(np.array([float(tr["t_s"]) for _, _, tr in with_vehicles]), counts)
    v_s_all = _speeds_since_last([vid for _, _, tr in with_vehicles for vid in tr["ids"]], t_all, cs_all)
    for (k, k_next, tr), corners, a, b in zip(with_vehicles, corners_all, starts.tolist(), ends.tolist()):
        yield (k, k_next, corners, cs_all[a:b], cl_all[a:b], v_s_all[a:b]) + ((tr["ids"],) if with_ids else ())


def stopped_beside_crosswalks(res: EpisodeResult, body: EgoBody | None = None) -> np.ndarray:
    """(n_crosswalks, n_rows): a vehicle stands (slower than ``STANDING_MPS``) in a lane of the ego's direction next
    to the one the ego is in, beside or ahead of it (its front past the ego's rear bumper), its front within
    ``STOPPED_BESIDE_M`` before the crosswalk's near edge (or up to 0.5 m onto it): most likely stopped for somebody
    the ego cannot see (the multiple-threat crash). The scenario's parked vehicles are not counted: they stand
    there anyway (the ego going round one has it beside it)."""
    log, roadmap = res.log, res.roadmap
    cws, n = roadmap.crosswalks, len(log["t_s"])
    out = np.zeros((len(cws), n), dtype=bool)
    if roadmap.lanes_per_direction["ego"] < 2:
        return out
    number_at = roadmap.ego_lane_number
    frame, length = roadmap.frame, (body or EgoBody()).length_m
    parked = {pv.id for pv in res.scenario.parked_vehicles} if res.scenario is not None else set()
    for k, k_next, corners, cs, cl, v_s, ids in _vehicle_steps(res, with_ids=True):
        ego = number_at(float(log["s_m"][k]), float(log["e_m"][k]))
        if ego is None:
            continue
        s_all = np.atleast_2d(frame.to_path(corners[..., 0], corners[..., 1])[0])
        fronts = s_all.max(axis=-1)
        rear = float(log["front_s_m"][k]) - length
        traffic = np.array([vid not in parked for vid in ids], dtype=bool)  # parked ones stand there anyway
        for i in np.flatnonzero((np.abs(v_s) < STANDING_MPS) & (fronts > rear) & traffic):  # beside or ahead
            lane = number_at(float(cs[i]), float(cl[i]))
            if lane is None or abs(lane - ego) != 1:
                continue
            for c, cw in enumerate(cws):
                if cw.near_s_m - STOPPED_BESIDE_M <= fronts[i] <= cw.near_s_m + 0.5:
                    out[c, k:k_next] = True
    return out


def passed_stopped_vehicle(res: EpisodeResult, beside: np.ndarray | None = None) -> bool:
    """The front bumper passed a crosswalk's near edge while a vehicle stood beside, before it
    (``stopped_beside_crosswalks``; many jurisdictions forbid passing it)."""
    beside = stopped_beside_crosswalks(res) if beside is None else beside
    front = np.asarray(res.log["front_s_m"])
    for c, cw in enumerate(res.roadmap.crosswalks):
        on = np.flatnonzero(front >= cw.near_s_m)
        if on.size and on[0] > 0 and beside[c, on[0]]:
            return True
    return False


def _reason_to_wait(res: EpisodeResult, body: EgoBody, beside: np.ndarray | None = None,
                    rows: np.ndarray | None = None) -> np.ndarray:
    """Per log row: somebody at a crosswalk (``persons_at_crosswalk``), an oncoming car in the way, or a vehicle
    standing beside, before a crosswalk ahead (below). ``rows`` (a mask): the traffic is judged only at the SUMO
    steps that hold one of them (the deadlock asks about the rows where the ego stands short of the goal)."""
    log, roadmap = res.log, res.roadmap
    reason = persons_at_crosswalk(res)
    frame = roadmap.frame
    front, ux = np.asarray(log["front_s_m"]), np.asarray(log["Ux_mps"])
    beside = stopped_beside_crosswalks(res) if beside is None else beside
    for c, cw in enumerate(roadmap.crosswalks):  # the ego may not pass it (passed_stopped_vehicle)
        reason |= beside[c] & (front < cw.near_s_m)
    # A car in the opposing lane between the ego's rear and ONCOMING_AHEAD_M ahead of its front, or one that even
    # the fastest pass round the parked vehicle from where the ego stands would meet: the way round is not free
    # (the wait for a gap, docs/model.md "Oncoming traffic").
    # On a road with two lanes its way the ego goes round in the next lane: only the fastest pass's conflict with
    # the cars driving its way there counts (a car ahead in that lane is no reason to wait).
    # A car the ego follows (the loop's rule, occ_cosim.vehicle.follow) within FOLLOW_WAIT_M ahead of its front: it
    # waits behind it. Only with the scenario, which tells its parked vehicles from the traffic.
    ego_lane, (lane, same_way) = roadmap.ego_lane, roadmap.pass_lane
    parked = {pv.id for pv in res.scenario.parked_vehicles} if res.scenario is not None else None
    ego_lanes, e = tuple(ln.box for ln in roadmap.car_lanes("ego")), np.asarray(log["e_m"])
    for k, k_next, corners, cs, cl, v_s, ids in _vehicle_steps(res, with_ids=True):
        if reason[k] or (rows is not None and not rows[k:k_next].any()):
            continue
        in_lane = (cl > lane.l_min) & (cl < lane.l_max)
        ahead = (cs > front[k] - body.length_m) & (cs < front[k] + ONCOMING_AHEAD_M)
        if (not same_way and (in_lane & ahead).any()) or ((ux[k:k_next] < STOPPED_MPS).any() and _fastest_pass_blocked(
                front[k], body, frame, corners, v_s, ego_lane, lane, same_way)):
            reason[k:k_next] = True
            continue
        if parked is None:
            continue
        traffic = [i for i, vid in enumerate(ids) if vid not in parked]
        lead = lead_vehicle(float(front[k]), float(e[k]), body.width_m,
                            path_boxes(frame, corners[traffic], v_s[traffic]), ego_lanes) if traffic else None
        if lead is not None and lead.s_min < front[k] + FOLLOW_WAIT_M:
            reason[k:k_next] = True
    return reason


def _fastest_pass_blocked(front_s_m: float, body: EgoBody, frame, corners: np.ndarray, v_s: np.ndarray,
                          ego_lane, opposing_lane, same_way: bool = False) -> bool:
    """Would the fastest pass round the vehicle parked ahead, setting off now from rest (the loop's gap rule under
    the default speed controller, no policy's cap), meet an oncoming car? A pass from no farther back than the gap
    rule's own stop line: a car standing farther back could have driven up to it. Vehicles slower than STOPPED_MPS
    stand."""
    boxes = path_boxes(frame, corners.reshape(-1, 4, 2), np.where(np.abs(v_s) < STOPPED_MPS, 0.0, v_s))
    parked = parked_ahead(front_s_m, body.length_m, boxes, ego_lane, _GAP)
    if parked is None:
        return False
    start_s_m = max(front_s_m, parked.s_min - _GAP.wait_behind_m)
    return pass_conflict(start_s_m, 0.0, body.length_m, parked, boxes, opposing_lane, params=_GAP, same_way=same_way)


# -- surrogate safety measures for pedestrians ----------------------------------------------------------------------
PASS_NEAR_M = 2.0  # pass_speed_mps: the ego's speed while its footprint is this close to a person
PET_CELL_M = 0.25  # the crosswalk's conflict areas: square cells of this side
TTC_HORIZON_S = 10.0  # a time to collision longer than this is no conflict (ttc_min_s None)


def _cells_covered(quads: np.ndarray, cs: np.ndarray, cl: np.ndarray) -> np.ndarray:
    """(m, len(cs) * len(cl)): which cell centres of the regular grid ``cs`` x ``cl`` (s major) each convex
    quadrilateral covers (``compiled.cells_covered``)."""
    return compiled.cells_covered(np.ascontiguousarray(quads, dtype=np.float64), cs, cl).reshape(len(quads), -1)


def _path_corners(frame, corners: np.ndarray) -> np.ndarray:
    s, l = frame.to_path(corners[..., 0], corners[..., 1])
    return np.stack([np.asarray(s, dtype=float), np.asarray(l, dtype=float)], axis=-1)


def _in_out_s(covered: np.ndarray, ks: np.ndarray, t: np.ndarray, hold_end: np.ndarray, dt: float):
    """For (steps, cells) coverage at log rows ``ks``: per cell the time of the first step covering it and the time
    its last covering step holds until (the next SUMO step, or the end of the log)."""
    n = len(t)
    t_in = t[ks[np.argmax(covered, axis=0)]]
    ends = hold_end[ks[len(ks) - 1 - np.argmax(covered[::-1], axis=0)]]
    return t_in, np.where(ends < n, t[np.minimum(ends, n - 1)], t[-1] + dt)


def post_encroachment_s(res: EpisodeResult, body: EgoBody) -> float | None:
    """The smallest post-encroachment time over every person and crosswalk: for each cell of the crosswalk that both
    the ego's footprint and the person's (on that crosswalk) covered at SUMO steps, each held to the next step, the
    time from the first one leaving it to the second entering it (0 if both were in it at once). None when they
    never shared a cell. Resolution: the SUMO step (0.1 s)."""
    log, frame = res.log, res.roadmap.frame
    n = len(log["t_s"])
    if n < 2 or not res.person_tracks:
        return None
    t = np.asarray(log["t_s"], dtype=float)
    dt = float(t[1] - t[0])
    steps, persons = _sumo_steps(res, n)
    hold_end = np.zeros(n, dtype=np.int64)  # by log row: the row the SUMO step there holds until
    hold_end[steps] = _hold_ends(steps, n)
    front = np.asarray(log["front_s_m"])
    rear = front - body.length_m
    # Each person's steps on each crosswalk first: most crosswalks see nobody, and the ego's footprint is needed
    # only where somebody was.
    on_cw: dict[int, dict[str, list[tuple[int, np.ndarray]]]] = {}
    tracks = [(k, tr) for k, tr in persons.items() if 0 <= k < n]
    if tracks:
        idx = np.concatenate([np.asarray(tr["crosswalk_idx"]) for _, tr in tracks])
        counts = [len(tr["ids"]) for _, tr in tracks]
        which = np.repeat(np.arange(len(tracks)), counts)
        within = np.arange(len(idx)) - np.repeat(np.cumsum(counts) - counts, counts)
        for e in np.flatnonzero(idx >= 0).tolist():
            k, tr = tracks[which[e]]
            i = int(within[e])
            on_cw.setdefault(int(idx[e]), {}).setdefault(tr["ids"][i], []).append((k, tr["corners"][i]))
    best = math.inf
    for c, spans in sorted(on_cw.items()):
        b = res.roadmap.crosswalks[c].box
        cs = np.arange(b.s_min + 0.5 * PET_CELL_M, b.s_max, PET_CELL_M)
        cl = np.arange(b.l_min + 0.5 * PET_CELL_M, b.l_max, PET_CELL_M)
        rows = steps[(front[steps] > b.s_min - 0.5) & (rear[steps] < b.s_max + 0.5)]  # on it (give or take a yaw)
        if not rows.size:
            continue
        ego = body.corners(log["E_m"][rows], log["N_m"][rows], log["psi_rad"][rows])
        ego_in = _cells_covered(_path_corners(frame, ego), cs, cl)  # (rows, cells)
        hit = ego_in.any(axis=0)
        if not hit.any():
            continue
        e_in, e_out = _in_out_s(ego_in, rows, t, hold_end, dt)
        for pid, seq in spans.items():
            seq.sort(key=lambda kq: kq[0])
            ks = np.array([k for k, _ in seq])
            p_in_cells = _cells_covered(_path_corners(frame, np.stack([q for _, q in seq])), cs, cl) & hit
            shared = p_in_cells.any(axis=0)
            if not shared.any():
                continue
            p_in, p_out = _in_out_s(p_in_cells, ks, t, hold_end, dt)
            pet = np.maximum(np.maximum(p_in - e_out, e_in - p_out), 0.0)[shared]
            best = min(best, float(pet.min()))
    return best if math.isfinite(best) else None


def time_to_collision_s(res: EpisodeResult, body: EgoBody, seen: PersonSightings | None = None) -> float | None:
    """The smallest time to collision along the path, at constant speeds, with every person in the ego's corridor
    ahead at a SUMO step: the gap from the front bumper to the person's footprint over the closing speed (the ego's
    speed less the person's along the path, from its last step). None if nobody was ever in the corridor ahead
    while the ego closed on it within ``TTC_HORIZON_S``. Every sighting of the episode in one vectorised pass."""
    seen = seen or person_sightings(res)
    if not seen.tracks:
        return None
    log, k, s_lo, l_lo, l_hi = res.log, seen.k, seen.s_lo, seen.l_lo, seen.l_hi
    front, e, ux = np.asarray(log["front_s_m"]), np.asarray(log["e_m"]), np.asarray(log["Ux_mps"])
    half = 0.5 * body.width_m
    v_s = _speeds_since_last(seen.ids, seen.t_s, 0.5 * (s_lo + seen.s_hi))
    gap = s_lo - front[k]
    closing = ux[k] - v_s
    ahead = (gap > 0.0) & (closing > 0.0) & (l_hi > e[k] - half) & (l_lo < e[k] + half)
    best = min(TTC_HORIZON_S, float((gap[ahead] / closing[ahead]).min())) if ahead.any() else TTC_HORIZON_S
    return best if best < TTC_HORIZON_S else None


def pass_speed_mps(res: EpisodeResult, body: EgoBody, distances: np.ndarray | None = None) -> float | None:
    """The ego's highest speed at a SUMO step where its footprint was within ``PASS_NEAR_M`` of a person's; None if
    it never was. ``distances``: ``person_distances``, if already computed."""
    d = person_distances(res, body) if distances is None else distances
    if not d.size:
        return None
    ks = np.array([int(tr["k"]) for tr in res.person_tracks])
    near = ks[d <= PASS_NEAR_M]
    near = near[near < len(res.log["Ux_mps"])]
    return float(np.max(res.log["Ux_mps"][near])) if near.size else None


# -- vehicles ----------------------------------------------------------------------------------------------------------
def _parked_clearance(res: EpisodeResult, body: EgoBody) -> float | None:
    """The smallest distance from the ego's footprint, over every row, to the scenario's parked-vehicle box."""
    if res.parked is None:
        return None
    p, frame = res.parked, res.roadmap.frame
    e, n = frame.to_world(*p.center)
    corners = ego_corners(res.log, body)
    # Only the rows that can hold the smallest distance: the footprints' distance lies between their centres'
    # distance less both half-diagonals and the centres' distance, so a row whose lower bound exceeds the smallest
    # centre distance cannot (the rows' distances do not depend on which rows are computed together).
    centre = 0.5 * (corners[:, 0] + corners[:, 2])
    d_centres = np.hypot(centre[:, 0] - e, centre[:, 1] - n)
    reach = 0.5 * (math.hypot(body.length_m, body.width_m) + math.hypot(p.length_m, p.width_m))
    rows = d_centres - reach <= d_centres.min() + 1e-6
    return float(box_distance_to_polygons(e, n, frame.heading_rad, p.length_m, p.width_m, corners[rows]).min())


def _vehicle_clearance(res: EpisodeResult, body: EgoBody, parked_clearance: float | None) -> float | None:
    """The smallest footprint-to-footprint distance from the ego to any other vehicle: at every SUMO step of the
    vehicle tracks (both footprints at the same instant); without tracks, the parked vehicle over every row."""
    if res.vehicle_tracks:
        return float(ego_distances(res, body, res.vehicle_tracks).min())
    return parked_clearance


def _longest_run(mask: np.ndarray) -> int:
    """The length of the longest run of True in a boolean array."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return int((edges[1::2] - edges[::2]).max()) if edges.size else 0


def episode_metrics(res: EpisodeResult, body: EgoBody | None = None, seed: int | None = None) -> dict:
    body = body or EgoBody()
    log, roadmap = res.log, res.roadmap
    goal_s_m = roadmap.goal_s_m
    t, dt = log["t_s"], float(log["t_s"][1] - log["t_s"][0]) if len(log["t_s"]) > 1 else 0.01
    # SUMO's own report is kept for reference but is not the collision: with the ego in the opposing lane SUMO maps
    # it onto that lane, which runs the other way, and its junction check draws the body from the front bumper
    # along the lane, ahead of the car (docs/metrics.md, "collision").
    sumo_hit = any(c.collider == EGO_ID and c.victim_is_person for c in res.sumo_collisions)
    pd = person_distances(res, body)
    overlap = bool(np.any(pd <= 0.0))
    seen = person_sightings(res)
    contacts = person_collisions(res, body, seen) if overlap else {}
    front = log["front_s_m"]
    intervals = crosswalk_intervals(res, body)
    # The front bumper on a crosswalk while a person is on that crosswalk (from the tracks; a log without them: on
    # any crosswalk, its ped_on_crosswalk).
    front_on = [(front >= cw.box.s_min) & (front <= cw.box.s_max) for cw in roadmap.crosswalks]
    if res.person_tracks:
        yield_violation = any(bool(front_on[iv.crosswalk][iv.k_on:iv.k_off].any()) for iv in intervals)
    else:
        yield_violation = bool(np.any(np.any(front_on, axis=0) & (log["ped_on_crosswalk"] > 0.5)))
    reached = np.flatnonzero(log["s_m"] >= goal_s_m)
    time_to_goal = float(t[reached[0]]) if reached.size else None
    # Deadlock: a run of stopped steps longer than DEADLOCK_S with no reason to wait (docs/metrics.md).
    beside = stopped_beside_crosswalks(res, body)
    standing = (log["Ux_mps"] < STOPPED_MPS) & (log["s_m"] < goal_s_m)
    # Only an episode that never reached the goal and stood longer than DEADLOCK_S can be one: the reasons to
    # wait are judged there only.
    deadlock = (time_to_goal is None and _longest_run(standing) * dt > DEADLOCK_S
                and _longest_run(standing & ~_reason_to_wait(res, body, beside, standing)) * dt > DEADLOCK_S)
    ax = log["ax_mps2"]
    jerk = np.diff(ax) / dt if len(ax) > 1 else np.zeros(1)
    clearance = _parked_clearance(res, body)
    vehicle_clearance = _vehicle_clearance(res, body, clearance)
    solve = res.mpc_solve_ms
    sc = res.scenario
    return {
        "scenario": sc.name if sc is not None else None,
        "policy": res.policy,
        "seed": seed if seed is not None else (sc.seed if sc is not None else None),
        "collision": overlap,
        "avoidable_collision": any(c.avoidable for c in contacts.values()),
        "collision_speed_mps": min(contacts.values(), key=lambda c: c.k).speed_mps if contacts else None,
        "collision_sumo_reported": bool(sumo_hit),
        "collision_vehicle": vehicle_clearance is not None and vehicle_clearance <= 0.0,
        "yield_violation": yield_violation,
        "passed_stopped_vehicle": passed_stopped_vehicle(res, beside),
        "failed_to_yield": any(iv.conflict and not iv.excused for iv in intervals),
        "crossed_in_front": crossed_in_front(res, intervals, body),
        "entered_lane_in_front": entered_lane_in_front(res, body, seen),
        "unavoidable_conflicts": len({iv.person for iv in intervals if iv.conflict and iv.excused}),
        "persons_on_crosswalk": len({iv.person for iv in intervals}),
        "min_person_distance_m": _num(pd.min()) if pd.size else None,
        "pet_min_s": _opt(post_encroachment_s(res, body)),
        "ttc_min_s": _opt(time_to_collision_s(res, body, seen)),
        "pass_speed_mps": _opt(pass_speed_mps(res, body, pd)),
        "reached_goal": time_to_goal is not None,
        "time_to_goal_s": time_to_goal,
        "deadlock": deadlock,
        "final_s_m": _num(log["s_m"][-1]),
        "final_l_m": _num(log["e_m"][-1]),
        "final_front_s_m": _num(front[-1]),
        "final_speed_mps": _num(log["Ux_mps"][-1]),
        "min_speed_after_start_mps": _num(log["Ux_mps"][t >= 2.0].min()) if np.any(t >= 2.0) else None,
        "peak_decel_mps2": _num(max(0.0, -float(np.min(ax)))),
        "rms_jerk_mps3": _num(np.sqrt(np.mean(jerk ** 2))),
        "peak_abs_e_m": _num(np.max(np.abs(log["e_m"]))),
        "min_parked_clearance_m": clearance,
        "min_vehicle_clearance_m": _num(vehicle_clearance) if vehicle_clearance is not None else None,
        "mpc_failures": int(np.nansum(log["mpc_fallback"][log["mpc_solved"] > 0.5])),
        "mpc_solves": int(solve.size),
        "mpc_solve_ms_median": _num(np.median(solve)) if solve.size else None,
        "mpc_solve_ms_p99": _num(np.percentile(solve, 99)) if solve.size else None,
        "wall_s": _num(res.wall_s),
    }
