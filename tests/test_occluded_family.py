"""The occluded family (docs/scenarios.md, "The occluded family"): its draws, its validation, and, in real SUMO, that
its pedestrians come out from behind the parked vehicle when planned: the world alone, the ego pushed along its
nominal motion each 0.1 s step."""

import json
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import libsumo
import numpy as np
import pytest

from occ_cosim.evaluation.batch import BatchSpec
from occ_cosim.core.params import EgoBody
from occ_cosim.world.site import default_map
from occ_cosim.world.scenario import (OccludedParams, Scenario, ScenarioError, WalkingPedestrian, default_duration_s,
                                make_scenario, nominal_ego_s_m, nominal_time_to_travel_s)
from occ_cosim.world.sumo_world import SumoWorld, start_pose

ROOT = Path(__file__).resolve().parent.parent
MAP = default_map()
CW = MAP.crosswalk.box
SEEDS = range(30)
STEP_S = 0.1
N_STEPS = 220  # 22 s: every emerging pedestrian has stepped on or waited and walked away by then


@dataclass
class Track:
    """What one emerging pedestrian did in SUMO."""

    behaviour: str
    planned_s: float
    step_on_s: float | None = None  # first episode time its footprint overlapped the crosswalk
    roads: set = field(default_factory=set)
    stopped: list = field(default_factory=list)  # (t, s, l) of its footprint centre while at rest after departing
    s_l: list = field(default_factory=list)      # (t, s, l) throughout


@dataclass
class Measured:
    scenario: Scenario
    t_reach_s: float  # when the nominal ego's front bumper reaches the crosswalk's near edge
    tracks: dict


def _nominal_pose(sc: Scenario, t_s: float):
    p = sc.occluded_params
    s = float(nominal_ego_s_m(t_s, sc.ego_start_s_m, sc.ego_start_speed_mps, p.nominal_accel_mps2,
                              p.nominal_speed_mps))
    v = min(sc.ego_start_speed_mps + p.nominal_accel_mps2 * t_s, max(p.nominal_speed_mps, sc.ego_start_speed_mps))
    return start_pose(MAP.frame, s, 0.0, v)


def measure(seed: int) -> Measured:
    sc = make_scenario("occluded", seed)
    p = sc.occluded_params
    t_reach = nominal_time_to_travel_s(CW.s_min - sc.ego_start_s_m - EgoBody().cg_to_front_m,
                                       sc.ego_start_speed_mps, p.nominal_accel_mps2, p.nominal_speed_mps)
    tracks = {e.id: Track(e.behaviour, e.planned_step_on_s) for e in sc.emerging}
    with SumoWorld(sc, _nominal_pose(sc, 0.0)) as world:
        for k in range(N_STEPS):
            t = k * STEP_S  # the loop's clock: this step's snapshot is SUMO time t + 0.3
            fp = world.step(_nominal_pose(sc, t)).footprints
            s_all, l_all = MAP.frame.to_path(fp.center_e_m, fp.center_n_m)
            for pid, tr in tracks.items():
                if pid not in fp.ids:
                    continue
                i = fp.ids.index(pid)
                s, l = float(np.atleast_1d(s_all)[i]), float(np.atleast_1d(l_all)[i])
                tr.roads.add(libsumo.person.getRoadID(pid))
                tr.s_l.append((t, s, l))
                if fp.crosswalk_idx[i] >= 0 and tr.step_on_s is None:
                    tr.step_on_s = t
                if libsumo.person.getSpeed(pid) < 0.05 and len(tr.s_l) > 2:
                    tr.stopped.append((t, s, l))
    return Measured(sc, t_reach, tracks)


@pytest.fixture(scope="module")
def measured() -> list[Measured]:
    return [measure(seed) for seed in SEEDS]


def _longest_stop(stopped: list) -> list:
    """The longest run of consecutive at-rest samples. A walker may also stop briefly for the ego on the crossing
    (SUMO's pedestrians treat a vehicle on the crossing as an obstacle) or behind another pedestrian."""
    runs, run = [], []
    for sample in stopped:
        if run and sample[0] - run[-1][0] > 1.5 * STEP_S:
            runs.append(run)
            run = []
        run.append(sample)
    runs.append(run)
    return max(runs, key=len)


def _steppers(measured):
    return [(m, tr) for m in measured for tr in m.tracks.values() if tr.behaviour in ("cross", "stand")]


def test_most_emerging_pedestrians_step_on_while_the_nominal_ego_is_0_to_6_s_from_the_crosswalk(measured):
    steppers = _steppers(measured)
    assert len(steppers) >= 20
    assert all(tr.step_on_s is not None for _, tr in steppers), "every crosser and stander reaches the crosswalk"
    ego_time = np.array([m.t_reach_s - tr.step_on_s for m, tr in steppers])
    inside = np.mean((ego_time >= 0.0) & (ego_time <= 6.0))
    error = np.array([tr.step_on_s - tr.planned_s for _, tr in steppers])
    print(f"\n{len(steppers)} crossers and standers in {len(measured)} episodes: {100 * inside:.0f} % step on while "
          f"the nominal ego is 0-6 s from the crosswalk; nominal ego time from the crosswalk at step-on: median "
          f"{np.median(ego_time):.2f} s, quartiles {np.percentile(ego_time, 25):.2f} / "
          f"{np.percentile(ego_time, 75):.2f} s; actual - planned step-on: median {np.median(error):+.2f} s, "
          f"|error| <= 0.3 s for {100 * np.mean(np.abs(error) <= 0.3):.0f} %, max |error| "
          f"{np.abs(error).max():.2f} s")
    assert inside >= 0.7
    assert abs(np.median(error)) <= 0.15 and np.mean(np.abs(error) <= 0.5) >= 0.8


def test_they_come_from_behind_the_parked_vehicle_on_the_right_sidewalk(measured):
    for m in measured:
        for pid, tr in m.tracks.items():
            t0, s0, l0 = tr.s_l[0]
            assert m.scenario.parked.s_min - 0.5 <= s0 <= CW.s_min, (m.scenario.seed, pid, s0)
            assert -3.8 <= l0 <= -1.8 and "wb_approach" in tr.roads


def test_standers_stop_on_the_crosswalk_in_the_ego_lane_for_their_pause(measured):
    standers = [(m, pid, tr) for m in measured for pid, tr in m.tracks.items() if tr.behaviour == "stand"]
    assert standers
    for m, pid, tr in standers:
        w = next(w for w in m.scenario.walkers if w.id == pid)
        pause = _longest_stop(tr.stopped)
        assert len(pause) * STEP_S == pytest.approx(w.pause_s, abs=0.35), (m.scenario.seed, pid)
        assert all(CW.s_min <= s <= CW.s_max and -1.8 <= l <= 1.8 for _, s, l in pause)  # the ego lane
        assert pause[0][2] + 0.25 == pytest.approx(w.pause_l_m, abs=0.2)  # its front past the pause point


def test_kerb_waiters_stop_at_the_kerb_never_step_on_and_walk_back_along_the_sidewalk(measured):
    waiters = [(m, pid, tr) for m in measured for pid, tr in m.tracks.items() if tr.behaviour == "wait"]
    assert len(waiters) >= 3
    for m, pid, tr in waiters:
        w = next(w for w in m.scenario.walkers if w.id == pid)
        assert tr.step_on_s is None, (m.scenario.seed, pid)                      # never on the crosswalk
        assert not any(r in {c.edge for c in MAP.crosswalks} for r in tr.roads)  # never on the crossing lane
        assert max(l for _, _, l in tr.s_l) < -1.8                               # always on the sidewalk
        kerb = _longest_stop(tr.stopped)
        # It stands at the kerb just before the crosswalk (its footprint within 1.2 m of the near edge, off the
        # crosswalk) for its wait, from about when it was planned to get there.
        assert len(kerb) * STEP_S == pytest.approx(w.pause_s, abs=0.35), (m.scenario.seed, pid)
        assert all(CW.s_min - 1.2 <= s - 0.25 and s + 0.25 < CW.s_min and -3.8 <= l <= -1.8 for _, s, l in kerb)
        assert kerb[0][0] == pytest.approx(tr.planned_s, abs=0.5), (m.scenario.seed, pid)
        # Then it walks back along the right sidewalk, never entering the junction.
        t_last, s_last, _ = tr.s_l[-1]
        assert tr.roads == {"wb_approach"} and s_last < w.pause_at_s_m - 1.0


def test_about_one_episode_in_five_has_nobody_emerging(measured):
    nobody = np.mean([len(make_scenario("occluded", s).emerging) == 0 for s in range(1000)])
    assert 0.17 <= nobody <= 0.23
    assert any(not m.tracks for m in measured) and any(m.tracks for m in measured)
    counts = {len(make_scenario("occluded", s).emerging) for s in range(200)}
    assert counts == {0, 1, 2, 3}


def test_the_draws_follow_the_family_parameters():
    p = OccludedParams()
    behaviours, speeds, at_rest = [], [], []
    for seed in range(400):
        sc = make_scenario("occluded", seed)
        pk = sc.parked
        assert 4.2 <= pk.length_m <= 6.0 and 1.8 <= pk.l_max - pk.l_min <= 2.3
        assert 0.3 <= pk.l_min + 1.8 <= 0.7 and 0.5 <= CW.s_min - pk.s_max <= 8.0
        assert 15.0 <= pk.s_min - sc.ego_start_s_m <= 40.0
        at_rest.append(sc.ego_start_speed_mps == 0.0)
        assert sc.ego_start_speed_mps == 0.0 or 2.0 <= sc.ego_start_speed_mps <= 10.0
        for e in sc.emerging:
            w = next(w for w in sc.walkers if w.id == e.id)
            behaviours.append(e.behaviour)
            speeds.append(w.speed_mps)
            assert w.from_side == "right" and pk.s_min <= w.start_s_m <= CW.s_min - p.start_before_crosswalk_min_m
            assert w.crosses == (e.behaviour != "wait")
            if e.behaviour == "stand":
                assert 2.0 <= w.pause_s <= 8.0 and -1.2 <= w.pause_l_m <= 1.2
            elif e.behaviour == "wait":
                assert 2.0 <= w.pause_s <= 6.0 and w.end_s_m < w.pause_at_s_m == pytest.approx(CW.s_min - 0.7)
            else:
                assert w.pause_s == 0.0
        flows = [w for w in sc.walkers if not w.id.startswith("emerge.")]
        assert all(w.id.startswith(("ped_right.", "ped_left.")) for w in flows)
    assert np.mean(at_rest) == pytest.approx(0.3, abs=0.06)
    share = {b: behaviours.count(b) / len(behaviours) for b in ("cross", "stand", "wait")}
    assert share == pytest.approx({"cross": 0.4, "stand": 0.4, "wait": 0.2}, abs=0.06)
    assert np.mean(speeds) == pytest.approx(1.3, abs=0.05) and 0.5 <= min(speeds) and max(speeds) <= 2.5


def test_the_low_rate_flows_run_on_top():
    n_flow = [sum(not w.id.startswith("emerge.") for w in make_scenario("occluded", s).walkers) for s in range(300)]
    assert np.mean(n_flow) == pytest.approx(2 * 0.01 * 60.0, rel=0.25)  # Poisson, both sidewalks, over 60 s
    busy = make_scenario("occluded", 3, occluded_params=OccludedParams(flow_ped_rate_per_s=0.5,
                                                                       oncoming_rate_per_s=0.2))
    assert sum(w.id.startswith("ped_") for w in busy.walkers) > 20 and busy.traffic


def test_the_same_seed_gives_the_same_scenario_and_the_same_emergence_in_sumo(measured):
    assert make_scenario("occluded", 7) == make_scenario("occluded", 7)
    assert make_scenario("occluded", 7) != make_scenario("occluded", 8)
    p = OccludedParams(nobody_probability=0.0)
    assert make_scenario("occluded", 7, occluded_params=p) == make_scenario("occluded", 7, occluded_params=p)
    seed = next(m.scenario.seed for m in measured if len(m.tracks) >= 2)
    again = measure(seed)
    first = next(m for m in measured if m.scenario.seed == seed)
    assert {k: v.s_l for k, v in again.tracks.items()} == {k: v.s_l for k, v in first.tracks.items()}


def test_nominal_motion():
    assert nominal_time_to_travel_s(25.0, 0.0) == pytest.approx(5.0)        # 0 -> 10 m/s in 5 s over 25 m
    assert nominal_time_to_travel_s(35.0, 0.0) == pytest.approx(6.0)
    assert nominal_time_to_travel_s(20.0, 10.0) == pytest.approx(2.0)
    for d, v0 in ((3.0, 2.0), (40.0, 4.0), (10.0, 0.0)):
        t = nominal_time_to_travel_s(d, v0)
        assert float(nominal_ego_s_m(t, -10.0, v0)) == pytest.approx(-10.0 + d)


@pytest.mark.parametrize("kwargs, message", [
    ({"occluder_gap_m": (0.5, 40.0)}, "occluder_gap_m[1] must be in [0.5, 30]"),
    ({"occluder_length_m": (6.0, 4.2)}, "occluder_length_m[1] must be in [6, 12]"),
    ({"ego_distance_m": (15.0,)}, "ego_distance_m must be a (min, max) pair"),
    ({"ego_at_rest_probability": 1.5}, "ego_at_rest_probability must be in [0, 1]"),
    ({"nobody_probability": -0.1}, "nobody_probability must be in [0, 1]"),
    ({"n_emerging": (1, 11)}, "n_emerging[1] must be in [1, 10]"),
    ({"n_emerging": (1.5, 3)}, "n_emerging must be a pair of integers"),
    ({"cross_probability": 0.5}, "cross_probability + stand_probability + wait_probability must be 1"),
    ({"walk_speed_mean_mps": 3.0}, "walk_speed_mean_mps must be in [0.5, 2.5]"),
    ({"emerge_time_to_ego_s": (-1.0, 6.0)}, "emerge_time_to_ego_s[0] must be in [0, 30]"),
    ({"stand_front_l_m": (-1.2, 2.5)}, "stand_front_l_m[1] must be in [-1.2, 1.8]"),
    ({"wait_s": (6.0, 2.0)}, "wait_s[1] must be in [6, 600]"),
    ({"ego_speed_mps": (2.0, 12.0)}, "ego_speed_mps[1] must be in [2, 10], at most nominal_speed_mps"),
    ({"flow_ped_rate_per_s": -1.0}, "flow_ped_rate_per_s must be in [0, 2]"),
    ({"nominal_accel_mps2": float("nan")}, "nominal_accel_mps2 must be in [0.1, 10]"),
])
def test_bad_parameters_get_a_one_line_error_naming_the_field_and_range(kwargs, message):
    with pytest.raises(ScenarioError) as err:
        OccludedParams(**kwargs)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_ranges_that_do_not_fit_the_map_are_refused():
    with pytest.raises(ScenarioError, match=r"occluder_gap_m\[1\] \+ occluder_length_m\[1\] must be at most 16.5"):
        make_scenario("occluded", 0, occluded_params=OccludedParams(occluder_gap_m=(0.5, 12.0)))
    with pytest.raises(ScenarioError, match=r"\+ ego_distance_m\[1\] must be at most 54.5"):
        make_scenario("occluded", 0, occluded_params=OccludedParams(ego_distance_m=(15.0, 45.0)))
    with pytest.raises(ScenarioError, match=r"start_before_crosswalk_min_m must be at most occluder_gap_m\[0\] \+ "
                                            r"occluder_length_m\[0\] = 4.7 m"):
        make_scenario("occluded", 0, occluded_params=OccludedParams(start_before_crosswalk_min_m=5.0))
    with pytest.raises(ScenarioError, match="pause_at_s_m must be given"):
        WalkingPedestrian("w", 0.0, "right", 10.0, 30.0, 1.3, pause_s=3.0, crosses=False)
    away = WalkingPedestrian("w", 0.0, "right", 10.0, 30.0, 1.3, pause_s=3.0, crosses=False, pause_at_s_m=120.0)
    with pytest.raises(ScenarioError, match=r"pedestrian w: pause_at_s_m must be in \[-38, 98\]"):
        Scenario("x", walkers=(away,)).check_on(MAP)
    with pytest.raises(ScenarioError, match=r"wait_before_crosswalk_m must be in \[0.6, 10\]"):
        OccludedParams(wait_before_crosswalk_m=0.3)


def test_durations_default_to_the_family_default():
    assert default_duration_s("occluded") == 30.0
    assert all(default_duration_s(n) == 15.0 for n in ("empty", "hidden", "exposed", "random"))
    spec = BatchSpec("occluded", episodes=2, policies=("oracle",))
    assert spec.duration_s == 30.0 and BatchSpec("random", episodes=2, policies=("oracle",)).duration_s == 15.0
    assert BatchSpec("occluded", episodes=2, policies=("oracle",), duration_s=5.0).duration_s == 5.0
    manifest = json.loads(json.dumps(spec.manifest()))  # as batch.json holds it
    back = BatchSpec.from_manifest(manifest)  # (its RandomFlowParams keeps JSON lists: compared field by field)
    assert back.occluded == spec.occluded and back.duration_s == 30.0 and "occluded" in manifest
    assert "occluded" not in BatchSpec("random", episodes=2, policies=("oracle",)).manifest()

    from occ_cosim.cli import _duration, _loop_config, build_parser

    parser = build_parser()
    assert _loop_config(parser.parse_args(["run", "--scenario", "occluded", "--policy", "oracle", "--out", "x"])
                        ).duration_s == 30.0
    assert _loop_config(parser.parse_args(["run", "--scenario", "hidden", "--policy", "oracle", "--out", "x"])
                        ).duration_s == 15.0
    assert _duration(parser.parse_args(["drive", "--out", "x"]), None) == 15.0
    args = parser.parse_args(["batch", "--scenario", "occluded", "--episodes", "1", "--out", "x"])
    assert args.duration is None


def test_describe_shows_the_ego_start_the_parked_vehicle_and_the_emerging_schedule():
    seed = next(s for s in range(50) if len(make_scenario("occluded", s).emerging) == 3)
    sc = make_scenario("occluded", seed)
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "scenario", "occluded", "--describe", "--seed",
                           str(seed)], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["ego_start"] == {"s": round(sc.ego_start_s_m, 4), "l": 0.0, "speed_mps": round(sc.ego_start_speed_mps, 4)}
    for key in ("s_min", "s_max", "l_min", "l_max"):
        assert d["parked_vehicle"][key] == pytest.approx(getattr(sc.parked, key), abs=0.05)
    assert [e["id"] for e in d["emerging"]] == [e.id for e in sc.emerging]
    for got, e in zip(d["emerging"], sc.emerging):
        w = next(w for w in sc.walkers if w.id == e.id)
        assert got["behaviour"] == e.behaviour and got["depart_s"] == w.depart_s
        assert got["planned_step_on_s"] == e.planned_step_on_s
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "scenario", "occluded", "--describe",
                           "--ped-rate", "-1"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and "flow_ped_rate_per_s must be in [0, 2]" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_run_and_batch_accept_the_occluded_family(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "run", "--scenario", "occluded", "--seed", "4",
                           "--policy", "oracle", "--duration", "2", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["scenario"] == "occluded" and summary["duration_s"] == 2.0
    log = (tmp_path / "run" / "log.csv").read_text().splitlines()
    header, first = log[0].split(","), log[1].split(",")
    sc = make_scenario("occluded", 4)
    assert float(first[header.index("s_m")]) == pytest.approx(sc.ego_start_s_m, abs=1e-6)
    assert float(first[header.index("Ux_mps")]) == pytest.approx(sc.ego_start_speed_mps, abs=1e-6)
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "batch", "--scenario", "occluded", "--episodes",
                           "2", "--policies", "oracle", "--seed", "3", "--duration", "1", "--workers", "1", "--quiet",
                           "--out", str(tmp_path / "batch")], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    manifest = json.loads((tmp_path / "batch" / "batch.json").read_text())
    assert manifest["scenario"] == "occluded" and manifest["occluded"]["flow_ped_rate_per_s"] == 0.01
    rows = (tmp_path / "batch" / "episodes.csv").read_text().splitlines()
    assert len(rows) == 3 and all(",ok," in r for r in rows[1:])


def test_fast_walkers_draw_valid_scenarios():
    """Runners (mean 2.2 m/s, up to 3 m/s) once drew a kerb-waiter at its mark before the episode's start (seed 211:
    planned_step_on_s -0.0024, a ScenarioError for every policy); such a walker now starts farther back."""
    params = OccludedParams(walk_speed_mean_mps=2.2, walk_speed_sd_mps=0.4, walk_speed_clip_mps=(0.5, 3.0))
    plans = [e for seed in range(300) for e in make_scenario("occluded", seed=seed, occluded_params=params).emerging]
    assert plans and min(e.planned_step_on_s for e in plans) >= 0.0
    assert any(e.planned_step_on_s < 0.05 for e in plans)  # the case that failed is among them
