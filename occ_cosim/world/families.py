"""Scenario families by name (docs/scenarios.md): each name maps to a ``"module:function"`` string, imported only
when the family is asked for, and to the family's default episode length. A family's function is
``(seed, roadmap, flow_params, occluded_params) -> Scenario``; ``make_scenario`` validates what it returns against the
map."""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Family:
    target: str        # "module:function"
    duration_s: float  # the default episode length

    def builder(self):
        module, _, function = self.target.partition(":")
        return getattr(importlib.import_module(module), function)


# The study's 15 s for its scenes and the random flows; 30 s for the occluded family, long enough for a careful
# policy that slows or waits behind the parked vehicle to reach the goal; 20 s for the scripted oncoming scene.
FAMILIES: dict[str, Family] = {
    "empty": Family("occ_cosim.world.scenario:empty_scene", 15.0),
    "hidden": Family("occ_cosim.world.scenario:hidden_scene", 15.0),
    "exposed": Family("occ_cosim.world.scenario:exposed_scene", 15.0),
    "random": Family("occ_cosim.world.scenario:random_family", 15.0),
    "occluded": Family("occ_cosim.world.scenario:occluded_family", 30.0),
    "oncoming": Family("occ_cosim.world.scenario:oncoming_scene", 20.0),
    # On a site with two lanes in the ego's direction: the car beside it stops for a pedestrian it hides (30 s).
    "multiple_threat": Family("occ_cosim.world.scenario:multiple_threat_family", 30.0),
    # On a site with a parking lane on the ego's right: a child or an adult steps out between parked vehicles (20 s).
    "dart_out": Family("occ_cosim.world.darting:dart_out_family", 20.0),
}
