"""The safety layer (docs/design.md, "The last line of defence"): where the speed profile must stop, whatever the
policy commands: the near edge of each crosswalk a known pedestrian is on, and, wherever the car is, before any
person it sees in its path or walking into it."""

from __future__ import annotations

import numpy as np

from occ_cosim.core.params import EgoBody
from occ_cosim.vehicle.mpc import MpcResult
from occ_cosim.vehicle.plant import VehicleState
from policies.base import PersonSeen

# A person is in the ego's path when it is (or walks, within IN_PATH_HORIZON_S, into) the ego's width plus
# IN_PATH_MARGIN_M about its plan, at most IN_PATH_RANGE_M ahead of the front bumper.
IN_PATH_MARGIN_M = 0.3
IN_PATH_HORIZON_S = 3.0
IN_PATH_RANGE_M = 40.0
IN_PATH_LATENCY_S = 0.2  # perception step and actuator lag before the brakes bite
IN_PATH_CLEARANCE_M = 0.5  # the front bumper stops at least this far short of the person (even braking late)


class SafetyLayer:
    """The stops the loop adds to the policy's command, for a car of ``body`` braking at most ``a_brake_mps2``."""

    def __init__(self, roadmap, body: EgoBody, a_brake_mps2: float) -> None:
        self.map, self.body, self.a_brake_mps2 = roadmap, body, a_brake_mps2
        self._plan_e_memo: dict = {}

    def crosswalk_stops(self, x: VehicleState, known: dict) -> list[float]:
        """The near edge of each crosswalk a known pedestrian is on (``known``: id -> KnownPedestrian), while the
        front bumper is short of it."""
        cws, front = self.map.crosswalks, x.s_m + self.body.cg_to_front_m
        # A crosswalk's near edge is a stop until the front bumper is past it; a car that came to rest just past it
        # (braking late) holds there. A moving car already on it clears it (the path check still applies).
        return sorted({cw.near_s_m for cw in (cws[k.crosswalk] for k in known.values())
                       if front <= cw.near_s_m or (front <= cw.near_s_m + 0.5 and x.ux_mps < 0.5)})

    def path_stops(self, x: VehicleState, seen: dict[str, PersonSeen], plan: MpcResult | None) -> list[float]:
        """A stop short of every person seen in the car's path or walking into it (``in_path``)."""
        stops = []
        for person in seen.values():
            s_stop = self.in_path(x, person, plan)
            if s_stop is not None:
                stops.append(s_stop)
        return stops

    def in_path(self, x: VehicleState, person: PersonSeen, plan: MpcResult | None) -> float | None:
        """A stop ``IN_PATH_CLEARANCE_M`` short of a person's footprint if it is in the ego's corridor ahead, or
        walks (at its estimated velocity) into it before the car has passed it and the car can still stop short of
        it; None otherwise. The corridor is the ego's width plus a margin about its planned lateral offset at the
        person's station. A car that can no longer stop short of a person about to step into its way drives on:
        stopping in the person's way would only have the person walk into it."""
        body = self.body
        front = x.s_m + body.cg_to_front_m
        s_near = person.s_m - 0.5 * person.length_m - IN_PATH_CLEARANCE_M
        if person.s_m + 0.5 * person.length_m < front or s_near - front > IN_PATH_RANGE_M:
            return None  # behind the front bumper (beside the car or passed) or too far ahead to matter yet
        e = x.lat_m if plan is None else self._plan_e_at(plan, person.s_m - body.cg_to_front_m)
        half = 0.5 * (body.width_m + person.width_m) + IN_PATH_MARGIN_M
        if abs(person.l_m - e) <= half:
            return s_near  # in the way now: brake whatever is left
        gap = s_near - front
        v = max(x.ux_mps, 0.0)
        if gap < v * IN_PATH_LATENCY_S + v * v / (2.0 * self.a_brake_mps2):
            return None  # too late to stop short of it: clear its way instead
        # In the way at any time until the car's rear has passed it.
        rear = front - body.length_m
        t_pass = min((person.s_m + 0.5 * person.length_m - rear) / max(v, 1.0), IN_PATH_HORIZON_S)
        l_then = person.l_m + person.v_l_mps * t_pass
        if max(person.l_m, l_then) < e - half or min(person.l_m, l_then) > e + half:
            return None
        return s_near

    def _plan_e_at(self, plan: MpcResult, s_m: float) -> float:
        """The plan's lateral offset at station s, remembered until the plan or the station changes (both change
        at most every SUMO step or MPC solve; the path check asks at every control step)."""
        key = (id(plan), s_m)
        memo = self._plan_e_memo
        if key not in memo:
            if len(memo) > 64:
                memo.clear()
            memo[key] = (plan, float(np.interp(s_m, plan.s_nodes_m, plan.e_plan_m)))  # the plan kept: ids stay unique
        return memo[key][1]
