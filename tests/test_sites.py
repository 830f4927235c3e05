"""Sites: the site registry, a network given by path, what cannot be taken, and a copy of Fremont Road moved and
turned elsewhere in the world running exactly as the original. Real netconvert, libsumo and OSQP."""

import json
import math
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from occ_cosim.world import network
from occ_cosim.world.site import MapError, SiteError, load_site, site_names
from policies.learned import load_observation

SHIFT_EN_M = (500.0, -500.0)
TURN_RAD = math.radians(40.0)


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "occ_cosim.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)


def write_fremont_copy(out_dir, transform=lambda x, y: (x, y), drop_crossing=False, name="copy"):
    """Fremont Road's plain-XML sources with every node moved by ``transform``, built by netconvert."""
    out_dir.mkdir(parents=True, exist_ok=True)
    nodes = ET.parse(network.SUMO_NET_DIR / "fremont.nod.xml")
    for node in nodes.getroot().iter("node"):
        x, y = transform(float(node.get("x")), float(node.get("y")))
        node.set("x", f"{x:.4f}")
        node.set("y", f"{y:.4f}")
    nodes.write(out_dir / f"{name}.nod.xml")
    (out_dir / f"{name}.edg.xml").write_text((network.SUMO_NET_DIR / "fremont.edg.xml").read_text())
    if not drop_crossing:
        (out_dir / f"{name}.con.xml").write_text((network.SUMO_NET_DIR / "fremont.con.xml").read_text())
    return network.build(name, sources_dir=out_dir)


def moved(x, y):
    c, s = math.cos(TURN_RAD), math.sin(TURN_RAD)
    return c * x - s * y + SHIFT_EN_M[0], s * x + c * y + SHIFT_EN_M[1]


@pytest.fixture(scope="module")
def fremont_elsewhere(tmp_path_factory):
    return write_fremont_copy(tmp_path_factory.mktemp("elsewhere"), moved)


def test_the_shipped_sites_are_listed_and_fremont_is_the_studys_road():
    assert "fremont" in site_names()
    site = load_site("fremont")
    assert site.route == ("wb_approach", "wb_exit") and site.map.goal_s_m == 60.0
    assert site.map.speed_limit_mps == 10.0 and site.map.crosswalk.box.s_min == 19.5
    assert (site.frame.origin_e_m, site.frame.origin_n_m) == (-101.7906, -157.4858)  # the study's P0, from its data
    proc = cli("site", "fremont", "--describe")
    assert proc.returncode == 0, proc.stderr
    described = json.loads(proc.stdout)
    assert described["route"] == ["wb_approach", "wb_exit"] and described["crosswalks"][0]["s_min_m"] == 19.5
    assert {ln["kind"] for ln in described["lanes"]} == {"car", "sidewalk"}


def same_box(a, b, tol_m=0.025):
    """Equal to netconvert's precision: it writes coordinates to 0.01 m in whatever frame the road lies."""
    return all(abs(getattr(a, k) - getattr(b, k)) <= tol_m for k in ("s_min", "s_max", "l_min", "l_max"))


def test_a_moved_and_turned_copy_of_fremont_is_understood_as_the_same_road(fremont_elsewhere):
    here, there = load_site("fremont").map, load_site(str(fremont_elsewhere), "wb_approach,wb_exit").map
    assert same_box(there.road, here.road) and same_box(there.crosswalk.box, here.crosswalk.box)
    assert there.goal_s_m == here.goal_s_m and there.speed_limit_mps == here.speed_limit_mps
    lanes_here, lanes_there = ({ln.id: ln for ln in m.lanes} for m in (here, there))  # the same SUMO ids
    assert lanes_there.keys() == lanes_here.keys()
    for lane_id, lane in lanes_there.items():
        assert (lane.kind, lane.side) == (lanes_here[lane_id].kind, lanes_here[lane_id].side)
        assert same_box(lane.box, lanes_here[lane_id].box), lane_id
    heading_turn = there.frame.heading_rad - here.frame.heading_rad
    assert math.isclose(math.remainder(heading_turn, 2 * math.pi), TURN_RAD, abs_tol=1e-4)


def test_reach_drives_the_moved_copy_as_it_drives_fremont(fremont_elsewhere, tmp_path):
    """The same scenes, the same outcome, wherever the road lies: nothing of Fremont's place is left in the code."""
    for scenario in ("empty", "hidden"):
        results = {}
        for label, site_args in (("fremont", ()), ("elsewhere", ("--site", fremont_elsewhere,
                                                                 "--route", "wb_approach,wb_exit"))):
            out = tmp_path / f"{scenario}_{label}"
            proc = cli("run", "--scenario", scenario, "--policy", "reach", *site_args, "--out", out)
            assert proc.returncode == 0, proc.stderr
            results[label] = json.loads((out / "summary.json").read_text())
        a, b = results["fremont"], results["elsewhere"]
        assert b["site"] == str(fremont_elsewhere) and b["route"] == "wb_approach,wb_exit" and a["site"] == "fremont"
        for key in ("collision", "collision_vehicle", "failed_to_yield", "reached_goal", "deadlock"):
            assert a[key] == b[key], (scenario, key)
        # Not bit for bit: the grids differ by a few tiles (their centres rounded in another frame: 4114 and 4107
        # unobservable at 2.2 s in the empty scene), and a tile of the shadows moves reach's caps by a tile (the
        # shadow before the crosswalk and the one in front of the parked vehicle: 12.45 and 12.51 s to the goal).
        tolerance_m = 0.6 if scenario == "empty" else 0.15  # the empty scene ends on at speed, 0.06 s apart
        assert abs(a["final_front_s_m"] - b["final_front_s_m"]) < tolerance_m
        assert abs(a["final_l_m"] - b["final_l_m"]) < 0.05
        if scenario == "empty":
            assert a["reached_goal"] and abs(a["time_to_goal_s"] - b["time_to_goal_s"]) < 0.1
        else:
            assert not a["reached_goal"] and a["final_front_s_m"] < 19.5  # stopped for the hidden pedestrian
    # the replay of the copy's run uses the copy's network, recorded in the run: the ego is replayed where the
    # copy's road is, 500 m and 40 degrees from Fremont's
    from occ_cosim.viz.replay import replay, run_site

    assert run_site(tmp_path / "hidden_elsewhere").net_file == fremont_elsewhere
    record = replay(tmp_path / "hidden_elsewhere", headless=True)
    there = load_site(str(fremont_elsewhere), "wb_approach,wb_exit").map
    ego = [pos["ego"] for pos in record.positions.values() if "ego" in pos]
    s, l = there.frame.to_path(*np.array(ego).T)
    assert len(ego) > 100 and np.all(np.abs(l) < 3.0) and s.min() > -5.0  # on the copy's road


def test_a_network_the_model_cannot_take_is_one_line_naming_it(tmp_path):
    no_crossing = write_fremont_copy(tmp_path / "nx", drop_crossing=True, name="nocross")
    cases = [(("--site", "atlantis"), "site must be one of arterial, fremont, parking"),
             (("--site", tmp_path / "missing.net.xml"), "no network file"),
             (("--site", no_crossing), "the route has no crosswalk"),
             (("--site", network.net_file("fremont"), "--route", "wb_approach,nowhere"), "route: no edge 'nowhere'"),
             (("--site", network.net_file("fremont"), "--route", "wb_approach"), "route must be FROM_EDGE,TO_EDGE")]
    for args, says in cases:
        proc = cli("run", "--scenario", "empty", "--policy", "oracle", *args, "--out", tmp_path / "r")
        assert proc.returncode == 2 and says in proc.stderr, (args, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "r").exists()
    with pytest.raises((MapError, SiteError), match="curved routes are not supported"):
        bent = write_fremont_copy(tmp_path / "bent", lambda x, y: (x, y + (3.0 if x < -150 else 0.0)), name="bent")
        load_site(str(bent), "wb_approach,wb_exit")


def test_a_site_file_is_checked_field_by_field(tmp_path):
    net = network.net_file("fremont")
    good = {"net_file": str(net), "route": ["wb_approach", "wb_exit"]}
    site = load_site(str(_site_file(tmp_path / "good.site.json", good)))
    assert site.map.crosswalk.box.s_min == pytest.approx(19.5, abs=0.02) and site.grid.n_ahead == 210
    cases = [([1, 2], "one JSON object"),
             ({**good, "colour": "red"}, "unknown key 'colour'"),
             ({"route": good["route"]}, "net_file must be"),
             ({**good, "route": ["wb_approach"]}, "route must be [FROM_EDGE, TO_EDGE]"),
             ({**good, "frame": {"origin_en_m": [0, 0]}}, "frame must be"),
             ({**good, "goal_s_m": "far"}, "goal_s_m must be a station"),
             ({**good, "grid": {"n_ahed": 3}}, "grid must be an object of GridSpec fields"),
             ({**good, "grid": {"n_ahead": 0}}, "grid: GridSpec.n_ahead must be"),
             ({**good, "policy_settings": {"pomdp": 3}}, "policy_settings must be"),
             ({**good, "policy_settings": {"pomdp": {"model": "nowhere.npz"}}},
              "policy_settings.pomdp.model: no file"),
             ({**good, "policy_settings": {"oracle": {"speed": 3}}}, "policy_settings.oracle: unknown setting")]
    for k, (data, says) in enumerate(cases):
        path = _site_file(tmp_path / f"bad{k}.site.json", data)
        proc = cli("run", "--scenario", "empty", "--policy", "oracle", "--site", path, "--out", tmp_path / "r")
        assert proc.returncode == 2 and says in proc.stderr, (data, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


def test_a_site_file_gives_a_policy_its_settings_there_and_a_spec_overrides_them(tmp_path):
    from occ_cosim.evaluation.runner import site_policy
    from policies.learned import DEFAULT_OBSERVATION_MODEL

    shutil.copy(DEFAULT_OBSERVATION_MODEL, tmp_path / "here.npz")
    data = {"net_file": str(network.net_file("fremont")),
            "policy_settings": {"pomdp": {"model": "here.npz", "v_max_mps": 8}}}
    site = load_site(str(_site_file(tmp_path / "own.site.json", data)))
    assert site.describe()["policy_settings"] == {"pomdp": {"model": str(tmp_path / "here.npz"), "v_max_mps": 8}}
    on_site = site_policy(site, "pomdp", {})
    assert on_site.model.params.v_max_mps == 8.0
    assert on_site.model.observation.digest() == load_observation(DEFAULT_OBSERVATION_MODEL).digest()
    assert site_policy(site, "pomdp", {"v_max_mps": 9.0}).model.params.v_max_mps == 9.0
    assert site_policy(load_site("fremont"), "pomdp", {}).model.params.v_max_mps == 10.0
    data["policy_settings"]["pomdp"]["v_max_mps"] = 8.5
    with pytest.raises(ValueError, match="v_max_mps must be a whole number"):
        site_policy(load_site(str(_site_file(tmp_path / "half.site.json", data))), "pomdp", {})


def _site_file(path, data):
    path.write_text(json.dumps(data))
    return path


def test_a_run_from_before_sites_is_fremonts():
    from occ_cosim.world.site import recorded_site

    assert recorded_site({"scenario": "hidden", "policy": "oracle"}) is load_site("fremont")


def test_the_parking_street_and_the_arterial_are_understood_lane_by_lane():
    """The shipped multi-lane and parking-lane sites, as `site --describe` prints them: every lane's kind, side and
    number, the ego's own lane on l = 0, the next lane and the opposing lane beside the centre line."""
    parking, arterial = load_site("parking").map, load_site("arterial").map
    assert parking.lanes_per_direction == {"ego": 1, "opposing": 1} and parking.next_lane is None
    assert {(ln.side, ln.box.l_min, ln.box.l_max) for ln in parking.parking_lanes} == {
        ("right", -4.15, -1.75), ("left", 5.25, 7.65)}
    assert (parking.ego_lane.l_min, parking.ego_lane.l_max, parking.speed_limit_mps) == (-1.75, 1.75, 8.33)
    assert arterial.lanes_per_direction == {"ego": 2, "opposing": 2} and not arterial.parking_lanes
    assert (arterial.ego_lane.l_min, arterial.ego_lane.l_max) == (-1.75, 1.75)
    assert (arterial.next_lane.l_min, arterial.next_lane.l_max) == (1.75, 5.25)
    assert (arterial.opposing_lane.l_min, arterial.opposing_lane.l_max) == (5.25, 8.75)
    assert (arterial.road.l_min, arterial.road.l_max, arterial.speed_limit_mps) == (-1.75, 12.25, 13.89)
    assert arterial.ego_route == ("eb_approach", "eb_exit") and arterial.opposing_route == ("wb_approach", "wb_exit")
    proc = cli("site", "arterial", "--describe")
    assert proc.returncode == 0, proc.stderr
    lanes = json.loads(proc.stdout)["lanes"]
    assert sorted((ln["side"], ln["number"]) for ln in lanes if ln["kind"] == "car") == [
        ("ego", 0), ("ego", 0), ("ego", 1), ("ego", 1), ("opposing", 0), ("opposing", 0), ("opposing", 1),
        ("opposing", 1)]
    proc = cli("site", "parking", "--describe")
    assert {ln["kind"] for ln in json.loads(proc.stdout)["lanes"]} == {"car", "parking", "sidewalk"}


def test_parked_rows_fill_the_parking_lanes_clear_of_the_crosswalk_and_sumo_holds_them_there():
    """On the parking street the random and occluded families draw rows of cars, vans and buses in both parking
    lanes (the occluder in the right one); SUMO holds every one of them where the scenario puts it."""
    from occ_cosim.world.scenario import make_scenario
    from occ_cosim.world.sumo_world import SumoWorld, start_pose

    site = load_site("parking")
    m = site.map
    sc = make_scenario("occluded", 0, roadmap=m)
    kerb = next(ln.box for ln in m.parking_lanes if ln.side == "right")
    assert kerb.l_min <= sc.parked.l_min and sc.parked.s_max <= m.crosswalk.near_s_m
    rows = sc.also_parked
    assert {pv.id.split(".")[0] for pv in rows} == {"row_left", "row_right"} and len(rows) > 10
    for pv in rows:
        lane = next(ln.box for ln in m.parking_lanes if ln.box.s_min <= pv.box.center[0] <= ln.box.s_max
                    and ln.box.l_min <= pv.box.center[1] <= ln.box.l_max)
        # Its kerb side in the parking lane; a bus, wider than the lane, stands out into the car lane.
        if lane.l_max < 0.0:
            assert lane.l_min <= pv.box.l_min and pv.box.l_max <= lane.l_max + (0.3 if pv.kind == "bus" else 0.0)
        else:
            assert pv.box.l_max <= lane.l_max and pv.box.l_min >= lane.l_min - (0.3 if pv.kind == "bus" else 0.0)
        assert pv.box.s_max <= m.crosswalk.near_s_m - 1.0 or pv.box.s_min >= m.crosswalk.far_s_m + 1.0
    assert make_scenario("occluded", 0, roadmap=m) == sc  # reproducible from its seed
    with SumoWorld(sc, start_pose(m.frame, sc.ego_start_s_m), roadmap=m) as world:
        described = world.describe()
    held = {d["id"]: d for d in described["other_parked_vehicles"]}
    assert set(held) == {pv.id for pv in rows}
    for pv in rows:
        d = held[pv.id]
        assert abs(d["s_min"] - pv.box.s_min) < 0.05 and abs(d["l_min"] - pv.box.l_min) < 0.05, (pv, d)
    assert abs(described["parked_vehicle"]["l_min"] - sc.parked.l_min) < 0.05


def _two_crossings_network(out_dir, name, lanes, x2_m, east_m, y_m, width_m):
    """A straight network of the test's own, built by netconvert: ``lanes`` = (eastbound, westbound) lanes of
    ``width_m``, two prioritised crosswalks at x = 25.5 m and ``x2_m``, the road from x = -40 m to ``east_m``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{name}.nod.xml").write_text(
        f'<nodes><node id="w" x="-40" y="{y_m}"/><node id="x1" x="25.5" y="{y_m}"/>'
        f'<node id="x2" x="{x2_m}" y="{y_m}"/><node id="e" x="{east_m}" y="{y_m}"/></nodes>')
    edges = "".join(f'<edge id="{i}" from="{a}" to="{b}" numLanes="{lanes[i[0] == "w"]}" speed="10" '
                    f'width="{width_m}" sidewalkWidth="2"/>'
                    for i, a, b in (("eb0", "w", "x1"), ("eb1", "x1", "x2"), ("eb2", "x2", "e"),
                                    ("wb0", "e", "x2"), ("wb1", "x2", "x1"), ("wb2", "x1", "w")))
    (out_dir / f"{name}.edg.xml").write_text(f"<edges>{edges}</edges>")
    (out_dir / f"{name}.con.xml").write_text(
        '<connections><crossing node="x1" edges="eb0 wb2" priority="true" width="3"/>'
        '<crossing node="x2" edges="eb1 wb1" priority="true" width="3"/></connections>')
    return network.build(name, sources_dir=out_dir)


def _three_lane_network(out_dir):
    """Three lanes the ego's way, one the other, two crosswalks (near edges 24 and 43.5 m)."""
    return _two_crossings_network(out_dir, "three", (3, 1), 45, 100, 8.75, 3.5)


def test_reach_crosses_both_crosswalks_of_a_three_lane_road_of_its_own_to_the_goal(tmp_path):
    """The issue's own network: the map reads three ego lanes, one opposing, two crosswalks; reach goes round the
    study's parked vehicle, passes the first crosswalk, stops before the second for a pedestrian crossing it and
    reaches the goal."""
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.world.scenario import Scenario, WalkingPedestrian, study_scene

    site = load_site(str(_three_lane_network(tmp_path)))
    m = site.map
    assert m.lanes_per_direction == {"ego": 3, "opposing": 1}
    assert [(c.near_s_m, c.far_s_m) for c in m.crosswalks] == [(24.0, 27.0), (43.5, 46.5)]
    walker = WalkingPedestrian("w", 2.0, "right", 41.5, 49.0, 1.2)  # over the second crosswalk, on it from 5.7 s
    sc = Scenario("two_crossings", parked=study_scene(m).parked, walkers=(walker,))
    res, metrics = simulate(sc, "reach", LoopConfig(duration_s=30.0), site=site)
    assert metrics["reached_goal"] and not metrics["collision"] and not metrics["failed_to_yield"]
    assert not metrics["yield_violation"] and not metrics["deadlock"] and metrics["persons_on_crosswalk"] == 1
    log = res.log
    waiting = (log["Ux_mps"] < 0.05) & (log["t_s"] > 1.0)
    assert waiting.any()
    assert 41.0 < log["front_s_m"][waiting].min() and log["front_s_m"][waiting].max() < 43.5  # before the second
    assert log["front_s_m"][waiting].min() > m.crosswalks[0].far_s_m  # past the first


def _close_crossings_network(out_dir):
    """A two-lane road with two crosswalks 14.5 m apart (near edges 24 and 38.5 m)."""
    return _two_crossings_network(out_dir, "two", (1, 1), 40, 110, 0, 3.6)


def test_reach_slows_for_a_hidden_second_crosswalk_while_it_passes_the_first(tmp_path):
    """Two crosswalks close together, a van parked 2 m before the second hiding its kerb: reach (crosswalks only,
    places=0) comes to the second at creep speed although the first is clear; and it stands before the second,
    past the first, for a walker coming out from behind the van onto it while the car nears the first. Judging
    only the first crosswalk it had not cleared, it saw the second once its rear had cleared the first, committed,
    and passed it at 9.95 m/s (with the walker: 7 m/s^2, 1.09 m from her)."""
    from occ_cosim.core.geometry import PathBox
    from occ_cosim.core.params import EgoBody
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.world.scenario import ParkedVehicle, Scenario, WalkingPedestrian

    site = load_site(str(_close_crossings_network(tmp_path)))
    m = site.map
    assert [(c.near_s_m, c.far_s_m) for c in m.crosswalks] == [(24.0, 27.0), (38.5, 41.5)]
    near2, lane = m.crosswalks[1].near_s_m, m.ego_lane
    van = ParkedVehicle("van", PathBox(near2 - 6.7, near2 - 2.0, lane.l_min + 0.3, lane.l_min + 2.3), "van")

    def run(walkers):
        sc = Scenario("two_close", parked=None, also_parked=(van,), walkers=walkers, ego_start_s_m=-30.0,
                      ego_start_speed_mps=10.0)
        return simulate(sc, "reach:places=0", LoopConfig(duration_s=30.0), site=site)

    res, metrics = run(())
    log = res.log
    at = lambda s_m: log["Ux_mps"][np.argmax(log["front_s_m"] >= s_m)]  # noqa: E731
    assert at(m.crosswalks[0].near_s_m) > 9.0      # the first crosswalk in view and clear: full speed
    assert at(near2) < 2.5                         # the second's kerb hidden: creep speed at its near edge
    assert metrics["reached_goal"] and metrics["peak_decel_mps2"] < 5.0

    walker = WalkingPedestrian("w", 0.0, "right", van.box.s_min + 1.0, near2 + 6.0, 1.4)  # from behind the van
    res, metrics = run((walker,))
    assert not metrics["yield_violation"] and not metrics["failed_to_yield"] and not metrics["collision"]
    assert metrics["min_person_distance_m"] > 2.0 and metrics["peak_decel_mps2"] < 5.0
    assert metrics["reached_goal"]
    log = res.log
    standing = (log["Ux_mps"] < 0.05) & (log["t_s"] > 1.0)
    assert standing.any()
    front = log["front_s_m"][standing]
    rear = front - EgoBody().length_m
    assert front.max() < near2 and rear.min() > m.crosswalks[0].far_s_m  # before the second, past the first


def test_the_multiple_threat_family_on_the_arterial_and_the_car_stopped_beside():
    """The car in the next lane stops at the crosswalk for a pedestrian it hides; the oracle drives past it while it
    stands there (passed_stopped_vehicle, seed 119: nobody is there, the car stops to turn), reach waits before the
    crosswalk until it has gone, and fails to yield to nobody. The family is refused on a road with one lane each way."""
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.world.scenario import ScenarioError, make_scenario

    site = load_site("arterial")
    sc = make_scenario("multiple_threat", 119, roadmap=site.map)
    assert make_scenario("multiple_threat", 119, roadmap=site.map) == sc
    car = sc.traffic[0]
    assert (car.lane, car.lane_number, car.keep_lane, car.stop_s_m) == ("ego", 1, True, 39.0) and not sc.walkers
    config = LoopConfig(duration_s=30.0)
    _, oracle = simulate(sc, "oracle", config, site=site)
    _, reach = simulate(sc, "reach", config, site=site)
    assert oracle["passed_stopped_vehicle"] and not reach["passed_stopped_vehicle"]
    assert reach["reached_goal"] and not reach["deadlock"] and reach["time_to_goal_s"] > oracle["time_to_goal_s"]
    _, passing = simulate(sc, "reach:pass_stopped_vehicle=1", config, site=site)  # reasons on what it sees instead
    assert passing["reached_goal"] and passing["time_to_goal_s"] <= reach["time_to_goal_s"]
    walking = make_scenario("multiple_threat", 101, roadmap=site.map)
    assert walking.walkers and walking.emerging[0].ego_time_to_crosswalk_s >= 0.0
    _, m = simulate(walking, "reach", config, site=site)
    assert not m["collision"] and not m["failed_to_yield"] and not m["passed_stopped_vehicle"] and m["reached_goal"]
    with pytest.raises(ScenarioError, match="multiple_threat needs two car lanes in the ego's direction"):
        make_scenario("multiple_threat", 0, roadmap=load_site("fremont").map)


def test_reach_is_slow_when_it_commits_past_a_car_parked_just_before_the_crosswalk():
    """A car parked in the parking lane 0.5 m before the crosswalk hides the crosswalk's parking-lane part until the
    ego's front is almost on it: somebody may stand there unseen (occluded seed 20530480: a pedestrian steps on at
    2.3 s, in its shadow, and stands at the kerb). reach reaches its creep speed before it could no longer stop, so
    it sees her before that; committed at 4 m/s 2 m before the edge, as it was, it entered the crosswalk with her
    on it (failed_to_yield)."""
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.world.scenario import make_scenario

    site = load_site("parking")
    sc = make_scenario("occluded", 20530480, roadmap=site.map)
    assert sc.parked.s_max > site.map.crosswalk.near_s_m - 0.6 and sc.emerging[0].behaviour == "stand"
    res, m = simulate(sc, "reach", LoopConfig(duration_s=30.0), site=site)
    assert not m["failed_to_yield"] and not m["collision"] and m["reached_goal"]
    log = res.log
    d_near = site.map.crosswalk.near_s_m - log["front_s_m"]
    v = log["Ux_mps"]
    committed = np.flatnonzero(d_near < 0.2 * v + v * v / 14.0)[0]  # reach's commit test (0.2 s, 7 m/s^2)
    assert v[committed] < 2.3 and d_near[committed] < 1.0


def test_traffic_the_egos_way_in_the_next_lane_brakes_for_it_going_round_the_parked_vehicle():
    """On the arterial with cars in the next lane (occluded seed 303 at 0.15 cars/s): the ego goes round the parked
    vehicle in that lane and stops there for the crosswalk; before SUMO's cars were made to brake for it (SUMO maps
    the ego onto the lane its centre is in) one drove into its side. The gap rule waits for the next lane's cars;
    the parked vehicle beside the ego is no stopped car to wait behind."""
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.world.scenario import OccludedParams, make_scenario

    site = load_site("arterial")
    sc = make_scenario("occluded", 303, roadmap=site.map, occluded_params=OccludedParams(same_way_rate_per_s=0.15))
    assert any(c.lane == "ego" and c.lane_number == 1 and c.keep_lane for c in sc.traffic)
    res, m = simulate(sc, "reach", LoopConfig(duration_s=30.0), site=site)
    assert not m["collision_vehicle"] and m["min_vehicle_clearance_m"] > 0.2 and not m["collision"]
    assert not m["passed_stopped_vehicle"] and m["peak_abs_e_m"] > 1.5  # it did go round in the next lane


def test_cars_behind_the_ego_in_its_own_lane_follow_it_and_queue_behind_it_and_the_parked_vehicle():
    """--behind-rate: cars entering behind the ego in its own lane, drawn after every other draw (the rest of the
    scenario is the one without them), follow it by SUMO's car following and never touch it; on Fremont Road, with
    the ego gone round the parked vehicle into the opposing lane, they queue behind the parked vehicle."""
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.world.scenario import OccludedParams, ScenarioError, make_scenario

    site = load_site("fremont")
    plain = make_scenario("occluded", 20620001, roadmap=site.map)
    sc = make_scenario("occluded", 20620001, roadmap=site.map, occluded_params=OccludedParams(behind_rate_per_s=0.3))
    behind = [c for c in sc.traffic if c.id.startswith("behind.")]
    assert len(behind) >= 3 and all(c.lane == "ego" and c.lane_number == 0 and c.keep_lane for c in behind)
    assert (sc.walkers, sc.parked, sc.ego_start_s_m) == (plain.walkers, plain.parked, plain.ego_start_s_m)
    res, m = simulate(sc, "reach", LoopConfig(duration_s=30.0), site=site)
    assert not m["collision_vehicle"] and m["min_vehicle_clearance_m"] > 0.3 and m["reached_goal"]
    frame, parked = site.map.frame, sc.parked
    queued = set()
    for step in res.vehicle_tracks:
        for vid, corners in zip(step["ids"], step["corners"]):
            if vid.startswith("behind."):
                s_m, l_m = frame.to_path(corners[:, 0], corners[:, 1])
                assert s_m.max() < parked.s_min  # never past the parked vehicle: it keeps its lane
                if s_m.max() > parked.s_min - 3.5 and abs(float(l_m.mean())) < 1.0:
                    queued.add(vid)
    assert "behind.0" in queued  # up to its rear, in the ego's lane
    with pytest.raises(ScenarioError, match="behind_rate_per_s must be in"):
        OccludedParams(behind_rate_per_s=2.0)


def test_the_next_lane_gap_rule_ignores_the_parked_vehicle_and_sees_cars_far_behind_a_slow_pass():
    """gap.same_way_conflict on the arterial's lanes: the parked vehicle reaching a millimetre over the lane line is
    no car to wait for; a car 70 m back at 10 m/s meets a pass capped at 2 m/s; a stop on the crosswalk is refused."""
    from occ_cosim.core.geometry import PathBox
    from occ_cosim.vehicle.gap import gap_stop
    from occ_cosim.world.scenario import Scenario, ScenarioError, TrafficCar

    m = load_site("arterial").map
    parked = PathBox(10.0, 15.0, -0.75, 1.7501)
    assert gap_stop(0.0, 0.0, 0.0, 4.5, [parked], m.ego_lane, m.next_lane, same_way=True) is None

    class Cap:
        v_cap_mps, cap_s_m, cap_decel_mps2, cap_end_s_m = 2.0, None, None, 30.0

    far = PathBox(-75.0, -70.5, 2.6, 4.4, 10.0)
    assert gap_stop(0.0, 0.0, 0.0, 4.5, [parked, far], m.ego_lane, m.next_lane, Cap(), same_way=True) == 2.0
    assert gap_stop(0.0, 0.0, 0.0, 4.5, [parked, far], m.ego_lane, m.next_lane, same_way=True) is None  # fast pass
    with pytest.raises(ScenarioError, match="stop_s_m must be on its lane"):
        car = TrafficCar("c", 0.0, 5.0, lane="ego", lane_number=1, stop_s_m=41.5)
        Scenario("x", parked=None, traffic=(car,)).check_on(m)
