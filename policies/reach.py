"""``reach``: a reachability speed policy, safe to the end of what the car can see (docs/policies.md, "reach").

For each crosswalk ahead that the ego has not yet cleared, it asks how soon a pedestrian could step onto it, and how
soon one could be in the ego's way on it (its corridor: its width plus a margin about the lateral offsets it will
have there): from the nearest unobservable tile that could hold a pedestrian (on a sidewalk or on the road) and
from every person the car sees, the distance divided by ``v_ped_max_mps`` (Autoware's occlusion-spot idea: an
assumed pedestrian speed and a safety time buffer). Then:

- if the ego, driving on as fast as the speed controller lets it, will have its front bumper on the crosswalk
  ``t_buffer_s`` before any pedestrian could step on (it yields to anyone on it first, wherever on it), and its
  rear bumper past the far edge ``t_buffer_s`` before any could be in its corridor, nothing is commanded;
- if a pedestrian it sees could beat either, it gives the speed controller a stop line at the crosswalk's near
  edge (and releases it as soon as that is no longer so: it never waits at a stop line it can see is clear);
- if only an unseen pedestrian could, it caps the speed at ``v_creep_mps`` from ``t_react_s`` before the near edge
  on, approached on a braking curve at ``a_plan_mps2``: the car stays able to stop before the crosswalk until it
  is slow, then creeps on rather than stopping, and its view round the occluder widens as it does (where somebody
  may stand on the crosswalk unseen, the cap starts where creeping commits it, so that it commits slow). It is
  committed, and lets the car clear the crosswalk, once it could no longer stop before it even braking at
  ``a_brake_mps2``. A car standing at the near edge would see no more than it does, so
  waiting there would wait for ever; creeping is our answer to Autoware's open "best safe motion". Once the front
  bumper is on the crosswalk the policy lets the car clear it; the loop's own last line of defence still stops it
  for any person it sees in its path. With several crosswalks ahead the strictest of their commands is sent
  (``ReachPolicy._stricter``), so that, committed to one or clear to pass it, the car still slows for the next.

Off the crosswalks (``places``), every place next to its way where somebody could stand unseen (the edge of the
unobservable space on the road or a sidewalk) or stands in view gets a speed cap too: somebody there needs ``t_p``
to be in the car's way, and at v <= 2 a_brake (t_p - t_react) the car can always either pass first or stop before
the place once it sees them set off (Autoware's occlusion-spot safe velocity); never below ``v_creep_mps``.

The policy uses only what the car perceives: the occupancy grid, the persons it sees (positions and velocities), the
map, its own state. Where pedestrians can be hidden is read off the grid, not from the scenario.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from occ_cosim.core.geometry import PathBox
from occ_cosim.world.roadmap import STANDING_MPS, STOPPED_BESIDE_M
from occ_cosim.vehicle.speed import SpeedParams, capped_time_to_cover  # the car's own kinematics
from policies.base import PolicyInput, SpeedCommand, SpeedPolicy

FREE, UNOBSERVABLE = 0, 2  # occupancy tile states (occ_cosim.perception.occupancy)
AWAY_GAP_M = 1.0   # a person walking away from the crosswalk still counts while this close to it
WALKING_MPS = 0.3  # slower than this, a person counts as standing (it may set off in any direction)
# A walker lost from view on a crosswalk is taken to walk on at this share of its measured pace: a velocity from two
# sightings 0.1 s apart is off by up to about 15 % (0.96 to 1.20 m/s for a 1.05 m/s walker).
LOST_PACE = 0.75


@dataclass(frozen=True)
class ReachParams:
    v_ped_max_mps: float = 2.0      # fastest pedestrian assumed: the families' walking speeds reach 2.5 m/s rarely
    ped_speed_margin: float = 0.25  # a person seen walking may speed up by this fraction (up to v_ped_max_mps)
    t_memory_s: float = 3.0         # a person lost from view is assumed walking on, unseen, this long
    t_pause_s: float = 0.0          # a walker lost from view on a crosswalk may stand still on it this long first
    t_react_s: float = 0.2          # the car's reaction time: perception, decision, actuator lag
    t_latency_s: float = 0.0        # how old what it perceives is (a perception latency): people come nearer meanwhile
    noise_margin_m: float = 0.0     # a person it sees may be this much nearer than its sighting (position noise)
    a_plan_mps2: float = 4.0        # the braking curve down to the creep speed: firm, well below the 7 limit
    t_buffer_s: float = 0.5         # on the crosswalk, and out of its way, this long before a pedestrian could be
    v_creep_mps: float = 2.0        # never slower than this for an unseen pedestrian
    ped_radius_m: float = 0.25      # half a pedestrian's footprint
    corridor_margin_m: float = 0.3  # the car's way across the crosswalk: its width plus this each side (the loop's)
    # 0: it stops before a crosswalk while a vehicle stands in the lane beside its own, before that crosswalk
    # (stopped, most likely, for somebody it hides: the multiple-threat crash; passing it is forbidden in many
    # places); 1: it passes, reasoning on what it can see as everywhere else.
    pass_stopped_vehicle: float = 0.0
    # 1: it also slows for every place off the crosswalks next to its way where somebody could stand unseen, or
    # stands in view (dart-outs: children between parked cars); 0: crosswalks only.
    places: float = 1.0
    v_dart_mps: float = 3.0         # how fast somebody standing there in view could run into its way (runners)
    v_hidden_mps: float = 1.0       # how fast somebody unseen there could (0: the car assumes nobody is)

    def __post_init__(self) -> None:
        ranges = {"v_ped_max_mps": (0.1, 10.0), "ped_speed_margin": (0.0, 10.0),
                  "t_memory_s": (0.0, 30.0), "t_pause_s": (0.0, 30.0), "t_react_s": (0.0, 3.0), "t_latency_s": (0.0, 2.0),
                  "noise_margin_m": (0.0, 2.0), "a_plan_mps2": (0.5, 10.0),
                  "t_buffer_s": (0.0, 10.0), "v_creep_mps": (0.0, 10.0),
                  "ped_radius_m": (0.0, 2.0), "corridor_margin_m": (0.0, 5.0), "pass_stopped_vehicle": (0.0, 1.0),
                  "places": (0.0, 1.0), "v_dart_mps": (0.1, 10.0), "v_hidden_mps": (0.0, 10.0)}
        for f in fields(self):
            lo, hi = ranges[f.name]
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"reach: {f.name} must be in [{lo:g}, {hi:g}] (got {v!r})")


def _still_crossing(q, age_s: float, crosswalks, pause_s: float = 0.0) -> bool:
    """Whether a person last seen ``age_s`` ago walking on a crosswalk would still be on it, carried on at
    ``LOST_PACE`` of its measured velocity after standing still ``pause_s`` of that time."""
    if not q.on_crosswalk or math.hypot(q.v_s_mps, q.v_l_mps) <= WALKING_MPS:
        return False
    walked_s = max(age_s - pause_s, 0.0)
    s, l = q.s_m + LOST_PACE * q.v_s_mps * walked_s, q.l_m + LOST_PACE * q.v_l_mps * walked_s
    return any(_touches(q, s, l, cw.box) for cw in crosswalks)


def _may_pause_unseen(q, age_s: float, hidden, crosswalks) -> bool:
    """Whether a walker lost from view on a crosswalk ``age_s`` ago could be standing still on it now, unseen: an
    unobservable tile (``ReachPolicy._hidden_tiles``) touches her way on the crosswalk since her last sighting (from
    there to where ``LOST_PACE`` would have taken her, her footprint wide). Where all of it is in view, she would be
    seen standing there."""
    s1, l1 = q.s_m + LOST_PACE * q.v_s_mps * age_s, q.l_m + LOST_PACE * q.v_l_mps * age_s
    hs, hl = 0.5 * q.length_m, 0.5 * q.width_m
    for cw in crosswalks:
        if not _touches(q, q.s_m, q.l_m, cw.box):
            continue  # not the crosswalk she was on
        b = cw.box
        s_lo, s_hi = max(min(q.s_m, s1) - hs, b.s_min), min(max(q.s_m, s1) + hs, b.s_max)
        l_lo, l_hi = max(min(q.l_m, l1) - hl, b.l_min), min(max(q.l_m, l1) + hl, b.l_max)
        if s_hi > s_lo and l_hi > l_lo and ReachPolicy._hidden_on(hidden, PathBox(s_lo, s_hi, l_lo, l_hi)):
            return True
    return False


def _touches(q, s_m: float, l_m: float, box) -> bool:
    """Whether person ``q``'s footprint, centred at (s_m, l_m), touches the path-frame box."""
    hs, hl = 0.5 * q.length_m, 0.5 * q.width_m
    return box.s_min - hs <= s_m <= box.s_max + hs and box.l_min - hl <= l_m <= box.l_max + hl


def _on_foot(roadmap, l_m: np.ndarray) -> np.ndarray:
    """Which lateral offsets lie on the road or a sidewalk: where a pedestrian can be."""
    walk = [roadmap.road] + [w.box for w in roadmap.sidewalks]
    return (l_m >= min(b.l_min for b in walk)) & (l_m <= max(b.l_max for b in walk))


def _stopping_m(v_mps, t_react_s: float, a_brake_mps2: float):
    """Distance to stop from ``v_mps`` (a float or an array): reacting, then braking at the limit."""
    return v_mps * t_react_s + v_mps * v_mps / (2.0 * a_brake_mps2)


def _gap_to_box(s, l, half_s, half_l, box) -> np.ndarray:
    """Distance from boxes centred at (s, l) with half sizes to an axis-aligned path-frame box (0 if they touch)."""
    ds = np.maximum(np.maximum(box.s_min - (s + half_s), (s - half_s) - box.s_max), 0.0)
    dl = np.maximum(np.maximum(box.l_min - (l + half_l), (l - half_l) - box.l_max), 0.0)
    return np.hypot(ds, dl)


class ReachPolicy(SpeedPolicy):
    name = "reach"
    settings = {f.name: float for f in fields(ReachParams)}

    def __init__(self, **settings) -> None:
        self.p = ReachParams(**settings)
        self._last_seen: dict[str, tuple[float, object]] = {}  # person id -> (time, its last sighting)

    def reset(self) -> None:
        self._last_seen = {}

    @property
    def decision_period_s(self) -> float:
        return 0.1  # every perception step: the stop line and the cap follow what the car sees

    def scale(self, obs: PolicyInput) -> float:
        return self.command(obs).scale

    def command(self, obs: PolicyInput) -> SpeedCommand:
        if obs.roadmap is None or obs.grid is None or obs.car is None:  # not in a loop: nothing to reason about
            return SpeedCommand(1.0)
        sightings = self._sightings(obs)
        cap = self._places_cap(obs, sightings) if self.p.places >= 0.5 else None
        return self._slower(obs, self._crosswalks(obs, sightings, cap), cap)

    def _crosswalks(self, obs: PolicyInput, sightings, cap=None) -> SpeedCommand:
        """The command for the crosswalks ahead (the module's docstring), its deadlines met driving under ``cap``
        (the places' speed cap, ``_places_cap``) where there is one. Each crosswalk the car has not cleared is
        judged on its own, and the strictest of their commands kept (``_stricter``): committed to one, or clear to
        pass it, the car must still be able to slow for the next (two crosswalks a few metres apart)."""
        p, roadmap, car = self.p, obs.roadmap, obs.car
        body = car.body
        hidden = None  # the unobservable tiles a pedestrian could be in (_hidden_tiles): read once, when needed
        front = obs.s_m + body.cg_to_front_m
        rear = front - body.length_m
        t_react = p.t_react_s + p.t_latency_s
        out = None
        for cw in roadmap.crosswalks:
            if cw.far_s_m < rear:
                continue  # cleared
            d_near = cw.near_s_m - front
            if d_near < _stopping_m(max(obs.speed_mps, 0.0), t_react, car.a_brake_mps2):
                # On it, or so close that it could not stop before it even braking at the limit: committed, it
                # clears it (the loop still brakes for anyone it sees in its path).
                continue
            if p.pass_stopped_vehicle < 0.5 and self._stopped_beside(obs, cw):
                out = self._stricter(obs, out, SpeedCommand(1.0, stop_s_m=cw.near_s_m))  # not past it: wait
                continue
            # Two deadlines: the front bumper on the crosswalk before anyone could step onto it (the yield), and
            # the rear past its far edge before anyone could be in the car's way there (its corridor).
            # What it perceives is t_latency_s old: anyone may have come that much nearer since.
            def cover(d_m):  # time_to_cover where there is no cap
                return capped_time_to_cover(front, obs.speed_mps, d_m, car.a_go_mps2, car.v_max_mps, *(cap or ()))

            need_on_s = cover(d_near) + p.t_buffer_s + p.t_latency_s
            need_s = cover(cw.far_s_m - rear) + p.t_buffer_s + p.t_latency_s
            way = self._corridor(obs, cw)
            seen_first = (self._seen_reach_s(sightings, cw.box) < need_on_s
                          or self._seen_reach_s(sightings, way) < need_s)
            if hidden is None:
                hidden = self._hidden_tiles(obs)
            hidden_first = (self._hidden_reach_s(hidden, cw.box, need_on_s * p.v_ped_max_mps) < need_on_s
                            or self._hidden_reach_s(hidden, way, need_s * p.v_ped_max_mps) < need_s)
            if not (seen_first or hidden_first):
                continue  # on it and out of the way before anyone could get there
            if seen_first:
                out = self._stricter(obs, out, SpeedCommand(1.0, stop_s_m=cw.near_s_m))  # someone it sees could
                continue
            # Able to stop before the near edge: creep speed from t_react before it, on a braking curve at a_plan.
            # Somebody may be on the crosswalk already, unseen: then at creep speed where creeping commits it. On
            # the curve to the edge it would commit at 4 m/s 2 m before the edge, seeing less, and a person on the
            # crosswalk before it commits is one it has failed to yield to. Anybody else steps on in view, or
            # after it has committed. Committed by the near edge at the latest: the cap ends there.
            if self._hidden_on(hidden, cw.box):
                # The curve's start placed so that none of it commits the car: stopping_m(v) less the curve's
                # distance down to creep speed, at its largest over the speeds it runs through.
                v = np.linspace(p.v_creep_mps, max(obs.speed_mps, p.v_creep_mps), 32)
                ahead_m = float(np.max(_stopping_m(v, t_react, car.a_brake_mps2)
                                       - (v * v - p.v_creep_mps ** 2) / (2.0 * p.a_plan_mps2)))
            else:
                ahead_m = t_react * p.v_creep_mps
            cap_s = cw.near_s_m - ahead_m
            out = self._stricter(obs, out, SpeedCommand(1.0, v_cap_mps=p.v_creep_mps, cap_s_m=cap_s,
                                                        cap_decel_mps2=p.a_plan_mps2, cap_end_s_m=cw.near_s_m))
        return SpeedCommand(1.0) if out is None else out

    @classmethod
    def _stricter(cls, obs: PolicyInput, cmd: SpeedCommand | None, other: SpeedCommand) -> SpeedCommand:
        """Two crosswalks' commands as one: the nearer stop line, and the cap that allows the lower speed at the
        front bumper now (``_slower``; the policy decides again at every perception step, so the other cap takes
        over where it becomes the lower)."""
        if cmd is None:
            return other
        if other.v_cap_mps is not None:
            cmd = cls._slower(obs, cmd, (other.v_cap_mps, other.cap_s_m, other.cap_decel_mps2, other.cap_end_s_m))
        if other.stop_s_m is not None and (cmd.stop_s_m is None or other.stop_s_m < cmd.stop_s_m):
            cmd = replace(cmd, stop_s_m=other.stop_s_m)
        return cmd

    def _places_cap(self, obs: PolicyInput, sightings) -> tuple[float, float, float, float] | None:
        """The speed cap for the places off the crosswalks next to the car's way ahead (docs/policies.md, "Places off
        the crosswalks"), as (v_cap, cap_s, cap_decel, cap_end), or None. Somebody at such a place, unseen at the
        edge of unobservable space or seen, could be in the car's corridor ``t_p`` after setting off (at
        ``v_dart_mps``; one seen walking, at about its pace). Seeing them set off, the car meets them only if it can
        neither pass first nor stop before their station: at a speed v <= 2 a_brake (t_p - t_react) it can always do
        one or the other (Autoware's occlusion-spot safe velocity). So it caps its speed there, never below
        ``v_creep_mps``, from where it could no longer stop before the place until its front bumper is past it,
        approached on a braking curve (``a_plan_mps2``; the car's firmest braking for a place it meets late). The
        place that allows the lowest speed at the front bumper now is the one commanded."""
        p, car = self.p, obs.car
        front = obs.s_m + car.body.cg_to_front_m
        t_react, a_b = p.t_react_s + p.t_latency_s, car.a_brake_mps2
        # Farther than this a place allows the speed limit still: its braking curve from the limit, and its start.
        within_m = (_stopping_m(car.v_max_mps, t_react, a_b)
                    + max(car.v_max_mps ** 2 - p.v_creep_mps ** 2, 0.0) / (2.0 * p.a_plan_mps2) + 1.0)
        s_at, t_p, seen = self._place_times(obs, sightings, front, within_m)
        v_c = np.maximum(2.0 * a_b * (t_p - t_react), p.v_creep_mps)
        keep = v_c < car.v_max_mps
        if not keep.any():
            return None
        s_at, v_c, seen = s_at[keep], v_c[keep], seen[keep]
        v_top = car.v_max_mps  # the fastest it may drive on the curve (above every kept place's v_c)

        def curve(a_c):  # (speed allowed at the front bumper, the cap's station) on a braking curve at a_c
            # The curve's start: where stopping_m(v) less the curve's distance down to v_c, at its largest over the
            # speeds it runs through, is left before the place (so that none of the curve commits the car).
            v_star = np.clip(t_react / (1.0 / a_c - 1.0 / a_b), v_c, v_top) if a_c < a_b else v_top
            cap_s = s_at - (_stopping_m(v_star, t_react, a_b) - (v_star * v_star - v_c * v_c) / (2.0 * a_c))
            return np.sqrt(v_c * v_c + 2.0 * a_c * np.maximum(cap_s - front, 0.0)), cap_s

        allowed, cap_s = curve(p.a_plan_mps2)
        a_c = np.full(allowed.shape, p.a_plan_mps2)
        # A person it sees from above the planned curve (stepping out ahead): the car's firmest braking to it. Not for
        # an unseen one: the edge of what it sees moves as it drives, and braking hard for every edge that came
        # nearer would shake the car for nobody.
        late = seen & (allowed < obs.speed_mps - 1e-9)
        if late.any():
            allowed_b, cap_s_b = curve(a_b)
            allowed, cap_s = np.where(late, allowed_b, allowed), np.where(late, cap_s_b, cap_s)
            a_c = np.where(late, a_b, a_c)
        k = int(np.argmin(allowed))
        return float(v_c[k]), float(cap_s[k]), float(a_c[k]), float(s_at[k])

    def _place_times(self, obs: PolicyInput, sightings, front_m: float, within_m: float):
        """Stations (s) the car must be able to stop before, and the time ``t_p`` somebody there needs to be in the
        car's corridor at that station, for every place off the crosswalks within ``within_m`` ahead of the front
        bumper: each unobservable tile on the road or a sidewalk at the edge of what the car sees (a person there
        steps into view first: a tile deeper in has its person come out through the edge), and each person seen or
        remembered (``_sightings``) off the crosswalks."""
        p, roadmap, body = self.p, obs.roadmap, obs.car.body
        half_w = 0.5 * body.width_m  # the body itself: nearer than corridor_margin_m, the loop brakes anyway
        plan_s = np.asarray(obs.plan_s_m, dtype=float)
        plan_e = np.asarray(obs.plan_e_m, dtype=float)
        lat_now = obs.ego.lat_m if obs.ego is not None else 0.0

        def lane_offset(s_m):  # the car's planned lateral offset when its front reaches station s
            if plan_s.size == 0:
                return np.full(np.shape(s_m), lat_now)
            return np.interp(np.asarray(s_m, dtype=float) - body.cg_to_front_m, plan_s, plan_e)

        def off_crosswalks(s_lo, s_hi):
            ok = np.ones(np.shape(s_lo), dtype=bool)
            for cw in roadmap.crosswalks:
                ok &= (s_hi < cw.box.s_min) | (s_lo > cw.box.s_max)
            return ok

        # Unobservable tiles with a free neighbour: where a hidden person would step into view.
        g, model = obs.grid, obs.grid_model
        half_tile = 0.5 / model.spec.tiles_per_m
        hidden = g.tiles == UNOBSERVABLE
        free = g.tiles == FREE
        edge = np.zeros_like(hidden)
        edge[1:] |= free[:-1]
        edge[:-1] |= free[1:]
        edge[:, 1:] |= free[:, :-1]
        edge[:, :-1] |= free[:, 1:]
        i, j = np.nonzero(hidden & edge)
        s, l = model.tiles_path_coords_at(g, i, j)
        r = half_tile + p.ped_radius_m
        keep = ((s - r > front_m) & (s - r <= front_m + within_m) & off_crosswalks(s - r, s + r)
                & _on_foot(roadmap, l))
        s, l = s[keep], l[keep]
        gap = np.maximum(np.abs(l - lane_offset(s)) - half_w - r, 0.0)
        stations, times = ([s - r], [gap / p.v_hidden_mps]) if p.v_hidden_mps > 0.0 else ([], [])
        n_hidden = int(s.size) if stations else 0

        for age_s, q in sightings:
            s_near = q.s_m - 0.5 * q.length_m - p.noise_margin_m
            if (q.on_crosswalk or not front_m < s_near <= front_m + within_m
                    or not off_crosswalks(s_near, q.s_m + 0.5 * q.length_m + p.noise_margin_m)):
                continue
            e = float(lane_offset(q.s_m))
            way = PathBox(front_m, front_m + 2.0 * within_m, e - half_w, e + half_w)
            t_reach = self._seen_reach_s([(age_s, q)], way, p.v_dart_mps)
            if math.isfinite(t_reach):
                stations.append(np.array([s_near]))
                times.append(np.array([t_reach]))
        if not stations:
            return np.empty(0), np.empty(0), np.empty(0, dtype=bool)
        s_at = np.concatenate(stations)
        return s_at, np.concatenate(times), np.arange(s_at.size) >= n_hidden

    @staticmethod
    def _slower(obs: PolicyInput, cmd: SpeedCommand, cap) -> SpeedCommand:
        """``cmd`` with the cap ``cap`` (v_cap, cap_s, cap_decel, cap_end) in place of its own where that allows a
        lower speed at the front bumper now (its stop line kept)."""
        if cap is None:
            return cmd
        front = obs.s_m + obs.car.body.cg_to_front_m

        def allowed(v_cap, cap_s, a, cap_end):
            if v_cap is None or (cap_end is not None and front > cap_end):
                return math.inf
            d = -math.inf if cap_s is None else cap_s - front
            return v_cap if d <= 0.0 else math.sqrt(v_cap * v_cap + 2.0 * a * d)

        a_cmd = cmd.cap_decel_mps2 or SpeedParams.a_comf_mps2  # as the speed profile applies it
        if allowed(*cap) >= allowed(cmd.v_cap_mps, cmd.cap_s_m, a_cmd, cmd.cap_end_s_m):
            return cmd
        v_cap, cap_s, a, cap_end = cap
        return replace(cmd, v_cap_mps=v_cap, cap_s_m=cap_s, cap_decel_mps2=a, cap_end_s_m=cap_end)

    @staticmethod
    def _stopped_beside(obs: PolicyInput, cw) -> bool:
        """A vehicle standing in a lane of the ego's direction next to the one it is in, beside or ahead of it, its
        front within ``STOPPED_BESIDE_M`` before the crosswalk's near edge (or up to 0.5 m onto it)."""
        roadmap = obs.roadmap
        if not obs.vehicles or roadmap.lanes_per_direction["ego"] < 2 or obs.ego is None:
            return False
        number_at = roadmap.ego_lane_number
        ego = number_at(obs.s_m, obs.ego.lat_m)
        rear = obs.s_m + obs.car.body.cg_to_front_m - obs.car.body.length_m
        for ob in obs.vehicles:
            if abs(ob.v_s_mps) >= STANDING_MPS or not cw.near_s_m - STOPPED_BESIDE_M <= ob.s_max <= cw.near_s_m + 0.5:
                continue
            if ob.s_max <= rear:
                continue  # behind the car (one waiting for it to pull out, say): it hides nothing ahead
            lane = number_at(*ob.center)
            if ego is not None and lane is not None and abs(lane - ego) == 1:
                return True
        return False

    def _corridor(self, obs: PolicyInput, cw) -> PathBox:
        """The part of the crosswalk the car will sweep: its stations, and the car's width plus ``corridor_margin_m``
        about every lateral offset it will have there: where it is now, its plan's offsets while its body is on the
        crosswalk, and its lane's centre, where it returns to."""
        p = self.p
        offsets = [0.0] + ([obs.ego.lat_m] if obs.ego is not None else [])
        body = obs.car.body
        lo_s, hi_s = cw.near_s_m - body.cg_to_front_m, cw.far_s_m + body.length_m - body.cg_to_front_m
        offsets += [e for s, e in zip(obs.plan_s_m, obs.plan_e_m) if lo_s <= s <= hi_s]
        half = 0.5 * body.width_m + p.corridor_margin_m
        box = cw.box
        return PathBox(box.s_min, box.s_max, max(box.l_min, min(offsets) - half), min(box.l_max, max(offsets) + half))

    def _sightings(self, obs: PolicyInput) -> list[tuple[float, object]]:
        """(seconds since seen, person) for every person seen now (0) and every person lost from view less than
        ``t_memory_s`` ago: one that walks behind the parked vehicle towards the crosswalk is still coming. One lost
        from view walking on a crosswalk is remembered for as long as it would still be on it at ``LOST_PACE`` of
        its measured pace (a walker lost on the far lanes of a wide road is still crossing them), after standing
        still up to ``t_pause_s`` there."""
        for q in obs.persons:
            self._last_seen[q.id] = (obs.t_s, q)
        crosswalks, hidden = obs.roadmap.crosswalks, None

        def kept(q, age_s: float) -> bool:
            nonlocal hidden
            if age_s <= self.p.t_memory_s or _still_crossing(q, age_s, crosswalks):
                return True
            if self.p.t_pause_s <= 0.0 or not _still_crossing(q, age_s, crosswalks, self.p.t_pause_s):
                return False  # (with no pause, the test above was this one)
            hidden = self._hidden_tiles(obs) if hidden is None else hidden
            return _may_pause_unseen(q, age_s, hidden, crosswalks)

        for pid in [pid for pid, (t, q) in self._last_seen.items() if not kept(q, obs.t_s - t)]:
            del self._last_seen[pid]
        return [(obs.t_s - t, q) for t, q in self._last_seen.values()]

    def _seen_reach_s(self, sightings: list[tuple[float, object]], box, v_max_mps: float | None = None) -> float:
        """Earliest time a person it sees could step onto the crosswalk: its footprint's gap over the speed it could
        walk at. A person standing may set off at ``v_ped_max_mps`` in any direction; one walking keeps about its
        pace, whatever way it turns: its measured speed, ``ped_speed_margin`` faster (at most ``v_ped_max_mps``).
        One walking away, more than ``AWAY_GAP_M`` off it, is no threat: it would have to stop and turn first, and
        is seen doing so. One lost from view ``age_s`` ago has walked on since: towards the crosswalk, it is that
        much nearer (whichever way it turned); away from it, it is where it went. ``v_max_mps`` (default
        ``v_ped_max_mps``) is the fastest it could go."""
        p, best = self.p, math.inf
        v_max = p.v_ped_max_mps if v_max_mps is None else v_max_mps
        for age_s, q in sightings:
            s_m, l_m = q.s_m, q.l_m
            speed = math.hypot(q.v_s_mps, q.v_l_mps)
            v_mps = v_max
            if speed > WALKING_MPS:
                v_mps = min(v_max, speed * (1.0 + p.ped_speed_margin))
                # Towards the box's nearest point, or away from it?
                ds = min(max(s_m, box.s_min), box.s_max) - s_m
                dl = min(max(l_m, box.l_min), box.l_max) - l_m
                if ds * q.v_s_mps + dl * q.v_l_mps <= 0.0:
                    # Where it went; one lost on a crosswalk at LOST_PACE after standing up to t_pause_s
                    # (``_sightings``: it is still crossing).
                    pace, walked_s = (LOST_PACE, max(age_s - p.t_pause_s, 0.0)) if q.on_crosswalk else (1.0, age_s)
                    s_m, l_m, age_s = s_m + pace * q.v_s_mps * walked_s, l_m + pace * q.v_l_mps * walked_s, 0.0
                    if float(_gap_to_box(s_m, l_m, 0.5 * q.length_m, 0.5 * q.width_m, box)) > AWAY_GAP_M:
                        continue
            gap = max(float(_gap_to_box(s_m, l_m, 0.5 * q.length_m, 0.5 * q.width_m, box)) - p.noise_margin_m, 0.0)
            best = min(best, max(gap / v_mps - age_s, 0.0))
        return best

    @staticmethod
    def _hidden_tiles(obs: PolicyInput) -> tuple[np.ndarray, np.ndarray, float]:
        """Path-frame centres (s, l) of the unobservable tiles on a sidewalk or the road, and half a tile's side."""
        g, roadmap = obs.grid, obs.roadmap
        half_tile = 0.5 / obs.grid_model.spec.tiles_per_m
        hidden = g.tiles == UNOBSERVABLE
        if not hidden.any():
            return np.empty(0), np.empty(0), half_tile
        s, l = obs.grid_model.tile_path_coords(g.sensor_e_m, g.sensor_n_m, g.heading_rad)
        s, l = s[hidden], l[hidden]
        on_foot = _on_foot(roadmap, l)
        return s[on_foot], l[on_foot], half_tile

    @staticmethod
    def _hidden_on(hidden, box) -> bool:
        """Could a pedestrian it cannot see stand on the crosswalk now: an unobservable tile (``_hidden_tiles``)
        holding a point of it."""
        s, l, half_tile = hidden
        return bool(np.any(_gap_to_box(s, l, half_tile, half_tile, box) == 0.0))

    def _hidden_reach_s(self, hidden, box, within_m: float) -> float:
        """Earliest time a pedestrian hidden in an unobservable tile on a sidewalk or the road (``_hidden_tiles``)
        could step onto the crosswalk (tiles farther than ``within_m`` do not matter)."""
        s, l, half_tile = hidden
        near = (s >= box.s_min - within_m) & (s <= box.s_max + within_m)
        if not near.any():
            return math.inf
        # A tile stands for a pedestrian anywhere in it: its centre's distance less half its diagonal.
        gap = _gap_to_box(s[near], l[near], half_tile + self.p.ped_radius_m, half_tile + self.p.ped_radius_m, box)
        return float(gap.min()) / self.p.v_ped_max_mps
