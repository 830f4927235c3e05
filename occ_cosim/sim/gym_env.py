"""The Gymnasium environment on the steppable episode (docs/gym.md): ``occ_cosim/Crosswalk-v0``.

One ``step`` is one decision period of the loop (0.5 s by default, the study's): the agent's action is the speed
scale for it (and, optionally, a stop line at the next crosswalk); the loop runs its control steps, with the same
speed controller, lateral MPC, last line of defence and SUMO world as every run, to the next decision, and the
observation is what a policy sees there. The agent sees only what the car perceives; the reward, like the metrics,
is judged on SUMO's truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from occ_cosim import GYM_ENV_ID
from occ_cosim.world.site import DEFAULT_SITE
from policies.base import SpeedPolicy

ENV_ID = GYM_ENV_ID  # registered by occ_cosim/__init__.py once gymnasium is imported
MAX_PERSONS = 8            # persons seen, nearest first; the rest are left out
PERSON_FIELDS = ("s_m", "l_m", "v_s_mps", "v_l_mps", "present")
NO_CROSSWALK_M = 1000.0    # the distance to the next crosswalk when none is ahead


@dataclass(frozen=True)
class RewardParams:
    """The study's reward, per decision period (docs/gym.md): ``goal`` once on reaching the goal; ``not_yielding``
    for each period with a SUMO step at which the car moves with its footprint on a crosswalk a person is on;
    ``fast_unseen`` for each period with a control step faster than ``fast_unseen_speed_mps`` while somebody is on a
    crosswalk and the car sees nobody on one; ``collision`` (ours; the study has none) once, on touching a person,
    which ends the episode."""

    goal: float = 100.0
    not_yielding: float = -50.0
    fast_unseen: float = -5.0
    fast_unseen_speed_mps: float = 6.0
    collision: float = -50.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise ValueError(f"RewardParams.{f.name} must be a finite number (got {v!r})")
        if self.fast_unseen_speed_mps < 0:
            raise ValueError(f"RewardParams.fast_unseen_speed_mps must be >= 0 (got {self.fast_unseen_speed_mps!r})")


class CrosswalkEnv(gym.Env):
    """``gymnasium.make("occ_cosim/Crosswalk-v0", site="fremont", scenario="occluded", seed=0)``.

    Observation (a ``Dict``): ``speed_mps``, ``s_m`` (the centre of gravity's station), ``crosswalk_m`` (front bumper
    to the next crosswalk's near edge; 1000 with none ahead), ``counts`` (unobservable tiles: whole grid, road, ego
    lane), ``ped_detected`` (a person seen on a crosswalk), ``persons`` (up to 8 persons seen, nearest first: s, l,
    velocity along s and l, present flag; zero rows after them), and with ``observe_grid=True`` the ``grid`` (tiles:
    0 free, 1 occupied, 2 unobservable). Action: the speed scale in [0, 1] (a ``Box`` of one); with
    ``stop_line_action=True`` a ``Dict`` of ``scale`` and ``stop`` (1: stop before the next crosswalk). ``terminated``
    at the goal or on touching a person; ``truncated`` at the duration. ``info`` holds ``t_s`` and, when the episode
    ends, ``metrics``: the episode's metrics as ``summary.json`` has them. ``perception``: faults the agent sees
    through (``latency=S,dropout=P,noise=M``, docs/perception.md; default none).
    """

    metadata = {"render_modes": []}

    def __init__(self, site: str = DEFAULT_SITE, scenario: str = "occluded", seed: int | None = None,
                 duration_s: float | None = None, decision_period_s: float | None = None,
                 reward: RewardParams | None = None, observe_grid: bool = False, stop_line_action: bool = False,
                 route: str | None = None, perception: str = "none") -> None:
        from occ_cosim.perception.faults import PerceptionFaults
        from occ_cosim.sim.episode import DEFAULT_DECISION_PERIOD_S, LoopConfig
        from occ_cosim.world.scenario import SCENARIO_NAMES, default_duration_s
        from occ_cosim.world.site import check_site_arg

        if scenario not in SCENARIO_NAMES:
            raise ValueError(f"scenario must be one of {', '.join(SCENARIO_NAMES)} (got {scenario!r})")
        self.site = check_site_arg(site, route)
        self.scenario_name = scenario
        self.config = LoopConfig(
            duration_s=default_duration_s(scenario) if duration_s is None else duration_s,
            decision_period_s=DEFAULT_DECISION_PERIOD_S if decision_period_s is None else decision_period_s,
            perception=PerceptionFaults.parse(perception))
        self.reward_params = reward or RewardParams()
        self.observe_grid, self.stop_line_action = observe_grid, stop_line_action
        self._next_seed = 0 if seed is None else int(seed)
        grid = self.site.grid
        n_tiles = grid.n_ahead * grid.n_lateral
        inf = np.inf
        obs = {"speed_mps": spaces.Box(0.0, inf, (1,), np.float64), "s_m": spaces.Box(-inf, inf, (1,), np.float64),
               "crosswalk_m": spaces.Box(-inf, inf, (1,), np.float64),
               "counts": spaces.Box(0.0, float(n_tiles), (3,), np.float64), "ped_detected": spaces.Discrete(2),
               "persons": spaces.Box(-inf, inf, (MAX_PERSONS, len(PERSON_FIELDS)), np.float64)}
        if observe_grid:
            obs["grid"] = spaces.Box(0, 2, (grid.n_ahead, grid.n_lateral), np.int8)
        self.observation_space = spaces.Dict(obs)
        scale = spaces.Box(0.0, 1.0, (1,), np.float64)
        self.action_space = spaces.Dict({"scale": scale, "stop": spaces.Discrete(2)}) if stop_line_action else scale
        self._world = self._episode = None
        self._ended = False
        self._tracks_seen = self._rows_seen = 0

    # -- Gymnasium ----------------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode of the scenario drawn with ``seed`` (default: the next seed after the last episode's)."""
        super().reset(seed=seed)
        from occ_cosim.sim.episode import Episode
        from occ_cosim.world.scenario import make_scenario
        from occ_cosim.world.sumo_world import SumoWorld, start_pose

        self._close_world()
        if seed is not None:
            self._next_seed = int(seed)
        self.scenario_seed, self._next_seed = self._next_seed, self._next_seed + 1
        roadmap = self.site.map
        scenario = make_scenario(self.scenario_name, seed=self.scenario_seed, roadmap=roadmap)
        pose = start_pose(roadmap.frame, scenario.ego_start_s_m, 0.0, scenario.ego_start_speed_mps)
        self._world = SumoWorld(scenario, pose, roadmap=roadmap)
        self._world.start()
        self._episode = Episode(scenario, AgentPolicy(), self._world, self.config, grid=self.site.grid,
                                roadmap=roadmap)
        pin = self._episode.reset()
        self._tracks_seen, self._rows_seen, self._ended = 0, 0, False
        return self._observation(pin), {"t_s": 0.0, "seed": self.scenario_seed}

    def step(self, action):
        from policies.base import SpeedCommand

        ep = self._episode
        if ep is None or self._ended:
            raise RuntimeError("CrosswalkEnv.step: call reset() first (the episode is over or never started)")
        scale, stop = self._action(action)
        stop_s_m = None
        if stop:
            pin = ep.current_input()
            cw = self.site.map.next_crosswalk(pin.s_m + pin.car.body.cg_to_front_m, pin.car.body.length_m)
            stop_s_m = cw.near_s_m if cw is not None else None
        ep.step(SpeedCommand(scale, stop_s_m=stop_s_m))
        reward, hit = self._reward(ep)
        goal = ep.vehicle.state.s_m >= self.site.map.goal_s_m
        terminated = bool(goal or hit)
        if goal:
            reward += self.reward_params.goal
        truncated = ep.done and not terminated
        self._ended = terminated or truncated
        info = {"t_s": ep.t_s, "seed": self.scenario_seed}
        if self._ended:
            info["metrics"] = self.metrics()
        return self._observation(ep.current_input()), float(reward), terminated, bool(truncated), info

    def close(self) -> None:
        self._close_world()

    # -- what the agent gets ------------------------------------------------------------------------------------------
    def episode_result(self):
        """The episode so far (``Episode.result``: its log, tracks and bookkeeping), all of it once it has ended."""
        if self._episode is None:
            raise RuntimeError("CrosswalkEnv: call reset() first")
        res = self._episode.result()
        res.policy = "gym"
        return res

    def metrics(self) -> dict:
        """The episode's metrics so far (all of it once it has ended), as ``summary.json`` has them."""
        from occ_cosim.sim.metrics import episode_metrics

        return {**episode_metrics(self.episode_result()), **self.site.record(), "seed": self.scenario_seed}

    def _observation(self, pin) -> dict:
        counts = pin.counts or {"whole": pin.n_unobservable, "road": 0, "ego_lane": 0}
        front = pin.s_m + pin.car.body.cg_to_front_m
        cw = self.site.map.next_crosswalk(front, pin.car.body.length_m)
        persons = np.zeros((MAX_PERSONS, len(PERSON_FIELDS)), np.float64)
        near = sorted(pin.persons, key=lambda q: math.hypot(q.s_m - pin.s_m, q.l_m))[:MAX_PERSONS]
        for i, q in enumerate(near):
            persons[i] = (q.s_m, q.l_m, q.v_s_mps, q.v_l_mps, 1.0)
        obs = {"speed_mps": np.array([max(pin.speed_mps, 0.0)], np.float64),
               "s_m": np.array([pin.s_m], np.float64),
               "crosswalk_m": np.array([cw.near_s_m - front if cw is not None else NO_CROSSWALK_M], np.float64),
               "counts": np.array([counts["whole"], counts["road"], counts["ego_lane"]], np.float64),
               "ped_detected": int(bool(pin.ped_detected)), "persons": persons}
        if self.observe_grid:
            obs["grid"] = pin.grid.tiles.astype(np.int8) if pin.grid is not None else np.zeros(
                self.observation_space["grid"].shape, np.int8)
        return obs

    def _action(self, action) -> tuple[float, bool]:
        if self.stop_line_action:
            scale, stop = np.asarray(action["scale"], dtype=float).reshape(-1)[0], bool(action["stop"])
        else:
            scale, stop = np.asarray(action, dtype=float).reshape(-1)[0], False
        if not math.isfinite(scale):
            raise ValueError(f"action: the scale must be a finite number in [0, 1] (got {scale!r})")
        return float(min(max(scale, 0.0), 1.0)), stop

    def _reward(self, ep) -> tuple[float, bool]:
        """This decision period's reward but the goal's, judged on SUMO's truth over the period's log rows and the
        persons at its SUMO steps, and whether the car touched a person in it."""
        from occ_cosim.sim.metrics import ego_distances

        p, body, cws = self.reward_params, ep.body, self.site.map.crosswalks
        res = ep.result()
        log, n_rows = res.log, len(res.log["t_s"])
        rows = slice(self._rows_seen, n_rows)
        self._rows_seen = n_rows
        # The persons at every SUMO step of this period whose log row exists (the next decision's is the next's).
        tracks = [tr for tr in res.person_tracks[self._tracks_seen:] if tr["k"] < n_rows]
        self._tracks_seen += len(tracks)
        reward = 0.0
        if any(self._moving_on(log, tr["k"], cws[i], body) for tr in tracks for i in tr["crosswalk_idx"] if i >= 0):
            reward += p.not_yielding
        fast = log["Ux_mps"][rows] > p.fast_unseen_speed_mps
        on = np.nan_to_num(log["ped_on_crosswalk"][rows]) > 0.5
        unseen = on & ~(np.nan_to_num(log["ped_detected"][rows]) > 0.5)
        if np.any(fast & unseen):
            reward += p.fast_unseen
        hit = bool(tracks) and bool(np.any(ego_distances(res, body, tracks) <= 0.0))
        if hit:
            reward += p.collision
        return reward, hit

    @staticmethod
    def _moving_on(log, k: int, cw, body) -> bool:
        """Whether the car, at log row k, moves with its footprint on crosswalk ``cw``."""
        front = log["front_s_m"][k]
        return log["Ux_mps"][k] > 0.1 and cw.near_s_m <= front and front - body.length_m <= cw.far_s_m

    def _close_world(self) -> None:
        if self._world is not None:
            self._world.close()
            self._world = None


class AgentPolicy(SpeedPolicy):
    """The loop's policy slot while an agent acts: its commands come through ``CrosswalkEnv.step``; it knows no
    ground truth and has no decision period of its own (the environment's)."""

    name = "gym"

    def command(self, obs):
        raise RuntimeError("the agent's command comes from CrosswalkEnv.step")

