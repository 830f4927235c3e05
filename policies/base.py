"""The interface every speed policy implements (docs/policies.md, "Writing a policy").

A policy turns what the car perceives into a speed command: ``reset()`` before an episode, then ``command(obs)``
once per decision period, which by default is the speed scale in [0, 1] of ``scale(obs)``; a policy may also give
the speed controller a stop line (the front bumper stops before it) or a speed cap. ``knows_ground_truth`` tells the
longitudinal controller whether it may use SUMO's ground truth about pedestrians (the oracle) or only detected
pedestrians (the others). A new policy is one small subclass, named on the command line by its registry name or as
``package.module:Class`` (``policies.registry``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occ_cosim.core.params import EgoBody


@dataclass(frozen=True)
class PersonSeen:
    """A person the car sees (or, for a ground-truth policy, knows of): footprint centre and size in the path frame,
    and its velocity estimated from the last two sightings (0 when first seen: ``v_measured`` False)."""

    id: str
    s_m: float
    l_m: float
    length_m: float
    width_m: float
    v_s_mps: float = 0.0
    v_l_mps: float = 0.0
    on_crosswalk: bool = False
    v_measured: bool = True     # False: a lone sighting, whose velocity (0) is not a measurement


@dataclass(frozen=True)
class CarLimits:
    """The car a policy drives, as the loop runs it: its body, the desired speed (the site's speed limit) and the
    speed controller's acceleration cap and firmest braking. A policy reads these, never copies of them."""

    body: EgoBody
    v_max_mps: float
    a_go_mps2: float
    a_brake_mps2: float


@dataclass(frozen=True)
class PolicyInput:
    """What a policy sees at one decision: the ego's speed and station, and the perception's observation: the
    unobservable count the loop is set to show (``LoopConfig.count``) and the detection flag; for policies that want
    more, all three counts (``counts``), the whole grid (``grid``: an ``occupancy.GridResult``, with ``grid_model``
    the ``OcclusionGrid`` that made it), the persons seen, the map, the ego's state (``vehicle.VehicleState``) and
    the lateral plan's stations and offsets (``plan_s_m``, ``plan_e_m``; empty before the first plan), the car's
    body and limits (``car``; None outside a loop) and the other vehicles (``vehicles``)."""

    speed_mps: float
    s_m: float
    n_unobservable: int
    ped_detected: bool
    t_s: float = 0.0
    grid: object | None = None
    grid_model: object | None = None
    persons: tuple[PersonSeen, ...] = ()
    roadmap: object | None = None
    ego: object | None = None
    plan_s_m: tuple[float, ...] = ()
    plan_e_m: tuple[float, ...] = ()
    counts: dict | None = None  # every unobservable count by name (whole, road, ego_lane), whichever one is shown
    car: CarLimits | None = None
    # The other vehicles, as path-frame boxes moving along s at their v_s_mps (SUMO's own: the car's perception of
    # vehicles is perfect, docs/perception.md).
    vehicles: tuple = ()


@dataclass(frozen=True)
class SpeedCommand:
    """A policy's command to the speed controller: the scale of the desired speed, and optionally a stop line
    (path station the front bumper must stop before) and a speed cap (m/s) for the front bumper, from now on or
    from station ``cap_s_m`` on, approached on a braking curve at ``cap_decel_mps2`` (default: the controller's
    comfortable deceleration, as for a stop), up to station ``cap_end_s_m`` (default: for ever). The end tells the
    loop's predictions of the ego's track (the wait for a gap in the oncoming traffic) where the car speeds up again.
    ``p_crossing`` is a belief-keeping policy's summary of its belief, that somebody is crossing or about to, for the
    log (NaN: it holds none)."""

    scale: float = 1.0
    stop_s_m: float | None = None
    v_cap_mps: float | None = None
    cap_s_m: float | None = None
    cap_decel_mps2: float | None = None
    cap_end_s_m: float | None = None
    p_crossing: float = math.nan

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and 0.0 <= self.scale <= 1.0):
            raise ValueError(f"SpeedCommand.scale must be in [0, 1] (got {self.scale!r})")
        if self.stop_s_m is not None and not math.isfinite(self.stop_s_m):
            raise ValueError(f"SpeedCommand.stop_s_m must be finite (got {self.stop_s_m!r})")
        if self.v_cap_mps is not None and not (math.isfinite(self.v_cap_mps) and self.v_cap_mps >= 0.0):
            raise ValueError(f"SpeedCommand.v_cap_mps must be >= 0 (got {self.v_cap_mps!r})")
        if self.cap_s_m is not None and (self.v_cap_mps is None or not math.isfinite(self.cap_s_m)):
            raise ValueError("SpeedCommand.cap_s_m must be finite and comes with v_cap_mps")
        if self.cap_decel_mps2 is not None and not (math.isfinite(self.cap_decel_mps2) and self.cap_decel_mps2 > 0):
            raise ValueError(f"SpeedCommand.cap_decel_mps2 must be > 0 (got {self.cap_decel_mps2!r})")
        if self.cap_end_s_m is not None and (self.v_cap_mps is None or not math.isfinite(self.cap_end_s_m)
                                             or (self.cap_s_m is not None and self.cap_end_s_m < self.cap_s_m)):
            raise ValueError("SpeedCommand.cap_end_s_m must be finite, not before cap_s_m, and comes with v_cap_mps")
        if not (math.isnan(self.p_crossing) or -1e-9 <= self.p_crossing <= 1.0 + 1e-9):  # a sum's rounding
            raise ValueError(f"SpeedCommand.p_crossing must be in [0, 1] or NaN (got {self.p_crossing!r})")


class SpeedPolicy:
    name = "base"
    knows_ground_truth = False
    settings: dict[str, type] = {}  # what ``name:key=value`` may set, with each value's type

    @classmethod
    def from_settings(cls, **settings) -> "SpeedPolicy":
        """The policy for settings parsed from a spec (by default: the constructor's keywords)."""
        return cls(**settings)

    @classmethod
    def validate(cls, **settings) -> None:
        """Raise ValueError for settings out of range (by default: build the policy, which is cheap)."""
        cls.from_settings(**settings)

    @property
    def decision_period_s(self) -> float | None:
        """The decision period the policy was built for (None: any); the loop refuses a different one."""
        return None

    def reset(self) -> None:
        """Forget everything from the previous episode."""

    def scale(self, obs: PolicyInput) -> float:
        raise NotImplementedError

    def command(self, obs: PolicyInput) -> SpeedCommand:
        """The speed command for this decision; by default the scale alone."""
        return SpeedCommand(float(self.scale(obs)))


def grid_weights(x: float, step: float, n: int) -> np.ndarray:
    pos = min(max(x / step, 0.0), n - 1)
    lo = min(int(math.floor(pos)), n - 1)
    w = np.zeros(n)
    if lo == n - 1:
        w[lo] = 1.0
    else:
        w[lo], w[lo + 1] = 1.0 - (pos - lo), pos - lo
    return w
