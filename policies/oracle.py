"""The oracle: full speed, with SUMO's ground truth about pedestrians for the speed controller."""

from __future__ import annotations

from policies.base import PolicyInput, SpeedPolicy


class OraclePolicy(SpeedPolicy):
    """Full speed; the longitudinal controller knows every pedestrian on the crosswalk, seen or not."""

    name = "oracle"
    knows_ground_truth = True

    def scale(self, obs: PolicyInput) -> float:
        return 1.0
