"""Foundation: the network, the scenarios as SUMO holds them, and the libsumo bridge (real headless libsumo)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import path_centers
from occ_cosim.world.scenario import (RandomFlowParams, Scenario, ScenarioError, StandingPedestrian,
                                TrafficCar, WalkingPedestrian, make_scenario)
from occ_cosim.core.geometry import PathBox
from occ_cosim.world.site import default_map
from occ_cosim.world.sumo_world import EgoPose, SumoWorld, SumoWorldError, start_pose

CROSSWALK = default_map().crosswalk.box

ROOT = Path(__file__).resolve().parent.parent
TOL_M = 0.05


def test_committed_network_equals_a_rebuild():
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_net.py"), "--check"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_check_fails_when_the_committed_network_differs(tmp_path, monkeypatch):
    from occ_cosim.world import network

    altered = tmp_path / "fremont.net.xml"
    altered.write_text(network.net_file("fremont").read_text().replace('width="3.00"', 'width="4.00"', 1))
    assert network.committed_matches_rebuild("fremont")
    assert not network.committed_matches_rebuild("fremont", altered)


def _describe(name, seed=0):
    with SumoWorld(make_scenario(name, seed), start_pose()) as world:
        return world.describe()


def _assert_box(box, s_min, s_max, l_min, l_max):
    got = np.array([box["s_min"], box["s_max"], box["l_min"], box["l_max"]])
    assert np.allclose(got, [s_min, s_max, l_min, l_max], atol=TOL_M), got


def test_geometry_read_back_from_sumo_matches_the_spec():
    d = _describe("hidden")
    _assert_box(d["crosswalk"], 19.5, 22.5, -1.8, 5.4)
    _assert_box(d["parked_vehicle"], 13.65, 18.35, -1.27, 0.90)
    lanes = d["lanes"]
    for ego_lane in ("wb_approach_1", "wb_exit_1"):
        _assert_box(lanes[ego_lane], lanes[ego_lane]["s_min"], lanes[ego_lane]["s_max"], -1.8, 1.8)
    for opposing in ("eb_exit_1", "eb_approach_1"):
        _assert_box(lanes[opposing], lanes[opposing]["s_min"], lanes[opposing]["s_max"], 1.8, 5.4)
    assert lanes["wb_approach_1"]["s_min"] == pytest.approx(-40, abs=TOL_M)
    assert lanes["wb_exit_1"]["s_max"] == pytest.approx(100, abs=TOL_M)
    (ped,) = d["pedestrians"]
    assert ped["id"] == "hidden" and ped["s"] == pytest.approx(21.0, abs=TOL_M)
    assert ped["l"] == pytest.approx(-1.06, abs=TOL_M)
    (ped,) = _describe("exposed")["pedestrians"]
    assert ped["s"] == pytest.approx(21.0, abs=TOL_M) and ped["l"] == pytest.approx(4.09, abs=TOL_M)


def test_describe_cli_prints_json_read_back_from_sumo():
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "scenario", "exposed", "--describe"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert {"crosswalk", "parked_vehicle", "lanes", "pedestrians"} <= set(d)
    assert [p["id"] for p in d["pedestrians"]] == ["exposed"]


def test_a_random_flow_person_walks_from_one_sidewalk_over_the_crossing_to_the_other(frame):
    walker = WalkingPedestrian("w", depart_s=0.0, from_side="right", start_s_m=14.0, end_s_m=28.0, speed_mps=1.3)
    ls, on_crossing = [], False
    with SumoWorld(Scenario("walk", parked=None, walkers=(walker,)), start_pose()) as world:
        for _ in range(400):
            snap = world.step(start_pose())
            if "w" not in snap.footprints.ids:
                break
            ls.append(path_centers(frame, snap.footprints, "w")[1])
            on_crossing |= bool(snap.footprints.on_crosswalk[snap.footprints.ids.index("w")])
    assert ls[0] < -1.8 and ls[-1] > 5.4  # right sidewalk -> left sidewalk
    assert on_crossing
    assert len(ls) < 400  # arrived and left the network


def test_a_pausing_walker_stops_on_the_crossing_then_walks_on(frame):
    walker = WalkingPedestrian("w", 0.0, "right", 16.0, 25.0, 1.3, pause_s=4.0, pause_l_m=1.0)
    track = []
    with SumoWorld(Scenario("pause", parked=None, walkers=(walker,)), start_pose()) as world:
        for _ in range(400):
            snap = world.step(start_pose())
            if "w" in snap.footprints.ids:
                track.append(path_centers(frame, snap.footprints, "w"))
    track = np.array(track)
    still = np.linalg.norm(np.diff(track, axis=0), axis=1) < 1e-6
    assert 35 <= still.sum() <= 45  # about 4 s at 0.1 s steps
    paused_l = track[1:][still][:, 1]  # footprint centre, 0.25 m behind the front that crossed l = 1.0
    assert np.all(paused_l > 0.7) and np.all(paused_l < 1.5)
    assert track[-1, 1] > 5.4


def test_a_standing_pedestrian_holds_its_place_for_15_s_and_still_registers_a_hit(frame):
    with SumoWorld(make_scenario("hidden"), start_pose()) as world:
        places = [path_centers(frame, world.step(start_pose()).footprints, "hidden") for _ in range(150)]
        assert np.max(np.abs(np.array(places) - [21.0, -1.06])) < TOL_M
        # After 15 s still not jammed: drive the ego through it and SUMO reports the hit on the crossing.
        hits = _drive_through(world, frame, l_m=-1.0)
    assert any(c.victim == "hidden" and c.victim_is_person for c in hits), hits


def _drive_through(world, frame, l_m, s_from=10.0, s_to=30.0, speed=5.0):
    hits = []
    for s in np.arange(s_from, s_to, speed * world.config.step_s):
        hits += world.step(start_pose(frame, s, l_m, speed)).collisions
    return hits


def test_sumo_reports_a_forced_car_person_collision_on_the_crossing(frame):
    sc = Scenario("hit", parked=None, standing=(StandingPedestrian("p", 21.0, 3.0),))
    with SumoWorld(sc, start_pose()) as world:
        hits = _drive_through(world, frame, l_m=3.0)
    assert [c.kind for c in hits if c.victim == "p"][:1] == ["crossing"]


def test_a_sumo_car_in_the_ego_lane_stops_for_a_pedestrian_on_the_crossing(frame):
    sc = Scenario("yield", parked=None, standing=(StandingPedestrian("p", 21.0, -0.5),),
                  traffic=(TrafficCar("car", 0.0, 8.0, lane="ego"),))
    with SumoWorld(sc, start_pose(frame, -30.0, 0.0)) as world:
        # Keep the ego out of the car's way: parked far behind on the opposing side.
        front = []
        for _ in range(300):
            snap = world.step(start_pose(frame, -30.0, 8.0))
            fp = snap.footprints
            k = fp.ids.index("car")
            s, _ = frame.to_path(fp.center_e_m[k], fp.center_n_m[k])
            front.append(s + 0.5 * fp.length_m[k])
    assert max(front) < CROSSWALK.s_min
    assert front[-1] - front[-50] == pytest.approx(0.0, abs=1e-6)  # standing, not creeping


def test_the_ego_moved_through_the_bridge_reports_the_commanded_pose():
    frame_poses = [start_pose(s_m=s, l_m=l) for s, l in ((0.0, 0.0), (5.0, 0.4), (12.0, 2.6), (40.0, -0.3))]
    with SumoWorld(make_scenario("empty"), frame_poses[0]) as world:
        for pose in frame_poses:
            tilted = EgoPose(pose.e_m, pose.n_m, pose.psi_rad + 0.1, 5.0)
            world.step(tilted)
            got = world.ego_pose_reported()
            assert math.hypot(got.e_m - tilted.e_m, got.n_m - tilted.n_m) < 0.01
            assert abs(got.psi_rad - tilted.psi_rad) < 1e-6


TRAJECTORY_SCRIPT = """
import hashlib, sys
import numpy as np
from occ_cosim.world.scenario import RandomFlowParams, make_scenario
from occ_cosim.world.sumo_world import SumoWorld, start_pose
sc = make_scenario("random", int(sys.argv[1]), RandomFlowParams(ped_rate_per_s=0.3, horizon_s=20.0))
h = hashlib.sha256()
with SumoWorld(sc, start_pose()) as world:
    for _ in range(300):
        fp = world.step(start_pose()).footprints
        h.update(repr(fp.ids).encode())
        h.update(np.round(np.stack([fp.center_e_m, fp.center_n_m]), 9).tobytes())
print(h.hexdigest())
"""


def _trajectory_hash(seed):
    proc = subprocess.run([sys.executable, "-c", TRAJECTORY_SCRIPT, str(seed)], capture_output=True, text=True,
                          check=True)
    return proc.stdout.strip()


def test_the_same_seed_gives_the_same_pedestrian_trajectories_in_separate_processes():
    assert _trajectory_hash(11) == _trajectory_hash(11)
    assert _trajectory_hash(11) != _trajectory_hash(12)


def test_random_scenarios_have_pedestrians_from_both_sidewalks_and_a_random_occluder():
    a = make_scenario("random", 5, RandomFlowParams(ped_rate_per_s=0.2))
    b = make_scenario("random", 6, RandomFlowParams(ped_rate_per_s=0.2))
    assert {w.from_side for w in a.walkers} == {"right", "left"}
    assert a.parked != b.parked and a.parked.s_max <= CROSSWALK.s_min
    assert a == make_scenario("random", 5, RandomFlowParams(ped_rate_per_s=0.2))
    speeds = [w.speed_mps for w in make_scenario("random", 1, RandomFlowParams(ped_rate_per_s=1.0)).walkers]
    assert 1.2 < np.mean(speeds) < 1.4 and np.std(speeds) > 0.1


@pytest.mark.parametrize("build, message", [
    (lambda: RandomFlowParams(ped_rate_per_s=-1.0), "ped_rate_per_s must be in [0, 2]"),
    (lambda: Scenario("x", parked=PathBox(16.0, 20.5, -1.27, 0.9)).check_on(default_map()), "parked vehicle: s_max must be <= 19.5"),
    (lambda: make_scenario("nowhere"), "scenario must be one of empty, hidden, exposed, random"),
    (lambda: make_scenario("random", -3), "seed must be an integer in [0,"),
])
def test_bad_input_gets_a_one_line_error_naming_the_field(build, message):
    with pytest.raises(ScenarioError) as err:
        build()
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("argv, message", [
    (["scenario", "nowhere", "--describe"], "scenario must be one of"),
    (["scenario", "random", "--describe", "--ped-rate", "-1"], "ped_rate_per_s must be in [0, 2]"),
])
def test_the_cli_rejects_bad_input_with_one_line_and_status_2(argv, message):
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", *argv], capture_output=True, text=True)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert proc.stdout == ""


def test_nothing_is_left_running_after_an_error_and_a_second_world_is_refused():
    with pytest.raises(ValueError):
        with SumoWorld(make_scenario("empty"), start_pose()):
            raise ValueError("boom")
    with SumoWorld(make_scenario("empty"), start_pose()) as world:  # the first one was closed
        with pytest.raises(SumoWorldError, match="already running"):
            SumoWorld(make_scenario("hidden"), start_pose()).start()
        world.step(start_pose())  # the running one is untouched
