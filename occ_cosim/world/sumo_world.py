"""The libsumo bridge: the only module that talks to SUMO.

``SumoWorld`` starts SUMO headless on its map's network (the site's: ``occ_cosim.world.site``), loads a
``Scenario`` into it, pushes the ego's pose each step and hands back plain data: the other actors' footprints as arrays, and SUMO's collision reports.

Conventions at the boundary (docs/frames.md): SUMO places a vehicle by its front-bumper centre and a walking
person by its front in the direction it faces, with navigational angles (degrees from North, clockwise). Inside the
program every pose is a footprint centre (or the ego's centre of gravity) with a Gerdes heading in radians.

libsumo runs one simulation per process and is not thread-safe, so this class refuses a second live instance in
the same process instead of letting libsumo silently replace the first; parallel batches use processes.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from occ_cosim.core import compiled
from occ_cosim.world import network
from occ_cosim.world.footprints import KIND_PERSON, KIND_VEHICLE, Footprints, remember_corners, remember_kinds
from occ_cosim.core.geometry import PathFrame, heading_unit, psi_to_sumo_angle_deg, sumo_angle_to_psi
from occ_cosim.core.params import EgoBody
from occ_cosim.world.roadmap import RoadMap
from occ_cosim.world.site import default_map
from occ_cosim.world.darting import darting_plan, heading_towards
from occ_cosim.world.scenario import PARKED_TYPES, Scenario, StandingPedestrian

EGO_ID = "ego"
# Two SUMO steps insert the actors before the loop starts, so SUMO's clock (and its FCD) runs this many steps
# ahead of the log's: the FCD at SUMO time t holds the pose of the log row at t - SETUP_STEPS x step.
SETUP_STEPS = 2
ONCOMING_DECEL_MPS2 = 4.5        # an oncoming car's braking for the ego in its lane (SUMO's default decel)
ONCOMING_MIN_GAP_M = 8.0         # it stops this far short of the ego: room for the ego to merge back in front
ONCOMING_LANE_OVERLAP_M = 0.2    # the ego's footprint this far into the opposing lane: in its way
SAME_WAY_MIN_GAP_M = 2.0         # a car of the ego's direction in the next lane stops this far behind the ego
PARKED_ID = "parked"
_ROUTE_EGO = "route_ego"            # the ego's direction
_ROUTE_OPPOSING = "route_opposing"  # oncoming traffic

_active_world: "SumoWorld | None" = None


class SumoWorldError(RuntimeError):
    pass


@dataclass(frozen=True)
class EgoPose:
    """The ego's centre of gravity in the world frame, Gerdes heading, and speed."""

    e_m: float
    n_m: float
    psi_rad: float
    speed_mps: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.e_m, self.n_m, self.psi_rad, self.speed_mps)):
            raise ValueError(f"EgoPose: all fields must be finite (got {self})")


@dataclass(frozen=True)
class CollisionReport:
    time_s: float
    collider: str
    victim: str
    kind: str  # SUMO's collision type: crossing, junctionPedestrian, collision, ...
    victim_is_person: bool


@dataclass(frozen=True)
class Snapshot:
    time_s: float
    footprints: Footprints
    collisions: tuple[CollisionReport, ...]  # reported during the step just taken


@dataclass(frozen=True)
class SumoWorldConfig:
    step_s: float = 0.1
    ego_body: EgoBody = field(default_factory=EgoBody)
    fcd_file: Path | None = None           # FCD output for replay (vehicles)
    person_fcd_file: Path | None = None    # persons in a file of their own
    collision_file: Path | None = None
    extra_args: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step_s) and 0.001 <= self.step_s <= 1.0):
            raise ValueError(f"SumoWorldConfig.step_s must be in [0.001, 1] s (got {self.step_s!r})")


def sumo_command(scenario: Scenario, config: SumoWorldConfig, net_file: Path, binary: str = "sumo") -> list[str]:
    """The SUMO command line for a scenario on a site's network (also used to replay a run in sumo-gui through
    traci)."""
    cmd = [network.sumo_binary(binary), "-n", str(net_file), "-a", str(network.VTYPES_FILE),
           "--step-length", f"{config.step_s:g}", "--seed", str(scenario.seed),
           # docs/scenarios.md: car-person hits on the crossing are only reported with junction checks; warn instead of
           # teleporting (the external ego must stay where the model puts it); never teleport stuck cars.
           "--collision.check-junctions", "true", "--collision.action", "warn",
           "--intermodal-collision.action", "warn", "--time-to-teleport", "-1",
           # Standing pedestrians must not be declared jammed (jammed persons register no collisions).
           "--pedestrian.model", "striping", "--pedestrian.striping.jamtime.crossing", "1e6",
           "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true"]
    if config.fcd_file is not None:
        cmd += ["--fcd-output", str(config.fcd_file)]
    if config.person_fcd_file is not None:
        cmd += ["--person-fcd-output", str(config.person_fcd_file)]
    if config.collision_file is not None:
        cmd += ["--collision-output", str(config.collision_file)]
    return cmd + list(config.extra_args)


def _through_links(config: SumoWorldConfig) -> tuple[SumoWorldConfig, Path | None]:
    """The config with its output files reachable by SUMO. SUMO takes an output file name with a ':' in it for
    host:port, a socket to write to, so a run directory such as ``runs/12:30`` could not take its FCD. Each folder of
    such a file is reached instead through a symbolic link without ':', in a temporary folder (returned, to be
    removed when SUMO has closed its files); SUMO writes through it into the folder itself."""
    outputs = {f: getattr(config, f) for f in ("fcd_file", "person_fcd_file", "collision_file")}
    colon = {f: path for f, path in outputs.items() if path is not None and ":" in str(path)}
    if not colon:
        return config, None
    named = next((p for p in colon.values() if ":" in p.name), None)
    if named is not None:
        raise SumoWorldError(f"SUMO cannot write to a file whose name has ':' in it ({named.name}): rename it")
    links = Path(tempfile.mkdtemp(prefix="occ-cosim-sumo-out-"))
    by_folder: dict[Path, Path] = {}
    try:
        if ":" in str(links):
            raise SumoWorldError(f"SUMO cannot write to a path with ':' in it ({next(iter(colon.values())).parent}), "
                                 f"and the temporary folder {links.parent} has one too: set TMPDIR to a folder "
                                 "without ':'")
        for path in colon.values():
            folder = path.parent.resolve()
            if folder not in by_folder:
                by_folder[folder] = links / f"d{len(by_folder)}"
                by_folder[folder].symlink_to(folder, target_is_directory=True)
    except BaseException:
        shutil.rmtree(links, ignore_errors=True)
        raise
    return replace(config, **{f: by_folder[p.parent.resolve()] / p.name for f, p in colon.items()}), links


def sidewalk_edge_pos(roadmap: RoadMap, side: str, s_m: float) -> tuple[str, float]:
    """The sidewalk edge and position along it for a path-frame station on the given side of the road."""
    lane = roadmap.sidewalk_at(side, s_m)
    return lane.edge, roadmap.lane_position(lane, s_m)


class SumoWorld:
    """A running SUMO simulation of one scenario. Use as a context manager; it always closes SUMO."""

    def __init__(self, scenario: Scenario, ego: EgoPose, config: SumoWorldConfig | None = None,
                 roadmap: RoadMap | None = None, binary: str = "sumo") -> None:
        self.map = roadmap or default_map()
        self.scenario = scenario.check_on(self.map)
        self.config = config or SumoWorldConfig()
        self.frame = self.map.frame
        self._crossing_edges = {c.edge for c in self.map.crosswalks}
        self._binary = binary
        self._initial_ego = ego
        self._traci = None
        self._links: Path | None = None  # see _through_links
        self._paused_until: dict[str, float] = {}
        self._pause_done: set[str] = set()
        self._walkers = {w.id: w for w in scenario.walkers}
        self._oncoming = {c.id for c in scenario.traffic if c.lane == "opposing"}
        self._same_way = {c.id for c in scenario.traffic if c.lane == "ego" and c.lane_number >= 1}
        self._yielding: set[str] = set()  # oncoming cars the bridge holds back for the ego
        self._person_ids: set[str] = {p.id for p in scenario.persons}
        self._collisions: list[CollisionReport] = []
        self._sizes: dict[str, tuple[float, float]] = {}  # (length, width) of each object: read once, they never change

    # -- life cycle ---------------------------------------------------------------------------------------------
    def __enter__(self) -> "SumoWorld":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        global _active_world
        if _active_world is not None:
            raise SumoWorldError("a SUMO simulation is already running in this process (libsumo allows one per "
                                 "process); close it first or run the next one in another process")
        if self._binary == "sumo":
            import libsumo as traci
        else:  # sumo-gui for replays goes through the socket client
            import traci
        self._traci = traci
        _active_world = self
        try:
            config, self._links = _through_links(self.config)
            traci.start(sumo_command(self.scenario, config, self.map.net_file, self._binary))
            self._load_scenario()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        global _active_world
        if self._traci is not None and _active_world is self:
            try:
                self._traci.close()
            except Exception:  # already closed by SUMO itself
                pass
        if _active_world is self:
            _active_world = None
        self._traci = None
        if self._links is not None:  # SUMO has closed its files: the links are no longer needed
            shutil.rmtree(self._links, ignore_errors=True)
            self._links = None

    @property
    def time_s(self) -> float:
        return float(self._traci.simulation.getTime())

    # -- loading ------------------------------------------------------------------------------------------------
    def _load_scenario(self) -> None:
        t = self._traci
        t.route.add(_ROUTE_EGO, list(self.map.ego_route))
        t.route.add(_ROUTE_OPPOSING, list(self.map.opposing_route))
        sc = self.scenario
        for pv in sc.parked_vehicles:
            self._add_parked(pv)
        for ped in sc.standing:
            self._add_standing(ped)
        for d in sc.darting:
            self._add_darting(d)
        for w in sc.walkers:
            edge, pos = sidewalk_edge_pos(self.map, w.from_side, w.start_s_m)
            tid = f"ped_{w.id}"
            t.vehicletype.copy("ped", tid)
            t.vehicletype.setLength(tid, w.length_m)
            t.vehicletype.setWidth(tid, w.width_m)
            if w.start_l_m is not None:  # already on the crossing (its lane runs from the left kerb, towards -l)
                edge, pos = self.map.crosswalk.edge, self.map.crosswalk.box.l_max - w.start_l_m
            t.person.add(w.id, edge, pos, depart=w.depart_s, typeID=tid)
            if w.crosses:  # one walk over the crossing to the far sidewalk
                end_edge, end_pos = sidewalk_edge_pos(self.map, "left" if w.from_side == "right" else "right",
                                                      w.end_s_m)
                t.person.appendWalkingStage(w.id, [edge, end_edge], arrivalPos=end_pos)
            else:  # along its own sidewalk: to its pause station (if any), then on to its end
                for s_m in ((w.pause_at_s_m,) if w.pause_at_s_m is not None else ()) + (w.end_s_m,):
                    to_edge, to_pos = sidewalk_edge_pos(self.map, w.from_side, s_m)
                    t.person.appendWalkingStage(w.id, [edge] if to_edge == edge else [edge, to_edge],
                                                arrivalPos=to_pos)
                    edge = to_edge
            t.person.setSpeed(w.id, w.speed_mps)
        for car in sc.traffic:
            first = self.map.car_lanes(car.lane, car.lane_number)[0]
            route, pos = _ROUTE_OPPOSING if car.lane == "opposing" else _ROUTE_EGO, f"{car.depart_pos_m:g}"
            s_depart = first.box.s_min + car.depart_pos_m
            if car.lane == "ego" and s_depart > first.box.s_max:  # beyond its route's first edge: from the one there
                first = self.map.car_lane_holding("ego", car.lane_number, s_depart)  # check_on: there is one
                route, pos = f"route_{car.id}", f"{self.map.lane_position(first, s_depart):.3f}"
                edges = list(self.map.ego_route)
                t.route.add(route, edges[edges.index(first.edge):])
            t.vehicle.add(car.id, route, typeID="car", depart=f"{car.depart_s:.1f}", departPos=pos,
                          departSpeed=f"{car.speed_mps:.3f}", departLane=str(first.index))
            t.vehicle.setMaxSpeed(car.id, max(car.speed_mps if car.max_speed_mps is None else car.max_speed_mps, 0.1))
            if car.keep_lane:
                t.vehicle.setLaneChangeMode(car.id, 0)
            if car.stop_s_m is not None:  # it stops there once, for its own reasons
                lane = next(ln for ln in self.map.car_lanes(car.lane, car.lane_number)
                            if ln.box.s_min <= car.stop_s_m <= ln.box.s_max)
                t.vehicle.setStop(car.id, lane.edge, pos=self.map.lane_position(lane, car.stop_s_m),
                                  laneIndex=lane.index, duration=car.stop_duration_s)
        self._insert_ego(self._initial_ego)
        self._traci.simulationStep()  # the first of the SETUP_STEPS
        for pv in sc.parked_vehicles:
            # Shift each parked vehicle sideways to its exact place; with speed 0 it stays there.
            ahead = self._parked_lane(pv)[1]
            self._move_vehicle(pv.id, *self.frame.to_world(pv.box.s_max if ahead else pv.box.s_min, pv.box.center[1]),
                               self.frame.heading_rad if ahead else self.frame.heading_rad + math.pi)
        for ped in sc.standing:
            self._hold_standing(ped)
        self._move_darting(self.time_s + self.config.step_s)
        self._traci.simulationStep()  # the second
        self._collect_collisions()

    def _parked_lane(self, pv) -> tuple:
        """The lane a parked vehicle stands in (its centre's; the ego lane if it is on none) and whether it faces
        the ego's way (+s: a car lane of the ego's direction, or the right parking lane)."""
        lane = self.map.lane_at(pv.box.s_max, pv.box.center[1]) or self.map.car_lanes("ego", 0)[0]
        return lane, lane.side in ("ego", "right")

    def _add_parked(self, pv) -> None:
        """A parked vehicle on its lane's edge (custom1, the parked types' class, may stand on a car lane and on a
        parking lane), its front at its place, held at speed 0: it stays there, and blocks SUMO traffic in a car
        lane."""
        t = self._traci
        lane, ahead = self._parked_lane(pv)
        if pv.id == PARKED_ID:  # the occluder: on the ego's route, as it always was
            route, type_id = _ROUTE_EGO, "parked"
            first = self.map.car_lanes("ego", 0)[0]
            lane = first if lane.kind == "car" and lane.side == "ego" else lane
        else:
            route, type_id = f"route_{pv.id}", PARKED_TYPES[pv.kind]
            t.route.add(route, [lane.edge])
        pos = self.map.lane_position(lane, pv.box.s_max if ahead else pv.box.s_min)
        extra = {} if pv.id == PARKED_ID and lane.kind == "car" else {"departLane": str(lane.index)}
        t.vehicle.add(pv.id, route, typeID=type_id, depart="now", departPos=f"{pos:.4f}", departSpeed="0", **extra)
        t.vehicle.setLength(pv.id, pv.box.length_m)
        t.vehicle.setWidth(pv.id, pv.box.width_m)
        t.vehicle.setSpeedMode(pv.id, 0)
        t.vehicle.setLaneChangeMode(pv.id, 0)
        t.vehicle.setSpeed(pv.id, 0.0)

    def _add_standing(self, ped: StandingPedestrian) -> None:
        t = self._traci
        tid = f"ped_{ped.id}"
        t.vehicletype.copy("ped_scripted", tid)
        t.vehicletype.setLength(tid, ped.length_m)
        t.vehicletype.setWidth(tid, ped.width_m)
        near = self.map.crosswalk_at(ped.s_m).near_s_m
        edge, pos = sidewalk_edge_pos(self.map, "right", near - 1.0)
        end_edge, end_pos = sidewalk_edge_pos(self.map, "left", near - 2.0)
        t.person.add(ped.id, edge, pos, depart=0.0, typeID=tid)
        t.person.appendWalkingStage(ped.id, [edge, end_edge], arrivalPos=end_pos)

    def _hold_standing(self, ped: StandingPedestrian) -> None:
        """Put a standing pedestrian on the crossing, facing along the crossing lane, and freeze it (speed 0)."""
        # The crossing lane runs from the left side to the right side (towards -l): SUMO reports a person moved
        # onto it with that heading, so we place it facing that way and its reported front stays consistent.
        psi = heading_towards(self.frame, -1.0)  # heading of -l
        ce, cn = self.frame.to_world(ped.s_m, ped.l_m)
        fe, fn = heading_unit(psi)
        t = self._traci
        t.person.moveToXY(ped.id, self.map.crosswalk_at(ped.s_m).edge, ce + 0.5 * ped.length_m * fe,
                          cn + 0.5 * ped.length_m * fn, angle=psi_to_sumo_angle_deg(psi), keepRoute=2)
        t.person.setSpeed(ped.id, 0.0)

    def _add_darting(self, d) -> None:
        """A dart-out person: on its nearer sidewalk at its station, with a walk along it that it never makes (held
        at speed 0, moved to its plan's pose at every step: ``_move_darting``)."""
        t = self._traci
        tid = f"ped_{d.id}"
        t.vehicletype.copy("ped_scripted", tid)
        t.vehicletype.setLength(tid, d.size_m)
        t.vehicletype.setWidth(tid, d.size_m)
        side = "right" if d.start_l_m < self.map.road.center[1] else "left"
        edge, pos = sidewalk_edge_pos(self.map, side, d.s_m)
        end_edge, end_pos = sidewalk_edge_pos(self.map, side, d.s_m + (1.0 if side == "right" else -1.0))
        t.person.add(d.id, edge, pos, depart=0.0, typeID=tid)
        t.person.appendWalkingStage(d.id, [edge] if end_edge == edge else [edge, end_edge], arrivalPos=end_pos)

    def _move_darting(self, sumo_time_s: float) -> None:
        """Put each dart-out person at its plan's pose for the snapshot at SUMO time ``sumo_time_s``, facing the way
        it walks (SUMO reports a person by its front). The loop's t = 0 is the snapshot after the SETUP_STEPS and its
        own first step (``SUMO_CLOCK_OFFSET_S`` at the 0.1 s step)."""
        if not self.scenario.darting:
            return
        t, frame = self._traci, self.frame
        t_episode = sumo_time_s - (SETUP_STEPS + 1) * self.config.step_s
        for d in self.scenario.darting:
            l_m, way = d.l_at(t_episode)
            psi = heading_towards(frame, way)
            ce, cn = frame.to_world(d.s_m, l_m)
            fe, fn = heading_unit(psi)
            half = 0.5 * d.size_m
            t.person.moveToXY(d.id, "", ce + half * fe, cn + half * fn, angle=psi_to_sumo_angle_deg(psi),
                              keepRoute=2)
            t.person.setSpeed(d.id, 0.0)

    def _insert_ego(self, ego: EgoPose) -> None:
        t = self._traci
        t.vehicle.add(EGO_ID, _ROUTE_EGO, typeID="ego", depart="now", departPos="0",
                      departSpeed=f"{max(ego.speed_mps, 0.0):.6f}")
        t.vehicle.setSpeedMode(EGO_ID, 0)
        t.vehicle.setLaneChangeMode(EGO_ID, 0)
        self._push_ego(ego)

    # -- stepping -----------------------------------------------------------------------------------------------
    def _move_vehicle(self, vid: str, cg_e: float, cg_n: float, psi_rad: float, front_offset_m: float = 0.0) -> None:
        fe, fn = heading_unit(psi_rad)
        self._traci.vehicle.moveToXY(vid, "", -1, cg_e + front_offset_m * fe, cg_n + front_offset_m * fn,
                                     angle=psi_to_sumo_angle_deg(psi_rad), keepRoute=2)

    def _push_ego(self, ego: EgoPose) -> None:
        self._move_vehicle(EGO_ID, ego.e_m, ego.n_m, ego.psi_rad, self.config.ego_body.cg_to_front_m)
        self._traci.vehicle.setSpeed(EGO_ID, max(ego.speed_mps, 0.0))

    def step(self, ego: EgoPose) -> Snapshot:
        """Move the ego to ``ego`` and advance SUMO by one step; return what SUMO then holds."""
        if self._traci is None:
            raise SumoWorldError("SumoWorld.step: the simulation is not running")
        self._push_ego(ego)
        self._yield_to_ego(ego)
        self._same_way_yield(ego)
        self._move_darting(self.time_s + self.config.step_s)
        self._traci.simulationStep()
        self._apply_pauses()
        new = self._collect_collisions()
        return Snapshot(self.time_s, self.footprints(), new)

    def _yield_to_ego(self, ego: EgoPose) -> None:
        """Oncoming cars brake for the ego when it is in their lane ahead of them (going round the parked vehicle,
        or waiting there at the crosswalk). SUMO's car following does not see it there: the ego is mapped onto its
        own route's lane. Each such car gets the speed that stops it ``ONCOMING_MIN_GAP_M`` short of the ego's
        footprint (of the parked vehicle's far end plus a car length, while the ego is behind or beside it; of the
        ego itself for a car already past that point, one that was standing there while the ego pulled out) at
        ``ONCOMING_DECEL_MPS2`` (SUMO's default car decelerates at 4.5 m/s^2); released to SUMO's own driving
        once the ego is out of its way or the car is beside it."""
        if not self._oncoming:
            return
        t, lane, body = self._traci, self.map.opposing_lane, self.config.ego_body
        corners = body.corners(ego.e_m, ego.n_m, ego.psi_rad)
        es, el = self.frame.to_path(corners[:, 0], corners[:, 1])
        in_lane = el.max() > lane.l_min + ONCOMING_LANE_OVERLAP_M
        if not in_lane and not self._yielding:
            return  # in its own lane, and nobody held back: nothing to do
        # Behind or beside the parked vehicle, the ego needs the lane up to past it to merge back: keep that free.
        ego_front = clear_to = float(es.max())
        parked = self.scenario.parked
        if parked is not None and clear_to < parked.s_max + ONCOMING_MIN_GAP_M:
            clear_to = parked.s_max + body.length_m
        present = set(t.vehicle.getIDList())
        for vid in sorted(self._oncoming & present):
            front_s, _ = self.frame.to_path(*t.vehicle.getPosition(vid))  # it drives towards -s: front is its min
            front_s = float(front_s)
            gap = front_s - (clear_to if front_s > clear_to else ego_front)
            if in_lane and front_s > ego_front - 1.0:  # not yet beside the ego
                v = math.sqrt(2.0 * ONCOMING_DECEL_MPS2 * max(gap - ONCOMING_MIN_GAP_M, 0.0))
                if v < t.vehicle.getAllowedSpeed(vid):
                    t.vehicle.slowDown(vid, v, self.config.step_s)
                    self._yielding.add(vid)
                    continue
            if vid in self._yielding:
                t.vehicle.setSpeed(vid, -1.0)  # back to SUMO's own driving
                self._yielding.discard(vid)

    def _same_way_yield(self, ego: EgoPose) -> None:
        """Cars driving the ego's way in the next lane brake for the ego when its footprint is in their lane ahead
        of them (going round a parked vehicle on a multi-lane road): SUMO maps the ego onto the lane its centre is in
        and does not see it in theirs. Each such car behind it gets the speed that stops it ``SAME_WAY_MIN_GAP_M``
        short of the ego's rear at ``ONCOMING_DECEL_MPS2``; released to SUMO's driving once the ego is out of its
        lane."""
        if not self._same_way or self.map.next_lane is None:
            return
        t, lane, body = self._traci, self.map.next_lane, self.config.ego_body
        corners = body.corners(ego.e_m, ego.n_m, ego.psi_rad)
        es, el = self.frame.to_path(corners[:, 0], corners[:, 1])
        in_lane = el.max() > lane.l_min + ONCOMING_LANE_OVERLAP_M and el.min() < lane.l_max
        if not in_lane and not self._yielding:
            return
        ego_rear, ego_front = float(es.min()), float(es.max())
        for vid in sorted(self._same_way & set(t.vehicle.getIDList())):
            front_s, _ = self.frame.to_path(*t.vehicle.getPosition(vid))  # it drives towards +s: front is its max
            if in_lane and float(front_s) < ego_front:  # behind the ego, or beside it
                v = math.sqrt(2.0 * ONCOMING_DECEL_MPS2 * max(ego_rear - float(front_s) - SAME_WAY_MIN_GAP_M, 0.0))
                if v < t.vehicle.getAllowedSpeed(vid):
                    t.vehicle.slowDown(vid, v, self.config.step_s)
                    self._yielding.add(vid)
                    continue
            if vid in self._yielding:
                t.vehicle.setSpeed(vid, -1.0)
                self._yielding.discard(vid)

    def _apply_pauses(self) -> None:
        """Walkers who pause stop once on the crossing past their pause point (a walker who does not cross: once it
        has reached its station ``pause_at_s_m``, the end of its first walk) and walk on after the pause."""
        if not self._walkers:
            return
        t = self._traci
        now = self.time_s
        for pid, until in list(self._paused_until.items()):
            if now >= until:
                t.person.setSpeed(pid, self._walkers[pid].speed_mps)
                del self._paused_until[pid]
        for pid in t.person.getIDList():
            w = self._walkers.get(pid)
            if w is None or w.pause_s <= 0.0 or pid in self._pause_done:
                continue
            if not w.crosses:
                crossed = t.person.getRemainingStages(pid) <= 1  # its first walk is done: it is at its station
            elif t.person.getRoadID(pid) not in self._crossing_edges:
                continue
            else:
                _, l_m = self.frame.to_path(*t.person.getPosition(pid))
                crossed = l_m >= w.pause_l_m if w.from_side == "right" else l_m <= w.pause_l_m
            if crossed:
                t.person.setSpeed(pid, 0.0)
                self._paused_until[pid] = now + w.pause_s
                self._pause_done.add(pid)

    def _collect_collisions(self) -> tuple[CollisionReport, ...]:
        now = self.time_s
        new = tuple(CollisionReport(now, c.collider, c.victim, c.type, c.victim in self._person_ids
                                    or c.victimType.startswith("ped"))
                    for c in self._traci.simulation.getCollisions())
        self._collisions.extend(new)
        return new

    def ego_pose_reported(self) -> EgoPose:
        """The ego's centre-of-gravity pose as SUMO reports it (front bumper and angle converted back)."""
        t = self._traci
        fe_m, fn_m = t.vehicle.getPosition(EGO_ID)
        psi = sumo_angle_to_psi(t.vehicle.getAngle(EGO_ID))
        ue, un = heading_unit(psi)
        d = self.config.ego_body.cg_to_front_m
        return EgoPose(fe_m - d * ue, fn_m - d * un, psi, t.vehicle.getSpeed(EGO_ID))

    @property
    def collisions(self) -> tuple[CollisionReport, ...]:
        """Every collision SUMO reported so far."""
        return tuple(self._collisions)

    # -- reading back -------------------------------------------------------------------------------------------
    def footprints(self) -> Footprints:
        """Footprints of every vehicle except the ego and of every person currently in the network."""
        t, sizes = self._traci, self._sizes
        ids, kind, rows = [], [], []
        for vid in t.vehicle.getIDList():
            if vid == EGO_ID:
                continue
            size = sizes.get(vid) or sizes.setdefault(vid, (t.vehicle.getLength(vid), t.vehicle.getWidth(vid)))
            ids.append(vid)
            kind.append(KIND_VEHICLE)
            rows.append((*t.vehicle.getPosition(vid), t.vehicle.getAngle(vid), *size, t.vehicle.getSpeed(vid)))
        n_vehicles = len(ids)
        for pid in t.person.getIDList():
            size = sizes.get(pid) or sizes.setdefault(pid, (t.person.getLength(pid), t.person.getWidth(pid)))
            ids.append(pid)
            kind.append(KIND_PERSON)
            # A person's velocity comes from its sightings (the loop).
            rows.append((*t.person.getPosition(pid), t.person.getAngle(pid), *size, 0.0))
        arr = np.array(rows, dtype=float).reshape(-1, 6)
        f = self.frame
        ce, cn, psi, corners, on_cw = compiled.sumo_footprints(arr, f.origin_e_m, f.origin_n_m, f.dir_e, f.dir_n,
                                                               f.left_e, f.left_n, self.map.crosswalk_boxes)
        fp = Footprints(tuple(ids), np.array(kind, dtype=np.int8), ce, cn, psi, arr[:, 3].copy(), arr[:, 4].copy(),
                        on_cw, arr[:, 5].copy())
        remember_corners(fp, corners)
        remember_kinds(fp, n_vehicles)
        return fp

    def lane_boxes(self) -> dict[str, dict]:
        """Every normal lane (car lanes and sidewalks) and the crossing as path-frame boxes, read from SUMO."""
        t = self._traci
        crossings = {c.id for c in self.map.crosswalks}
        out = {}
        for lane in t.lane.getIDList():
            if lane.startswith(":") and lane not in crossings:
                continue
            shape = np.array(t.lane.getShape(lane))
            s, l = self.frame.to_path(shape[:, 0], shape[:, 1])
            half = 0.5 * t.lane.getWidth(lane)
            if lane in crossings:  # runs across the road: its width is along s
                box = (float(np.mean(s)) - half, float(np.mean(s)) + half, float(np.min(l)), float(np.max(l)))
            else:
                box = (float(np.min(s)), float(np.max(s)), float(np.mean(l)) - half, float(np.mean(l)) + half)
            out[lane] = dict(zip(("s_min", "s_max", "l_min", "l_max"), (round(v, 4) for v in box)))
        return out

    def describe(self) -> dict:
        """The scenario as SUMO holds it, in the path frame (read back from SUMO, not from the scenario)."""
        lanes = self.lane_boxes()
        fp = self.footprints()
        parked, standing = None, []
        also = {pv.id: pv for pv in self.scenario.also_parked}
        persons = []
        s, l = self.frame.to_path(fp.center_e_m, fp.center_n_m)
        s, l = np.atleast_1d(s), np.atleast_1d(l)
        for k, aid in enumerate(fp.ids):
            if aid == PARKED_ID:
                parked = _box_dict(self.frame, fp.corners()[k])
            elif aid in also:
                standing.append({"id": aid, "kind": also[aid].kind, **_box_dict(self.frame, fp.corners()[k])})
            elif fp.kind[k] == KIND_PERSON:
                persons.append({"id": aid, "s": round(float(s[k]), 4), "l": round(float(l[k]), 4)})
        vehicles = []
        v_s = fp.speed_along_mps(self.frame.heading_rad)
        for k, aid in enumerate(fp.ids):
            if fp.kind[k] == KIND_VEHICLE and aid != PARKED_ID and aid not in also:
                vehicles.append({"id": aid, "s": round(float(s[k]), 4), "l": round(float(l[k]), 4),
                                 "v_s_mps": round(float(v_s[k]), 4)})
        walkers = {w.id: w for w in self.scenario.walkers}
        emerging = []
        for e in self.scenario.emerging:  # the schedule (the scenario's), not read back: most depart later
            w = walkers[e.id]
            item = {"id": e.id, "behaviour": e.behaviour, "depart_s": w.depart_s,
                    "planned_step_on_s": e.planned_step_on_s, "ego_time_to_crosswalk_s": e.ego_time_to_crosswalk_s,
                    "start_s": round(w.start_s_m, 4), "end_s": round(w.end_s_m, 4),
                    "speed_mps": round(w.speed_mps, 4)}
            if e.behaviour == "stand":
                item.update(pause_s=round(w.pause_s, 4), pause_l=round(w.pause_l_m, 4))
            elif e.behaviour == "wait":
                item.update(wait_s=round(w.pause_s, 4), wait_at_s=round(w.pause_at_s_m, 4))
            emerging.append(item)
        return {
            "scenario": self.scenario.name,
            "seed": self.scenario.seed,
            "time_s": round(self.time_s, 3),
            "crosswalk": lanes.pop(self.map.crosswalk.id),
            "parked_vehicle": parked,
            "other_parked_vehicles": standing,
            # Where the loop starts the ego (its centre of gravity, on the ego lane's centre, heading along the road):
            # the scenario's, not read back (SUMO has driven it on at its speed for the second loading step).
            "ego_start": {"s": round(self.scenario.ego_start_s_m, 4), "l": 0.0,
                          "speed_mps": round(self.scenario.ego_start_speed_mps, 4)},
            "lanes": lanes,
            "pedestrians": persons,
            "pedestrians_scheduled": len(self.scenario.walkers),
            "cars_scheduled": len(self.scenario.traffic),
            # Every car, as scheduled (depart on SUMO's clock, entering at its route's start), and those in the
            # network now, read back with their speed along s (oncoming: negative).
            "cars": [{"id": c.id, "lane": c.lane, "depart_s": round(c.depart_s, 3), "speed_mps": round(c.speed_mps, 4)}
                     for c in self.scenario.traffic],
            "vehicles": vehicles,
            # Depart and planned step-on times: depart_s on SUMO's clock (as every departure), the planned step-on
            # time on the episode's (SUMO's minus 0.3 s); for a kerb-waiter, when it reaches the kerb.
            "emerging": emerging,
            # The dart-outs' scripted paths (the episode's clock), the time each would enter the ego lane.
            "darting": [darting_plan(d, self.scenario, self.map) for d in self.scenario.darting],
        }


def _box_dict(frame: PathFrame, corners_en: np.ndarray) -> dict:
    s, l = frame.to_path(corners_en[:, 0], corners_en[:, 1])
    return {"s_min": round(float(s.min()), 4), "s_max": round(float(s.max()), 4),
            "l_min": round(float(l.min()), 4), "l_max": round(float(l.max()), 4)}


def start_pose(frame: PathFrame | None = None, s_m: float = 0.0, l_m: float = 0.0,
               speed_mps: float = 0.0) -> EgoPose:
    """The ego's centre of gravity at (s, l), heading along the road (the study starts it at rest at s = l = 0)."""
    frame = frame or default_map().frame
    e, n = frame.to_world(s_m, l_m)
    return EgoPose(e, n, frame.heading_rad, speed_mps)
