"""A world without SUMO: actors on straight constant-velocity tracks in the path frame.

``ScriptedWorld`` has the SUMO bridge's stepping interface (``step(EgoPose) -> Snapshot``), so the loop runs on it
unchanged. It is plain Python, not an imitation of libsumo: its actors do not react to the ego and nothing is
reported as a collision. It makes the loop's logic (pedestrian tracking, the MPC pause, the blocked-obstacle stop)
testable in milliseconds and is a quick sandbox for policies; SUMO stays the simulator of record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occ_cosim.world.footprints import KIND_PERSON, KIND_VEHICLE, Footprints
from occ_cosim.world.roadmap import RoadMap
from occ_cosim.world.site import default_map
from occ_cosim.world.sumo_world import EgoPose, Snapshot


@dataclass(frozen=True)
class ScriptedActor:
    """A box that is present from ``appear_s`` to ``leave_s`` and moves at (``v_s_mps``, ``v_l_mps``) from its
    centre (``s_m``, ``l_m``) at ``appear_s``, aligned with the road."""

    id: str
    person: bool
    s_m: float
    l_m: float
    length_m: float
    width_m: float
    v_s_mps: float = 0.0
    v_l_mps: float = 0.0
    appear_s: float = 0.0
    leave_s: float = math.inf

    def __post_init__(self) -> None:
        for name in ("s_m", "l_m", "length_m", "width_m", "v_s_mps", "v_l_mps", "appear_s"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"ScriptedActor {self.id}: {name} must be finite (got {getattr(self, name)!r})")
        if self.length_m <= 0 or self.width_m <= 0 or self.leave_s <= self.appear_s:
            raise ValueError(f"ScriptedActor {self.id}: needs a positive size and leave_s > appear_s")

    def at(self, t_s: float) -> tuple[float, float]:
        dt = t_s - self.appear_s
        return self.s_m + self.v_s_mps * dt, self.l_m + self.v_l_mps * dt


class ScriptedWorld:
    def __init__(self, actors: tuple[ScriptedActor, ...] | list, roadmap: RoadMap | None = None,
                 step_s: float = 0.1) -> None:
        self.actors = tuple(actors)
        self.map = roadmap or default_map()
        self.step_s = step_s
        self.time_s = 0.0
        self.steps = 0

    @property
    def parked_ids(self) -> frozenset[str]:
        """The vehicles that never move: parked (gone round, not followed: docs/model.md, "A car ahead")."""
        return frozenset(a.id for a in self.actors if not a.person and a.v_s_mps == 0.0 and a.v_l_mps == 0.0)

    def footprints(self) -> Footprints:
        live = [a for a in self.actors if a.appear_s <= self.time_s < a.leave_s]
        sl = np.array([a.at(self.time_s) for a in live]).reshape(-1, 2)
        return Footprints.from_path(self.map, [a.id for a in live],
                                    [KIND_PERSON if a.person else KIND_VEHICLE for a in live], sl[:, 0], sl[:, 1],
                                    [a.length_m for a in live], [a.width_m for a in live])

    def step(self, ego: EgoPose) -> Snapshot:
        self.steps += 1
        self.time_s = round(self.steps * self.step_s, 9)
        return Snapshot(self.time_s, self.footprints(), ())
