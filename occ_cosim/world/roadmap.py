"""The map: what the road is, read once from the SUMO network with sumolib (no running SUMO needed).

A ``RoadMap`` holds the path frame the ego drives in, every lane (car lanes and sidewalks) as a path-frame box with
its SUMO lane id and shape, the drivable road, the crosswalks (their polygons and path-frame boxes) and the goal.
The loop, the lateral MPC, the occlusion grid, the footprints, the metrics, the plots and the SUMO bridge take their
geometry from it, so a second crosswalk or another straight road is a different network file, not new code
(docs/frames.md).

The path frame is the study's path (its origin is where the ego starts; its direction is the road's): the network
carries no notion of a path origin, so the frame is given and checked against the network: the ego lane's centre
line must run along l = 0. Coordinates in the network file carry 0.01 m; the path-frame bounds read from it are
rounded to that precision.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occ_cosim.core.geometry import PathBox, PathFrame

NET_PRECISION_M = 0.01  # netconvert writes coordinates with two decimals
DEFAULT_GOAL_S_M = 60.0  # the end of the study's path (its POMDP path is s in [0, 60])


class MapError(ValueError):
    """A network that does not fit the model (one line naming what is wrong)."""


def _r(v: float) -> float:
    return round(round(v / NET_PRECISION_M) * NET_PRECISION_M, 6)


@dataclass(frozen=True, eq=False)
class Lane:
    """One SUMO lane in the path frame. ``kind`` is ``car``, ``parking`` or ``sidewalk``; ``side`` is ``ego`` or
    ``opposing`` for car lanes (travelling towards +s or -s) and ``right`` or ``left`` of the ego for sidewalks and
    parking lanes. ``number`` counts a car lane's place in its direction from the kerb: 0 is the rightmost lane as
    its traffic drives (the ego's own lane on its side), 1 the next one to the left, ...; ``index`` is SUMO's."""

    id: str
    edge: str
    kind: str
    side: str
    box: PathBox
    shape_en: tuple[tuple[float, float], ...]
    width_m: float
    speed_mps: float = 0.0
    number: int = 0
    index: int = 0


@dataclass(frozen=True, eq=False)
class Crosswalk:
    """A pedestrian crossing across the road: its SUMO lane and edge, its polygon (world) and its path-frame box.
    ``near_s_m`` is the edge the ego reaches first (it drives towards +s)."""

    id: str
    edge: str
    box: PathBox
    polygon_en: np.ndarray  # (4, 2), counter-clockwise

    @property
    def near_s_m(self) -> float:
        return self.box.s_min

    @property
    def far_s_m(self) -> float:
        return self.box.s_max


@dataclass(frozen=True, eq=False)
class RoadMap:
    frame: PathFrame
    lanes: tuple[Lane, ...]
    crosswalks: tuple[Crosswalk, ...]
    goal_s_m: float
    net_file: Path

    @functools.cached_property
    def speed_limit_mps(self) -> float:
        """The ego lanes' speed limit (the desired speed): the lowest along the route."""
        return min(ln.speed_mps for ln in self.car_lanes("ego"))

    # -- what the rest of the program asks --------------------------------------------------------------------------
    def car_lanes(self, side: str, number: int | None = None) -> tuple[Lane, ...]:
        """Car lanes travelling the ego's way (``ego``) or towards it (``opposing``), in the order they drive them;
        only those of lane ``number`` (``Lane.number``) if given."""
        lanes = [ln for ln in self.lanes if ln.kind == "car" and ln.side == side
                 and (number is None or ln.number == number)]
        return tuple(sorted(lanes, key=lambda ln: (ln.box.s_min, ln.number), reverse=(side == "opposing")))

    @functools.cached_property
    def lanes_per_direction(self) -> dict[str, int]:
        """How many car lanes each direction has (the most along the route)."""
        return {side: 1 + max((ln.number for ln in self.lanes if ln.kind == "car" and ln.side == side), default=-1)
                for side in ("ego", "opposing")}

    @functools.cached_property
    def ego_lane(self) -> PathBox:
        """The ego's own lane: the rightmost car lane of its direction, along the whole route."""
        return _union(ln.box for ln in self.car_lanes("ego", 0))

    @functools.cached_property
    def next_lane(self) -> PathBox | None:
        """The lane left of the ego's in its own direction (None on a road with one lane each way)."""
        lanes = self.car_lanes("ego", 1)
        return _union(ln.box for ln in lanes) if lanes else None

    @functools.cached_property
    def opposing_lane(self) -> PathBox:
        """The opposing direction's lane next to the centre line: where the ego goes round a parked vehicle on a
        road with one lane each way, and where the cars that meet it come from."""
        return _union(ln.box for ln in self.car_lanes("opposing", self.lanes_per_direction["opposing"] - 1))

    @property
    def pass_lane(self) -> tuple[PathBox, bool]:
        """Where the ego goes round a vehicle parked in its lane, and whether that lane runs its own way: the next
        lane on a road with two or more lanes its way, else the opposing lane."""
        return (self.next_lane, True) if self.next_lane is not None else (self.opposing_lane, False)

    @functools.cached_property
    def parking_lanes(self) -> tuple[Lane, ...]:
        return tuple(ln for ln in self.lanes if ln.kind == "parking")

    @functools.cached_property
    def road(self) -> PathBox:
        """The drivable road: every car lane."""
        return _union(ln.box for ln in self.lanes if ln.kind == "car")

    @functools.cached_property
    def crosswalk_boxes(self) -> np.ndarray:
        """The crosswalks as (k, 4) path-frame boxes (s_min, s_max, l_min, l_max), read-only: the
        compiled crosswalk test reads them every SUMO step."""
        boxes = np.array([[cw.box.s_min, cw.box.s_max, cw.box.l_min, cw.box.l_max] for cw in self.crosswalks],
                         dtype=float).reshape(-1, 4)
        boxes.setflags(write=False)
        return boxes

    @functools.cached_property
    def sidewalks(self) -> tuple[Lane, ...]:
        return tuple(ln for ln in self.lanes if ln.kind == "sidewalk")

    @property
    def ego_route(self) -> tuple[str, ...]:
        return tuple(ln.edge for ln in self.car_lanes("ego", 0))

    @property
    def opposing_route(self) -> tuple[str, ...]:
        return tuple(ln.edge for ln in self.car_lanes("opposing", 0))

    def next_crosswalk(self, front_s_m: float, length_m: float) -> Crosswalk | None:
        """The first crosswalk a car with its front bumper at ``front_s_m`` has not cleared (its rear not past the
        far edge), or None."""
        return next((cw for cw in self.crosswalks if cw.far_s_m >= front_s_m - length_m), None)

    @property
    def crosswalk(self) -> Crosswalk:
        """The first crosswalk on the path (the study's scene has one)."""
        return min(self.crosswalks, key=lambda c: c.near_s_m)

    def lane_at(self, s_m: float, l_m: float) -> Lane | None:
        """The car or parking lane holding the point (s, l), or None."""
        for ln in self.lanes:
            b = ln.box
            if ln.kind != "sidewalk" and b.s_min <= s_m <= b.s_max and b.l_min <= l_m <= b.l_max:
                return ln
        return None

    def crosswalk_at(self, s_m: float) -> Crosswalk:
        """The crosswalk holding station ``s_m``, or the nearest one."""
        return min(self.crosswalks, key=lambda c: max(c.near_s_m - s_m, s_m - c.far_s_m, 0.0))

    def car_lane_holding(self, side: str, number: int, s_m: float) -> Lane | None:
        """Car lane ``number`` of the ``side`` direction (``car_lanes``) where it holds station ``s_m``; None where
        it has none there (a junction, a crosswalk, off the road)."""
        return next((ln for ln in self.car_lanes(side, number) if ln.box.s_min <= s_m <= ln.box.s_max), None)

    def ego_lane_number(self, s_m: float, l_m: float) -> int | None:
        """The number (``Lane.number``) of the ego direction's car lane holding the point (s, l), or None."""
        ln = next((ln for ln in self.car_lanes("ego") if ln.box.s_min <= s_m <= ln.box.s_max
                   and ln.box.l_min <= l_m <= ln.box.l_max), None)
        return None if ln is None else ln.number

    def on_road(self, s_m: float, l_m: float) -> bool:
        r = self.road
        return r.s_min <= s_m <= r.s_max and r.l_min <= l_m <= r.l_max

    def sidewalk_at(self, side: str, s_m: float) -> Lane:
        """The sidewalk lane on the ego's ``right`` or ``left`` that holds station ``s_m``."""
        for ln in self.sidewalks:
            if ln.side == side and ln.box.s_min - 1e-6 <= s_m <= ln.box.s_max + 1e-6:
                return ln
        raise MapError(f"no {side} sidewalk at s = {s_m:g} m (sidewalks: "
                       + ", ".join(f"{ln.side} [{ln.box.s_min:g}, {ln.box.s_max:g}]" for ln in self.sidewalks) + ")")

    def lane_position(self, lane: Lane, s_m: float, l_m: float | None = None) -> float:
        """The position along a lane's shape (SUMO's lane position) of the point at station ``s_m`` on the lane's
        centre (or at lateral ``l_m``)."""
        import sumolib

        l_m = 0.5 * (lane.box.l_min + lane.box.l_max) if l_m is None else l_m
        e, n = self.frame.to_world(s_m, l_m)
        pos = sumolib.geomhelper.polygonOffsetWithMinimumDistanceToPoint((e, n), lane.shape_en, perpendicular=False)
        return float(min(max(pos, 0.0), sumolib.geomhelper.polyLength(lane.shape_en)))


def _union(boxes) -> PathBox:
    boxes = list(boxes)
    return PathBox(min(b.s_min for b in boxes), max(b.s_max for b in boxes), min(b.l_min for b in boxes),
                   max(b.l_max for b in boxes))


# A vehicle standing (slower than STANDING_MPS) beside the ego, its front within STOPPED_BESIDE_M before a crosswalk:
# stopped, most likely, for somebody it hides (the multiple-threat crash; metrics' passed_stopped_vehicle, reach).
STOPPED_BESIDE_M = 5.0
STANDING_MPS = 0.5
ROAD_HALF_WIDTH_M = 30.0  # a lane farther than this from the path's line belongs to another street
# A lane that no car may drive in, which is not a sidewalk, and which the parked vehicles' class (custom1, the
# "parked" vType) or SUMO's delivery class may use, is a kerbside parking lane.
PARKING_CLASSES = ("custom1", "delivery")


def load_map(net_file: Path, frame: PathFrame, goal_s_m: float = DEFAULT_GOAL_S_M,
             route: tuple[str, ...] = ()) -> RoadMap:
    """Read a straight road with sidewalks and crossings along ``frame`` from a SUMO network (``occ_cosim.world.site``
    chooses the network and the frame). The road is every edge that runs along the frame's line (parallel to it,
    within ``ROAD_HALF_WIDTH_M``), the crosswalks those that cross one of its edges; other streets of the network
    are left out."""
    import sumolib

    net_file = Path(net_file)
    net = sumolib.net.readNet(str(net_file), withInternal=True, withPedestrianConnections=True)
    along = {e.getID() for e in net.getEdges() if _runs_along(frame, e)} | set(route)
    lanes, crosswalks = [], []
    for edge in net.getEdges(withInternal=True):
        function = edge.getFunction()
        if function == "" and edge.getID() not in along:
            continue
        if function == "crossing" and not {e.getID() for e in edge.getCrossingEdges()} & along:
            continue
        car_number = {ln.getIndex(): n for n, ln in enumerate(ln for ln in edge.getLanes() if ln.allows("passenger"))}
        for lane in edge.getLanes():
            shape = np.asarray(lane.getShape(), dtype=float)
            s, l = frame.to_path(shape[:, 0], shape[:, 1])
            half = 0.5 * lane.getWidth()
            if function == "crossing":
                # Runs across the road: its width is along s.
                box = PathBox(_r(float(np.mean(s)) - half), _r(float(np.mean(s)) + half), _r(float(np.min(l))),
                              _r(float(np.max(l))))
                e0, n0 = frame.to_world(np.array([box.s_min, box.s_max, box.s_max, box.s_min]),
                                        np.array([box.l_min, box.l_min, box.l_max, box.l_max]))
                crosswalks.append(Crosswalk(lane.getID(), edge.getID(), box, np.stack([e0, n0], axis=1)))
                continue
            if function != "":  # internal junction lanes and walking areas belong to no lane of the road
                continue
            direction = float(s[-1] - s[0])
            l_mid = float(np.mean(l))
            box = PathBox(_r(float(np.min(s))), _r(float(np.max(s))), _r(l_mid - half), _r(l_mid + half))
            if lane.allows("passenger"):
                kind, side = "car", ("ego" if direction > 0 else "opposing")
            elif lane.allows("pedestrian"):
                kind, side = "sidewalk", ("right" if l_mid < 0 else "left")
            elif any(lane.allows(c) for c in PARKING_CLASSES):
                kind, side = "parking", ("right" if l_mid < 0 else "left")
            else:
                continue
            lanes.append(Lane(lane.getID(), edge.getID(), kind, side, box, tuple(map(tuple, shape)), lane.getWidth(),
                              lane.getSpeed(), car_number.get(lane.getIndex(), 0), lane.getIndex()))
    roadmap = RoadMap(frame, tuple(lanes), tuple(sorted(crosswalks, key=lambda c: c.near_s_m)), float(goal_s_m),
                      net_file)
    _check(roadmap)
    return roadmap


def _runs_along(frame: PathFrame, edge) -> bool:
    shape = np.asarray(edge.getShape(), dtype=float)
    s, l = frame.to_path(shape[:, 0], shape[:, 1])
    ds, dl = float(s[-1] - s[0]), float(l[-1] - l[0])
    return abs(dl) <= 1e-3 * max(abs(ds), 1e-9) and float(np.max(np.abs(l))) <= ROAD_HALF_WIDTH_M


def _check(m: RoadMap) -> None:
    if not m.car_lanes("ego"):
        raise MapError(f"{m.net_file.name}: no car lane runs along the path frame's direction")
    if not m.sidewalks:
        raise MapError(f"{m.net_file.name}: the route has no sidewalk (give its edges sidewalkWidth, or lanes that "
                       f"allow pedestrians only)")
    if not m.crosswalks:
        raise MapError(f"{m.net_file.name}: the route has no crosswalk (a <crossing> across its edges)")
    centre = 0.5 * (m.ego_lane.l_min + m.ego_lane.l_max)
    if abs(centre) > 0.05:
        raise MapError(f"{m.net_file.name}: the ego lane's centre is at l = {centre:g} m; the path frame must run "
                       f"along it (|l| <= 0.05 m)")
    if not (m.road.s_min < m.goal_s_m <= m.road.s_max):
        raise MapError(f"goal_s_m must be in ({m.road.s_min:g}, {m.road.s_max:g}] m, on the road (got {m.goal_s_m!r})")
    for c in m.crosswalks:
        if not math.isfinite(c.box.length_m):
            raise MapError(f"crosswalk {c.id}: degenerate shape")

