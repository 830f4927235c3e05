"""Longitudinal control (docs/model.md): proportional speed control to ``scale x v_des(s)``.

The speed profile ``v_des`` is the desired speed (the speed limit) capped, for every stop the controller knows of
inside its prediction horizon, by the comfortable-braking curve sqrt(2 a_comf d), d the distance from the front
bumper to ``stop_margin_m`` before the stop (a crosswalk's near edge with a known pedestrian, or an obstacle the
lateral plan cannot clear). The command adds the profile's own deceleration as feed-forward, so the car follows the
curve rather than lagging it. A stop closer than the comfortable curve allows gets v_des = 0, and the P law brakes
up to the actuator's limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occ_cosim.core import compiled
from occ_cosim.core.params import check_ranges


STOP_BEHIND_M = 0.5  # a stop up to this far behind the front bumper still binds (the bumper has just passed it)


@dataclass(frozen=True)
class SpeedParams:
    v_max_mps: float = 10.0        # the desired speed: the road's limit (docs/frames.md)
    kp_per_s: float = 1.0          # the POMDP's speed-control gain (policies.pomdp)
    a_comf_mps2: float = 2.5       # comfortable deceleration of the stop profile
    a_accel_mps2: float = 2.0      # acceleration cap of the command
    a_brake_mps2: float = 7.0      # the firmest braking the command asks for
    stop_margin_m: float = 1.0     # the front bumper stops this far before a stop
    fallback_brake_mps2: float = 3.0  # braking while the lateral MPC is in fallback
    hold_speed_mps: float = 0.05   # below this with v_ref = 0 the brakes hold the car
    brake_ramp_mps3: float = 50.0  # how fast the actuator builds up braking (the vehicle's ax_brake_rate_max_mps3)

    def __post_init__(self) -> None:
        check_ranges(self, (("v_max_mps", 0.1, 60.0), ("kp_per_s", 0.01, 100.0), ("a_comf_mps2", 0.1, 10.0),
                            ("a_accel_mps2", 0.1, 10.0), ("a_brake_mps2", 0.1, 15.0), ("stop_margin_m", 0.0, 20.0),
                            ("fallback_brake_mps2", 0.0, 15.0), ("hold_speed_mps", 0.0, 1.0),
                            ("brake_ramp_mps3", 0.1, 1000.0)))


def time_to_cover(v0_mps: float, distance_m: float, a_mps2: float, v_max_mps: float) -> float:
    """Time to drive ``distance_m`` from speed v0, accelerating at a up to v_max."""
    if distance_m <= 0.0:
        return 0.0
    v0 = min(max(v0_mps, 0.0), v_max_mps)
    t_acc = (v_max_mps - v0) / a_mps2
    d_acc = 0.5 * (v0 + v_max_mps) * t_acc
    if distance_m <= d_acc:
        return (-v0 + math.sqrt(v0 * v0 + 2.0 * a_mps2 * distance_m)) / a_mps2
    return t_acc + (distance_m - d_acc) / v_max_mps


def front_track(front_s_m: float, speed_mps: float, a_mps2: float, v_max_mps: float, t_s: np.ndarray):
    """The front bumper's station and speed at times t, accelerating at a from its speed up to v_max (``time_to_cover``
    the other way round)."""
    v0 = min(max(speed_mps, 0.0), v_max_mps)
    t_acc = (v_max_mps - v0) / a_mps2
    ta = np.minimum(t_s, t_acc)
    s = front_s_m + v0 * ta + 0.5 * a_mps2 * ta * ta + v_max_mps * np.maximum(t_s - t_acc, 0.0)
    return s, v0 + a_mps2 * ta


TRACK_DS_M = 0.25  # the station step of ``capped_front_track``: exact on each constant-acceleration piece


def capped_front_track(front_s_m: float, speed_mps: float, a_mps2: float, v_max_mps: float, t_s: np.ndarray,
                       v_cap_mps: float | None = None, cap_s_m: float | None = None,
                       cap_decel_mps2: float | None = None, cap_end_s_m: float | None = None):
    """``front_track`` under a policy's speed cap, as the speed profile applies it: accelerating at a up to v_max,
    at most v_cap from ``cap_s_m`` (None: from now) to ``cap_end_s_m`` (None: for ever), the cap approached on its
    braking curve at ``cap_decel_mps2`` and left accelerating at a. Computed on stations ``TRACK_DS_M`` apart:
    v(s) is the least of the speed the car can reach by s and the speed it must keep to, and each step's time is
    2 ds / (v_i + v_i+1), exact for constant acceleration."""
    if v_cap_mps is None:
        return front_track(front_s_m, speed_mps, a_mps2, v_max_mps, t_s)
    t_end = float(np.max(t_s)) if np.size(t_s) else 0.0
    s, v, t_grid = _capped_grid(front_s_m, speed_mps, a_mps2, v_max_mps, int(math.ceil(v_max_mps * t_end / TRACK_DS_M)),
                                v_cap_mps, cap_s_m, cap_decel_mps2, cap_end_s_m)
    s_t = np.interp(t_s, t_grid, s)
    v_t = np.interp(t_s, t_grid, v)
    beyond = t_s > t_grid[-1]  # past the last station (only at v_max): on at the last speed
    s_t = np.where(beyond, s[-1] + v[-1] * (t_s - t_grid[-1]), s_t)
    return s_t, v_t


def _capped_grid(front_s_m, speed_mps, a_mps2, v_max_mps, n_steps, v_cap_mps, cap_s_m, cap_decel_mps2, cap_end_s_m):
    """``capped_front_track``'s stations (n_steps + 2 of them, ``TRACK_DS_M`` apart from the front bumper), the
    speeds there and the times they are reached."""
    v0 = min(max(speed_mps, 0.0), v_max_mps)
    s = front_s_m + TRACK_DS_M * np.arange(n_steps + 2)
    v2 = np.minimum(v_max_mps * v_max_mps, v0 * v0 + 2.0 * a_mps2 * (s - front_s_m))
    start = front_s_m if cap_s_m is None else cap_s_m
    end = math.inf if cap_end_s_m is None else cap_end_s_m
    a_cap = cap_decel_mps2 or SpeedParams.a_comf_mps2  # the profile's default
    cap2 = np.where(s < start, v_cap_mps * v_cap_mps + 2.0 * a_cap * (start - s),
                    np.where(s <= end, v_cap_mps * v_cap_mps, v_cap_mps * v_cap_mps + 2.0 * a_mps2 * (s - end)))
    v = np.sqrt(np.minimum(v2, cap2))
    dt = 2.0 * TRACK_DS_M / np.maximum(v[:-1] + v[1:], 1e-9)
    return s, v, np.concatenate([[0.0], np.cumsum(dt)])


def capped_time_to_cover(front_s_m: float, speed_mps: float, distance_m: float, a_mps2: float, v_max_mps: float,
                         v_cap_mps: float | None = None, cap_s_m: float | None = None,
                         cap_decel_mps2: float | None = None, cap_end_s_m: float | None = None) -> float:
    """``time_to_cover`` under a speed cap (``capped_front_track``'s): the time for the front bumper, at station
    ``front_s_m``, to drive ``distance_m``."""
    if v_cap_mps is None:
        return time_to_cover(speed_mps, distance_m, a_mps2, v_max_mps)
    if distance_m <= 0.0:
        return 0.0
    s, _, t_grid = _capped_grid(front_s_m, speed_mps, a_mps2, v_max_mps, int(math.ceil(distance_m / TRACK_DS_M)),
                                v_cap_mps, cap_s_m, cap_decel_mps2, cap_end_s_m)
    return float(np.interp(front_s_m + distance_m, s, t_grid))


class SpeedController:
    def __init__(self, params: SpeedParams | None = None) -> None:
        self.p = params or SpeedParams()

    def profile(self, s_front_m: float, stops_s_m, horizon_m: float, v_cap_mps: float | None = None,
                cap_s_m: float | None = None, cap_decel_mps2: float | None = None,
                cap_end_s_m: float | None = None) -> tuple[float, float, float]:
        """(v_des, dv_des/ds, distance from the bumper to the nearest stop) at the front bumper's s, for the stops
        within ``horizon_m`` ahead of it, under an optional speed cap: from now on, or from station ``cap_s_m``
        on, approached on a braking curve (``cap_decel_mps2``, by default the comfortable one of the stops), and up
        to station ``cap_end_s_m`` (None: for ever)."""
        p = self.p
        v, slope, nearest = p.v_max_mps, 0.0, math.inf
        if v_cap_mps is not None and (cap_end_s_m is None or s_front_m <= cap_end_s_m):
            d = -math.inf if cap_s_m is None else cap_s_m - s_front_m
            a = cap_decel_mps2 or p.a_comf_mps2
            if d <= 0.0:
                v = min(v, v_cap_mps)
            elif d <= horizon_m:
                vc = math.sqrt(v_cap_mps * v_cap_mps + 2.0 * a * d)
                if vc < v:
                    v, slope = vc, -a / vc
        for s_stop in stops_s_m:
            if s_stop - s_front_m > horizon_m or s_stop < s_front_m - STOP_BEHIND_M:
                continue  # beyond the horizon, or already behind the bumper
            nearest = min(nearest, s_stop - s_front_m)
            d = s_stop - p.stop_margin_m - s_front_m
            if d <= 0.0:
                v, slope = 0.0, 0.0
                continue
            vc = math.sqrt(2.0 * p.a_comf_mps2 * d)
            if vc < v:
                v, slope = vc, -p.a_comf_mps2 / vc
        return v, slope, nearest

    def command(self, ux_mps: float, s_front_m: float, scale: float, stops_s_m=(), horizon_m: float = math.inf,
                brake: bool = False, v_cap_mps: float | None = None, cap_s_m: float | None = None,
                cap_decel_mps2: float | None = None, cap_end_s_m: float | None = None) -> tuple[float, float]:
        """(a_x command, speed reference) for the current state."""
        p = self.p
        v_des, slope, d_stop = self.profile(s_front_m, stops_s_m, horizon_m, v_cap_mps, cap_s_m, cap_decel_mps2,
                                            cap_end_s_m)
        v_ref = scale * v_des
        ff = max(scale * slope * ux_mps, -p.a_brake_mps2)  # the profile's own deceleration
        ax = p.kp_per_s * (v_ref - ux_mps) + ff
        if ux_mps > v_ref and d_stop < math.inf:
            # Above the profile near a stop (it became known late): brake at least as hard as stopping before the
            # stop needs, up to the limit; the P law alone would creep on into it.
            ax = min(ax, -self.late_stop_decel(ux_mps, d_stop))
        if v_ref <= 0.0 and ux_mps < p.hold_speed_mps:
            ax = -p.a_comf_mps2  # hold at rest
        if brake:
            ax = self.fallback_brake(ax)
        return min(max(ax, -p.a_brake_mps2), p.a_accel_mps2), v_ref

    def late_stop_decel(self, ux_mps: float, d_m: float) -> float:
        """The deceleration that stops the car within d from speed v, counting the distance run while the brakes
        ramp up at ``brake_ramp_mps3`` (about v a / (2 j)): a = v^2 / (2 (d - v a / (2 j))), solved by iteration."""
        p, v = self.p, ux_mps
        a = v * v / (2.0 * max(d_m, 0.05))
        for _ in range(4):
            d_eff = d_m - v * a / (2.0 * p.brake_ramp_mps3)
            if d_eff <= 0.05:
                return p.a_brake_mps2
            a = v * v / (2.0 * d_eff)
        return min(a, p.a_brake_mps2)

    def fallback_brake(self, ax_mps2: float) -> float:
        """The command while the lateral MPC is in fallback: at least ``fallback_brake_mps2`` of braking."""
        return max(min(ax_mps2, -self.p.fallback_brake_mps2), -self.p.a_brake_mps2)

    def predict(self, ux_mps: float, v_ref_mps: float, dts_s: np.ndarray) -> np.ndarray:
        """Speeds at the MPC's nodes under the P law towards a constant reference (for the lateral model)."""
        p = self.p
        return compiled.predict_speeds(float(ux_mps), float(v_ref_mps), np.asarray(dts_s, dtype=float), p.kp_per_s,
                                       p.a_brake_mps2, p.a_accel_mps2)
