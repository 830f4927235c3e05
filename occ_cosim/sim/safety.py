"""The safety layer (docs/design.md, "The last line of defence"): where the speed profile must stop, whatever the
policy commands: the near edge of each crosswalk a known pedestrian is on, and, wherever the car is, before any
person it sees in its path or walking into it; and the persons beside the car that the lateral plan must keep
clear of (it never sweeps a person beside it, returning to its lane)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from occ_cosim.core.geometry import PathBox
from occ_cosim.core.params import EgoBody
from occ_cosim.vehicle.mpc import MpcResult
from occ_cosim.vehicle.plant import VehicleState
from occ_cosim.vehicle.speed import STOP_BEHIND_M
from policies.base import PersonSeen

# A person is in the ego's path when it is (or walks, within IN_PATH_HORIZON_S, into) the ego's width plus
# IN_PATH_MARGIN_M about its plan, at most IN_PATH_RANGE_M ahead of the front bumper.
IN_PATH_MARGIN_M = 0.3
IN_PATH_HORIZON_S = 3.0
IN_PATH_RANGE_M = 40.0
IN_PATH_LATENCY_S = 0.2  # perception step and actuator lag before the brakes bite
IN_PATH_CLEARANCE_M = 0.5  # the front bumper stops at least this far short of the person (even braking late)
# Beside the car: a person seen within BESIDE_MEMORY_S (the grid looks ahead of the roof sensor only, so a person
# level with the rear is out of view), on the road alongside the body from BESIDE_BEHIND_M behind the rear bumper to
# BESIDE_AHEAD_M ahead of the front one, and clear of the car's width, bounds the lateral plan (never a stop: ahead of
# the car persons are the stops' business).
BESIDE_MEMORY_S = 2.0
BESIDE_BEHIND_M = 1.0
BESIDE_AHEAD_M = 0.5


def _held_before(cw, front_m: float, ux_mps: float) -> bool:
    """A crosswalk's near edge holds the car until its front bumper is past it; a car that came to rest just past it
    (braking late) holds there, as far past it as the speed profile still honours a stop. A moving car already on it
    clears it (the path check still applies)."""
    return front_m <= cw.near_s_m or (front_m <= cw.near_s_m + STOP_BEHIND_M and ux_mps < 0.5)


class SafetyLayer:
    """The stops the loop adds to the policy's command, for a car of ``body`` braking at most ``a_brake_mps2``."""

    def __init__(self, roadmap, body: EgoBody, a_brake_mps2: float) -> None:
        self.map, self.body, self.a_brake_mps2 = roadmap, body, a_brake_mps2
        self._plan_e_memo: dict = {}

    def crosswalk_stops(self, x: VehicleState, known: dict) -> list[float]:
        """The near edge of each crosswalk a known pedestrian is on (``known``: id -> KnownPedestrian), while the
        front bumper is short of it."""
        if not known:
            return []
        cws, front = self.map.crosswalks, x.s_m + self.body.cg_to_front_m
        return sorted({cw.near_s_m for cw in (cws[k.crosswalk] for k in known.values())
                       if _held_before(cw, front, x.ux_mps)})

    def beside(self, x: VehicleState, recent: dict[str, tuple[float, PersonSeen]], t_s: float) -> tuple[PathBox, ...]:
        """The persons beside the car that its lateral plan must keep clear of, as standing boxes for the MPC's
        envelope: each person seen in the last ``BESIDE_MEMORY_S`` (``recent``: id -> (when, sighting)), carried on
        to now at its velocity, alongside the body and not in its way (those are the stops' business). A box is
        grown towards the car by the way the person walks until the car's rear has passed it (at most
        ``IN_PATH_HORIZON_S``), but never past the car's centre: the plan keeps to the side it is on. A person off
        the road (on a sidewalk) is left out: the plan keeps the car on the road anyway."""
        body, road, out = self.body, self.map.road, []
        front = x.s_m + body.cg_to_front_m
        rear, e, v = front - body.length_m, x.lat_m, max(x.ux_mps, 1.0)
        for t_seen, q in recent.values():
            age = t_s - t_seen
            if age > BESIDE_MEMORY_S:
                continue
            s, l = q.s_m + q.v_s_mps * age, q.l_m + q.v_l_mps * age  # carried on to now
            hs, hl = 0.5 * q.length_m, 0.5 * q.width_m
            if s + hs < rear - BESIDE_BEHIND_M or s - hs > front + BESIDE_AHEAD_M:
                continue
            if abs(l - e) <= hl + 0.5 * body.width_m:
                continue  # in the car's way: the stops' business
            t_pass = min((s + hs - rear) / v, IN_PATH_HORIZON_S)
            if l < e:  # on the right: grown leftwards if it walks left, its centre kept right of the car's
                l_lo, l_hi = l - hl, l + hl + max(q.v_l_mps, 0.0) * max(t_pass, 0.0)
                l_hi = min(l_hi, 2.0 * e - l_lo)
            else:
                l_lo, l_hi = l - hl + min(q.v_l_mps, 0.0) * max(t_pass, 0.0), l + hl
                l_lo = max(l_lo, 2.0 * e - l_hi)
            if l_hi <= road.l_min or l_lo >= road.l_max:
                continue  # off the road (on a sidewalk): the plan keeps the car on the road anyway
            out.append(PathBox(s - hs, s + hs, l_lo, l_hi))
        return tuple(out)

    @staticmethod
    def carried_on(person: PersonSeen, age_s: float) -> PersonSeen:
        """A sighting ``age_s`` old carried on to now at its velocity (with a perception latency)."""
        return replace(person, s_m=person.s_m + person.v_s_mps * age_s, l_m=person.l_m + person.v_l_mps * age_s)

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
        stopping in the person's way would only have the person walk into it. So does a car under way on the
        crosswalk a person walks along towards its way: SUMO's persons walk the crosswalk's whole width, and stopping
        on it would have them walk into the car's side."""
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
        if person.on_crosswalk and self._clearing(x, front, person.s_m):
            return None  # a car standing on the crosswalk has the persons walk into it: clear it instead
        return s_near

    def _clearing(self, x: VehicleState, front_m: float, s_m: float) -> bool:
        """Whether the car is under way on the crosswalk at station s: where its stop no longer holds the car
        (``crosswalk_stops``)."""
        return any(cw.box.s_min <= s_m <= cw.box.s_max and not _held_before(cw, front_m, x.ux_mps)
                   for cw in self.map.crosswalks)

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
