"""The default baseline is calibrated to our grid (BaselinePolicy's docstring gives the rule) and reproduces the
study's baseline in both scenes; the study's literal range stays available. Real libsumo, real OSQP."""

import numpy as np

from occ_cosim.perception.occupancy import GridSpec, OcclusionGrid
from occ_cosim.world.site import default_map
from occ_cosim.evaluation.runner import simulate
from occ_cosim.world.scenario import STUDY_PARKED, make_scenario
from occ_cosim.world.sumo_world import SumoWorld, start_pose
from policies.baseline import CALIBRATED_COUNT_MAX, REFERENCE_COUNT, STUDY_COUNT_MAX, BaselinePolicy
from policies.registry import parse_policy_spec

CROSSWALK = default_map().crosswalk.box


def test_the_default_range_is_twice_the_count_at_the_reference_pose():
    """The rule: count_max = 2 x the whole-grid count from the study's start pose in the study's scene. Recomputed
    from the real grid, so a change to the grid or the scene that moves the count fails here, not silently."""
    grid = OcclusionGrid(GridSpec())
    pose = start_pose(grid.frame, 0.0, 0.0)
    with SumoWorld(make_scenario("hidden"), pose) as world:
        footprints = world.step(pose).footprints
    count = grid.compute(pose.e_m, pose.n_m, pose.psi_rad, footprints).observation.n_unobservable
    assert count == REFERENCE_COUNT
    assert BaselinePolicy().count_max == CALIBRATED_COUNT_MAX == 2.0 * count
    assert BaselinePolicy().bin(count) == 5  # the start view is the middle bin
    assert parse_policy_spec("baseline:count_max=1800")[1] == {"count_max": STUDY_COUNT_MAX}


def test_the_default_baseline_does_not_yield_to_the_hidden_pedestrian():
    res, m = simulate(make_scenario("hidden"), "baseline")
    log = res.log
    assert m["yield_violation"] and m["final_front_s_m"] > CROSSWALK.s_max  # drives over the occupied crosswalk
    # Moves off at once, at a reduced scale: the parked vehicle hides a third of the grid.
    moving = np.flatnonzero(log["Ux_mps"] > 0.1)
    assert moving.size and log["t_s"][moving[0]] < 1.0
    first = log["scale"][0]
    assert 0.0 < first < 1.0
    # Slows near the occluder: the scale falls below its start while the car closes in on the parked vehicle ...
    behind = log["front_s_m"] < STUDY_PARKED.s_min
    assert log["scale"][behind].min() < first
    # ... and speeds up again past it: full scale before the crosswalk, and at speed on it.
    before_cw = log["front_s_m"] < CROSSWALK.s_min
    assert log["scale"][before_cw].max() == 1.0
    on_cw = (log["front_s_m"] >= CROSSWALK.s_min) & (log["front_s_m"] <= CROSSWALK.s_max)
    assert log["Ux_mps"][on_cw].max() > 4.0
    assert log["Ux_mps"][on_cw & (log["ped_on_crosswalk"] > 0)].size  # the pedestrian is on it meanwhile


def test_the_default_baseline_stops_for_the_exposed_pedestrian_like_the_oracle():
    _, m = simulate(make_scenario("exposed"), "baseline")
    assert not m["yield_violation"] and not m["collision"]
    assert m["final_l_m"] > STUDY_PARKED.l_max + 0.9  # round the parked vehicle, not stalled behind it
    assert CROSSWALK.s_min - 3.0 < m["final_front_s_m"] < CROSSWALK.s_min and m["final_speed_mps"] < 0.1
    _, oracle = simulate(make_scenario("exposed"), "oracle")
    assert abs(m["final_front_s_m"] - oracle["final_front_s_m"]) < 0.5


def test_the_studys_literal_range_is_still_available_and_never_moves():
    res, m = simulate(make_scenario("hidden"), "baseline:count_max=1800")
    assert np.all(res.log["scale"] == 0.0) and res.log["Ux_mps"].max() < 0.1


def test_on_any_site_the_rule_is_applied_to_its_grid_and_scene():
    """Without count_max the baseline takes the rule on the site's own grid and scene at its first decision: on
    Fremont Road 6528 exactly; on the arterial (the same scene at the same distances) too; on the parking street,
    whose scene has the families' parked rows, twice the count they and the occluder hide from the start pose (which
    the rows alone put past 6528: the car would never set off); on a finer grid in proportion to its tiles."""
    from policies.baseline import REFERENCE_ROW_DRAWS, reference_count, site_count_max
    from occ_cosim.world.scenario import draw_rows, study_scene
    from occ_cosim.world.site import load_site

    for name in ("fremont", "arterial"):
        site = load_site(name)
        assert site_count_max(OcclusionGrid(site.grid, site.map), site.map) == CALIBRATED_COUNT_MAX
    parking = load_site("parking")
    grid = OcclusionGrid(parking.grid, parking.map)
    rows = [draw_rows(np.random.default_rng(seed), parking.map, study_scene(parking.map).parked)
            for seed in range(REFERENCE_ROW_DRAWS)]
    assert all(len(r) > 10 for r in rows)  # both parking lanes full, drawn as the families draw them
    count = reference_count(grid, parking.map)
    assert count == 8898 and CALIBRATED_COUNT_MAX < count < grid.spec.n_ahead * grid.spec.n_lateral  # docs quote it
    assert site_count_max(grid, parking.map) == CALIBRATED_COUNT_MAX * count / reference_count(OcclusionGrid(),
                                                                                               default_map())
    fine = OcclusionGrid(GridSpec(n_ahead=280, n_lateral=64, tiles_per_m=4.0))
    assert abs(site_count_max(fine, fine.map) / CALIBRATED_COUNT_MAX - 16.0 / 9.0) < 0.05
    res, m = simulate(make_scenario("exposed"), "baseline")
    assert m["yield_violation"] is False and res.log["scale"][0] == 4.0 / 9.0  # the start view's middle bin
