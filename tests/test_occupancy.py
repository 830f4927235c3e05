"""Perception: the occlusion grid against a slow reference, the study's scene, counts and detection."""

import json
import subprocess
import sys

import numpy as np
import pytest

from occ_cosim.world.footprints import KIND_PERSON, KIND_VEHICLE, Footprints
from occ_cosim.perception.occupancy import FREE, OCCUPIED, UNOBSERVABLE, GridSpec, OcclusionGrid
from occ_cosim.world.site import default_map
from occ_cosim.world.scenario import HIDDEN_PED_SL, EXPOSED_PED_SL, STUDY_PARKED
from occ_cosim.world.sumo_world import start_pose


# -- a slow, obviously correct reference: tile by tile, segment against every polygon edge -----------------------
def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _inside(p, poly):
    return all(_cross(poly[k], poly[(k + 1) % 4], p) >= 0 for k in range(4))


def _segments_properly_intersect(p1, p2, q1, q2):
    d1, d2 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    d3, d4 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    return d1 * d2 < 0 and d3 * d4 < 0


def reference_tiles(spec, polys):
    """polys in the grid frame (sensor at the origin, x ahead, y left)."""
    out = np.zeros((spec.n_ahead, spec.n_lateral), dtype=np.int8)
    margin = np.zeros((spec.n_ahead, spec.n_lateral))  # distance to the nearest tie, to excuse float ties
    origin = (0.0, 0.0)
    for i in range(spec.n_ahead):
        for j in range(spec.n_lateral):
            p = ((i + 0.5) / spec.tiles_per_m, (j - 0.5 * (spec.n_lateral - 1)) / spec.tiles_per_m)
            state, m = FREE, np.inf
            for poly in polys:
                for k in range(4):
                    a, b = poly[k], poly[(k + 1) % 4]
                    m = min(m, abs(_cross(a, b, p)) / np.hypot(*(b - a)), abs(_cross(origin, p, a)) / np.hypot(*p))
                if _inside(p, poly):
                    state = OCCUPIED
                    break
                if _inside(origin, poly) or any(_segments_properly_intersect(origin, p, poly[k], poly[(k + 1) % 4])
                                                for k in range(4)):
                    state = UNOBSERVABLE
            out[i, j], margin[i, j] = state, m
    return out, margin


def random_boxes(rng, n):
    """Oriented boxes (grid frame) anywhere around and ahead of the sensor, some overlapping."""
    cx = rng.uniform(-5, 72, n)
    cy = rng.uniform(-10, 10, n)
    psi = rng.uniform(-np.pi, np.pi, n)
    length = rng.uniform(0.3, 6, n)
    width = rng.uniform(0.3, 2.5, n)
    a = np.array([1.0, -1.0, -1.0, 1.0])[None] * (0.5 * length)[:, None]
    b = np.array([1.0, 1.0, -1.0, -1.0])[None] * (0.5 * width)[:, None]
    poly = np.empty((n, 4, 2))
    poly[..., 0] = cx[:, None] + a * np.cos(psi)[:, None] - b * np.sin(psi)[:, None]
    poly[..., 1] = cy[:, None] + a * np.sin(psi)[:, None] + b * np.cos(psi)[:, None]
    return poly


SMALL = GridSpec(n_ahead=60, n_lateral=24, tiles_per_m=1.0)


@pytest.mark.parametrize("seed", range(6))
def test_tile_states_agree_with_the_slow_reference_on_random_boxes(seed):
    rng = np.random.default_rng(seed)
    grid = OcclusionGrid(SMALL)
    polys = random_boxes(rng, int(rng.integers(1, 6)))
    polys = polys[[not _inside((0.0, 0.0), p) for p in polys]]
    expected, margin = reference_tiles(SMALL, polys)
    got = grid.tiles(polys)
    disagree = got != expected
    assert np.all(margin[disagree] < 1e-9), (np.argwhere(disagree), got[disagree], expected[disagree])
    assert (expected == UNOBSERVABLE).any()


def _study_footprints(frame, persons=("hidden", "exposed")):
    places = {"hidden": HIDDEN_PED_SL, "exposed": EXPOSED_PED_SL}
    s = [STUDY_PARKED.center[0]] + [places[p][0] for p in persons]
    l = [STUDY_PARKED.center[1]] + [places[p][1] for p in persons]
    return Footprints.from_path(default_map(), ("parked",) + tuple(persons), [KIND_VEHICLE] + [KIND_PERSON] * len(persons),
                                s, l, [STUDY_PARKED.length_m] + [1.0] * len(persons),
                                [STUDY_PARKED.width_m] + [1.0] * len(persons))


def test_the_studys_scene_agrees_with_the_reference_on_the_full_grid(frame):
    grid = OcclusionGrid()
    pose = start_pose(frame, 0.0, 0.0)
    polys = grid.footprints_in_grid(pose.e_m, pose.n_m, grid.grid_heading(pose.psi_rad), _study_footprints(frame))
    expected, margin = reference_tiles(grid.spec, polys)
    disagree = grid.tiles(polys) != expected
    assert np.all(margin[disagree] < 1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_step_is_the_step_by_step_grid_bit_for_bit(seed):
    """``compute`` on a road-aligned grid (one compiled call, ``compiled.observe``) gives the tiles, counts and
    detections of the step-by-step path (corners in the grid frame, silhouettes, regions, tiles, counts, detection),
    on random scenes of vehicles and persons, the sensor sometimes inside a footprint."""
    from occ_cosim.perception.occupancy import _Regions

    rng = np.random.default_rng(100 + seed)
    roadmap = default_map()
    grid, inside_seen = OcclusionGrid(roadmap=roadmap), False
    for _ in range(40):
        n = int(rng.integers(0, 12))
        person = rng.random(n) < 0.5
        fp = Footprints.from_path(roadmap, [f"a{k}" for k in range(n)], np.where(person, KIND_PERSON, KIND_VEHICLE),
                                  rng.uniform(-5, 75, n), rng.uniform(-8, 8, n), rng.uniform(0.4, 6, n),
                                  rng.uniform(0.4, 2.5, n), rng.uniform(-np.pi, np.pi, n))
        s, l = rng.uniform(-5, 30), rng.uniform(-2, 5)
        if n and rng.random() < 0.15:  # the sensor inside the first footprint
            s, l = roadmap.frame.to_path(fp.center_e_m[0], fp.center_n_m[0])
        pose = start_pose(roadmap.frame, float(s), float(l))
        got = grid.compute(pose.e_m, pose.n_m, pose.psi_rad, fp)
        heading = grid.grid_heading(pose.psi_rad)
        polys = grid.footprints_in_grid(pose.e_m, pose.n_m, heading, fp)
        regions = _Regions(polys) if n else None
        inside_seen |= bool(n) and regions.sensor_inside
        tiles = grid.tiles(polys, regions)
        assert np.array_equal(got.tiles, tiles)
        o = got.observation
        counts = (o.n_free, o.n_occupied, o.n_unobservable, o.n_unobservable_road, o.n_unobservable_ego_lane)
        assert counts == grid._counts(tiles, pose.e_m, pose.n_m, heading)
        cand = np.flatnonzero(fp.kind == KIND_PERSON)
        seen = grid.detected(polys, cand, regions)
        assert o.visible_ids == tuple(fp.ids[k] for k, v in zip(cand, seen) if v)
    assert inside_seen


def _observe(frame, s, l, persons=("hidden", "exposed"), spec=None):
    grid = OcclusionGrid(spec)
    pose = start_pose(frame, s, l)
    return grid.compute(pose.e_m, pose.n_m, pose.psi_rad, _study_footprints(frame, persons))


def _segment_crosses_open_box(p, q, box):
    """Does the segment p-q pass through the interior of the axis-aligned box (s_min, s_max, l_min, l_max)?
    Liang-Barsky clipping in the path frame; touching a corner or running along an edge does not count."""
    t0, t1 = 0.0, 1.0
    for axis, (lo, hi) in enumerate(((box[0], box[1]), (box[2], box[3]))):
        d = q[axis] - p[axis]
        if d == 0.0:
            if not lo < p[axis] < hi:
                return False
            continue
        ta, tb = sorted(((lo - p[axis]) / d, (hi - p[axis]) / d))
        t0, t1 = max(t0, ta), min(t1, tb)
    return t0 < t1


def _pedestrian_visible_by_geometry(sensor_sl, ped_sl, ped_size_m, occluder_box, per_edge=41):
    """Some point of the pedestrian's footprint boundary (corners included) seen past the occluder."""
    s0, l0 = ped_sl[0] - 0.5 * ped_size_m, ped_sl[1] - 0.5 * ped_size_m
    for k in range(per_edge):
        f = ped_size_m * k / (per_edge - 1)
        for point in ((s0 + f, l0), (s0 + f, l0 + ped_size_m), (s0, l0 + f), (s0 + ped_size_m, l0 + f)):
            if not _segment_crosses_open_box(sensor_sl, point, occluder_box):
                return True
    return False


def test_the_hidden_pedestrian_is_detected_only_once_the_line_of_sight_clears_the_parked_vehicle(frame):
    # Driving the study's line round the parked vehicle: out into the opposing lane and past it.
    step = 0.5
    path = [(s, 0.0) for s in np.arange(0.0, 8.0, 1.0)] + [(s, 2.6) for s in np.arange(8.0, 19.0, step)]
    seen = [_observe(frame, s, l, ("hidden",)).observation.ped_detected for s, l in path]
    # Line of sight by geometry alone (path frame, where the parked vehicle and the 1 m x 1 m pedestrian are
    # axis-aligned boxes and the sensor is at the ego's centre of gravity): the parked vehicle is the only occluder.
    parked = (STUDY_PARKED.s_min, STUDY_PARKED.s_max, STUDY_PARKED.l_min, STUDY_PARKED.l_max)
    geo = [_pedestrian_visible_by_geometry(p, HIDDEN_PED_SL, 1.0, parked) for p in path]
    assert not any(geo[:8])  # hidden all along the straight approach behind the parked vehicle
    # The first station of the l = 2.6 m leg with a clear line of sight, scanned every 2 cm.
    fine = np.arange(8.0, 19.0, 0.02)
    s_geo = next(s for s in fine if _pedestrian_visible_by_geometry((s, 2.6), HIDDEN_PED_SL, 1.0, parked))
    assert 9.0 < s_geo < 18.0  # it clears somewhere along the leg, not at its ends
    assert all(_pedestrian_visible_by_geometry((s, 2.6), HIDDEN_PED_SL, 1.0, parked) for s in fine[fine >= s_geo])
    # The grid agrees: not detected at any sampled station before the line of sight clears, detected from within
    # one sampling step after it clears, and from then on.
    assert not seen[0]
    first = seen.index(True)
    assert all(seen[first:]) and not any(seen[:first])
    s_first, l_first = path[first]
    assert l_first == 2.6 and s_geo <= s_first < s_geo + step, (s_geo, s_first)
    assert not any(seen[i] for i, (s, _) in enumerate(path) if s < s_geo)
    assert all(seen[i] for i, (s, _) in enumerate(path) if s >= s_geo + step)


def test_the_exposed_pedestrian_is_detected_from_the_start(frame):
    obs = _observe(frame, 0.0, 0.0, ("exposed",)).observation
    assert obs.ped_detected and obs.detected_ids == ("exposed",)


def test_the_count_falls_as_the_ego_passes_the_parked_vehicle_in_the_opposing_lane(frame):
    for count in ("n_unobservable", "n_unobservable_road", "n_unobservable_ego_lane"):
        counts = [getattr(_observe(frame, s, 2.6, ("hidden",)).observation, count) for s in np.arange(8.0, 21.0)]
        assert all(b < a for a, b in zip(counts, counts[1:])), (count, counts)


def test_counts_are_invariant_to_the_order_of_actors(frame):
    fp = _study_footprints(frame)
    grid = OcclusionGrid()
    pose = start_pose(frame, 5.0, 1.0)
    base = grid.compute(pose.e_m, pose.n_m, pose.psi_rad, fp)
    for order in ([2, 0, 1], [1, 2, 0]):
        shuffled = fp.select(np.zeros(3, dtype=bool))  # empty, then rebuilt in the new order
        shuffled = Footprints(tuple(fp.ids[k] for k in order), fp.kind[order], fp.center_e_m[order],
                              fp.center_n_m[order], fp.psi_rad[order], fp.length_m[order], fp.width_m[order],
                              fp.crosswalk_idx[order])
        other = grid.compute(pose.e_m, pose.n_m, pose.psi_rad, shuffled)
        assert np.array_equal(other.tiles, base.tiles)
        assert other.observation.as_dict() == base.observation.as_dict()


def test_a_grid_with_no_occluders_has_no_unobservable_tile(frame):
    grid = OcclusionGrid()
    pose = start_pose(frame, 0.0, 0.0)
    empty = _study_footprints(frame).select(np.zeros(3, dtype=bool))
    res = grid.compute(pose.e_m, pose.n_m, pose.psi_rad, empty)
    assert res.observation.n_unobservable == 0 and res.observation.n_free == 210 * 48
    assert not res.observation.ped_detected


def test_road_and_lane_counts_are_subsets_of_the_whole_grid(frame):
    for align in ("road", "car"):
        obs = _observe(frame, 3.0, 0.5, spec=GridSpec(align=align)).observation
        assert 0 < obs.n_unobservable_ego_lane <= obs.n_unobservable_road <= obs.n_unobservable
        assert obs.n_free + obs.n_occupied + obs.n_unobservable == 210 * 48


def test_the_road_counts_match_a_per_tile_mask(frame):
    grid = OcclusionGrid()
    pose = start_pose(frame, 3.0, 0.5)
    res = grid.compute(pose.e_m, pose.n_m, pose.psi_rad, _study_footprints(frame))
    s, l = grid.tile_path_coords(pose.e_m, pose.n_m, res.heading_rad)
    unobs = res.tiles == UNOBSERVABLE
    road = (l >= -1.8) & (l < 5.4) & (s >= -40) & (s < 100)
    assert res.observation.n_unobservable_road == int((unobs & road).sum())
    assert res.observation.n_unobservable_ego_lane == int((unobs & road & (l < 1.8)).sum())


def test_grid_cli_prints_counts_and_writes_the_array_and_picture(tmp_path):
    npy, png = tmp_path / "grid.npy", tmp_path / "grid.png"
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "grid", "--scenario", "hidden", "--s", "0",
                           "--l", "0", "--npy", str(npy), "--png", str(png)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) >= {"n_free", "n_occupied", "n_unobservable", "n_unobservable_road",
                        "n_unobservable_ego_lane", "ped_detected"}
    assert out["ped_detected"] is False and out["n_unobservable"] > 0
    tiles = np.load(npy)
    assert tiles.shape == (210, 48) and tiles.dtype == np.int8
    assert int((tiles == UNOBSERVABLE).sum()) == out["n_unobservable"]
    assert png.stat().st_size > 10_000
