"""The co-simulation loop (DESIGN.md's flow): SUMO step -> perception -> policy -> speed and lateral control ->
vehicle integration -> ego pose back into SUMO. The loop owns time.

Rates (``LoopConfig``): the vehicle and the speed controller run every ``control_dt_s`` (0.01 s); the lateral MPC
every ``mpc_period_s`` (0.1 s; between solves the plan's steer is followed in time; paused while the car is held
at rest); SUMO steps every ``sumo_step_s`` (0.1 s) and perception runs on each SUMO step; the speed policy decides
every ``decision_period_s`` (0.5 s, the POMDP's decision period, the same for every policy so they are compared
fairly).

Without a world (``occ-cosim drive``) the same loop runs the controllers and the vehicle alone: the obstacles are
the scenario's parked vehicle, the policy a fixed scale, and an optional stop at the crosswalk stands in for a known
pedestrian.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from occ_cosim.footprints import KIND_PERSON, KIND_VEHICLE, Footprints
from occ_cosim.geometry import PathBox, PathFrame, box_corners, box_distance_to_polygons, path_bounds_of_points
from occ_cosim.mpc import LateralMpc, MpcParams
from occ_cosim.occupancy import GridSpec, OcclusionGrid
from occ_cosim.params import EgoBody, check_ranges
from occ_cosim.scenario import CROSSWALK, Scenario
from occ_cosim.speed import SpeedController, SpeedParams
from occ_cosim.sumo_world import EgoPose  # plain data; importing the bridge does not start SUMO
from occ_cosim.vehicle import PSI, UX, Vehicle, VehicleParams
from policies.speed_policies import PolicyInput, SpeedPolicy

COUNT_FIELDS = {"whole": "n_unobservable", "road": "n_unobservable_road", "ego_lane": "n_unobservable_ego_lane"}


@dataclass(frozen=True)
class LoopConfig:
    duration_s: float = 15.0
    control_dt_s: float = 0.01
    mpc_period_s: float = 0.1
    sumo_step_s: float = 0.1
    decision_period_s: float = 0.5
    goal_s_m: float = 60.0            # the POMDP path's end
    count: str = "whole"              # which unobservable count the policy sees: whole, road, ego_lane
    plan_record_period_s: float = 0.1  # MPC plans kept for the overview figure
    pause_mpc_below_mps: float = 0.05  # the MPC pauses while the car is held at rest below this speed

    def __post_init__(self) -> None:
        if self.count not in COUNT_FIELDS:
            raise ValueError(f"LoopConfig.count must be one of {', '.join(COUNT_FIELDS)} (got {self.count!r})")
        check_ranges(self, (("duration_s", 0.01, 3600.0), ("control_dt_s", 0.001, 0.1), ("goal_s_m", 1.0, 99.0),
                            ("pause_mpc_below_mps", 0.0, 1.0)))
        for name in ("mpc_period_s", "sumo_step_s", "decision_period_s", "plan_record_period_s"):
            v = getattr(self, name)
            ratio = v / self.control_dt_s if math.isfinite(v) and v > 0 else -1.0
            if not (1.0 - 1e-9 <= ratio <= 1e5 and abs(ratio - round(ratio)) < 1e-6):
                raise ValueError(f"LoopConfig.{name} must be a positive whole multiple of control_dt_s = "
                                 f"{self.control_dt_s:g} s (got {v!r})")

    def every(self, period_s: float) -> int:
        return int(round(period_s / self.control_dt_s))

    @property
    def n_steps(self) -> int:
        return int(round(self.duration_s / self.control_dt_s))


@dataclass
class EpisodeResult:
    """What one episode leaves behind: the per-step log (columns of equal length), the MPC plans recorded for the
    figure, the collisions SUMO reported, and bookkeeping the metrics need."""

    log: dict[str, np.ndarray]
    plans: list[dict]
    sumo_collisions: list
    parked: PathBox | None
    scenario: Scenario | None
    policy: str
    wall_s: float
    person_tracks: list[dict] = field(default_factory=list)  # persons' footprints at each SUMO step (figures)
    timing_s: dict = field(default_factory=dict)  # wall time per stage of the loop (where the time goes)
    # Wall times are kept out of the log, so that the log depends on the seed only.
    mpc_solve_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))


class FixedScalePolicy(SpeedPolicy):
    """A constant scale (the drive sandbox)."""

    name = "fixed"

    def __init__(self, value: float) -> None:
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"scale must be in [0, 1] (got {value!r})")
        self.value = value

    def scale(self, obs: PolicyInput) -> float:
        return self.value


class Episode:
    """One closed-loop run. ``world`` is a started SumoWorld (or None for the controllers alone)."""

    def __init__(self, scenario: Scenario | None, policy: SpeedPolicy, world=None,
                 config: LoopConfig | None = None, vehicle: VehicleParams | None = None,
                 mpc: MpcParams | None = None, speed: SpeedParams | None = None, grid: GridSpec | None = None,
                 body: EgoBody | None = None, frame: PathFrame | None = None,
                 stop_at_crosswalk: bool = False) -> None:
        self.cfg = config or LoopConfig()
        self.frame = frame or PathFrame()
        self.body = body or EgoBody()
        self.scenario = scenario
        self.policy = policy
        self.world = world
        self.vehicle = Vehicle(vehicle, self.frame)
        self.mpc = LateralMpc(mpc, self.vehicle.p, self.body, self.frame)
        self.speed = SpeedController(speed)
        self.grid = OcclusionGrid(grid, self.frame) if world is not None else None
        self.stop_at_crosswalk = stop_at_crosswalk

    # -- helpers ------------------------------------------------------------------------------------------------------
    def _ego_pose(self) -> EgoPose:
        x = self.vehicle.x
        return EgoPose(x[5], x[4], x[PSI], max(x[UX], 0.0))

    def _obstacles(self, fp: Footprints | None) -> list[PathBox]:
        """Vehicles the lateral MPC plans round, as path-frame boxes at their current pose: every vehicle SUMO holds
        (the MPC keeps those its horizon reaches), or without SUMO the scenario's parked vehicle."""
        if fp is None:
            return [self.scenario.parked] if self.scenario is not None and self.scenario.parked else []
        idx = np.flatnonzero(fp.kind == KIND_VEHICLE)
        if idx.size == 0:
            return []
        corners = box_corners(fp.center_e_m[idx], fp.center_n_m[idx], fp.psi_rad[idx], fp.length_m[idx],
                              fp.width_m[idx])
        return [path_bounds_of_points(self.frame, c) for c in corners]

    # -- the loop -----------------------------------------------------------------------------------------------------
    def run(self) -> EpisodeResult:
        clock = time.perf_counter
        wall0 = clock()
        timing = dict.fromkeys(("sumo", "perception", "policy", "mpc", "vehicle"), 0.0)
        cfg, veh, body = self.cfg, self.vehicle, self.body
        veh.reset()
        self.policy.reset()
        n = cfg.n_steps
        every_mpc, every_sumo = cfg.every(cfg.mpc_period_s), cfg.every(cfg.sumo_step_s)
        every_dec, every_plan = cfg.every(cfg.decision_period_s), cfg.every(cfg.plan_record_period_s)
        count_field = COUNT_FIELDS[cfg.count]
        cols = {k: np.full(n, np.nan) for k in (
            "t_s", "E_m", "N_m", "psi_rad", "Ux_mps", "Uy_mps", "r_radps", "s_m", "e_m", "front_s_m",
            "delta_rad", "ax_mps2", "ax_cmd_mps2", "v_ref_mps", "scale", "n_unobservable", "n_unobservable_road",
            "n_unobservable_ego_lane", "ped_detected", "ped_on_crosswalk", "known_ped", "p_crossing",
            "mpc_fallback", "mpc_solved", "env_slack_m", "min_person_distance_m", "ego_person_overlap",
            "blocked_s_m")}
        cols["mpc_solved"][:] = 0.0
        plans, person_tracks, solve_ms = [], [], []
        parked = self.scenario.parked if self.scenario is not None else None
        fp: Footprints | None = None
        obstacles = self._obstacles(None)
        obs = None
        known: set[str] = set()
        scale, p_cross = 1.0, math.nan
        mpc_res, paused = None, False
        blocked: float | None = None
        person_dist, overlap, on_cw = math.inf, False, False
        sumo_collisions = []
        for k in range(n):
            t = k * cfg.control_dt_s
            x = veh.x
            # SUMO and perception.
            if self.world is not None and k % every_sumo == 0:
                c0 = clock()
                snap = self.world.step(self._ego_pose())
                c1 = clock()
                timing["sumo"] += c1 - c0
                fp = snap.footprints
                obstacles = self._obstacles(fp)  # new footprints only every SUMO step
                sumo_collisions.extend(snap.collisions)
                obs = self.grid.compute(x[5], x[4], x[PSI], fp).observation
                timing["perception"] += clock() - c1
                persons = fp.kind == KIND_PERSON
                on_cw_mask = persons & fp.on_crosswalk
                on_cw = bool(on_cw_mask.any())
                cw_ids = {fp.ids[i] for i in np.flatnonzero(on_cw_mask)}
                if self.policy.knows_ground_truth:
                    known = cw_ids
                else:  # a detected pedestrian stays known while it is on the crosswalk
                    known = (known | set(obs.detected_ids)) & cw_ids
                person_dist, overlap = math.inf, False
                if persons.any():
                    corners = fp.corners()[persons]
                    off = body.cg_to_center_m
                    d = box_distance_to_polygons(x[5] - off * math.sin(x[PSI]), x[4] + off * math.cos(x[PSI]),
                                                 x[PSI], body.length_m, body.width_m, corners)
                    person_dist, overlap = float(d.min()), bool((d <= 0.0).any())
                    person_tracks.append({"t_s": t, "corners": corners})
            # Policy.
            if k % every_dec == 0:
                if obs is not None:
                    pin = PolicyInput(x[UX], x[6], getattr(obs, count_field), obs.ped_detected)
                else:
                    pin = PolicyInput(x[UX], x[6], 0, False)
                c0 = clock()
                scale = float(self.policy.scale(pin))
                timing["policy"] += clock() - c0
                p_cross = getattr(self.policy, "crossing_probability", lambda: math.nan)()
            # Controllers.
            s_front = x[6] + body.cg_to_front_m
            stops = [CROSSWALK.s_min] if (known or (self.stop_at_crosswalk and self.world is None)) else []
            if blocked is not None:
                stops.append(blocked)
            if k % every_mpc == 0:
                _, v_ref = self.speed.command(x[UX], s_front, scale, stops)
                # Held at rest with nothing to drive to: the MPC pauses and the steer is held (Pigeon.jl pauses
                # the X1's MPC while stopped); it resumes, warm-started, as soon as the reference is positive. A stop
                # the MPC itself asked for (an obstacle it cannot clear) keeps it solving, so it can clear it.
                paused = x[UX] < cfg.pause_mpc_below_mps and v_ref <= 0.0 and blocked is None
                if not paused:
                    ux_nodes = self.speed.predict(x[UX], v_ref, self.mpc.time_steps(t))
                    c0 = clock()
                    mpc_res = self.mpc.solve(t, x, veh.delta_rad, ux_nodes, obstacles)
                    timing["mpc"] += clock() - c0
                    blocked = mpc_res.blocked_s_m
                    cols["mpc_solved"][k] = 1.0
                    solve_ms.append(mpc_res.solve_ms)
                    if k % every_plan == 0:
                        plans.append({"t_s": t, "s_m": mpc_res.s_nodes_m, "e_m": mpc_res.e_plan_m,
                                      "e_min_m": mpc_res.e_min_m, "e_max_m": mpc_res.e_max_m})
            if paused or mpc_res is None:
                delta_cmd = veh.delta_rad
            elif k % every_mpc == 0 or mpc_res.fallback:
                delta_cmd = mpc_res.delta_rad
            else:
                delta_cmd = self.mpc.planned_delta(t)
            fallback = mpc_res is not None and mpc_res.fallback and not paused
            horizon_m = body.cg_to_front_m + (float(mpc_res.s_nodes_m[-1] - mpc_res.s_nodes_m[0])
                                              if mpc_res is not None else 0.0)
            ax_cmd, v_ref = self.speed.command(x[UX], s_front, scale, stops, horizon_m, brake=fallback)
            # Log the state at t with the commands chosen at t.
            row = cols  # column arrays, written at index k
            row["t_s"][k], row["E_m"][k], row["N_m"][k], row["psi_rad"][k] = t, x[5], x[4], x[PSI]
            row["Ux_mps"][k], row["Uy_mps"][k], row["r_radps"][k] = x[UX], x[0], x[1]
            row["s_m"][k], row["e_m"][k], row["front_s_m"][k] = x[6], x[7], s_front
            row["ax_cmd_mps2"][k], row["v_ref_mps"][k], row["scale"][k] = ax_cmd, v_ref, scale
            if obs is not None:
                row["n_unobservable"][k] = obs.n_unobservable
                row["n_unobservable_road"][k] = obs.n_unobservable_road
                row["n_unobservable_ego_lane"][k] = obs.n_unobservable_ego_lane
                row["ped_detected"][k] = obs.ped_detected
            row["ped_on_crosswalk"][k] = on_cw
            row["known_ped"][k] = bool(known)
            row["p_crossing"][k] = p_cross
            row["mpc_fallback"][k] = fallback
            row["env_slack_m"][k] = mpc_res.env_slack_max_m if mpc_res is not None else math.nan
            row["min_person_distance_m"][k] = person_dist
            row["ego_person_overlap"][k] = overlap
            row["blocked_s_m"][k] = blocked if blocked is not None else math.nan
            # Vehicle.
            c0 = clock()
            veh.step(delta_cmd, ax_cmd, cfg.control_dt_s)
            timing["vehicle"] += clock() - c0
            row["delta_rad"][k], row["ax_mps2"][k] = veh.delta_rad, veh.ax_mps2
        wall = clock() - wall0
        timing["rest"] = wall - sum(timing.values())  # the loop itself: speed control, logging, bookkeeping
        return EpisodeResult(cols, plans, sumo_collisions, parked, self.scenario, self.policy.name, wall,
                             person_tracks, timing, np.asarray(solve_ms))
