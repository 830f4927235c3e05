"""Following a car ahead in the ego's lane (docs/model.md, "A car ahead"): the nearest traffic vehicle ahead of the
front bumper whose footprint overlaps the car's width about its lateral position, in a car lane of the ego's
direction, and not coming towards it. The speed controller stops behind where that car would stop if it braked now
at ``lead_decel_mps2``, ``standstill_m`` plus ``time_gap_s`` of the ego's speed short of it: a moving stop line (the
safe-distance idea of Gipps' car-following model). At equal speeds the gap settles at the standstill gap, the speed
profile's stop margin and the time gap. Closer than the time gap the line is where the ego must be able to stop,
and closer than that the front bumper itself, never behind it (``follow_stop_s_m``): the controller's late-stop
braking (up to its firmest) takes over.

The lateral plan does not go round such a car (it is not parked): the MPC is given the other obstacles only.
"""

from __future__ import annotations

from dataclasses import dataclass

from occ_cosim.core.geometry import PathBox
from occ_cosim.core.params import check_ranges

ONCOMING_MPS = -0.5  # slower along s than this, a vehicle comes towards the ego: not one to follow


@dataclass(frozen=True)
class FollowParams:
    standstill_m: float = 2.0      # the gap at rest, before the speed profile's own stop margin
    time_gap_s: float = 1.0        # and this much of the ego's speed more
    lead_decel_mps2: float = 2.5   # the braking assumed of the car ahead (the profile's comfortable deceleration)
    width_margin_m: float = 0.2    # beyond the car's half width on each side: a car that far in is in its way

    def __post_init__(self) -> None:
        check_ranges(self, (("standstill_m", 0.0, 50.0), ("time_gap_s", 0.0, 10.0),
                            ("lead_decel_mps2", 0.5, 15.0), ("width_margin_m", 0.0, 2.0)))


def in_ego_direction(l_m: float, lanes: tuple[PathBox, ...]) -> bool:
    """Whether lateral position ``l_m`` is on one of ``lanes`` (the car lanes of the ego's direction) across the
    road: by l only, so that a car on a crosswalk, between two lanes' ends, is still on its lane."""
    return any(ln.l_min <= l_m <= ln.l_max for ln in lanes)


def lead_vehicle(front_s_m: float, lat_m: float, width_m: float, traffic: tuple[PathBox, ...],
                 lanes: tuple[PathBox, ...], params: FollowParams = FollowParams()) -> PathBox | None:
    """The car ahead to follow among ``traffic`` (path-frame boxes moving along s at ``v_s_mps``; no parked
    vehicle), with ``lanes`` the car lanes of the ego's direction; None if there is none."""
    half = 0.5 * width_m + params.width_margin_m
    best = None
    for box in traffic:
        if box.s_max <= front_s_m or box.v_s_mps < ONCOMING_MPS:
            continue
        if box.l_max <= lat_m - half or box.l_min >= lat_m + half:
            continue
        if not in_ego_direction(0.5 * (box.l_min + box.l_max), lanes):
            continue
        if best is None or box.s_min < best.s_min:
            best = box
    return best


def follow_stop_s_m(lead: PathBox, front_s_m: float, ux_mps: float, params: FollowParams = FollowParams()) -> float:
    """The station the front bumper's speed profile stops at behind ``lead``: the time gap short of where the ego
    must be able to stop (the lead's stop less the standstill gap); closer than the time gap, that station
    itself, and never behind the bumper (the profile drops a stop behind it: there it brakes its hardest)."""
    v_lead = max(lead.v_s_mps, 0.0)
    must = lead.s_min + v_lead * v_lead / (2.0 * params.lead_decel_mps2) - params.standstill_m
    comfort = must - params.time_gap_s * max(ux_mps, 0.0)
    return comfort if comfort >= front_s_m else max(must, front_s_m)
