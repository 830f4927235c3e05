"""Scenarios: frozen, validated descriptions of the actors SUMO is to hold (docs/scenarios.md).

A scenario is plain data in the path frame: the actors only; the road, its lanes and crosswalks are the map's
(``occ_cosim.world.roadmap``), and ``Scenario.check_on(roadmap)`` validates the actors' places against it.
``make_scenario(name, seed)`` builds the study's scripted scenes (``empty``, ``hidden``, ``exposed``), the seeded
``random`` scene (Poisson pedestrian arrivals from both sidewalks, walking speeds around 1.3 m/s, some pedestrians
pausing on the crossing, a parked vehicle of random size and gap to the crosswalk, and optional oncoming traffic)
and the seeded ``occluded`` scene (the hard case: a random parked vehicle, an ego arriving at rest or at speed, and
zero to three pedestrians who come out from behind the parked vehicle while the ego is a few seconds from the
crosswalk, to cross, to stand on it or to wait at the kerb and walk away; the random flows run on top at a low
rate). Random draws happen here, in Python, from one numpy generator seeded by the scenario seed, so a scenario is
fully determined (and inspectable) before SUMO starts; SUMO's own RNG is seeded with the same number."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from occ_cosim.core.geometry import PathBox
from occ_cosim.core.params import EgoBody
from occ_cosim.world.families import FAMILIES
from occ_cosim.world.roadmap import RoadMap
from occ_cosim.world.site import default_map

# The study's scene (docs/frames.md): its parked vehicle and its two scripted pedestrians, in the study's frame, where
# the crosswalk's near edge is at s = 19.5 m, the ego lane's right edge at l = -1.8 m and the road's left edge at
# l = 5.4 m. On any site the scene is placed at the same distances from its first crosswalk and its road's edges
# (``study_scene``): on Fremont Road, where they are those numbers, exactly as here.
STUDY_PARKED = PathBox(13.65, 18.35, -1.27, 0.90)
HIDDEN_PED_SL = (21.0, -1.06)
EXPOSED_PED_SL = (21.0, 4.09)
STUDY_PED_SIZE_M = 1.0
STUDY_NEAR_EDGE_S_M, STUDY_RIGHT_EDGE_L_M, STUDY_LEFT_EDGE_L_M = 19.5, -1.8, 5.4

SCENARIO_NAMES = tuple(FAMILIES)  # the registry's (occ_cosim.world.families), each with its default duration
DEFAULT_DURATION_S = {name: f.duration_s for name, f in FAMILIES.items()}
# The scripted oncoming-traffic scene: the study's parked vehicle, no pedestrian, the ego arriving at 8 m/s from
# 30 m before the path's origin and an oncoming car entering at the road's far end at 10 m/s at once: driving on,
# they would meet beside the parked vehicle (docs/scenarios.md).
ONCOMING_SCENE_EGO = (-30.0, 8.0)
ONCOMING_SCENE_CAR_MPS = 10.0

# The SUMO timing the occluded family schedules its pedestrians with (docs/scenarios.md, "The occluded family"),
# for the loop's 0.1 s SUMO step. Episode time t (the loop's clock, the ego's nominal motion) is SUMO time t + 0.3 s
# in the snapshot the loop takes at t (loading takes two steps, then the loop's step ends 0.1 s later). A person
# departing at SUMO time d stands at its start in the snapshot at d + 0.1 s and walks from then. The striping
# model's dawdling (SUMO's default, 0.2) slows a walker each step by a random share of up to 20 %, 10 % on average.
# From the right sidewalk's end to the crossing a walker goes through the junction's walking area (`:xwalk_w0`,
# 2.2 m long in fremont.net.xml): it steps onto the crosswalk (its footprint overlaps it) as it enters the crossing.
SUMO_CLOCK_OFFSET_S = 0.3
PERSON_START_DELAY_S = 0.1
SUMO_DAWDLING = 0.2
WALKING_AREA_TO_CROSSING_M = 2.2
BEHAVIOURS = ("cross", "stand", "wait")


def default_duration_s(name: str) -> float:
    """The default episode length (s) of a scenario family."""
    if name not in DEFAULT_DURATION_S:
        raise ScenarioError(f"scenario must be one of {', '.join(SCENARIO_NAMES)} (got {name!r})")
    return DEFAULT_DURATION_S[name]


class ScenarioError(ValueError):
    """Invalid scenario input; the message is one line naming the field and its allowed range."""


# The families' traffic the ego's way came after their first manifests: at 0 a manifest leaves it out.
TRAFFIC_ADDED_LATER = ("same_way_rate_per_s", "behind_rate_per_s", "lead_probability")


def without_unset_traffic(params: dict) -> dict:
    """A family's parameters as a manifest records them: without the traffic the ego's way where it is 0, so a
    batch or a learning run without it reads as one written before those options."""
    return {k: v for k, v in params.items() if not (k in TRAFFIC_ADDED_LATER and v == 0.0)}


def check_range(field_name: str, value: float, lo: float, hi: float) -> None:
    """A finite number in [lo, hi], or a one-line ScenarioError naming the field and the range."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ScenarioError(f"{field_name} must be in [{lo:g}, {hi:g}] (got {value!r})")


def check_pair(name: str, pair, lo: float, hi: float, integer: bool = False) -> tuple:
    """A (min, max) pair with lo <= min <= max <= hi; returned as a tuple."""
    if not isinstance(pair, (tuple, list)) or len(pair) != 2:
        raise ScenarioError(f"{name} must be a (min, max) pair (got {pair!r})")
    if integer and not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in pair):
        raise ScenarioError(f"{name} must be a pair of integers in [{lo:g}, {hi:g}] (got {pair!r})")
    check_range(f"{name}[0]", pair[0], lo, hi)
    check_range(f"{name}[1]", pair[1], pair[0], hi)
    return tuple(pair)


def check_seed(seed) -> None:
    """A scenario seed: an integer in [0, 2^31)."""
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or not 0 <= seed < 2**31:
        raise ScenarioError(f"seed must be an integer in [0, {2**31 - 1}] (got {seed!r})")


# Parked vehicles' kinds: the SUMO vehicle type each is drawn with (sumo_net/vtypes.add.xml) and the size ranges
# (length, width) a parked row draws them from.
PARKED_TYPES = {"car": "parked_car", "van": "parked_van", "bus": "parked_bus"}
PARKED_SIZE_M = {"car": ((2.5, 6.5), (1.4, 2.3)), "van": ((4.5, 7.5), (1.8, 2.6)), "bus": ((8.0, 13.0), (2.3, 2.6))}


def parked_kind(box: PathBox) -> str:
    """How a footprint is drawn (the occluder's kind, by its size): a car up to 6.5 m, a bus from 8 m, else a van."""
    return "car" if box.length_m <= 6.5 else "bus" if box.length_m >= 8.0 else "van"


@dataclass(frozen=True)
class ParkedVehicle:
    """A vehicle standing still for the whole run: its footprint in the path frame and its ``kind`` (``car``,
    ``van`` or ``bus``: its size range and how sumo-gui draws it). It faces the way of the lane it stands in
    (``RoadMap.lane_at``): the ego's on the ego's half of the road, the other way on the far half."""

    id: str
    box: PathBox
    kind: str = "car"

    def __post_init__(self) -> None:
        if self.kind not in PARKED_TYPES:
            raise ScenarioError(f"parked {self.id}: kind must be one of {', '.join(PARKED_TYPES)} (got {self.kind!r})")
        check_range(f"parked {self.id}: length_m", self.box.length_m, 2.5, 13.0)
        check_range(f"parked {self.id}: width_m", self.box.width_m, 1.4, 2.6)

    def check_on(self, roadmap: RoadMap) -> None:
        """On the road or a parking lane, clear of every crosswalk."""
        b, road = self.box, roadmap.road
        kerbs = [road] + [ln.box for ln in roadmap.parking_lanes]
        l_lo, l_hi = min(k.l_min for k in kerbs), max(k.l_max for k in kerbs)
        check_range(f"parked {self.id}: s_min", b.s_min, road.s_min, road.s_max)
        check_range(f"parked {self.id}: s_max", b.s_max, b.s_min, road.s_max)
        check_range(f"parked {self.id}: l_min", b.l_min, l_lo, l_hi)
        check_range(f"parked {self.id}: l_max", b.l_max, b.l_min, l_hi)
        for cw in roadmap.crosswalks:
            if b.s_max > cw.near_s_m and b.s_min < cw.far_s_m:
                raise ScenarioError(f"parked {self.id}: it may not stand on crosswalk {cw.id} (s in [{cw.near_s_m:g}, "
                                    f"{cw.far_s_m:g}]; got s in [{b.s_min:g}, {b.s_max:g}])")


def lane_free_from_l(lane: PathBox, parked: list[PathBox], s_m, car_length_m: float) -> np.ndarray:
    """Where ``lane``'s free part begins at each station of ``s_m`` (path frame l, m): the lane's right edge, or,
    along vehicles parked in it, their outer side (beside a vehicle, and in a gap between two that is shorter than
    ``car_length_m``, where no car could drive in). A person standing there is out of a car's way and out of its
    sight; it enters the lane, for the metrics, when it steps past that side (docs/metrics.md,
    "avoidable_collision")."""
    s_m = np.asarray(s_m, dtype=float)
    boxes = sorted((b for b in parked if b.l_max > lane.l_min and b.l_min < lane.l_max), key=lambda b: b.s_min)
    free = np.full(s_m.shape, lane.l_min)
    for b in boxes:
        free = np.where((s_m >= b.s_min) & (s_m <= b.s_max), np.maximum(free, b.l_max), free)
    for a, b in zip(boxes, boxes[1:]):
        if b.s_min - a.s_max < car_length_m:
            free = np.where((s_m > a.s_max) & (s_m < b.s_min), np.maximum(free, max(a.l_max, b.l_max)), free)
    return free


@dataclass(frozen=True)
class StandingPedestrian:
    """A pedestrian standing still on the crossing for the whole run (the study's assumption)."""

    id: str
    s_m: float
    l_m: float
    length_m: float = STUDY_PED_SIZE_M
    width_m: float = STUDY_PED_SIZE_M

    def __post_init__(self) -> None:
        check_range(f"pedestrian {self.id}: length_m", self.length_m, 0.2, 1.5)
        check_range(f"pedestrian {self.id}: width_m", self.width_m, 0.2, 1.5)

    def check_on(self, roadmap: RoadMap) -> None:
        cw = roadmap.crosswalk_at(self.s_m)  # on any crosswalk of the route (the study's: the first)
        check_range(f"pedestrian {self.id}: s_m", self.s_m, cw.box.s_min + 0.5 * self.length_m,
                     cw.box.s_max - 0.5 * self.length_m)
        check_range(f"pedestrian {self.id}: l_m", self.l_m, cw.box.l_min, cw.box.l_max)


@dataclass(frozen=True)
class WalkingPedestrian:
    """A pedestrian who walks from one sidewalk over the crossing to the other, possibly pausing on it.

    ``from_side`` is ``"right"`` (the ego's right, l < -1.8) or ``"left"``; ``start_s_m`` is where on that sidewalk
    it appears and ``end_s_m`` where on the far sidewalk it leaves. A pause of ``pause_s`` seconds happens once its
    front (the point SUMO reports) has crossed ``pause_l_m`` on the crossing (no pause when ``pause_s`` is 0).

    With ``crosses=False`` it does not cross: it walks along its own sidewalk from ``start_s_m`` to the station
    ``pause_at_s_m``, pauses there ``pause_s`` seconds and walks on along the sidewalk to ``end_s_m``, back the way it
    came or on (the occluded family's kerb-waiter stops at the kerb just before the crosswalk and turns back).
    """

    id: str
    depart_s: float
    from_side: str
    start_s_m: float
    end_s_m: float
    speed_mps: float
    pause_s: float = 0.0
    pause_l_m: float = 1.8
    length_m: float = 0.5
    width_m: float = 0.5
    crosses: bool = True
    pause_at_s_m: float | None = None
    start_l_m: float | None = None  # it starts on the first crosswalk at this lateral offset, not on its sidewalk

    def __post_init__(self) -> None:
        if self.start_l_m is not None and not self.crosses:
            raise ScenarioError(f"pedestrian {self.id}: start_l_m (a start on the crosswalk) needs crosses=True")
        if self.from_side not in ("right", "left"):
            raise ScenarioError(f"pedestrian {self.id}: from_side must be one of right, left (got {self.from_side!r})")
        check_range(f"pedestrian {self.id}: depart_s", self.depart_s, 0.0, 1e5)
        check_range(f"pedestrian {self.id}: speed_mps", self.speed_mps, 0.3, 3.0)
        check_range(f"pedestrian {self.id}: pause_s", self.pause_s, 0.0, 600.0)
        check_range(f"pedestrian {self.id}: length_m", self.length_m, 0.2, 1.5)
        check_range(f"pedestrian {self.id}: width_m", self.width_m, 0.2, 1.5)
        if not isinstance(self.crosses, bool):
            raise ScenarioError(f"pedestrian {self.id}: crosses must be True or False (got {self.crosses!r})")
        if not self.crosses and self.pause_s > 0.0 and self.pause_at_s_m is None:
            raise ScenarioError(f"pedestrian {self.id}: pause_at_s_m must be given for a walker who does not cross "
                                f"and pauses")

    def check_on(self, roadmap: RoadMap) -> None:
        road, cw = roadmap.road, roadmap.crosswalk
        for name in ("start_s_m", "end_s_m"):
            check_range(f"pedestrian {self.id}: {name}", getattr(self, name), road.s_min + 2.0, road.s_max - 2.0)
        check_range(f"pedestrian {self.id}: pause_l_m", self.pause_l_m, cw.box.l_min, cw.box.l_max)
        if self.start_l_m is not None:
            check_range(f"pedestrian {self.id}: start_l_m", self.start_l_m, cw.box.l_min, cw.box.l_max)
        if not self.crosses and self.pause_at_s_m is not None:
            check_range(f"pedestrian {self.id}: pause_at_s_m", self.pause_at_s_m, road.s_min + 2.0,
                         road.s_max - 2.0)


@dataclass(frozen=True)
class TrafficCar:
    """A SUMO-driven car entering at the start of its route: ``lane="opposing"`` drives towards the ego from the
    road's far end, ``lane="ego"`` drives the ego's way from the road's near end; ``lane_number`` is its lane of that
    direction (``Lane.number``: 0 the rightmost as it drives), ``depart_pos_m`` how far along the route it enters.
    ``stop_s_m`` (with ``stop_duration_s``): a station where it stops once for that long whoever is there (a car that
    stops to turn), on its clock's first pass."""

    id: str
    depart_s: float
    speed_mps: float
    lane: str = "opposing"
    lane_number: int = 0
    depart_pos_m: float = 0.0
    stop_s_m: float | None = None
    stop_duration_s: float = 0.0
    keep_lane: bool = False  # never changes lanes (SUMO's cars keep right by default, standing ones too)
    max_speed_mps: float | None = None  # the fastest it drives (None: its departure speed, speed_mps)

    def __post_init__(self) -> None:
        if self.lane not in ("opposing", "ego"):
            raise ScenarioError(f"car {self.id}: lane must be one of opposing, ego (got {self.lane!r})")
        check_range(f"car {self.id}: depart_s", self.depart_s, 0.0, 1e5)
        check_range(f"car {self.id}: speed_mps", self.speed_mps, 0.0, 20.0)
        if not isinstance(self.lane_number, (int, np.integer)) or isinstance(self.lane_number, bool) \
                or not 0 <= self.lane_number <= 9:
            raise ScenarioError(f"car {self.id}: lane_number must be an integer in [0, 9] (got {self.lane_number!r})")
        check_range(f"car {self.id}: depart_pos_m", self.depart_pos_m, 0.0, 1e4)
        check_range(f"car {self.id}: stop_duration_s", self.stop_duration_s, 0.0, 600.0)
        if self.max_speed_mps is not None:
            check_range(f"car {self.id}: max_speed_mps", self.max_speed_mps, self.speed_mps, 20.0)

    def check_on(self, roadmap: RoadMap) -> None:
        lanes = roadmap.lanes_per_direction[self.lane]
        if self.lane_number >= lanes:
            raise ScenarioError(f"car {self.id}: lane_number must be in [0, {lanes - 1}] on this site's {self.lane} "
                                f"side (got {self.lane_number})")
        if self.stop_s_m is not None:
            check_range(f"car {self.id}: stop_s_m", self.stop_s_m, roadmap.road.s_min + 1.0, roadmap.road.s_max - 1.0)
            if roadmap.car_lane_holding(self.lane, self.lane_number, self.stop_s_m) is None:
                raise ScenarioError(f"car {self.id}: stop_s_m must be on its lane, not on a junction or crosswalk "
                                    f"(got {self.stop_s_m:g})")
        if self.lane == "ego" and self.depart_pos_m > 0.0:  # it departs on the ego-way lane that holds that station
            s_depart = roadmap.car_lanes("ego", self.lane_number)[0].box.s_min + self.depart_pos_m
            if roadmap.car_lane_holding("ego", self.lane_number, s_depart) is None:
                raise ScenarioError(f"car {self.id}: depart_pos_m must put it on a lane of the ego's way, not on a "
                                    f"junction or crosswalk or past the road's end (got {self.depart_pos_m:g}: s = "
                                    f"{s_depart:g})")


@dataclass(frozen=True)
class RandomFlowParams:
    """Parameters of the ``random`` scenario family (rates per second, lengths in metres)."""

    horizon_s: float = 60.0            # arrivals are drawn over [0, horizon_s)
    ped_rate_per_s: float = 0.05       # Poisson rate of crossing pedestrians from each sidewalk
    walk_speed_mean_mps: float = 1.3
    walk_speed_sd_mps: float = 0.2
    pause_probability: float = 0.3     # share of pedestrians that pause on the crossing
    pause_max_s: float = 8.0           # pause duration ~ U[1, pause_max_s]
    start_distance_max_m: float = 15.0  # appear up to this far along the sidewalk from the crosswalk
    occluder_length_m: tuple[float, float] = (4.2, 6.0)
    occluder_width_m: tuple[float, float] = (1.8, 2.3)
    # Crosswalk near edge minus occluder front. At most 4.5 m: with the longest occluder its rear is then >= 9 m
    # ahead of the ego's start, room enough to pull out round it from rest (7 m is about the least that works).
    occluder_gap_m: tuple[float, float] = (0.5, 4.5)
    occluder_kerb_offset_m: tuple[float, float] = (0.3, 0.7)  # road edge to occluder's right side
    oncoming_rate_per_s: float = 0.0   # Poisson rate of oncoming cars (0: none)
    oncoming_speed_mps: tuple[float, float] = (7.0, 10.0)
    # Poisson rate of cars driving the ego's way in each lane beside its own (a road with two or more lanes its way),
    # entering at the road's start at a speed ~ U[oncoming_speed_mps] (0: none)
    same_way_rate_per_s: float = 0.0
    # Poisson rate of cars driving the ego's way in its own lane, entering at the road's start behind it at a speed
    # ~ U[oncoming_speed_mps]; they keep their lane and follow it by SUMO's car following (0: none)
    behind_rate_per_s: float = 0.0
    lead_probability: float = 0.0      # a car ahead of the ego in its own lane at the start (``LEAD_GAP_M``)

    def __post_init__(self) -> None:
        check_range("horizon_s", self.horizon_s, 1.0, 3600.0)
        check_range("lead_probability", self.lead_probability, 0.0, 1.0)
        check_range("same_way_rate_per_s", self.same_way_rate_per_s, 0.0, 1.0)
        check_range("behind_rate_per_s", self.behind_rate_per_s, 0.0, 1.0)
        check_range("ped_rate_per_s", self.ped_rate_per_s, 0.0, 2.0)
        check_range("walk_speed_mean_mps", self.walk_speed_mean_mps, 0.5, 2.5)
        check_range("walk_speed_sd_mps", self.walk_speed_sd_mps, 0.0, 1.0)
        check_range("pause_probability", self.pause_probability, 0.0, 1.0)
        check_range("pause_max_s", self.pause_max_s, 1.0, 600.0)
        check_range("start_distance_max_m", self.start_distance_max_m, 3.0, 30.0)
        check_range("oncoming_rate_per_s", self.oncoming_rate_per_s, 0.0, 1.0)
        for name, lo, hi in (("occluder_length_m", 2.5, 12.0), ("occluder_width_m", 1.4, 2.6),
                             ("occluder_gap_m", 0.0, 30.0), ("occluder_kerb_offset_m", 0.0, 1.0),
                             ("oncoming_speed_mps", 0.0, 20.0)):
            pair = getattr(self, name)
            if len(pair) != 2:
                raise ScenarioError(f"{name} must be a (min, max) pair (got {pair!r})")
            check_range(f"{name}[0]", pair[0], lo, hi)
            check_range(f"{name}[1]", pair[1], pair[0], hi)


@dataclass(frozen=True)
class OccludedParams:
    """Parameters of the ``occluded`` scenario family (docs/scenarios.md): lengths in metres, times in seconds,
    pairs are (min, max) of a uniform draw. Times are on the episode's clock (the loop's t = 0 is the start)."""

    # The parked vehicle (as in the random family, with gaps up to 8 m).
    occluder_length_m: tuple[float, float] = (4.2, 6.0)
    occluder_width_m: tuple[float, float] = (1.8, 2.3)
    occluder_gap_m: tuple[float, float] = (0.5, 8.0)          # crosswalk near edge minus the occluder's front
    occluder_kerb_offset_m: tuple[float, float] = (0.3, 0.7)  # ego lane's right edge to the occluder's right side
    # The ego: its centre of gravity this far before the occluder's rear, on the ego lane's centre, at rest with
    # ego_at_rest_probability, else at a speed ~ U[ego_speed_mps].
    ego_distance_m: tuple[float, float] = (15.0, 40.0)
    ego_at_rest_probability: float = 0.3
    ego_speed_mps: tuple[float, float] = (2.0, 10.0)
    # The ego's nominal motion, which the pedestrians are timed against: from its start speed at nominal_accel_mps2
    # up to nominal_speed_mps (the road's limit); "its time from the crosswalk" is when its front bumper would reach
    # the crosswalk's near edge.
    nominal_accel_mps2: float = 2.0
    nominal_speed_mps: float = 10.0
    # Who comes out from behind the parked vehicle: nobody with nobody_probability, else n ~ U{n_emerging}, each
    # crossing, standing on the crossing a while (the study's hidden pedestrian) or waiting at the kerb and walking
    # away along the sidewalk, with these probabilities (they sum to 1).
    nobody_probability: float = 0.2
    n_emerging: tuple[int, int] = (1, 3)
    cross_probability: float = 0.4
    stand_probability: float = 0.4
    wait_probability: float = 0.2
    walk_speed_mean_mps: float = 1.3
    walk_speed_sd_mps: float = 0.2
    walk_speed_clip_mps: tuple[float, float] = (0.5, 2.5)     # speed ~ N(mean, sd) clipped to this range
    # When: the nominal ego's time from the crosswalk at the planned step-on ~ U[emerge_time_to_ego_s].
    emerge_time_to_ego_s: tuple[float, float] = (0.0, 6.0)
    # Where: a start on the right sidewalk between the occluder's rear and this far before the crosswalk.
    start_before_crosswalk_min_m: float = 0.5
    stand_pause_s: tuple[float, float] = (2.0, 8.0)           # standing: pause on the crossing ~ U
    stand_front_l_m: tuple[float, float] = (-1.2, 1.2)        # ... once its front has crossed l ~ U (the ego lane)
    wait_s: tuple[float, float] = (2.0, 6.0)                  # waiting at the kerb ~ U
    # Where a waiter waits: its front this far before the crosswalk's near edge, on the right sidewalk. At least
    # 0.6 m: it then turns back, and its 0.5 m body, now behind its front, stays off the crosswalk.
    wait_before_crosswalk_m: float = 0.7
    leave_distance_m: tuple[float, float] = (2.0, 15.0)       # where they leave, from the crosswalk along a sidewalk
    # The random family's flows on top (sample_random's walkers and oncoming cars).
    flow_horizon_s: float = 60.0
    flow_ped_rate_per_s: float = 0.01
    oncoming_rate_per_s: float = 0.0
    oncoming_speed_mps: tuple[float, float] = (7.0, 10.0)
    same_way_rate_per_s: float = 0.0
    behind_rate_per_s: float = 0.0
    lead_probability: float = 0.0

    _PAIRS = (("occluder_length_m", 2.5, 12.0), ("occluder_width_m", 1.4, 2.6), ("occluder_gap_m", 0.0, 30.0),
              ("occluder_kerb_offset_m", 0.0, 1.0), ("ego_distance_m", 5.0, 100.0), ("ego_speed_mps", 0.0, 20.0),
              ("walk_speed_clip_mps", 0.3, 3.0), ("emerge_time_to_ego_s", 0.0, 30.0),
              ("stand_pause_s", 0.0, 600.0), ("stand_front_l_m", -1.8, 1.8), ("wait_s", 0.0, 600.0),
              ("leave_distance_m", 1.0, 30.0), ("oncoming_speed_mps", 0.0, 20.0))
    _SCALARS = (("ego_at_rest_probability", 0.0, 1.0), ("nominal_accel_mps2", 0.1, 10.0),
                ("nominal_speed_mps", 1.0, 30.0), ("nobody_probability", 0.0, 1.0), ("cross_probability", 0.0, 1.0),
                ("stand_probability", 0.0, 1.0), ("wait_probability", 0.0, 1.0), ("walk_speed_mean_mps", 0.5, 2.5),
                ("walk_speed_sd_mps", 0.0, 1.0), ("start_before_crosswalk_min_m", 0.0, 10.0),
                ("wait_before_crosswalk_m", 0.6, 10.0),
                ("flow_horizon_s", 1.0, 3600.0), ("flow_ped_rate_per_s", 0.0, 2.0),
                ("oncoming_rate_per_s", 0.0, 1.0), ("same_way_rate_per_s", 0.0, 1.0),
                ("behind_rate_per_s", 0.0, 1.0), ("lead_probability", 0.0, 1.0))

    def __post_init__(self) -> None:
        for name, lo, hi in self._SCALARS:
            check_range(name, getattr(self, name), lo, hi)
        for name, lo, hi in self._PAIRS:  # lists (from JSON) become tuples
            object.__setattr__(self, name, check_pair(name, getattr(self, name), lo, hi))
        object.__setattr__(self, "n_emerging", check_pair("n_emerging", self.n_emerging, 1, 10, integer=True))
        total = self.cross_probability + self.stand_probability + self.wait_probability
        if abs(total - 1.0) > 1e-6:
            raise ScenarioError(f"cross_probability + stand_probability + wait_probability must be 1 (got {total:g})")
        if self.ego_speed_mps[1] > self.nominal_speed_mps:
            raise ScenarioError(f"ego_speed_mps[1] must be in [{self.ego_speed_mps[0]:g}, {self.nominal_speed_mps:g}]"
                                f", at most nominal_speed_mps (got {self.ego_speed_mps[1]!r})")

    def check_on(self, roadmap: RoadMap) -> "OccludedParams":
        """Raise ScenarioError when the ranges do not fit the map: the occluder must start at s >= 3 m and the ego
        at least 5 m into the road (Scenario.check_on), whatever the draws."""
        cw, road = roadmap.crosswalk, roadmap.road
        most = cw.near_s_m - 3.0
        total = self.occluder_gap_m[1] + self.occluder_length_m[1]
        if total > most:
            raise ScenarioError(f"occluder_gap_m[1] + occluder_length_m[1] must be at most {most:g} m, the parked "
                                f"vehicle starting at s >= 3 (got {total:g})")
        shortest = self.occluder_gap_m[0] + self.occluder_length_m[0]  # crosswalk to the nearest occluder rear
        for name, value in (("start_before_crosswalk_min_m", self.start_before_crosswalk_min_m),
                            ("wait_before_crosswalk_m + 0.3", self.wait_before_crosswalk_m + 0.3)):
            if value > shortest:
                raise ScenarioError(f"{name} must be at most occluder_gap_m[0] + occluder_length_m[0] = {shortest:g} "
                                    f"m: pedestrians start between the occluder's rear and there (got {value:g})")
        most = cw.near_s_m - (road.s_min + 5.0)
        total = self.occluder_gap_m[1] + self.occluder_length_m[1] + self.ego_distance_m[1]
        if total > most:
            raise ScenarioError(f"occluder_gap_m[1] + occluder_length_m[1] + ego_distance_m[1] must be at most "
                                f"{most:g} m, the ego starting at s >= {road.s_min + 5.0:g} (got {total:g})")
        return self

    def flow_params(self) -> RandomFlowParams:
        """The random family's parameters for the flows that run on top."""
        return RandomFlowParams(horizon_s=self.flow_horizon_s, ped_rate_per_s=self.flow_ped_rate_per_s,
                                walk_speed_mean_mps=self.walk_speed_mean_mps,
                                walk_speed_sd_mps=self.walk_speed_sd_mps, oncoming_rate_per_s=self.oncoming_rate_per_s,
                                oncoming_speed_mps=self.oncoming_speed_mps,
                                same_way_rate_per_s=self.same_way_rate_per_s,
                                behind_rate_per_s=self.behind_rate_per_s, lead_probability=self.lead_probability)


@dataclass(frozen=True)
class EmergingPedestrian:
    """The plan of one pedestrian of the occluded family who comes out from behind the parked vehicle: the walker
    ``id`` of ``Scenario.walkers``, its ``behaviour`` (``cross``, ``stand`` or ``wait``), the episode time at which
    it is scheduled to step onto the crosswalk (``wait``: to reach the kerb at the crosswalk's foot, where it stops)
    and the nominal ego's time from the crosswalk then."""

    id: str
    behaviour: str
    planned_step_on_s: float
    ego_time_to_crosswalk_s: float

    def __post_init__(self) -> None:
        if self.behaviour not in BEHAVIOURS:
            raise ScenarioError(f"emerging {self.id}: behaviour must be one of {', '.join(BEHAVIOURS)} "
                                f"(got {self.behaviour!r})")
        check_range(f"emerging {self.id}: planned_step_on_s", self.planned_step_on_s, 0.0, 1e5)


@dataclass(frozen=True)
class Scenario:
    """Everything SUMO holds besides the ego: the parked vehicle, pedestrians and other traffic."""

    name: str
    seed: int = 0
    parked: PathBox | None = STUDY_PARKED
    standing: tuple[StandingPedestrian, ...] = ()
    walkers: tuple[WalkingPedestrian, ...] = ()
    traffic: tuple[TrafficCar, ...] = ()
    flow_params: RandomFlowParams | None = field(default=None, compare=True)
    ego_start_s_m: float = 0.0        # the ego starts on the ego lane's centre here, heading along the road
    ego_start_speed_mps: float = 0.0  # (the study's: at rest at s = 0)
    emerging: tuple[EmergingPedestrian, ...] = ()   # the occluded family's plan: walkers from behind the occluder
    occluded_params: OccludedParams | None = None
    # Other parked vehicles (rows in the parking lanes, vans and buses on either side); ``parked`` is the one the
    # scene is about (the occluder before the crosswalk on the ego's side).
    also_parked: tuple[ParkedVehicle, ...] = ()
    # Persons who step into the road away from any crosswalk, on scripted paths (occ_cosim.world.darting).
    darting: tuple = ()

    def __post_init__(self) -> None:
        check_seed(self.seed)
        check_range("ego_start_speed_mps", self.ego_start_speed_mps, 0.0, 20.0)
        ids = ([p.id for p in self.standing] + [w.id for w in self.walkers] + [c.id for c in self.traffic]
               + [v.id for v in self.also_parked] + [d.id for d in self.darting])
        if len(set(ids)) != len(ids) or any(i in ("ego", "parked") for i in ids):
            raise ScenarioError("actor ids must be unique and not 'ego' or 'parked'")
        walkers = {w.id for w in self.walkers}
        plan = [e.id for e in self.emerging]
        if len(set(plan)) != len(plan) or not set(plan) <= walkers:
            raise ScenarioError("emerging: ids must be unique and name walkers of the scenario")

    def check_on(self, roadmap: RoadMap) -> "Scenario":
        """Raise ScenarioError when an actor's place does not fit the map (returns the scenario)."""
        road = roadmap.road
        check_range("ego_start_s_m", self.ego_start_s_m, road.s_min + 5.0, roadmap.goal_s_m - 1.0)
        if self.parked is not None:
            p, cw, lane = self.parked, roadmap.crosswalk, roadmap.ego_lane
            if p.s_max > cw.near_s_m:
                raise ScenarioError(f"parked vehicle: s_max must be <= {cw.near_s_m:g} (the crosswalk's near "
                                    f"edge), it may not overlap the crosswalk (got {p.s_max:g})")
            check_range("parked vehicle: s_min", p.s_min, 3.0, cw.near_s_m)
            # In the ego lane, or from the right parking lane (where the site has one) into it.
            kerb = min([lane.l_min] + [ln.box.l_min for ln in roadmap.parking_lanes if ln.side == "right"])
            check_range("parked vehicle: l_min", p.l_min, kerb, lane.l_max)
            check_range("parked vehicle: l_max", p.l_max, p.l_min, lane.l_max)
        for actor in self.standing + self.walkers + self.also_parked + self.traffic + self.darting:
            actor.check_on(roadmap)
        boxes = [v.box for v in self.parked_vehicles]
        for i, a in enumerate(boxes):
            for b in boxes[i + 1:]:
                if a.s_min < b.s_max and b.s_min < a.s_max and a.l_min < b.l_max and b.l_min < a.l_max:
                    raise ScenarioError(f"parked vehicles may not overlap (s in [{a.s_min:g}, {a.s_max:g}] and "
                                        f"[{b.s_min:g}, {b.s_max:g}])")
        return self

    @property
    def persons(self) -> tuple:
        return self.standing + self.walkers + self.darting

    @property
    def parked_vehicles(self) -> tuple[ParkedVehicle, ...]:
        """Every parked vehicle: the occluder (id ``parked``) first, then the others."""
        occluder = ((ParkedVehicle("parked", self.parked, parked_kind(self.parked)),) if self.parked is not None
                    else ())
        return occluder + self.also_parked


@dataclass(frozen=True)
class StudyScene:
    """The study's scene placed on a map: its parked vehicle, its two pedestrians' places, the oncoming scene's
    ego start station."""

    parked: PathBox
    hidden_sl: tuple[float, float]
    exposed_sl: tuple[float, float]
    oncoming_ego_s_m: float


def study_scene(roadmap: RoadMap) -> StudyScene:
    """The study's scene at the same distances from ``roadmap``'s first crosswalk and road edges as on Fremont Road
    (there the shifts are zero and the scene is the study's numbers exactly)."""
    ds = roadmap.crosswalk.near_s_m - STUDY_NEAR_EDGE_S_M
    dl_right = roadmap.ego_lane.l_min - STUDY_RIGHT_EDGE_L_M
    dl_left = roadmap.road.l_max - STUDY_LEFT_EDGE_L_M
    p = STUDY_PARKED
    return StudyScene(PathBox(p.s_min + ds, p.s_max + ds, p.l_min + dl_right, p.l_max + dl_right),
                      (HIDDEN_PED_SL[0] + ds, HIDDEN_PED_SL[1] + dl_right),
                      (EXPOSED_PED_SL[0] + ds, EXPOSED_PED_SL[1] + dl_left), ONCOMING_SCENE_EGO[0] + ds)


def make_scenario(name: str, seed: int = 0, flow_params: RandomFlowParams | None = None,
                  roadmap: RoadMap | None = None, occluded_params: OccludedParams | None = None) -> Scenario:
    """The named scenario on ``roadmap`` (default: the project's network). ``seed`` drives the random and occluded
    families (and SUMO's RNG for all of them); ``flow_params`` is the random family's, ``occluded_params`` the
    occluded family's."""
    if name not in FAMILIES:
        raise ScenarioError(f"scenario must be one of {', '.join(SCENARIO_NAMES)} (got {name!r})")
    roadmap = roadmap or default_map()
    build = FAMILIES[name].builder()
    scenario = build(seed, roadmap, flow_params or RandomFlowParams(), occluded_params or OccludedParams())
    return scenario.check_on(roadmap)


# -- the families (occ_cosim.world.families names them) -----------------------------------------------------------
def empty_scene(seed: int, roadmap: RoadMap, flow_params=None, occluded_params=None) -> Scenario:
    """The study's scene without a pedestrian."""
    return Scenario("empty", seed, parked=study_scene(roadmap).parked)


def hidden_scene(seed: int, roadmap: RoadMap, flow_params=None, occluded_params=None) -> Scenario:
    """The study's hidden pedestrian, standing on the crosswalk just past the parked vehicle."""
    study = study_scene(roadmap)
    return Scenario("hidden", seed, parked=study.parked, standing=(StandingPedestrian("hidden", *study.hidden_sl),))


def exposed_scene(seed: int, roadmap: RoadMap, flow_params=None, occluded_params=None) -> Scenario:
    """The study's exposed pedestrian, standing on the crosswalk in the opposing lane."""
    study = study_scene(roadmap)
    return Scenario("exposed", seed, parked=study.parked,
                    standing=(StandingPedestrian("exposed", *study.exposed_sl),))


def oncoming_scene(seed: int, roadmap: RoadMap, flow_params=None, occluded_params=None) -> Scenario:
    """The scripted oncoming-traffic scene (ONCOMING_SCENE_EGO, ONCOMING_SCENE_CAR_MPS)."""
    study = study_scene(roadmap)
    return Scenario("oncoming", seed, parked=study.parked, traffic=(TrafficCar("car.0", 0.0, ONCOMING_SCENE_CAR_MPS),),
                    ego_start_s_m=study.oncoming_ego_s_m, ego_start_speed_mps=ONCOMING_SCENE_EGO[1])


def random_family(seed: int, roadmap: RoadMap, flow_params: RandomFlowParams, occluded_params=None) -> Scenario:
    return sample_random(seed, flow_params, roadmap)


def occluded_family(seed: int, roadmap: RoadMap, flow_params, occluded_params: OccludedParams) -> Scenario:
    return sample_occluded(seed, occluded_params, roadmap)


def _draw_parked(rng: np.random.Generator, params, roadmap: RoadMap) -> PathBox:
    """The parked vehicle of a random or occluded draw: size, gap before the crosswalk and kerb offset from
    ``params``' (min, max) ranges, on the ego lane (in the right parking lane where the site has one, its kerb
    offset from the parking lane's kerb: a wide one stands out into the ego lane)."""
    cw, lane = roadmap.crosswalk.box, roadmap.ego_lane
    length = rng.uniform(*params.occluder_length_m)
    width = rng.uniform(*params.occluder_width_m)
    gap = rng.uniform(*params.occluder_gap_m)
    s_max = cw.s_min - gap
    kerb = next((ln.box for ln in roadmap.parking_lanes if ln.side == "right"
                 and ln.box.s_min <= s_max - length and s_max <= ln.box.s_max), lane)
    l_min = kerb.l_min + rng.uniform(*params.occluder_kerb_offset_m)
    return PathBox(s_max - length, s_max, l_min, min(l_min + width, lane.l_max))


# Parked rows (docs/scenarios.md, "Parked rows"): on a site with kerbside parking lanes, the random and occluded
# families fill each parking lane with cars, vans and now and then a bus, front to rear with gaps, leaving the
# crosswalks and ROW_CLEAR_M beside them free (and the occluder's place); the draws come after all the others, so
# a site without parking lanes draws the same scenario as before.
ROW_KINDS = (("car", 0.80, (4.0, 5.0), (1.7, 1.9)), ("van", 0.15, (5.0, 6.5), (1.9, 2.2)),
             ("bus", 0.05, (10.0, 12.0), (2.45, 2.55)))
ROW_GAP_M = (0.8, 3.0)           # between parked vehicles
ROW_SPACE_PROBABILITY = 0.15     # now and then an empty space instead
ROW_SPACE_M = (5.0, 10.0)
ROW_CLEAR_M = 1.0                # kept free beside each crosswalk and each end of the lane
ROW_KERB_OFFSET_M = (0.1, 0.3)   # parking lane's kerb to the vehicle's kerb side


def draw_rows(rng: np.random.Generator, roadmap: RoadMap, occluder: PathBox | None) -> tuple[ParkedVehicle, ...]:
    """The parked rows of every parking lane of the map (none without one), clear of the crosswalks and of
    ``occluder``'s place."""
    out = []
    for ln in sorted(roadmap.parking_lanes, key=lambda ln: (ln.side, ln.box.s_min)):
        lo, hi = ln.box.s_min + ROW_CLEAR_M, ln.box.s_max - ROW_CLEAR_M
        blocked = [(cw.near_s_m - ROW_CLEAR_M, cw.far_s_m + ROW_CLEAR_M) for cw in roadmap.crosswalks]
        if occluder is not None and ln.box.l_min <= occluder.center[1] <= ln.box.l_max:
            blocked.append((occluder.s_min - ROW_GAP_M[0], occluder.s_max + ROW_GAP_M[0]))
        s = lo
        while True:
            if rng.random() < ROW_SPACE_PROBABILITY:
                s += rng.uniform(*ROW_SPACE_M)
            u, acc = rng.random(), 0.0
            kind, length_r, width_r = ROW_KINDS[-1][0], ROW_KINDS[-1][2], ROW_KINDS[-1][3]
            for k, share, lr, wr in ROW_KINDS:
                acc += share
                if u < acc:
                    kind, length_r, width_r = k, lr, wr
                    break
            length, width = float(rng.uniform(*length_r)), float(rng.uniform(*width_r))
            # Kerb offset: within the lane where the vehicle fits (a bus, wider than the lane, stands out).
            offset = max(0.05, min(float(rng.uniform(*ROW_KERB_OFFSET_M)), ln.box.width_m - width))
            gap = float(rng.uniform(*ROW_GAP_M))
            if s + length > hi:
                break
            clash = next((b for b in blocked if s < b[1] and b[0] < s + length), None)
            if clash is not None:
                s = clash[1]
                continue
            if ln.side == "right":
                l_min = ln.box.l_min + offset
                box = PathBox(s, s + length, l_min, l_min + width)
            else:
                l_max = ln.box.l_max - offset
                box = PathBox(s, s + length, l_max - width, l_max)
            out.append(ParkedVehicle(f"row_{ln.side}.{len(out)}", box, kind))
            s += length + gap
    return tuple(out)


def sample_random(seed: int, params: RandomFlowParams, roadmap: RoadMap | None = None) -> Scenario:
    """One draw of the random family; the same seed and parameters give the same scenario."""
    check_seed(seed)
    roadmap = roadmap or default_map()
    cw = roadmap.crosswalk.box
    rng = np.random.default_rng(seed)
    parked = _draw_parked(rng, params, roadmap)
    walkers = _flow_walkers(rng, params, cw)
    oncoming = _oncoming_cars(rng, params)
    rows = draw_rows(rng, roadmap, parked)
    same = _same_way_cars(rng, params, roadmap)
    # The random family's ego starts at s = 0 (Scenario.ego_start_s_m).
    lead = _lead_car(rng, params, roadmap, EgoBody().cg_to_front_m, (parked,) + tuple(pv.box for pv in rows))
    return Scenario("random", seed, parked=parked, walkers=walkers, traffic=oncoming + same + lead,
                    flow_params=params, also_parked=rows)


def _flow_walkers(rng: np.random.Generator, params: RandomFlowParams, cw: PathBox) -> tuple[WalkingPedestrian, ...]:
    """The random family's Poisson walkers from both sidewalks (right, then left), sorted by departure."""
    walkers = []
    for side in ("right", "left"):
        for k, t in enumerate(_poisson_times(rng, params.ped_rate_per_s, params.horizon_s)):
            # Appear on this side's sidewalk before or after the crosswalk, leave on the far side likewise.
            start = _sidewalk_s(rng, params.start_distance_max_m, cw)
            end = _sidewalk_s(rng, params.start_distance_max_m, cw)
            speed = float(np.clip(rng.normal(params.walk_speed_mean_mps, params.walk_speed_sd_mps), 0.5, 2.5))
            pauses = rng.random() < params.pause_probability
            pause_s = float(rng.uniform(1.0, params.pause_max_s)) if pauses else 0.0
            pause_l = float(rng.uniform(cw.l_min + 0.3, cw.l_max - 0.3))
            walkers.append(WalkingPedestrian(f"ped_{side}.{k}", float(t), side, start, end, speed, pause_s, pause_l))
    walkers.sort(key=lambda w: (w.depart_s, w.id))
    return tuple(walkers)


def _same_way_cars(rng: np.random.Generator, params: RandomFlowParams, roadmap: RoadMap) -> tuple[TrafficCar, ...]:
    """Cars driving the ego's way in each lane beside its own (none on a road with one lane its way), then in its
    own lane behind it (``behind.k``), drawn after every other draw; they keep their lane (SUMO's keep-right would
    bring them into the ego's; one behind the ego waits behind it, and behind a vehicle parked in its lane)."""
    cars = []
    for number in range(1, roadmap.lanes_per_direction["ego"]):
        for k, t in enumerate(_poisson_times(rng, params.same_way_rate_per_s, params.horizon_s)):
            cars.append(TrafficCar(f"same_{number}.{k}", float(t), round(float(rng.uniform(*params.oncoming_speed_mps)),
                                   3), lane="ego", lane_number=number, keep_lane=True))
    for k, t in enumerate(_poisson_times(rng, params.behind_rate_per_s, params.horizon_s)):
        cars.append(TrafficCar(f"behind.{k}", float(t), round(float(rng.uniform(*params.oncoming_speed_mps)), 3),
                               lane="ego", lane_number=0, keep_lane=True))
    return tuple(cars)


def _oncoming_cars(rng: np.random.Generator, params: RandomFlowParams) -> tuple[TrafficCar, ...]:
    return tuple(TrafficCar(f"car.{k}", float(t), float(rng.uniform(*params.oncoming_speed_mps)))
                 for k, t in enumerate(_poisson_times(rng, params.oncoming_rate_per_s, params.horizon_s)))


# A car ahead (``lead_probability``): its rear this far ahead of the ego's front bumper, past any vehicle parked in
# the ego's lane there; driving the ego's way in its lane at up to a speed ~ U(LEAD_SPEED_MPS).
LEAD_GAP_M = (8.0, 30.0)
LEAD_SPEED_MPS = (3.0, 9.0)
LEAD_LENGTH_M = 5.0       # SUMO's passenger car (vtypes.add.xml), with room
LEAD_DEPART_DECEL_MPS2 = 4.0  # SUMO lets it depart only at a speed it can stop from before the crossing ahead


def _lead_car(rng: np.random.Generator, params: RandomFlowParams, roadmap: RoadMap, ego_front_s_m: float,
              parked: tuple[PathBox, ...]) -> tuple[TrafficCar, ...]:
    """With ``lead_probability``, one car ahead of the ego in its own lane at the start (``lead.0``), drawn last:
    whether, its gap, its speed. It departs at that speed or slower, as SUMO lets it before the crossing ahead, and
    keeps its lane (SUMO's car following and its yielding at the crossings drive it); the ego follows it
    (docs/model.md, "A car ahead")."""
    if params.lead_probability <= 0.0:
        return ()
    there = rng.random() < params.lead_probability
    gap, speed = float(rng.uniform(*LEAD_GAP_M)), float(rng.uniform(*LEAD_SPEED_MPS))
    if not there:
        return ()
    lane = roadmap.ego_lane
    front = ego_front_s_m + gap + LEAD_LENGTH_M
    # Past every vehicle parked in the ego lane ahead (SUMO's cars wait behind one for ever), and off the crosswalks.
    in_lane = [(b, True) for b in parked if b.l_max > lane.l_min + 0.5 and b.l_min < lane.l_max - 0.5]
    crossings = [(PathBox(cw.near_s_m - 1.0, cw.far_s_m + 1.0, lane.l_min, lane.l_max), False)
                 for cw in roadmap.crosswalks]
    for box, is_parked in sorted(in_lane + crossings, key=lambda bp: bp[0].s_min):
        if box.s_max > ego_front_s_m and (is_parked or box.s_min < front + 2.0):
            front = max(front, box.s_max + 2.0 + LEAD_LENGTH_M)
    ahead = [cw.near_s_m - front for cw in roadmap.crosswalks if cw.near_s_m > front]
    depart = min(speed, math.sqrt(2.0 * LEAD_DEPART_DECEL_MPS2 * max(min(ahead, default=1e3) - 2.0, 0.0)))
    if front > roadmap.road.s_max - 10.0:
        return ()
    return (TrafficCar("lead.0", 0.0, round(depart, 3), lane="ego", lane_number=0,
                       depart_pos_m=round(front - roadmap.road.s_min, 3), keep_lane=True,
                       max_speed_mps=round(max(speed, depart), 3)),)


# -- the occluded family ----------------------------------------------------------------------------------------------
def nominal_ego_s_m(t_s, start_s_m: float, start_speed_mps: float, accel_mps2: float = 2.0,
                    v_max_mps: float = 10.0):
    """The ego's centre-of-gravity station at episode time ``t_s`` on its nominal motion: from its start speed at
    ``accel_mps2`` up to ``v_max_mps`` (a start speed above it is kept). Accepts arrays."""
    t = np.maximum(np.asarray(t_s, dtype=float), 0.0)
    v0 = float(start_speed_mps)
    t_acc = max(v_max_mps - v0, 0.0) / accel_mps2
    top = max(v0, v_max_mps)
    s = np.where(t <= t_acc, v0 * t + 0.5 * accel_mps2 * t ** 2,
                 v0 * t_acc + 0.5 * accel_mps2 * t_acc ** 2 + top * (t - t_acc))
    return start_s_m + (float(s) if s.ndim == 0 else s)


def nominal_time_to_travel_s(distance_m: float, start_speed_mps: float, accel_mps2: float = 2.0,
                             v_max_mps: float = 10.0) -> float:
    """When the nominal motion (see ``nominal_ego_s_m``) has covered ``distance_m`` (0 for none)."""
    d, v0 = max(float(distance_m), 0.0), float(start_speed_mps)
    if v0 >= v_max_mps:
        return d / v0
    t_acc = (v_max_mps - v0) / accel_mps2
    d_acc = 0.5 * (v0 + v_max_mps) * t_acc
    if d <= d_acc:
        return (-v0 + math.sqrt(v0 * v0 + 2.0 * accel_mps2 * d)) / accel_mps2
    return t_acc + (d - d_acc) / v_max_mps


def kerb_stop_s_m(roadmap: RoadMap, params: OccludedParams) -> float:
    """Where a kerb-waiter of the occluded family stops (its front) and turns back: on the right sidewalk,
    ``wait_before_crosswalk_m`` before the crosswalk's near edge."""
    return roadmap.crosswalk.near_s_m - params.wait_before_crosswalk_m


def right_walk_to_crosswalk_m(roadmap: RoadMap, start_s_m: float, behaviour: str,
                              params: OccludedParams | None = None) -> float:
    """How far a pedestrian of the occluded family walks from ``start_s_m`` on the right sidewalk until it steps
    onto the crosswalk (``cross``, ``stand``) or stops at the kerb (``wait``): SUMO's walking path."""
    if behaviour == "wait":
        return kerb_stop_s_m(roadmap, params or OccludedParams()) - start_s_m
    sidewalk_end = roadmap.sidewalk_at("right", roadmap.crosswalk.near_s_m - 0.01).box.s_max
    return sidewalk_end - start_s_m + WALKING_AREA_TO_CROSSING_M


def sample_occluded(seed: int, params: OccludedParams, roadmap: RoadMap | None = None) -> Scenario:
    """One draw of the occluded family (docs/scenarios.md); the same seed and parameters give the same scenario.

    Draws, all from one ``numpy.random.default_rng(seed)``, in this order: the occluder (length, width, gap, kerb
    offset), the ego (distance, at rest or not, speed), whether anybody emerges and how many, then per emerging
    pedestrian (behaviour, speed, time, start, where it leaves, pause or wait, pause point), then the random
    family's walkers (right, left) and oncoming cars.
    """
    check_seed(seed)
    roadmap = roadmap or default_map()
    params.check_on(roadmap)
    p = params
    cw = roadmap.crosswalk.box
    rng = np.random.default_rng(seed)
    parked = _draw_parked(rng, p, roadmap)

    ego_s = float(parked.s_min - rng.uniform(*p.ego_distance_m))
    at_rest = rng.random() < p.ego_at_rest_probability
    ego_speed = float(rng.uniform(*p.ego_speed_mps))
    ego_speed = 0.0 if at_rest else ego_speed
    front_gap = cw.s_min - (ego_s + EgoBody().cg_to_front_m)
    t_reach = nominal_time_to_travel_s(front_gap, ego_speed, p.nominal_accel_mps2, p.nominal_speed_mps)

    nobody = rng.random() < p.nobody_probability
    count = int(rng.integers(p.n_emerging[0], p.n_emerging[1] + 1))
    emerging = [_emerging_walker(rng, k, p, roadmap, parked, t_reach) for k in range(0 if nobody else count)]
    walkers, plan = [w for w, _ in emerging], [e for _, e in emerging]

    flow = p.flow_params()
    walkers = tuple(walkers) + _flow_walkers(rng, flow, cw)
    oncoming = _oncoming_cars(rng, flow)
    rows = draw_rows(rng, roadmap, parked)
    same = _same_way_cars(rng, flow, roadmap)
    lead = _lead_car(rng, flow, roadmap, ego_s + EgoBody().cg_to_front_m, (parked,) + tuple(pv.box for pv in rows))
    return Scenario("occluded", seed, parked=parked, walkers=walkers, traffic=oncoming + same + lead, flow_params=flow,
                    ego_start_s_m=ego_s, ego_start_speed_mps=ego_speed, emerging=tuple(plan), occluded_params=p,
                    also_parked=rows)


def _emerging_walker(rng: np.random.Generator, k: int, p: OccludedParams, roadmap: RoadMap, parked: PathBox,
                     t_reach: float) -> tuple[WalkingPedestrian, EmergingPedestrian]:
    """The k-th pedestrian from behind the parked vehicle: its draws (behaviour, speed, time, start, where it
    leaves, pause or wait, pause point, in this order), and the walk that steps it on at the planned time."""
    cw = roadmap.crosswalk.box
    lead = SUMO_CLOCK_OFFSET_S - PERSON_START_DELAY_S  # SUMO departure = episode time of the walk's start + lead
    u = rng.random()
    behaviour = ("cross" if u < p.cross_probability else
                 "stand" if u < p.cross_probability + p.stand_probability else "wait")
    speed = float(np.clip(rng.normal(p.walk_speed_mean_mps, p.walk_speed_sd_mps), *p.walk_speed_clip_mps))
    u_time = rng.random()
    u_start = rng.random()
    leave = float(rng.uniform(*p.leave_distance_m))
    leave_before = rng.random() < 0.5
    hold = float(rng.uniform(*(p.wait_s if behaviour == "wait" else p.stand_pause_s)))
    stand_l = float(rng.uniform(*p.stand_front_l_m))

    # When: the nominal ego's time from the crosswalk ~ U[emerge_time_to_ego_s], within what a walker can do:
    # departing at SUMO time >= 0 from the latest start, it cannot step on before t_earliest. When even that
    # is too late (the ego arrives too soon), it steps on as early as it can.
    v_eff = speed * (1.0 - 0.5 * SUMO_DAWDLING)
    hi = cw.s_min - p.start_before_crosswalk_min_m
    if behaviour == "wait":
        hi = min(hi, kerb_stop_s_m(roadmap, p) - 0.3)
    lo = parked.s_min
    t_earliest = right_walk_to_crosswalk_m(roadmap, hi, behaviour, p) / v_eff - lead
    tau_lo, tau_hi = p.emerge_time_to_ego_s[0], min(p.emerge_time_to_ego_s[1], t_reach - t_earliest)
    tau = tau_lo + u_time * (tau_hi - tau_lo) if tau_hi >= tau_lo else t_reach - t_earliest
    # Where: a start between the occluder's rear and the crosswalk from which, departing at SUMO time >= 0, it
    # reaches the crosswalk at the planned time ~ U.
    t_plan = t_reach - tau
    d_max = v_eff * (t_plan + lead)
    lo_feasible = max(lo, hi - (d_max - right_walk_to_crosswalk_m(roadmap, hi, behaviour, p)))
    start = lo_feasible + u_start * (hi - lo_feasible) if lo_feasible <= hi else hi
    walk_s = right_walk_to_crosswalk_m(roadmap, start, behaviour, p) / v_eff
    depart = max(0.0, round(t_plan + lead - walk_s, 1))  # on the 0.1 s SUMO step
    # The departure on the step grid moves the start by up to 0.05 s of walking, to keep the planned time.
    start = float(np.clip(start + v_eff * (depart - (t_plan + lead - walk_s)), lo, hi))
    walk_s = right_walk_to_crosswalk_m(roadmap, start, behaviour, p) / v_eff
    t_plan = depart - lead + walk_s
    if t_plan < 0.0:
        # A fast walker departing at once from the latest start would be at its mark before the episode starts
        # (a kerb-waiter 0.3 m from the kerb at 3 m/s): it starts farther back, to get there at time 0.
        start = max(lo, start - v_eff * -t_plan)
        walk_s = right_walk_to_crosswalk_m(roadmap, start, behaviour, p) / v_eff
        t_plan = max(depart - lead + walk_s, 0.0)

    wid = f"emerge.{k}"
    if behaviour == "wait":
        kerb = kerb_stop_s_m(roadmap, p)  # it waits there, then turns and walks back along the sidewalk
        w = WalkingPedestrian(wid, depart, "right", start, kerb - leave, speed, pause_s=hold, crosses=False,
                              pause_at_s_m=kerb)
    else:
        end = cw.s_min - leave if leave_before else cw.s_max + leave
        w = WalkingPedestrian(wid, depart, "right", start, end, speed,
                              pause_s=hold if behaviour == "stand" else 0.0, pause_l_m=stand_l)
    return w, EmergingPedestrian(wid, behaviour, round(t_plan, 4), round(t_reach - t_plan, 4))


# -- the multiple-threat family ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MultipleThreatParams:
    """Parameters of the ``multiple_threat`` family (docs/scenarios.md): a car in the lane beside the ego's, ahead of
    it, stops at the crosswalk for a pedestrian crossing from the far side, who walks on past the stopped car into the
    ego's lane, hidden by it until it steps out. Pairs are (min, max) of a uniform draw; times on the episode's clock."""

    # The ego: at rest with ego_at_rest_probability, else at a speed ~ U, this long from the crosswalk on its nominal
    # approach (from its start speed at nominal_accel_mps2 up to the site's limit), as far back as the road allows.
    ego_time_s: tuple[float, float] = (12.0, 18.0)
    ego_at_rest_probability: float = 0.3
    ego_speed_mps: tuple[float, float] = (4.0, 13.0)     # at most the site's limit
    nominal_accel_mps2: float = 2.0
    car_speed_mps: tuple[float, float] = (5.0, 10.0)     # the stopping car's speed ~ U (SUMO's car: at most 10)
    car_lead_s: tuple[float, float] = (0.5, 3.0)         # it stops this long before the pedestrian reaches its lane
    nobody_probability: float = 0.2                       # it stops for nobody (to turn): the time lost
    stop_for_nobody_s: tuple[float, float] = (2.0, 6.0)  # ... standing this long
    walk_speed_mean_mps: float = 1.3
    walk_speed_sd_mps: float = 0.2
    walk_speed_clip_mps: tuple[float, float] = (0.5, 2.5)
    # When: the nominal ego's time from the crosswalk as the pedestrian steps into the ego's lane ~ U.
    step_in_time_to_ego_s: tuple[float, float] = (0.0, 6.0)
    start_along_m: tuple[float, float] = (1.0, 6.0)      # its start on the far sidewalk, this far from the crosswalk
    leave_distance_m: tuple[float, float] = (2.0, 15.0)  # where it leaves on the ego's sidewalk, from the crosswalk

    _PAIRS = (("ego_time_s", 1.0, 60.0), ("ego_speed_mps", 0.0, 30.0), ("car_speed_mps", 1.0, 10.0),
              ("car_lead_s", 0.0, 10.0), ("stop_for_nobody_s", 0.5, 60.0), ("walk_speed_clip_mps", 0.3, 3.0),
              ("step_in_time_to_ego_s", 0.0, 30.0), ("start_along_m", 0.5, 30.0), ("leave_distance_m", 1.0, 30.0))
    _SCALARS = (("ego_at_rest_probability", 0.0, 1.0), ("nominal_accel_mps2", 0.1, 10.0),
                ("nobody_probability", 0.0, 1.0), ("walk_speed_mean_mps", 0.5, 2.5), ("walk_speed_sd_mps", 0.0, 1.0))

    def __post_init__(self) -> None:
        for name, lo, hi in self._SCALARS:
            check_range(name, getattr(self, name), lo, hi)
        for name, lo, hi in self._PAIRS:
            object.__setattr__(self, name, check_pair(name, getattr(self, name), lo, hi))


THREAT_CAR_DECEL_MPS2 = 3.0  # how the stopping car's arrival is timed (SUMO's car brakes at up to 4.5 m/s^2)
THREAT_CAR_RUN_M = 30.0      # it runs at least this far to the crosswalk, or stands there from the start


def multiple_threat_family(seed: int, roadmap: RoadMap, flow_params=None, occluded_params=None) -> Scenario:
    return sample_multiple_threat(seed, MultipleThreatParams(), roadmap)


def sample_multiple_threat(seed: int, params: MultipleThreatParams, roadmap: RoadMap | None = None) -> Scenario:
    """One draw of the multiple-threat family; the same seed gives the same scenario. Draws, from one
    ``numpy.random.default_rng(seed)``, in this order: the ego (time, at rest or not, speed), nobody or not, the
    pedestrian (speed, when, start, where it leaves), the car (speed, lead, stop for nobody)."""
    check_seed(seed)
    roadmap = roadmap or default_map()
    if roadmap.lanes_per_direction["ego"] < 2 or roadmap.next_lane is None:
        raise ScenarioError(f"multiple_threat needs two car lanes in the ego's direction (this site has "
                            f"{roadmap.lanes_per_direction['ego']})")
    p, cw, road = params, roadmap.crosswalk, roadmap.road
    v_limit = roadmap.speed_limit_mps
    rng = np.random.default_rng(seed)
    ego_time = float(rng.uniform(*p.ego_time_s))
    at_rest = rng.random() < p.ego_at_rest_probability
    ego_speed = 0.0 if at_rest else float(min(rng.uniform(*p.ego_speed_mps), v_limit))
    cg_to_front = EgoBody().cg_to_front_m
    travel = float(nominal_ego_s_m(ego_time, 0.0, ego_speed, p.nominal_accel_mps2, v_limit))
    ego_s = max(cw.near_s_m - cg_to_front - travel, road.s_min + 5.0)
    front_gap = cw.near_s_m - (ego_s + cg_to_front)
    t_reach = nominal_time_to_travel_s(front_gap, ego_speed, p.nominal_accel_mps2, v_limit)
    nobody = rng.random() < p.nobody_probability

    speed = float(np.clip(rng.normal(p.walk_speed_mean_mps, p.walk_speed_sd_mps), *p.walk_speed_clip_mps))
    tau = float(rng.uniform(*p.step_in_time_to_ego_s))
    along = float(rng.uniform(*p.start_along_m))
    after = rng.random() < 0.5
    leave = float(rng.uniform(*p.leave_distance_m))
    car_speed = float(min(rng.uniform(*p.car_speed_mps), v_limit))
    lead = float(rng.uniform(*p.car_lead_s))
    stop_s = float(rng.uniform(*p.stop_for_nobody_s))

    # The pedestrian: from the far (left) sidewalk over the crosswalk into the ego's lane. Its walk to the ego lane's
    # left edge: along the sidewalk to the crossing, the walking area, then across the lanes in between. Where even
    # departing at once it would step in too late, it starts on the crosswalk that much nearer (already crossing).
    v_eff = speed * (1.0 - 0.5 * SUMO_DAWDLING)
    lead_s = SUMO_CLOCK_OFFSET_S - PERSON_START_DELAY_S
    start = cw.far_s_m + along if after else cw.near_s_m - along
    to_kerb = along + 0.5 * cw.box.length_m + WALKING_AREA_TO_CROSSING_M
    ego_edge, next_edge = roadmap.ego_lane.l_max, roadmap.next_lane.l_max
    t_in = max(t_reach - tau, 0.5)  # it steps into the ego's lane then (episode time)
    walk_m = v_eff * (t_in + lead_s)  # how far it can walk by then, departing at SUMO time 0
    cross_m = road.l_max - ego_edge   # from the far kerb to the ego's lane
    full_m = to_kerb + cross_m
    start_l, to_go = None, full_m
    if walk_m < full_m:  # on the crosswalk: at its kerb, or already as far out as it walks by then
        start_l = round(ego_edge + min(walk_m, cross_m), 3)
        to_go = start_l - ego_edge
    depart = max(round(t_in + lead_s - to_go / v_eff, 1), 0.0) + 0.0  # on the SUMO step that gets it there in time
    t_in = depart - lead_s + to_go / v_eff
    t_next = t_in - (next_edge - ego_edge) / v_eff  # it reaches the next lane (the car's) then
    end = cw.near_s_m - leave if rng.random() < 0.5 else cw.far_s_m + leave
    walkers, plan = (), ()
    if not nobody:
        walkers = (WalkingPedestrian("threat.0", depart, "left", start, end, speed, start_l_m=start_l),)
        plan = (EmergingPedestrian("threat.0", "cross", round(max(t_in, 0.0), 4), round(t_reach - t_in, 4)),)

    # The car in the next lane: stopped at the crosswalk (2 m before it: SUMO's cars yield to the persons on it)
    # ``lead`` before the pedestrian reaches its lane, having cruised and then braked at THREAT_CAR_DECEL_MPS2; a car
    # with too little time for that comes slower (standing there already, at the least). It enters at t = 0 as far
    # back as that needs, or later at the road's start.
    t_stop = max(t_next - lead, 0.0)
    a = THREAT_CAR_DECEL_MPS2
    drawn_speed = car_speed
    car_speed = min(car_speed, a * t_stop)
    run_m = car_speed * t_stop - car_speed * car_speed / (2.0 * a)
    if run_m < THREAT_CAR_RUN_M and nobody:  # its stop needs a run-up: it arrives a little later
        run_m = THREAT_CAR_RUN_M
    elif run_m < THREAT_CAR_RUN_M:  # SUMO inserts no moving car that close to the crossing: it stands there already
        car_speed, run_m = 0.0, 0.0
    front0 = cw.near_s_m - 2.0 - run_m
    car_depart = 0.0
    entry = road.s_min + 10.0
    if front0 < entry:
        car_depart, front0 = round((entry - front0) / car_speed, 1), entry
    # (Its speed to the mm/s: SUMO refuses a departure speed above the maximum, and the bridge writes three decimals.)
    car = TrafficCar("threat_car", car_depart, round(car_speed, 3), lane="ego", lane_number=1,
                     max_speed_mps=round(drawn_speed, 3),
                     depart_pos_m=round(front0 - road.s_min, 3), keep_lane=True,
                     stop_s_m=cw.near_s_m - 1.0 if nobody else None, stop_duration_s=stop_s if nobody else 0.0)
    return Scenario("multiple_threat", seed, parked=None, walkers=walkers, traffic=(car,), ego_start_s_m=ego_s,
                    ego_start_speed_mps=ego_speed, emerging=plan)


def _poisson_times(rng: np.random.Generator, rate_per_s: float, horizon_s: float) -> list[float]:
    if rate_per_s <= 0.0:
        return []
    times, t = [], 0.0
    while True:
        t += rng.exponential(1.0 / rate_per_s)
        if t >= horizon_s:
            return times
        times.append(round(t, 1))  # on the 0.1 s SUMO step grid


def _sidewalk_s(rng: np.random.Generator, max_distance_m: float, crosswalk: PathBox) -> float:
    d = rng.uniform(2.0, max_distance_m)
    return float(crosswalk.s_min - d if rng.random() < 0.5 else crosswalk.s_max + d)
