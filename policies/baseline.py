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

    The study's literal setting stays available: ``baseline:count_max=1800`` (``STUDY_COUNT_MAX``).

    **On any site** the rule is applied to the site's own grid and scene: without ``count_max`` the policy takes, at
    its first decision, ``site_count_max``: 6528 x the whole-grid count at the study's start pose in the study's scene
    placed on the site (``study_scene``), over the same count on Fremont Road, both from the scene's footprints
    (Fremont's: 3273 tiles; SUMO, placing the parked vehicle a few centimetres off, gives the 3264 above). On Fremont
    the ratio is 1: count_max stays 6528. A site with kerbside parking has the families' parked rows in its scene
    (``reference_count``): their count is what the car sees there from the start, so the start view again falls in
    the middle bin, where without them the rows alone put it in the top bin and the car never set off."""

    name = "baseline"
    settings = {"count_max": float, "n_bins": int}

    def __init__(self, count_max: float | None = None, n_bins: int = 10) -> None:
        if count_max is not None and not (math.isfinite(count_max) and count_max > 0):
            raise ValueError(f"count_max must be > 0 (got {count_max!r})")
        if not (isinstance(n_bins, int) and n_bins >= 2):
            raise ValueError(f"n_bins must be an integer >= 2 (got {n_bins!r})")
        self._per_site = count_max is None
        self.count_max, self.n_bins = float(CALIBRATED_COUNT_MAX if count_max is None else count_max), n_bins

    def bin(self, n_unobservable: float) -> int:
        return int(min(max(math.floor(n_unobservable * self.n_bins / self.count_max), 0), self.n_bins - 1))

    def scale(self, obs: PolicyInput) -> float:
        if self._per_site and obs.grid_model is not None and obs.roadmap is not None:
            self.count_max, self._per_site = site_count_max(obs.grid_model, obs.roadmap), False
        return (self.n_bins - 1 - self.bin(obs.n_unobservable)) / (self.n_bins - 1)


# On a site with kerbside parking the families park rows of vehicles there: the reference count is the median over
# this many drawings of them (seeds 0, 1, ...), each with the study's parked vehicle.
REFERENCE_ROW_DRAWS = 9


def reference_count(grid_model, roadmap) -> int:
    """The whole-grid unobservable count from the study's start pose with the study's parked vehicle, both placed on
    the site as the study's scene is (``occ_cosim.world.scenario.study_scene``: at the study's distances from the
    first crosswalk; the pose on the ego lane's centre, along the road, 19.5 m before the crosswalk's near edge: s = l
    = 0 on Fremont Road), from the parked vehicles' footprints alone. On a site with kerbside parking, where the
    families park rows of vehicles (``draw_rows``) that hide far more of the grid than the one occluder, the scene
    has them too: the median count over ``REFERENCE_ROW_DRAWS`` drawings of the rows."""
    import numpy as np

    from occ_cosim.world.footprints import KIND_VEHICLE, Footprints
    from occ_cosim.world.scenario import STUDY_NEAR_EDGE_S_M, draw_rows, study_scene

    parked = study_scene(roadmap).parked
    e, n = roadmap.frame.to_world(roadmap.crosswalk.near_s_m - STUDY_NEAR_EDGE_S_M, 0.0)

    def count(boxes) -> int:
        fp = Footprints.from_path(roadmap, [f"v{k}" for k in range(len(boxes))], [KIND_VEHICLE] * len(boxes),
                                  [b.center[0] for b in boxes], [b.center[1] for b in boxes],
                                  [b.length_m for b in boxes], [b.width_m for b in boxes])
        return int(grid_model.compute(e, n, roadmap.frame.heading_rad, fp).observation.n_unobservable)

    if not roadmap.parking_lanes:
        return count([parked])
    return int(np.median([count([parked] + [pv.box for pv in draw_rows(np.random.default_rng(seed), roadmap, parked)])
                          for seed in range(REFERENCE_ROW_DRAWS)]))


_SITE_COUNT_MAX: dict = {}


def site_count_max(grid_model, roadmap) -> float:
    """``CALIBRATED_COUNT_MAX`` scaled to a site's grid and scene (the class docstring); computed once per site."""
    key = (str(roadmap.net_file), roadmap.frame, grid_model.spec)
    if key not in _SITE_COUNT_MAX:
        from occ_cosim.perception.occupancy import OcclusionGrid
        from occ_cosim.world.site import default_map

        fremont = default_map()
        ref = reference_count(OcclusionGrid(None, fremont), fremont)
        _SITE_COUNT_MAX[key] = CALIBRATED_COUNT_MAX * reference_count(grid_model, roadmap) / ref
    return _SITE_COUNT_MAX[key]
