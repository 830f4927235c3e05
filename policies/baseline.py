"""The study's baseline: slower the more of the grid it cannot see."""

from __future__ import annotations

import math

from policies.base import PolicyInput, SpeedPolicy

# The baseline's bin range (tiles). The study's is 1800; ours is calibrated to our grid by the rule in BaselinePolicy.
STUDY_COUNT_MAX = 1800.0
# The unobservable counts from the study's start pose in the study's scene (the `hidden` scenario, ego at s = l = 0,
# road-aligned 210 x 48 grid): `occ-cosim grid --scenario hidden --s 0 --l 0` prints them.
REFERENCE_COUNTS = {"whole": 3264, "road": 2130, "ego_lane": 1537}
REFERENCE_COUNT = REFERENCE_COUNTS["whole"]
CALIBRATED_COUNT_MAX = 2.0 * REFERENCE_COUNT  # 6528 tiles


class BaselinePolicy(SpeedPolicy):
    """Slows in proportion to the uncertainty: the count of unobservable tiles in ``n_bins`` linear bins over
    [0, count_max], mapped to 1.0 in the lowest bin down to 0.0 in the highest ((n_bins - 1 - bin) / (n_bins - 1)).

    The default range is calibrated to our grid, not the study's literal 1800 tiles. Our exact grid already counts
    3264 unobservable tiles from the study's start pose (a third of the 10080 tiles, hidden by the parked vehicle
    11.5 m ahead), past the study's range: with 1800 the scale is 0 from the start and the car never moves. The rule:
    **count_max = 2 x the whole-grid count at the reference pose** (the study's start pose in the study's scene,
    ``REFERENCE_COUNT`` = 3264), so count_max = 6528. The start view then falls in the middle bin (scale 4/9), and
    the study's intent holds: views clearer than the start (the count falling while the car passes the occluder)
    fill the lower bins, with full speed below 653 tiles (a clear view, 6.5 % of the grid); views more occluded than
    the start (closing in on the occluder) fill the upper ones, and the car is stopped (scale 0, above 5875 tiles)
    only when the occluder hides most of the grid (58 %; behind the parked vehicle in its lane, its front bumper 1 m
    from it, it hides 82 %). In the study's two scenes this reproduces its baseline: hidden pedestrian, it slows
    near the occluder, speeds up past it and does not yield; exposed pedestrian, seen from the start, it stops at
    the crosswalk like the oracle. A grid or scene that changes the reference count calls for the rule to be re-applied
    (tests/test_baseline_default.py recomputes the count from the real grid). Another count (``count=road`` or
    ``count=ego_lane``) has its own reference count (2130, 1537 tiles) and needs ``count_max`` set to twice it.

    The study's literal setting stays available: ``baseline:count_max=1800`` (``STUDY_COUNT_MAX``)."""

    name = "baseline"
    settings = {"count_max": float, "n_bins": int}

    def __init__(self, count_max: float = CALIBRATED_COUNT_MAX, n_bins: int = 10) -> None:
        if not (math.isfinite(count_max) and count_max > 0):
            raise ValueError(f"count_max must be > 0 (got {count_max!r})")
        if not (isinstance(n_bins, int) and n_bins >= 2):
            raise ValueError(f"n_bins must be an integer >= 2 (got {n_bins!r})")
        self.count_max, self.n_bins = float(count_max), n_bins

    def bin(self, n_unobservable: float) -> int:
        return int(min(max(math.floor(n_unobservable * self.n_bins / self.count_max), 0), self.n_bins - 1))

    def scale(self, obs: PolicyInput) -> float:
        return (self.n_bins - 1 - self.bin(obs.n_unobservable)) / (self.n_bins - 1)
