"""The co-simulation loop (docs/design.md): sense -> know -> decide -> control -> record -> vehicle, one direction,
and the loop owns time.

Each control step (``LoopConfig.control_dt_s``, 0.01 s):
- **sense** on each SUMO step (``sumo_step_s``, 0.1 s): the ego's pose goes to the world, the world steps and hands
  back footprints; the occlusion grid gives the observation; the vehicles become the MPC's obstacles;
- **know**: which pedestrians the speed controller knows of (every person on a crosswalk for a ground-truth policy,
  otherwise those detected on one, kept until the car sees them off it or a prediction from their last sighting
  says they have left: ``occ_cosim.sim.tracking``), and, wherever the car is, anyone it sees in its
  path (the last line of defence, ``occ_cosim.sim.safety``);
- **decide** every decision period (the policy's own: the study's 0.5 s for its policies, the POMDP's decision
  period; 0.1 s, every perception step, for ``reach``): the policy's speed command (a scale, optionally a stop line
  or a speed cap);
- **control**: one speed command per step (used both for the lateral MPC's speed prediction and for the actuator);
  the lateral MPC every ``mpc_period_s`` (0.1 s; between solves its plan's steer is followed in time; paused while
  the car is held at rest);
- **record** the log row; then the vehicle integrates over the step.

While the car is held at rest (the brakes on, the actuators at their commands, the steer held) nothing it acts on
changes until the next event (a SUMO step, a decision, an MPC step): the loop steps there at once, repeating the log
row at each step's time (``Episode._hold``; the log is the step-by-step loop's, bit for bit).

The episode ends at ``duration_s``, or before, at a SUMO step, once the car has reached the map's goal and nobody is
on a crosswalk (``LoopConfig.end_at_goal``): the log and the tracks up to there are what a longer run records.

Metrics are computed after the run (``occ_cosim.sim.metrics``) from the log and the person tracks recorded here.

Without a world (``occ-cosim drive``) the same loop runs the controllers and the vehicle alone: the obstacles are
the scenario's parked vehicle, the policy a fixed scale, and an optional stop at the crosswalk stands in for a known
pedestrian.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from occ_cosim.world.footprints import Footprints
from occ_cosim.vehicle.follow import FollowParams, follow_stop_s_m, lead_vehicle
from occ_cosim.vehicle.gap import GapParams, gap_stop
from occ_cosim.core.geometry import PathBox, path_boxes
from occ_cosim.vehicle.mpc import LateralMpc, MpcParams, MpcResult
from occ_cosim.perception.faults import FaultySensor, PerceptionFaults, velocity_window_steps
from occ_cosim.perception.occupancy import UNOBSERVABLE, GridResult, GridSpec, OcclusionGrid, Observation
from occ_cosim.core.params import EgoBody, check_ranges
from occ_cosim.world.roadmap import RoadMap
from occ_cosim.world.site import default_map
from occ_cosim.world.scenario import Scenario
from occ_cosim.vehicle.speed import SpeedController, SpeedParams
from occ_cosim.world.sumo_world import EgoPose  # plain data; importing the bridge does not start SUMO
from occ_cosim.vehicle.plant import Vehicle, VehicleParams, VehicleState
from occ_cosim.sim.safety import BESIDE_MEMORY_S, SafetyLayer
from occ_cosim.sim.tracking import KnownPedestrian, PersonTracker
from policies.base import CarLimits, PersonSeen, PolicyInput, SpeedCommand, SpeedPolicy

DEFAULT_DECISION_PERIOD_S = 0.5  # the POMDP's decision period: the study's, for every policy without its own
COUNT_FIELDS = {"whole": "n_unobservable", "road": "n_unobservable_road", "ego_lane": "n_unobservable_ego_lane"}
LOG_COLUMNS = ("t_s", "E_m", "N_m", "psi_rad", "Ux_mps", "Uy_mps", "r_radps", "s_m", "e_m", "front_s_m",
               "delta_rad", "ax_mps2", "ax_cmd_mps2", "v_ref_mps", "scale", "n_unobservable", "n_unobservable_road",
               "n_unobservable_ego_lane", "ped_detected", "ped_on_crosswalk", "known_ped", "p_crossing",
               "mpc_fallback", "mpc_solved", "env_slack_m", "blocked_s_m")


@dataclass(frozen=True)
class LoopConfig:
    duration_s: float = 15.0
    control_dt_s: float = 0.01
    mpc_period_s: float = 0.1
    sumo_step_s: float = 0.1
    decision_period_s: float | None = None  # None: the policy's own period, or 0.5 s (the POMDP's) if it has none
    count: str = "whole"              # which unobservable count the policy sees: whole, road, ego_lane
    plan_record_period_s: float = 0.1  # MPC plans kept for the overview figure
    pause_mpc_below_mps: float = 0.05  # the MPC pauses while the car is held at rest below this speed
    # The episode ends at the first SUMO step at which the car has reached the goal and nobody is on a crosswalk
    # (nothing is left to measure: every crosswalk is behind it); False runs on to ``duration_s`` (--run-on).
    end_at_goal: bool = True
    # What the car's perception gets wrong (latency, missed detections, position noise; docs/perception.md):
    # nothing by default. The oracle's ground truth is never degraded.
    perception: PerceptionFaults = PerceptionFaults()

    def __post_init__(self) -> None:
        if not isinstance(self.perception, PerceptionFaults):
            raise ValueError(f"LoopConfig.perception must be a PerceptionFaults (got {self.perception!r})")
        self.perception.latency_steps(self.sumo_step_s)
        if self.count not in COUNT_FIELDS:
            raise ValueError(f"LoopConfig.count must be one of {', '.join(COUNT_FIELDS)} (got {self.count!r})")
        check_ranges(self, (("duration_s", 0.01, 3600.0), ("control_dt_s", 0.001, 0.1),
                            ("pause_mpc_below_mps", 0.0, 1.0)))
        for name in ("mpc_period_s", "sumo_step_s", "decision_period_s", "plan_record_period_s"):
            v = getattr(self, name)
            if v is None and name == "decision_period_s":
                continue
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
    figure, the collisions SUMO reported, the persons' tracks and bookkeeping the metrics need."""

    log: dict[str, np.ndarray]
    plans: list[dict]
    sumo_collisions: list
    parked: PathBox | None
    scenario: Scenario | None
    policy: str
    wall_s: float
    roadmap: RoadMap
    # Persons at each SUMO step: {"k": log row, "t_s", "ids", "corners" (n, 4, 2), "crosswalk_idx" (n,)}.
    person_tracks: list[dict] = field(default_factory=list)
    timing_s: dict = field(default_factory=dict)  # wall time per stage of the loop (where the time goes)
    # Wall times are kept out of the log, so that the log depends on the seed only.
    mpc_solve_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # Other vehicles at each SUMO step: {"k": log row, "t_s", "ids", "corners" (n, 4, 2)}.
    vehicle_tracks: list[dict] = field(default_factory=list)
    # The grid at each SUMO step: {"k", "sensor": (e, n, heading), "unobservable": packed bits of its tiles}.
    grid_frames: list[dict] = field(default_factory=list)
    grid_spec: GridSpec | None = None


class FixedScalePolicy(SpeedPolicy):
    """A constant scale (the drive sandbox)."""

    name = "fixed"

    def __init__(self, value: float) -> None:
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"scale must be in [0, 1] (got {value!r})")
        self.value = value

    def scale(self, obs: PolicyInput) -> float:
        return self.value


@dataclass(frozen=True)
class Sensed:
    """What one sense step gives: the observation (None without a world), the obstacles for the MPC, and SUMO's
    truth about who is on which crosswalk now (for ground-truth policies, the log and the metrics). With a
    perception latency the observation, the persons seen and the grid are an older step's, ``age_s`` old, whose
    detected persons were on the crosswalks of ``seen_on``."""

    obs: Observation | None
    obstacles: tuple[PathBox, ...]
    on_crosswalk: dict[str, int]  # person id -> index of the crosswalk it is on
    seen: dict[str, PersonSeen] = field(default_factory=dict)  # those the car may act on (all, for ground truth)
    grid: GridResult | None = None  # the tiles the observation was counted on
    age_s: float = 0.0  # how long ago the observation was made
    beside: tuple[PathBox, ...] = ()  # persons beside the car, for the lateral plan only (SafetyLayer.beside)
    seen_on: dict[str, int] | None = None  # the crosswalk of each person detected on one then (None: on_crosswalk)
    seen_now: dict[str, PersonSeen] | None = None  # ``seen`` carried on by ``age_s`` (None: seen), for the stops
    traffic: tuple[PathBox, ...] = ()  # the obstacles that are traffic, not parked (the policy's ``vehicles``)
    lead: PathBox | None = None  # the car ahead it follows (``occ_cosim.vehicle.follow``), not in ``obstacles``


class Command(NamedTuple):
    """One control step's commands (a tuple: one is made every 10 ms)."""

    delta_rad: float
    ax_mps2: float
    v_ref_mps: float
    mpc_solved: bool
    fallback: bool


@dataclass(frozen=True)
class Steering:
    """The lateral controller's state between steps, as ``Episode.control`` returns it: its last solve, whether it is
    paused, and the stop it asked for (the near edge of an obstacle its plan cannot clear)."""

    last: MpcResult | None = None
    paused: bool = False
    blocked_s_m: float | None = None


def decision_period(policy: SpeedPolicy, config: LoopConfig) -> float:
    """The loop's decision period for a policy: the one asked for, or the policy's own, or the POMDP's 0.5 s; a
    period asked for that differs from the policy's own is refused (one line)."""
    own, asked = policy.decision_period_s, config.decision_period_s
    if own is not None and asked is not None and abs(own - asked) > 1e-9:
        raise ValueError(f"LoopConfig.decision_period_s (--decision-period) must equal the {policy.name} "
                         f"policy's decision_period_s = {own:g} s (got {asked:g})")
    return asked or own or DEFAULT_DECISION_PERIOD_S


class Episode:
    """One closed-loop run. ``world`` is a started SumoWorld or anything with the same ``step(EgoPose) ->
    Snapshot`` (None: the controllers alone)."""

    def __init__(self, scenario: Scenario | None, policy: SpeedPolicy, world=None,
                 config: LoopConfig | None = None, vehicle: VehicleParams | None = None,
                 mpc: MpcParams | None = None, speed: SpeedParams | None = None, grid: GridSpec | None = None,
                 body: EgoBody | None = None, roadmap: RoadMap | None = None,
                 stop_at_crosswalk: bool = False, gap: GapParams | None = None) -> None:
        self.cfg = config or LoopConfig()
        self.map = roadmap or default_map()
        self.body = body or EgoBody()
        self.scenario = scenario
        self.policy = policy
        self.world = world
        self.vehicle = Vehicle(vehicle, self.map.frame)
        self.mpc = LateralMpc(mpc, self.vehicle.p, self.body, self.map.frame, road=self.map.road)
        self.speed = SpeedController(speed or SpeedParams(v_max_mps=self.map.speed_limit_mps))  # the road's limit
        self.gap = gap or GapParams(a_go_mps2=self.speed.p.a_accel_mps2, v_max_mps=self.speed.p.v_max_mps)
        self.follow = FollowParams()
        self._ego_lanes = tuple(ln.box for ln in self.map.car_lanes("ego"))
        # What the policy is told of the car: the loop's own body and limits (policies keep no copies).
        self.car = CarLimits(self.body, self.speed.p.v_max_mps, self.speed.p.a_accel_mps2, self.speed.p.a_brake_mps2)
        self.grid = OcclusionGrid(grid, self.map) if world is not None else None
        self.stop_at_crosswalk = stop_at_crosswalk
        self.decision_period_s = decision_period(policy, self.cfg)
        self._every_mpc = self.cfg.every(self.cfg.mpc_period_s)
        self.timing = dict.fromkeys(("sumo", "perception", "policy", "mpc", "vehicle"), 0.0)
        self._rec: EpisodeRecorder | None = None  # set by reset(): the episode has started
        faults = self.cfg.perception if not policy.knows_ground_truth else PerceptionFaults()
        self.faults = faults  # those this policy sees through (none for a ground-truth one)
        self.tracker = PersonTracker(self.map, self.cfg.sumo_step_s, policy.knows_ground_truth, self.grid,
                                     velocity_window_steps(faults, self.cfg.sumo_step_s), bool(faults.noise_m))
        self.safety = SafetyLayer(self.map, self.body, self.speed.p.a_brake_mps2)
        self._parked_ids = (frozenset(pv.id for pv in scenario.parked_vehicles) if scenario is not None else frozenset()
                            ) | getattr(world, "parked_ids", frozenset())  # a scripted world's standing vehicles

    # -- the loop, steppable -------------------------------------------------------------------------------------------
    # reset() starts the episode and takes the first perception step; step() runs one decision period: the decision
    # (the policy's, or a command given from outside, as the Gymnasium environment gives it), then the control steps
    # up to the next decision, whose perception it takes; run() is reset() and step() to the end. The order within
    # each control step is the same whoever steps it: sense -> know -> decide -> control -> record -> vehicle.
    def run(self) -> EpisodeResult:
        self.reset()
        while not self.done:
            self.step()
        return self.result()

    def reset(self) -> PolicyInput:
        """Start the episode (the car at the scenario's start, the policy reset) and perceive; returns what the policy
        sees at the first decision. An Episode runs once: its world, its MPC's warm start and its tracks are the
        episode's, so another episode is another Episode on a freshly started world."""
        if self._rec is not None:
            raise RuntimeError("Episode.reset: an Episode runs once; build a new one (on a freshly started world)")
        cfg, sc = self.cfg, self.scenario
        self._wall0 = time.perf_counter()
        self.vehicle.reset(sc.ego_start_s_m if sc else 0.0, 0.0, sc.ego_start_speed_mps if sc else 0.0)
        self.policy.reset()
        self._rec = EpisodeRecorder(cfg.n_steps, cfg.every(cfg.plan_record_period_s))
        self._sensed = Sensed(None, self._scenario_obstacles(), {})
        self._sensor = (FaultySensor(self.faults, sc.seed, cfg.sumo_step_s)
                        if self.faults.active and sc is not None else None)
        self._known: dict[str, KnownPedestrian] = {}
        self._recent: dict[str, tuple[float, PersonSeen]] = {}  # person id -> (when seen, its sighting)
        self._decision, self._steering, self._gap_s = SpeedCommand(), Steering(), None
        self._every_sumo, self._every_decision = cfg.every(cfg.sumo_step_s), cfg.every(self.decision_period_s)
        self.k, self._n_steps = 0, cfg.n_steps
        self._input = self._perceive()
        return self._input

    @property
    def done(self) -> bool:
        self._started()
        return self.k >= self._n_steps

    def _started(self) -> None:
        if self._rec is None:
            raise RuntimeError("Episode: call reset() first")

    @property
    def t_s(self) -> float:
        return self.k * self.cfg.control_dt_s

    def current_input(self) -> PolicyInput:
        """What a policy would see now: the next decision's input, or, once the episode is over, the last state's."""
        self._started()
        if self._input is not None:
            return self._input
        return self.policy_input(self.t_s, self.vehicle.state, self._sensed, self._steering)

    def step(self, command: SpeedCommand | None = None) -> PolicyInput | None:
        """One decision period: the decision (``command``, or the policy's on what it sees), then the control steps to
        the next decision; returns what the policy sees there (None once the episode is over)."""
        if self.done:
            raise RuntimeError("Episode.step: the episode is over")
        self._decision = self.decide(self._input, command)
        while True:  # the control steps: k and the end compared directly (thousands of times an episode)
            held = self._act()
            self.k += 1
            if held:
                self._hold()
            if self.k >= self._n_steps or self._at_goal():
                self._n_steps = self.k
                self._input = None
                return None
            pin = self._perceive()
            if pin is not None:
                self._input = pin
                return pin

    def result(self) -> EpisodeResult:
        """The episode so far (the whole of it once ``done``): its log, tracks and bookkeeping."""
        self._started()
        wall = time.perf_counter() - self._wall0
        timing = {**self.timing, "rest": wall - sum(self.timing.values())}  # the loop itself: bookkeeping
        return self._rec.result(self, wall, timing)

    def _at_goal(self) -> bool:
        """At a SUMO step, before it is taken: the log's last row has reached the goal and the last perception step
        saw nobody on a crosswalk (with a world; the sandbox runs to its duration)."""
        return (self.cfg.end_at_goal and self.world is not None and self.k % self._every_sumo == 0
                and self._rec.cols["s_m"][self.k - 1] >= self.map.goal_s_m and not self._sensed.on_crosswalk)

    def _perceive(self) -> PolicyInput | None:
        """Control step k's perception (on SUMO steps: sense and know), and what the policy sees if it decides now."""
        k, x = self.k, self.vehicle.state
        t = k * self.cfg.control_dt_s
        if self.world is not None and k % self._every_sumo == 0:
            sensed = self.sense(x, self._rec, k, t)
            self._known = self.know(self._known, sensed, t)
            self._sensed = self.keep_clear(x, sensed, t)
        return self.policy_input(t, x, self._sensed, self._steering) if k % self._every_decision == 0 else None

    def _act(self) -> bool:
        """Control step k after its decision: the wait for a gap, the stops, the controllers, the log row, the
        vehicle's integration over the step. Returns whether the car is held at rest (``_hold``)."""
        k, x, cfg, rec, sensed, steering = self.k, self.vehicle.state, self.cfg, self._rec, self._sensed, self._steering
        t = k * cfg.control_dt_s
        if self.world is not None and k % self._every_sumo == 0:  # after the decision: it follows the speed cap
            self._gap_s = self.wait_for_gap(x, sensed, self._decision)
        stops = self.stops(x, self._known, sensed, self._decision, self._steering, self._gap_s)
        command, self._steering = self.control(k, t, x, self._decision, stops, sensed.obstacles, self._steering,
                                               sensed.beside)
        rec.record(k, t, x, self.body, sensed, self._known, self._decision, command, self._steering)
        c0 = time.perf_counter()
        vehicle = self.vehicle
        vehicle.step(command.delta_rad, command.ax_mps2, cfg.control_dt_s)
        self.timing["vehicle"] += time.perf_counter() - c0
        rec.applied(k, vehicle.delta_rad, vehicle.ax_mps2)
        # Held: at rest with the brakes on (the vehicle kept its state), the actuators at their commands and the
        # steer held (the MPC paused, or not started) before and after the step, so that the next step's command is
        # this one's (a step that paused the MPC out of a fallback braked harder than the next will).
        return (vehicle.state is x and vehicle.ax_mps2 == command.ax_mps2 and vehicle.delta_rad == command.delta_rad
                and all(st.paused or st.last is None for st in (steering, self._steering)))

    def _hold(self) -> None:
        """The control steps up to the next event (a SUMO step, a decision, an MPC step, the end) of a car held at
        rest, at once: until then nothing it acts on changes (its state, what it knows and sees, the decision, the
        lateral controller), so each step would repeat the last one's stops, commands and log row, at its own time.
        The log is the step-by-step loop's, bit for bit."""
        k, n = self.k, self._n_steps
        end = min(n, *(k + (-k) % every for every in (self._every_sumo, self._every_decision, self._every_mpc)))
        if end <= k:
            return
        cols = self._rec.cols
        for col in cols.values():
            col[k:end] = col[k - 1]
        cols["t_s"][k:end] = np.arange(k, end) * self.cfg.control_dt_s
        self.k = end

    # -- the steps ----------------------------------------------------------------------------------------------------
    def sense(self, x: VehicleState, rec: "EpisodeRecorder", k: int, t: float) -> Sensed:
        """Step SUMO and perceive: the grid and the persons the car detects (for a ground-truth policy, every person),
        through the configured perception faults (``LoopConfig.perception``)."""
        c0 = time.perf_counter()
        snap = self.world.step(EgoPose(x.east_m, x.north_m, x.psi_rad, max(x.ux_mps, 0.0)))
        c1 = time.perf_counter()
        fp = snap.footprints
        result = self.grid.compute(x.east_m, x.north_m, x.psi_rad, fp)
        self.timing["sumo"] += c1 - c0
        rec.track(k, t, fp, snap.collisions, result)
        idx = fp.person_idx
        on = {fp.ids[i]: int(fp.crosswalk_idx[i]) for i in idx if fp.crosswalk_idx[i] >= 0}
        obstacles, step = self._vehicle_obstacles(fp), k // self._every_sumo
        traffic = self._traffic(fp, obstacles)
        lead = lead_vehicle(x.s_m + self.body.cg_to_front_m, x.lat_m, self.body.width_m, traffic, self._ego_lanes,
                            self.follow) if traffic else None
        if lead is not None:  # followed, not gone round: the lateral plan is not given it
            obstacles = tuple(ob for ob in obstacles if ob is not lead)
        if self.policy.knows_ground_truth:
            sensed = Sensed(result.observation, obstacles, on, self.tracker.persons(fp, idx, step), result)
        elif self._sensor is None:
            # A velocity needs two sightings: the tracker keeps the sightings of the persons the car sees.
            visible = set(result.observation.visible_ids)
            seen_idx = np.array([i for i in idx if fp.ids[i] in visible], dtype=np.int64)
            sensed = Sensed(result.observation, obstacles, on, self.tracker.persons(fp, seen_idx, step), result)
        else:
            sensed = self._sense_faulty(fp, idx, step, t, result, obstacles, on)
        self.timing["perception"] += time.perf_counter() - c1
        return replace(sensed, traffic=traffic, lead=lead) if traffic else sensed

    def _sense_faulty(self, fp: Footprints, idx: np.ndarray, step: int, t: float, result: GridResult,
                      obstacles: tuple[PathBox, ...], on: dict[str, int]) -> Sensed:
        """The perception step through the sensor's faults: visible persons missed, their sightings moved by the
        noise, and the whole result (grid, counts, persons) handed on ``latency`` SUMO steps later. The vehicles
        (obstacles) and SUMO's truth stay current."""
        sensor, obs = self._sensor, result.observation
        detected = sensor.detect(obs.visible_ids)
        if len(detected) != len(obs.visible_ids):
            keep = set(detected)
            ids = tuple(pid for pid in obs.detected_ids if pid in keep)
            obs = replace(obs, ped_detected=bool(ids), detected_ids=ids, visible_ids=detected)
            result = replace(result, observation=obs)
        order = {pid: n for n, pid in enumerate(detected)}
        seen_idx = np.array(sorted((i for i in idx if fp.ids[i] in order), key=lambda i: order[fp.ids[i]]),
                            dtype=np.int64)
        seen = self.tracker.persons(fp, seen_idx, step, sensor.offsets(len(seen_idx)))
        fresh = (obs, seen, result, t, {pid: on[pid] for pid in obs.detected_ids})
        obs, seen, result, t_seen, seen_on = sensor.delayed(fresh)
        age = t - t_seen
        seen_now = {pid: self.safety.carried_on(q, age) for pid, q in seen.items()} if age > 0.0 else None
        return Sensed(obs, obstacles, on, seen, result, age_s=age, seen_on=seen_on, seen_now=seen_now)

    def keep_clear(self, x: VehicleState, sensed: Sensed, t_s: float) -> Sensed:
        """The persons beside the car its lateral plan keeps clear of, from those seen in the last
        ``safety.BESIDE_MEMORY_S`` (``SafetyLayer.beside``)."""
        t_seen = t_s - sensed.age_s
        for pid, q in sensed.seen.items():
            self._recent[pid] = (t_seen, q)
        for pid in [pid for pid, (ts, _) in self._recent.items() if t_s - ts > BESIDE_MEMORY_S]:
            del self._recent[pid]
        beside = self.safety.beside(x, self._recent, t_s) if self._recent else ()
        return replace(sensed, beside=beside) if beside else sensed

    def know(self, known: dict[str, KnownPedestrian], sensed: Sensed, t_s: float) -> dict[str, KnownPedestrian]:
        """The pedestrians the speed controller knows of (``PersonTracker.know``), from what it saw at the
        observation's time."""
        on = sensed.seen_on if sensed.seen_on is not None else sensed.on_crosswalk
        return self.tracker.know(known, t_s - sensed.age_s, sensed.obs, sensed.seen, on, sensed.grid)

    def policy_input(self, t: float, x: VehicleState, sensed: Sensed, steering: Steering) -> PolicyInput:
        """What the policy sees at a decision: the perception, the persons it may act on, the map, the car."""
        obs, last = sensed.obs, steering.last
        plan = (tuple(last.s_nodes_m), tuple(last.e_plan_m)) if last is not None and not last.fallback else ((), ())
        common = dict(t_s=t, persons=tuple(sensed.seen.values()), roadmap=self.map, ego=x,
                      plan_s_m=plan[0], plan_e_m=plan[1], car=self.car, vehicles=sensed.traffic)
        if obs is not None:
            pin = PolicyInput(x.ux_mps, x.s_m, getattr(obs, COUNT_FIELDS[self.cfg.count]), obs.ped_detected,
                              grid=sensed.grid, grid_model=self.grid,
                              counts={k: getattr(obs, f) for k, f in COUNT_FIELDS.items()}, **common)
        else:
            pin = PolicyInput(x.ux_mps, x.s_m, 0, False, **common)
        return pin

    def decide(self, pin: PolicyInput, command: SpeedCommand | None = None) -> SpeedCommand:
        """The policy's command on what it sees (or ``command``, given from outside), which the loop holds until the
        next decision."""
        if command is None:
            c0 = time.perf_counter()
            command = self.policy.command(pin)
            self.timing["policy"] += time.perf_counter() - c0
        return command

    def wait_for_gap(self, x: VehicleState, sensed: Sensed, decision: SpeedCommand) -> float | None:
        """The stop line behind the parked vehicle while an oncoming car would meet the ego going round it
        (``occ_cosim.vehicle.gap``), judged at every SUMO step under the policy's speed cap."""
        lane, same_way = self.map.pass_lane
        return gap_stop(x.s_m + self.body.cg_to_front_m, x.lat_m, x.ux_mps, self.body.length_m, sensed.obstacles,
                        self.map.ego_lane, lane, decision, self.gap, same_way)

    def stops(self, x: VehicleState, known: dict[str, KnownPedestrian], sensed: Sensed, decision: SpeedCommand,
              steering: Steering, gap_s_m: float | None = None) -> list[float]:
        """Where the speed profile must stop: the near edge of each crosswalk a known pedestrian is on, the
        policy's stop line, the obstacle the lateral plan cannot clear, the wait behind the parked vehicle for a
        gap in the oncoming traffic, behind the car ahead in its lane (moving with it), past the goal the road's
        end, and, wherever the ego is, before any person it sees in its path (the car's own last line of defence; in
        the sandbox, optionally the first crosswalk)."""
        stops = self.safety.crosswalk_stops(x, known)
        if x.s_m >= self.map.goal_s_m:  # past the goal (a run that goes on), the road's end: stop before it
            stops.append(self.map.road.s_max)
        if self.stop_at_crosswalk and self.world is None:
            stops.append(self.map.crosswalk.near_s_m)
        if decision.stop_s_m is not None:
            stops.append(decision.stop_s_m)
        if steering.blocked_s_m is not None:
            stops.append(steering.blocked_s_m)
        if gap_s_m is not None:  # an oncoming car would meet it going round the parked vehicle: wait for a gap
            stops.append(gap_s_m)
        if sensed.lead is not None:  # a car ahead in its lane: follow it
            stops.append(follow_stop_s_m(sensed.lead, x.s_m + self.body.cg_to_front_m, x.ux_mps, self.follow))
        last = steering.last if steering.last is not None and not steering.last.fallback else None
        return stops + self.safety.path_stops(x, sensed.seen if sensed.seen_now is None else sensed.seen_now, last)

    def control(self, k: int, t: float, x: VehicleState, decision: SpeedCommand, stops: list[float],
                obstacles: tuple[PathBox, ...], steering: Steering,
                beside: tuple[PathBox, ...] = ()) -> tuple[Command, Steering]:
        """One speed command from what is known at the start of the step; the MPC, when due, predicts with it.
        Returns the command and the lateral controller's state after the step."""
        body, last = self.body, steering.last
        horizon_m = body.cg_to_front_m + (float(last.s_nodes_m[-1] - last.s_nodes_m[0]) if last else 0.0)
        fallback = last is not None and last.fallback and not steering.paused
        ax, v_ref = self.speed.command(x.ux_mps, x.s_m + body.cg_to_front_m, decision.scale, stops, horizon_m,
                                       brake=fallback, v_cap_mps=decision.v_cap_mps, cap_s_m=decision.cap_s_m,
                                       cap_decel_mps2=decision.cap_decel_mps2, cap_end_s_m=decision.cap_end_s_m)
        solved = False
        if k % self._every_mpc == 0:
            # Held at rest with nothing to drive to: the MPC pauses and the steer is held (Pigeon.jl pauses the X1's
            # MPC while stopped); a stop the MPC itself asked for keeps it solving, so that it can clear it.
            paused = x.ux_mps < self.cfg.pause_mpc_below_mps and v_ref <= 0.0 and steering.blocked_s_m is None
            steering = replace(steering, paused=paused)
            if not paused:
                ux_nodes = self.speed.predict(x.ux_mps, v_ref, self.mpc.time_steps(t))
                c0 = time.perf_counter()
                last = self.mpc.solve(t, x, self.vehicle.delta_rad, ux_nodes, obstacles, beside)
                self.timing["mpc"] += time.perf_counter() - c0
                steering = Steering(last, False, last.blocked_s_m)
                solved = True
                if last.fallback:  # the plan it predicted with failed: brake now, not one step later
                    ax = self.speed.fallback_brake(ax)
        if steering.paused or last is None:
            delta = self.vehicle.delta_rad
        elif solved or last.fallback:
            delta = last.delta_rad
        else:
            delta = self.mpc.planned_delta(t)
        return Command(delta, ax, v_ref, solved, last is not None and last.fallback and not steering.paused), steering

    # -- obstacles ----------------------------------------------------------------------------------------------------
    def _scenario_obstacles(self) -> tuple[PathBox, ...]:
        """Without SUMO, the scenario's parked vehicles are the only obstacles."""
        return tuple(pv.box for pv in self.scenario.parked_vehicles) if self.scenario is not None else ()

    def _traffic(self, fp: Footprints, obstacles: tuple[PathBox, ...]) -> tuple[PathBox, ...]:
        """The obstacles that are traffic, not the scenario's parked vehicles (a classification the car's
        perception makes; here from SUMO's ids, as every vehicle is SUMO's own)."""
        if not obstacles or self.scenario is None:
            return ()
        parked = self._parked_ids
        ids = [fp.ids[i] for i in fp.vehicle_idx]
        return tuple(ob for vid, ob in zip(ids, obstacles) if vid not in parked)

    def _vehicle_obstacles(self, fp: Footprints) -> tuple[PathBox, ...]:
        """Every vehicle SUMO holds, as a path-frame box at its current pose moving along s at its speed's
        component along the road (the MPC predicts it at each node, and keeps those its horizon reaches)."""
        idx = fp.vehicle_idx
        if not idx.size:
            return ()
        return path_boxes(self.map.frame, fp.corners()[idx], fp.speed_along_mps(self.map.frame.heading_rad)[idx])


class EpisodeRecorder:
    """The log: one row per control step, plus the persons' tracks, SUMO's collision reports and the MPC plans."""

    def __init__(self, n_steps: int, plan_every: int) -> None:
        self.cols = {c: np.full(n_steps, np.nan) for c in LOG_COLUMNS}
        self.cols["mpc_solved"][:] = 0.0
        self.plans: list[dict] = []
        self.tracks: list[dict] = []          # persons
        self.vehicle_tracks: list[dict] = []  # other vehicles (parked and moving)
        self.grid_frames: list[dict] = []     # the grid's unobservable tiles at each perception step
        self.collisions: list = []
        self.collision_ks: list[int] = []     # the SUMO step each collision report came with
        self.solve_ms: list[float] = []
        self.plan_every = plan_every

    def track(self, k: int, t: float, fp: Footprints, collisions, grid: GridResult) -> None:
        self.collisions.extend(collisions)
        self.collision_ks.extend([k] * len(collisions))
        self.grid_frames.append({"k": k, "sensor": (grid.sensor_e_m, grid.sensor_n_m, grid.heading_rad),
                                 "unobservable": np.packbits(grid.tiles == UNOBSERVABLE)})
        persons, vehicles = fp.person_idx, fp.vehicle_idx
        corners = fp.corners()
        if persons.size:
            self.tracks.append({"k": k, "t_s": t, "ids": tuple(fp.ids[i] for i in persons),
                                "corners": corners[persons], "crosswalk_idx": fp.crosswalk_idx[persons]})
        if vehicles.size:
            self.vehicle_tracks.append({"k": k, "t_s": t, "ids": tuple(fp.ids[i] for i in vehicles),
                                        "corners": corners[vehicles]})

    def record(self, k: int, t: float, x: VehicleState, body: EgoBody, sensed: Sensed, known, decision: SpeedCommand,
               command: Command, steering: Steering) -> None:
        row = self.cols
        row["t_s"][k], row["E_m"][k], row["N_m"][k], row["psi_rad"][k] = t, x.east_m, x.north_m, x.psi_rad
        row["Ux_mps"][k], row["Uy_mps"][k], row["r_radps"][k] = x.ux_mps, x.uy_mps, x.yaw_rate_radps
        row["s_m"][k], row["e_m"][k], row["front_s_m"][k] = x.s_m, x.lat_m, x.s_m + body.cg_to_front_m
        row["ax_cmd_mps2"][k], row["v_ref_mps"][k] = command.ax_mps2, command.v_ref_mps
        row["scale"][k], row["p_crossing"][k] = decision.scale, decision.p_crossing
        obs = sensed.obs
        if obs is not None:
            row["n_unobservable"][k] = obs.n_unobservable
            row["n_unobservable_road"][k] = obs.n_unobservable_road
            row["n_unobservable_ego_lane"][k] = obs.n_unobservable_ego_lane
            row["ped_detected"][k] = obs.ped_detected
        row["ped_on_crosswalk"][k] = bool(sensed.on_crosswalk)
        row["known_ped"][k] = bool(known)
        row["mpc_fallback"][k] = command.fallback
        last = steering.last
        row["env_slack_m"][k] = last.env_slack_max_m if last is not None else math.nan
        row["blocked_s_m"][k] = steering.blocked_s_m if steering.blocked_s_m is not None else math.nan
        if command.mpc_solved:
            row["mpc_solved"][k] = 1.0
            self.solve_ms.append(last.solve_ms)
            if k % self.plan_every == 0:
                self.plans.append({"t_s": t, "s_m": last.s_nodes_m, "e_m": last.e_plan_m, "e_min_m": last.e_min_m,
                                   "e_max_m": last.e_max_m})

    def applied(self, k: int, delta_rad: float, ax_mps2: float) -> None:
        self.cols["delta_rad"][k], self.cols["ax_mps2"][k] = delta_rad, ax_mps2

    def result(self, ep: Episode, wall_s: float, timing: dict) -> EpisodeResult:
        """The episode's record up to control step ``ep.k`` (all of it once it is done): the log's rows before it and
        what was sensed at them."""
        cols, tracks, vehicles, grids = self.cols, self.tracks, self.vehicle_tracks, self.grid_frames
        plans, collisions, solve_ms = self.plans, self.collisions, self.solve_ms
        k = ep.k
        if k < len(cols["t_s"]):  # the rows so far (a copy while the recorder goes on), and what they saw
            t_s = ep.t_s
            cols = {c: v[:k].copy() for c, v in cols.items()}
            tracks, vehicles, grids = ([r for r in rows if r["k"] < k] for rows in (tracks, vehicles, grids))
            plans = [pl for pl in plans if pl["t_s"] < t_s - 1e-9]
            collisions = [c for c, ck in zip(collisions, self.collision_ks) if ck < k]
            solve_ms = list(solve_ms)
        return EpisodeResult(cols, plans, collisions,
                             ep.scenario.parked if ep.scenario is not None else None, ep.scenario, ep.policy.name,
                             wall_s, ep.map, tracks, timing, np.asarray(solve_ms), vehicles,
                             grids, ep.grid.spec if ep.grid is not None else None)
