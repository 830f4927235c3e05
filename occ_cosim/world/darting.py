"""Pedestrians who step into the road away from any crosswalk, and the ``dart_out`` family (docs/scenarios.md, "The
dart_out family"): a child stepping out from a gap between parked cars, an adult from in front of a parked van,
walking or running, as Euro NCAP's AEB pedestrian tests have them.

SUMO's pedestrians keep to sidewalks and crossings, so these are scripted: SUMO holds each at the pose of its plan
at every step (``person.moveToXY``, as it holds the study's standing pedestrians), its FCD records it, and the loop
reads it back like any other person. SUMO's own cars do not see it on the road (it stays on its sidewalk lane for
SUMO); the ego's collisions are the footprints' (docs/metrics.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occ_cosim.core.params import EgoBody
from occ_cosim.world.roadmap import RoadMap
from occ_cosim.core.geometry import PathBox
from occ_cosim.world.scenario import (ROW_CLEAR_M, ROW_GAP_M, ROW_KERB_OFFSET_M, ROW_KINDS, ParkedVehicle, Scenario,
                                      ScenarioError, check_pair, check_range, check_seed, draw_rows,
                                      lane_free_from_l, nominal_time_to_travel_s)

KINDS = {"child": 0.3, "adult": 0.5}  # footprint side (m): docs/scenarios.md, "The dart_out family"
CROSSWALK_CLEAR_M = 5.0  # a dart-out this far from any crosswalk at least: off the crosswalk, not at its kerb
# A dart-out at most this far before the goal, so that the ego, starting 25-50 m before it, is at most 130 m from the
# goal: 9.4 s at the arterial's 13.9 m/s, 12.8 s from rest, so a careful policy reaches it within about the family's
# 20 s (the arterial's road starts 240 m before its goal). On the shipped 140 m roads of Fremont and the parking
# street it removes no station.
GOAL_WITHIN_M = 80.0


@dataclass(frozen=True)
class DartingPedestrian:
    """A person on a straight scripted path across the road at station ``s_m``: standing at ``start_l_m`` (in a gap
    between parked vehicles, or on a sidewalk) until episode time ``start_s``, then walking at ``speed_mps`` to
    ``end_l_m``; with ``back_after_s`` it stands there that long and walks back to ``start_l_m`` (a child who stops
    at the kerb line between the cars and goes back), else it stays there. Its footprint is a square of
    ``KINDS[kind]``; it faces the way it walks."""

    id: str
    s_m: float
    start_l_m: float
    end_l_m: float
    start_s: float
    speed_mps: float
    kind: str = "child"
    back_after_s: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ScenarioError(f"darting {self.id}: kind must be one of {', '.join(KINDS)} (got {self.kind!r})")
        for name in ("s_m", "start_l_m", "end_l_m"):  # numbers first (the map checks their ranges)
            check_range(f"darting {self.id}: {name}", getattr(self, name), -1e4, 1e4)
        check_range(f"darting {self.id}: start_s", self.start_s, 0.0, 1e5)
        check_range(f"darting {self.id}: speed_mps", self.speed_mps, 0.3, 3.5)
        if self.back_after_s is not None:
            check_range(f"darting {self.id}: back_after_s", self.back_after_s, 0.0, 600.0)
        if abs(self.end_l_m - self.start_l_m) < 0.1:
            raise ScenarioError(f"darting {self.id}: end_l_m must be at least 0.1 m from start_l_m (got "
                                f"{self.start_l_m:g} and {self.end_l_m:g})")

    @property
    def size_m(self) -> float:
        return KINDS[self.kind]

    def check_on(self, roadmap: RoadMap) -> None:
        """On the modelled road or its sidewalks, and away from every crosswalk (``CROSSWALK_CLEAR_M``)."""
        road = roadmap.road
        walkable = [road] + [ln.box for ln in roadmap.lanes]
        l_lo, l_hi = min(b.l_min for b in walkable), max(b.l_max for b in walkable)
        check_range(f"darting {self.id}: s_m", self.s_m, road.s_min + 2.0, road.s_max - 2.0)
        for name in ("start_l_m", "end_l_m"):
            check_range(f"darting {self.id}: {name}", getattr(self, name), l_lo, l_hi)
        for cw in roadmap.crosswalks:
            lo, hi = cw.near_s_m - CROSSWALK_CLEAR_M, cw.far_s_m + CROSSWALK_CLEAR_M
            if lo < self.s_m < hi:
                raise ScenarioError(f"darting {self.id}: s_m must be outside [{lo:g}, {hi:g}], at least "
                                    f"{CROSSWALK_CLEAR_M:g} m from crosswalk {cw.id} (got {self.s_m:g})")

    def l_at(self, t_s: float) -> tuple[float, float]:
        """(l, direction it faces: +1 towards +l, -1 towards -l) at episode time ``t_s``."""
        way = 1.0 if self.end_l_m > self.start_l_m else -1.0
        span = abs(self.end_l_m - self.start_l_m)
        t_out = self.start_s + span / self.speed_mps  # arrives at end_l_m
        if t_s <= self.start_s:
            return self.start_l_m, way
        if t_s <= t_out:
            return self.start_l_m + way * self.speed_mps * (t_s - self.start_s), way
        if self.back_after_s is None or t_s <= t_out + self.back_after_s:
            return self.end_l_m, way
        back = min(self.speed_mps * (t_s - t_out - self.back_after_s), span)
        return self.end_l_m - way * back, -way

    def enters_lane_s(self, lane_l_min: float, lane_l_max: float) -> float | None:
        """The episode time its footprint first overlaps the l-range [lane_l_min, lane_l_max] (None: never)."""
        half, way = 0.5 * self.size_m, 1.0 if self.end_l_m > self.start_l_m else -1.0
        lo, hi = self.start_l_m - half, self.start_l_m + half
        if hi > lane_l_min and lo < lane_l_max:
            return 0.0
        far = self.end_l_m + way * half  # its leading edge at the end of its walk
        edge = lane_l_min if way > 0 else lane_l_max
        reach = (edge - (self.start_l_m + way * half)) * way
        if reach <= 0.0 or (far - edge) * way <= 0.0:
            return None
        return self.start_s + reach / self.speed_mps


# -- the family ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DartOutParams:
    """Parameters of the ``dart_out`` family (docs/scenarios.md). Pairs are (min, max) of a uniform draw; times on
    the episode's clock. The ego comes from ``ego_distance_m`` before the dart-out's station, at rest with
    ``ego_at_rest_probability``, else at a speed ~ U; it is timed on its nominal motion (``nominal_accel_mps2`` up to
    the site's speed limit)."""

    nobody_probability: float = 0.2
    child_probability: float = 0.6     # else an adult, from in front of a parked van (a car where the row has none)
    run_probability: float = 0.3       # running, else walking
    child_walk_mps: tuple[float, float] = (1.0, 1.7)
    adult_walk_mps: tuple[float, float] = (1.0, 1.8)
    run_mps: tuple[float, float] = (2.0, 3.0)
    stop_probability: float = 0.2      # stops at the kerb line between the cars and goes back after ~ U
    stop_back_after_s: tuple[float, float] = (0.5, 2.0)
    # When: the nominal ego's time to the dart-out's station as the person's footprint enters the ego lane ~ U.
    enter_time_to_ego_s: tuple[float, float] = (0.0, 4.0)
    ego_distance_m: tuple[float, float] = (25.0, 50.0)  # the ego's front bumper this far before the station
    ego_at_rest_probability: float = 0.3
    ego_speed_mps: tuple[float, float] = (3.0, 14.0)    # at most the site's limit
    nominal_accel_mps2: float = 2.0
    gap_min_m: float = 0.8             # the smallest gap between parked vehicles a person steps out of

    _PAIRS = (("child_walk_mps", 0.3, 3.5), ("adult_walk_mps", 0.3, 3.5), ("run_mps", 0.3, 3.5),
              ("stop_back_after_s", 0.0, 60.0), ("enter_time_to_ego_s", 0.0, 30.0), ("ego_distance_m", 5.0, 120.0),
              ("ego_speed_mps", 0.0, 30.0))
    _SCALARS = (("nobody_probability", 0.0, 1.0), ("child_probability", 0.0, 1.0), ("run_probability", 0.0, 1.0),
                ("stop_probability", 0.0, 1.0), ("ego_at_rest_probability", 0.0, 1.0),
                ("nominal_accel_mps2", 0.1, 10.0), ("gap_min_m", 0.4, 10.0))

    def __post_init__(self) -> None:
        for name, lo, hi in self._SCALARS:
            check_range(name, getattr(self, name), lo, hi)
        for name, lo, hi in self._PAIRS:
            object.__setattr__(self, name, check_pair(name, getattr(self, name), lo, hi))


def has_right_parking(roadmap: RoadMap) -> bool:
    """Where the person steps out: a gap in the parked row of a parking lane on the ego's right where the site has
    one, else the gap of a pair of vehicles the family parks at the ego lane's kerb (``_kerb_pair``)."""
    return any(ln.side == "right" for ln in roadmap.parking_lanes)


def dart_out_family(seed: int, roadmap: RoadMap, flow_params=None, occluded_params=None):
    return sample_dart_out(seed, DartOutParams(), roadmap)


def _gaps(rows, roadmap: RoadMap, gap_min_m: float, size_m: float) -> list[tuple[float, object]]:
    """The right parking lane's gaps between consecutive parked vehicles where a person of ``size_m`` stands clear
    of both, away from the crosswalks: (the gap's station, the vehicle behind it, the one the ego passes first)."""
    right = sorted((pv for pv in rows if pv.box.center[1] < roadmap.ego_lane.l_min), key=lambda pv: pv.box.s_min)
    out = []
    for behind, ahead in zip(right, right[1:]):
        gap = ahead.box.s_min - behind.box.s_max
        s = 0.5 * (behind.box.s_max + ahead.box.s_min)
        if gap < max(gap_min_m, size_m + 0.2):
            continue
        if any(cw.near_s_m - CROSSWALK_CLEAR_M < s < cw.far_s_m + CROSSWALK_CLEAR_M for cw in roadmap.crosswalks):
            continue
        out.append((s, behind))
    return out


def sample_dart_out(seed: int, params: DartOutParams, roadmap: RoadMap):
    """One draw of the dart_out family; the same seed gives the same scenario. Draws, from one
    ``numpy.random.default_rng(seed)``, in this order: the parked rows, nobody or not, child or adult, running or
    not, its speed, stopping at the kerb line or not and for how long, the gap (among those that fit), when it
    enters the ego lane, the ego (distance, at rest or not, speed); then, on a site without a right parking lane,
    the pair of vehicles at the ego lane's kerb (``_kerb_pair``)."""
    check_seed(seed)
    p = params
    rng = np.random.default_rng(seed)
    rows = draw_rows(rng, roadmap, None)
    nobody = rng.random() < p.nobody_probability
    kind = "child" if rng.random() < p.child_probability else "adult"
    running = rng.random() < p.run_probability
    speed = float(rng.uniform(*(p.run_mps if running else p.child_walk_mps if kind == "child" else p.adult_walk_mps)))
    stops = rng.random() < p.stop_probability
    back_after = float(rng.uniform(*p.stop_back_after_s))
    u_gap, tau = rng.random(), float(rng.uniform(*p.enter_time_to_ego_s))
    ego_distance = float(rng.uniform(*p.ego_distance_m))
    at_rest = rng.random() < p.ego_at_rest_probability
    v_limit = roadmap.speed_limit_mps
    ego_speed = 0.0 if at_rest else float(min(rng.uniform(*p.ego_speed_mps), v_limit))

    size = KINDS[kind]
    body, road, lane = EgoBody(), roadmap.road, roadmap.ego_lane
    ego_front_min = road.s_min + 5.0 + body.cg_to_front_m
    if has_right_parking(roadmap):
        gaps = [(s, behind) for s, behind in _gaps(rows, roadmap, p.gap_min_m, size)
                if s - ego_distance >= ego_front_min
                and roadmap.goal_s_m - GOAL_WITHIN_M <= s <= roadmap.goal_s_m - 5.0]
        if kind == "adult":  # from in front of a van where the row has one
            vans = [(s, behind) for s, behind in gaps if behind.kind != "car"]
            gaps = vans or gaps
        if not gaps:
            raise ScenarioError(f"dart_out seed {seed}: no gap of at least {p.gap_min_m:g} m between parked "
                                f"vehicles in the right parking lane fits {GOAL_WITHIN_M:g} m or less before the "
                                f"goal (the site's rows are too short or too full there)")
        s_m, behind = gaps[min(int(u_gap * len(gaps)), len(gaps) - 1)]
        cover_l = lane.l_min  # it comes out of cover where it steps into the ego lane
    else:
        _check_pair_fits(p)
        rows = _kerb_pair(rng, p, roadmap, kind, u_gap, ego_front_min + ego_distance)
        behind = rows[0]
        s_m = 0.5 * (behind.box.s_max + rows[1].box.s_min)
        cover_l = max(pv.box.l_max for pv in rows)  # ... or, between vehicles in the lane, past their outer side
    ego_s = s_m - ego_distance - body.cg_to_front_m
    # In the gap, its far side 0.3 m inside the vehicles' outer side; it walks across to the left sidewalk's middle,
    # or stops with its leading edge at that side (the kerb line between the cars) and goes back.
    start_l = behind.box.l_max - 0.5 * size - 0.3
    kerb_l = behind.box.l_max - 0.5 * size
    far = max(ln.box.l_max for ln in roadmap.sidewalks) - 1.0
    end_l = kerb_l if stops else far
    # Timed so that its footprint comes out of cover when the nominal ego is tau from its station (for one that
    # stops: when it would have); as early as it can where even setting off at once is too late.
    t_ego = nominal_time_to_travel_s(s_m - (ego_s + body.cg_to_front_m), ego_speed, p.nominal_accel_mps2, v_limit)
    to_cover = (cover_l - (start_l + 0.5 * size)) / speed
    start_s = max(round(t_ego - tau - to_cover, 1), 0.0)
    darting = () if nobody else (DartingPedestrian("dart.0", round(s_m, 3), round(start_l, 3), round(end_l, 3),
                                                   start_s, round(speed, 3), kind,
                                                   round(back_after, 3) if stops else None),)
    return Scenario("dart_out", seed, parked=None, also_parked=rows, darting=darting, ego_start_s_m=round(ego_s, 3),
                    ego_start_speed_mps=round(ego_speed, 3))


PAIR_EGO_CLEAR_M = 3.0  # the ego's front at least this far behind the pair's first vehicle


def _check_pair_fits(p: DartOutParams) -> None:
    """The family's ranges where it parks its own pair: the ego starts behind the pair (half the widest gap and
    the longest first vehicle behind the gap's centre), and the gap is shorter than a car (a longer one would be a
    free stretch of the lane, which the metrics take it to enter at once)."""
    longest = max(lengths[1] for kind, _, lengths, _ in ROW_KINDS if kind != "bus")
    least = 0.5 * max(ROW_GAP_M[1], p.gap_min_m, max(KINDS.values()) + 0.2) + longest + PAIR_EGO_CLEAR_M
    if p.ego_distance_m[0] < least:
        raise ScenarioError(f"ego_distance_m must be in [{least:g}, 120] on a site without a parking lane on the "
                            f"ego's right (the parked pair stands behind the gap; got {p.ego_distance_m[0]:g})")
    if p.gap_min_m >= EgoBody().length_m:
        raise ScenarioError(f"gap_min_m must be in [0.4, {EgoBody().length_m:g}) on a site without a parking lane "
                            f"on the ego's right (got {p.gap_min_m:g})")


def _kerb_pair(rng: np.random.Generator, p: DartOutParams, roadmap: RoadMap, kind: str, u_gap: float,
               s_lowest: float) -> tuple[ParkedVehicle, ParkedVehicle]:
    """Two vehicles parked at the ego lane's kerb with a gap between them (Euro NCAP's obstructed child: two parked
    cars; an adult steps out in front of a van): the one the ego passes first (a van for an adult), a gap ~
    ``ROW_GAP_M`` and a car, each ``ROW_KERB_OFFSET_M`` off the kerb. Draws, in this order: the first's length and
    width, the gap, the second's length and width, the two kerb offsets. The gap's station is the ``u_gap``
    quantile of the stations where it is at least ``s_lowest``, 5 to ``GOAL_WITHIN_M`` before the goal,
    ``CROSSWALK_CLEAR_M`` from every crosswalk and both vehicles ``ROW_CLEAR_M`` off it."""
    first = "van" if kind == "adult" else "car"
    sizes = {k: (lr, wr) for k, _, lr, wr in ROW_KINDS}
    len_1, wid_1 = (float(rng.uniform(*r)) for r in sizes[first])
    gap = max(float(rng.uniform(*ROW_GAP_M)), p.gap_min_m, KINDS[kind] + 0.2)
    len_2, wid_2 = (float(rng.uniform(*r)) for r in sizes["car"])
    offsets = [float(rng.uniform(*ROW_KERB_OFFSET_M)) for _ in range(2)]
    road, lane = roadmap.road, roadmap.ego_lane
    lo = max(s_lowest, road.s_min + 3.0 + len_1 + 0.5 * gap, roadmap.goal_s_m - GOAL_WITHIN_M)
    hi = min(roadmap.goal_s_m - 5.0, road.s_max - 3.0 - len_2 - 0.5 * gap)
    free = [(lo, hi)]
    for cw in roadmap.crosswalks:  # the station's own clearance, and the vehicles'
        cut = (min(cw.near_s_m - CROSSWALK_CLEAR_M, cw.near_s_m - ROW_CLEAR_M - 0.5 * gap - len_2),
               max(cw.far_s_m + CROSSWALK_CLEAR_M, cw.far_s_m + ROW_CLEAR_M + 0.5 * gap + len_1))
        free = [piece for a, b in free for piece in ((a, min(b, cut[0])), (max(a, cut[1]), b)) if piece[1] > piece[0]]
    total = sum(b - a for a, b in free)
    if total <= 0.0:
        raise ScenarioError(f"dart_out: no station on this site's ego lane holds a parked pair {CROSSWALK_CLEAR_M:g} m "
                            f"from every crosswalk, {GOAL_WITHIN_M:g} m or less before the goal, with the ego "
                            f"starting {p.ego_distance_m[0]:g}-{p.ego_distance_m[1]:g} m before it (the road is too "
                            f"short)")
    at, s = u_gap * total, free[-1][1]  # the last station if rounding leaves some over
    for a, b in free:
        if at <= b - a:
            s = a + at
            break
        at -= b - a
    boxes = []
    for (s_min, s_max), wid, offset in (((s - 0.5 * gap - len_1, s - 0.5 * gap), wid_1, offsets[0]),
                                        ((s + 0.5 * gap, s + 0.5 * gap + len_2), wid_2, offsets[1])):
        l_min = lane.l_min + offset
        boxes.append(PathBox(round(s_min, 3), round(s_max, 3), round(l_min, 3), round(l_min + wid, 3)))
    return (ParkedVehicle("pair.0", boxes[0], first), ParkedVehicle("pair.1", boxes[1], "car"))


def darting_plan(d: DartingPedestrian, sc: Scenario, roadmap: RoadMap) -> dict:
    """What ``scenario --describe`` prints of a dart-out: its plan (not read back: it moves on SUMO's clock), with
    when it enters the ego lane (its free part, beyond vehicles parked in it: ``lane_free_from_l``)."""
    lane = roadmap.ego_lane
    free_l = float(lane_free_from_l(lane, [pv.box for pv in sc.parked_vehicles], d.s_m, EgoBody().length_m))
    t_in = d.enters_lane_s(free_l, lane.l_max)
    return {"id": d.id, "kind": d.kind, "s": d.s_m, "start_l": d.start_l_m, "end_l": d.end_l_m,
            "start_s": d.start_s, "speed_mps": d.speed_mps, "back_after_s": d.back_after_s,
            "enters_ego_lane_s": None if t_in is None else round(t_in, 3), "size_m": d.size_m}


def heading_towards(frame, way: float) -> float:
    """The Gerdes heading of the path's +l (way +1) or -l (way -1)."""
    return math.atan2(-way * frame.left_e, way * frame.left_n)
