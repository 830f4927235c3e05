"""The closed loop in real headless libsumo: single runs, the study's outcomes, batches on processes and on a real
local Ray, resume after a kill, and bad input."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from occ_cosim.evaluation.batch import (BatchError, BatchSpec, code_fingerprint, read_rows, run_batch, run_episode,
                                      wilson)
from occ_cosim.evaluation.runner import RunDir, simulate
from occ_cosim.world.site import default_map
from occ_cosim.world.scenario import STUDY_PARKED, make_scenario

CROSSWALK = default_map().crosswalk.box

ROOT = Path(__file__).resolve().parent.parent
SUMMARY_METRICS = ["collision", "yield_violation", "min_person_distance_m", "reached_goal", "time_to_goal_s", "deadlock",
          "final_s_m", "final_l_m", "final_front_s_m", "peak_decel_mps2", "rms_jerk_mps3", "peak_abs_e_m",
          "min_parked_clearance_m", "mpc_failures", "mpc_solve_ms_median", "mpc_solve_ms_p99", "wall_s", "scenario",
          "policy", "seed"]


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "occ_cosim.cli", *map(str, args)], capture_output=True, text=True,
                          **kw)


# -- single runs ---------------------------------------------------------------------------------------------------------
def test_run_writes_a_complete_run_directory_and_the_oracle_yields_to_the_hidden_pedestrian(tmp_path):
    out = tmp_path / "run"
    proc = cli("run", "--scenario", "hidden", "--policy", "oracle", "--out", out)
    assert proc.returncode == 0, proc.stderr
    names = {p.name for p in out.iterdir()}
    assert {"log.csv", "summary.json", "overview.png", "fcd.xml", "person_fcd.xml"} <= names
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left behind
    s = json.loads((out / "summary.json").read_text())
    assert set(SUMMARY_METRICS) <= set(s)
    assert s["scenario"] == "hidden" and s["policy"] == "oracle" and s["seed"] == 0
    assert not s["collision"] and not s["yield_violation"]
    assert s["final_front_s_m"] < CROSSWALK.s_min and s["final_l_m"] > STUDY_PARKED.l_max  # round it, then stops
    assert s["min_parked_clearance_m"] >= 0.3 and s["mpc_failures"] == 0
    import pandas as pd

    log = pd.read_csv(out / "log.csv")
    assert len(log) == 1500
    assert {"t_s", "E_m", "N_m", "psi_rad", "Ux_mps", "s_m", "e_m", "delta_rad", "ax_mps2", "scale",
            "n_unobservable", "ped_detected"} <= set(log.columns)
    fcd = (out / "fcd.xml").read_text()
    assert 'id="ego"' in fcd and 'id="parked"' in fcd  # the ego is in SUMO's record, for replay


def test_a_run_directory_with_a_colon_in_its_path_gets_its_fcd(tmp_path, monkeypatch):
    # SUMO takes an output name with ':' for host:port; the run reaches such a folder through a link.
    links = tmp_path / "tmp"
    links.mkdir()
    monkeypatch.setenv("TMPDIR", str(links))
    out = tmp_path / "runs 12:30" / "run"
    proc = cli("run", "--scenario", "hidden", "--policy", "oracle", "--duration", 3, "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    fcd = (out / "fcd.xml").read_text()
    assert 'id="ego"' in fcd and fcd.rstrip().endswith("</fcd-export>")
    assert "<person " in (out / "person_fcd.xml").read_text() and (out / "collisions.xml").exists()
    assert not list(links.glob("occ-cosim-sumo-out-*"))  # the links are gone with the simulation
    monkeypatch.setenv("TMPDIR", str(tmp_path / "a:b"))
    (tmp_path / "a:b").mkdir()
    proc = cli("run", "--scenario", "hidden", "--policy", "oracle", "--duration", 3, "--out", tmp_path / "c:d" / "r")
    assert proc.returncode == 1 and len(proc.stderr.strip().splitlines()) == 1
    assert "set TMPDIR to a folder without ':'" in proc.stderr
    assert not (tmp_path / "c:d" / "r").exists() and not list((tmp_path / "a:b").glob("occ-cosim-sumo-out-*"))


def test_the_same_seed_gives_the_same_log_bit_for_bit(tmp_path):
    for k in (1, 2):
        proc = cli("run", "--scenario", "random", "--seed", 7, "--policy", "baseline", "--duration", 6,
                   "--out", tmp_path / f"r{k}")
        assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "r1" / "log.csv").read_bytes() == (tmp_path / "r2" / "log.csv").read_bytes()


def test_an_episode_ends_at_the_goal_with_the_log_a_longer_run_records_up_to_there():
    """The default ends at the first SUMO step after the goal with nobody on the crosswalk; --run-on goes on to
    the duration and stops before the road's end. Up to the goal both logs and person tracks are the same, bit
    for bit, and so are the metrics measured there."""
    from occ_cosim.sim.episode import LoopConfig

    scenario = make_scenario("occluded", seed=3)
    short, m_short = simulate(scenario, "reach")
    long, m_long = simulate(scenario, "reach", LoopConfig(duration_s=30.0, end_at_goal=False))
    n = len(short.log["t_s"])
    assert m_short["reached_goal"] and n < len(long.log["t_s"]) == 3000
    assert long.log["s_m"][n - 11] < default_map().goal_s_m <= short.log["s_m"][-1]  # within one SUMO step
    for col in short.log:
        assert np.array_equal(short.log[col], long.log[col][:n], equal_nan=True), col
    def same_rows(a, b):
        b = [r for r in b if r["k"] < n]
        return len(a) == len(b) and all(ra.keys() == rb.keys() and all(np.array_equal(ra[c], rb[c]) for c in ra)
                                        for ra, rb in zip(a, b))

    assert same_rows(short.person_tracks, long.person_tracks) and short.person_tracks
    assert same_rows(short.vehicle_tracks, long.vehicle_tracks) and short.vehicle_tracks
    assert same_rows(short.grid_frames, long.grid_frames) and len(short.grid_frames) == (n + 9) // 10
    t_end = short.log["t_s"][-1]
    assert [p["t_s"] for p in short.plans] == [p["t_s"] for p in long.plans if p["t_s"] <= t_end]
    assert short.sumo_collisions == long.sumo_collisions[:len(short.sumo_collisions)]
    for key in ("time_to_goal_s", "failed_to_yield", "collision", "min_person_distance_m", "peak_decel_mps2"):
        assert m_short[key] == m_long[key], key
    # Run on, the car stops before the road's end (it used to drive off the network's end).
    road_end = default_map().road.s_max
    assert m_long["final_front_s_m"] <= road_end and m_long["final_speed_mps"] < 0.05


def test_a_car_held_at_rest_is_stepped_at_once_with_the_step_by_step_log(monkeypatch):
    """While the car is held at rest the loop steps to the next event at once (``Episode._hold``): the study's QMDP
    waits most of the hidden scene, so most of its control steps are held. Its log, plans, tracks and metrics are
    those of the loop stepping every control step, bit for bit."""
    from occ_cosim.sim.episode import Episode

    scenario = make_scenario("hidden")
    acted = {"n": 0}
    act = Episode._act

    def counted(self):
        acted["n"] += 1
        return act(self)

    monkeypatch.setattr(Episode, "_act", counted)
    held, m_held = simulate(scenario, "qmdp")
    n_held = acted["n"]
    monkeypatch.setattr(Episode, "_hold", lambda self: None)
    acted["n"] = 0
    stepped, m_stepped = simulate(scenario, "qmdp")
    n = len(stepped.log["t_s"])
    assert acted["n"] == n and n_held < 0.5 * n  # most steps held at rest, none lost
    for col in stepped.log:
        assert np.array_equal(held.log[col], stepped.log[col], equal_nan=True), col
    assert len(held.plans) == len(stepped.plans) and all(
        a["t_s"] == b["t_s"] and np.array_equal(a["e_m"], b["e_m"]) for a, b in zip(held.plans, stepped.plans))
    assert len(held.person_tracks) == len(stepped.person_tracks) > 0 and all(
        a["k"] == b["k"] and np.array_equal(a["corners"], b["corners"])
        for a, b in zip(held.person_tracks, stepped.person_tracks))
    timing = {"wall_s", "mpc_solve_ms_median", "mpc_solve_ms_p99"}
    assert {k: v for k, v in m_held.items() if k not in timing} == {k: v for k, v in m_stepped.items()
                                                                      if k not in timing}


def test_the_studys_qmdp_is_too_conservative_within_the_studys_15_s():
    """The README's measured QMDP: hidden pedestrian, it waits about 11 s (drives off at 11.2 s) while its belief in
    a crossing decays, then drives off and is still short of the crosswalk at 15 s; exposed, it never moves."""
    res, m = simulate(make_scenario("hidden"), "qmdp")
    log = res.log
    assert not m["yield_violation"] and not m["collision"]
    t, ux, p = log["t_s"], log["Ux_mps"], log["p_crossing"]
    moving = np.flatnonzero(ux > 0.1)
    assert moving.size > 0, "the QMDP never moved in the hidden scene"
    t_start = t[moving[0]]
    assert 9.0 < t_start < 13.0, t_start  # neither immediately nor never: after its belief has decayed
    wait = t < t_start
    assert np.all(log["scale"][t < 9.0] == 0.0) and np.all(ux[wait] <= 0.1)
    assert np.ptp(log["front_s_m"][wait]) < 0.01  # held at rest over the wait
    # The belief in a crossing: the uniform 0.5 at the start, falling (nothing is detected) over the wait,
    # down to below 0.1 when it drives off (the README: 0.075).
    assert not log["ped_detected"].any()
    assert p[0] == pytest.approx(0.5, abs=1e-9)
    assert np.all(np.diff(p[wait]) <= 1e-12) and p[wait][-1] < 0.1
    # It drives off at speed but is still short of the crosswalk (beside the parked vehicle) when the run ends.
    assert STUDY_PARKED.s_min < m["final_front_s_m"] < CROSSWALK.s_min
    assert ux[-1] > 5.0
    # With the exposed pedestrian, detected from the start, its belief in a crossing rises and it never moves.
    res, m = simulate(make_scenario("exposed"), "qmdp")
    log = res.log
    assert not m["yield_violation"] and not m["collision"]
    assert log["ped_detected"][0] and log["p_crossing"][-1] > 0.9
    assert np.all(log["scale"] == 0.0) and np.all(log["Ux_mps"] <= 0.01)
    assert np.ptp(log["front_s_m"]) < 0.01


def test_run_rejects_bad_input_with_one_line_and_leaves_nothing(tmp_path):
    proc = cli("run", "--scenario", "hidden", "--policy", "psychic", "--out", tmp_path / "x")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "policy must be one of oracle, baseline, qmdp" in proc.stderr
    proc = cli("run", "--scenario", "nowhere", "--policy", "oracle", "--out", tmp_path / "x")
    assert proc.returncode == 2 and "scenario must be one of" in proc.stderr
    proc = cli("run", "--scenario", "hidden", "--policy", "baseline:colour=red", "--out", tmp_path / "x")
    assert proc.returncode == 2 and "unknown setting 'colour'" in proc.stderr
    proc = cli("run", "--scenario", "hidden", "--policy", "oracle", "--overview-at", 50, "--out", tmp_path / "x")
    assert proc.returncode == 2 and "--overview-at) must be in [0, 15] s" in proc.stderr
    assert not list(tmp_path.iterdir())


def test_a_run_that_fails_midway_leaves_no_run_directory(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError):
        with RunDir(out) as stage:
            (stage / "log.csv").write_text("half")
            raise RuntimeError("killed")
    assert not out.exists() and not list(tmp_path.iterdir())


# -- batches -------------------------------------------------------------------------------------------------------------
BATCH = ["--episodes", 20, "--policies", "oracle,baseline,qmdp", "--seed", 11, "--duration", 5, "--quiet"]


@pytest.fixture(scope="module")
def batch_one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("b1") / "batch"
    proc = cli("batch", *BATCH, "--workers", 1, "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out


def test_a_batch_writes_one_row_per_episode_and_policy_and_the_tables(batch_one_worker):
    rows = read_rows(batch_one_worker / "episodes.csv")
    assert len(rows) == 60
    assert [(int(r["episode"]), r["policy"]) for r in rows] == \
        [(i, p) for i in range(20) for p in ("oracle", "baseline", "qmdp")]
    assert all(r["status"] == "ok" for r in rows)
    assert len({r["seed"] for r in rows}) == 20  # one scenario per episode, shared by the policies
    with open(batch_one_worker / "summary.csv") as fh:
        table = list(csv.DictReader(fh))
    assert [t["policy"] for t in table] == ["oracle", "baseline", "qmdp"]
    for t in table:
        k = sum(r["collision"] == "True" for r in rows if r["policy"] == t["policy"])
        lo, hi = wilson(k, 20)
        assert float(t["collision_lo95"]) == pytest.approx(lo) and float(t["collision_hi95"]) == pytest.approx(hi)
    assert "| oracle | 20 | 0 |" in (batch_one_worker / "summary.md").read_text()


def test_wilson_intervals_match_the_closed_form():
    z = 1.959963984540054
    for k, n in ((0, 20), (3, 20), (20, 20), (7, 50)):
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        assert wilson(k, n) == pytest.approx((centre - half, centre + half), abs=1e-9)


def test_a_batch_draws_its_summary_figure(batch_one_worker):
    from PIL import Image

    with Image.open(batch_one_worker / "summary.png") as im:
        assert im.size[0] > 600 and im.size[1] > 600


def test_two_workers_give_the_same_episodes_file(batch_one_worker, tmp_path):
    proc = cli("batch", *BATCH, "--workers", 2, "--out", tmp_path / "b2")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "b2" / "episodes.csv").read_bytes() == (batch_one_worker / "episodes.csv").read_bytes()
    # occ-cosim report: the two batches in one table (paired rows alike) and one figure
    proc = cli("report", batch_one_worker, tmp_path / "b2", "--out", tmp_path / "rep")
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("| ") and "| oracle |" in ln]
    assert len(lines) == 2 and lines[0].split("|")[5:] == lines[1].split("|")[5:]  # same episodes, same rates
    assert (tmp_path / "rep" / "report.md").read_text() == proc.stdout
    assert (tmp_path / "rep" / "report.png").stat().st_size > 10_000
    proc = cli("report", tmp_path / "nothing", "--out", tmp_path / "rep2")
    assert proc.returncode == 2 and "is not a batch directory" in proc.stderr and not (tmp_path / "rep2").exists()


def test_the_ray_executor_gives_the_same_episodes_file(batch_one_worker, tmp_path):
    pytest.importorskip("ray")
    proc = cli("batch", *BATCH, "--workers", 2, "--executor", "ray", "--out", tmp_path / "br")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "br" / "episodes.csv").read_bytes() == (batch_one_worker / "episodes.csv").read_bytes()


def test_a_batch_killed_midway_resumes_without_losing_or_repeating_an_episode(batch_one_worker, tmp_path):
    out = tmp_path / "bk"
    cmd = [sys.executable, "-m", "occ_cosim.cli", "batch", *map(str, BATCH), "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            rows = read_rows(out / "episodes.csv") if (out / "episodes.csv").exists() else []
            if len(rows) >= 15:
                break
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    n_before = len(read_rows(out / "episodes.csv"))
    assert 15 <= n_before < 60
    with open(out / "episodes.csv", "a") as fh:  # a torn line, as a kill during a write leaves it
        fh.write("99,oracle,random,1")
    resumed = cli("batch", *BATCH, "--workers", 2, "--out", out, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads(resumed.stdout.strip().splitlines()[-1])["episodes_run"] == 60 - n_before
    assert (out / "episodes.csv").read_bytes() == (batch_one_worker / "episodes.csv").read_bytes()


def test_a_failed_episode_is_recorded_with_its_error_not_raised():
    manifest = BatchSpec(episodes=1, policies=("oracle",)).manifest()
    manifest["flow"]["ped_rate_per_s"] = -1.0  # invalid: make_scenario refuses it inside the worker
    row, _ = run_episode(manifest, 0, "oracle")
    assert row["status"] == "failed" and "ped_rate_per_s" in row["error"]


def test_batch_rejects_bad_input_and_leaves_existing_results_untouched(batch_one_worker, tmp_path):
    proc = cli("batch", "--episodes", 3, "--policies", "oracle,psychic", "--out", tmp_path / "x")
    assert proc.returncode == 2 and "policies: policy must be one of" in proc.stderr
    proc = cli("batch", "--episodes", 0, "--out", tmp_path / "x")
    assert proc.returncode == 2 and "episodes must be an integer in [1, 10000000]" in proc.stderr
    assert not (tmp_path / "x").exists()
    before = {p.name: p.read_bytes() for p in batch_one_worker.iterdir()}
    other = [a if a != 11 else 12 for a in BATCH]  # another seed: another batch
    proc = cli("batch", *other, "--out", batch_one_worker, "--resume")
    assert proc.returncode == 2 and "holds another batch's rows (it differs in seed)" in proc.stderr
    proc = cli("batch", *BATCH, "--out", batch_one_worker)
    assert proc.returncode == 2 and "already holds a batch" in proc.stderr
    assert {p.name: p.read_bytes() for p in batch_one_worker.iterdir()} == before
    # Begun by other code (batch.json records a fingerprint of it): resuming would mix two versions' rows.
    assert json.loads(before["batch.json"])["code"] == code_fingerprint()
    older = tmp_path / "older"
    older.mkdir()
    for name, data in before.items():
        (older / name).write_bytes(data)
    manifest = json.loads(before["batch.json"])
    (older / "batch.json").write_text(json.dumps({**manifest, "code": "0123456789ab"}))
    proc = cli("batch", *BATCH, "--out", older, "--resume")
    assert proc.returncode == 2 and "was begun by other code (code 0123456789ab" in proc.stderr
    with pytest.raises(BatchError, match=r"workers must be an integer in \[1, 4096\]"):
        run_batch(BatchSpec(episodes=1), tmp_path / "y", workers=0)
    with pytest.raises(BatchError, match="executor must be one of local, ray"):
        run_batch(BatchSpec(episodes=1), tmp_path / "y", executor="slurm")


def test_reproduce_study_writes_the_six_runs_and_the_comparison(tmp_path):
    out = tmp_path / "study"
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "reproduce_study.py"), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    results = json.loads((out / "results.json").read_text())
    assert len(results) == 20 and (out / "results.md").exists() and (out / "speeds.png").exists()
    same = {(r["scenario"], r["policy"]): r["same_outcome"] for r in results}
    for scenario in ("hidden", "exposed"):
        assert same[(scenario, "oracle")] and same[(scenario, "baseline (calibrated range, the default)")]
        assert not same[(scenario, "baseline (study's range, 1800)")]  # the README says why
    assert same[("hidden", "QMDP (study)")]
    reach = "reach (ours: safe to the end of what it sees)"
    assert same[("hidden", reach)] and same[("exposed", reach)] and same[("empty", reach)]
    for label in ("pomdp (ours: the study's next step, learned and position-aware; QMDP)",
                  "pomdp (the same, solved with the fast informed bound)"):
        assert same[("hidden", label)] and same[("empty", label)]
    from occ_cosim.world.site import default_map

    near_edge_m = default_map().crosswalk.near_s_m
    # The exposed pedestrian: neither solver enters the crosswalk (QMDP is still rolling at its stop line, 1.0 m
    # short of it, when the 15 s end, so the table does not call it a stop).
    for r in results:
        if r["scenario"] == "exposed" and r["policy"].startswith("pomdp"):
            m = json.loads((out / r["run"] / "summary.json").read_text())
            assert not m["yield_violation"] and not m["collision"] and m["final_front_s_m"] < near_edge_m
    for r in results:
        assert (out / r["run"] / "summary.json").exists() and (out / r["run"] / "overview.png").exists()


@pytest.mark.slow
def test_study_the_oracle_reaches_the_goal_in_random_flows(tmp_path):
    """A slow study (pytest -m slow): 100 random-flow episodes; the oracle reaches the goal in at least 95 %,
    never deadlocks and collides in at most 2."""
    spec = BatchSpec(episodes=100, policies=("oracle",), seed=1000)
    run_batch(spec, tmp_path / "b", progress=False)
    rows = read_rows(tmp_path / "b" / "episodes.csv")
    assert len(rows) == 100 and all(r["status"] == "ok" for r in rows)
    assert sum(r["reached_goal"] == "True" for r in rows) >= 95
    assert not any(r["deadlock"] == "True" for r in rows)
    assert sum(r["collision"] == "True" for r in rows) <= 2


@pytest.mark.parametrize("executor", ["local", "ray"])
def test_a_worker_that_dies_fails_its_episode_only(tmp_path, executor):
    """A crash in native code kills the worker process (injected here through CRASH_ENV): that episode is recorded
    as failed and every other episode runs as it would have."""
    if executor == "ray":
        pytest.importorskip("ray")
    from occ_cosim.evaluation.batch import CRASH_ENV

    args = ["--episodes", 6, "--policies", "oracle", "--seed", 5, "--duration", 3, "--quiet", "--workers", 2,
            "--executor", executor]
    ok = cli("batch", *args, "--out", tmp_path / "ok")
    assert ok.returncode == 0, ok.stderr
    crashed = cli("batch", *args, "--out", tmp_path / "crash", env={**os.environ, CRASH_ENV: "2"})
    assert crashed.returncode == 0, crashed.stderr
    good = {r["episode"]: r for r in read_rows(tmp_path / "ok" / "episodes.csv")}
    rows = {r["episode"]: r for r in read_rows(tmp_path / "crash" / "episodes.csv")}
    assert sorted(rows) == sorted(good) and len(rows) == 6
    assert rows["2"]["status"] == "failed" and rows["2"]["error"]
    assert all(rows[k] == good[k] for k in rows if k != "2")
    assert "| oracle | 5 | 1 |" in (tmp_path / "crash" / "summary.md").read_text()


def test_a_new_policy_is_one_small_class(monkeypatch):
    from policies import registry
    from policies.base import SpeedPolicy

    class HalfSpeed(SpeedPolicy):
        name = "half"

        def scale(self, obs):
            return 0.5

    monkeypatch.setitem(registry.REGISTERED, "half", HalfSpeed)
    res, m = simulate(make_scenario("empty"), "half")
    assert m["policy"] == "half" and np.all(res.log["scale"] == 0.5)
    assert res.log["Ux_mps"].max() < 5.05 and m["final_s_m"] > 40.0


def test_footprint_distances_match_hand_computations():
    from occ_cosim.core.geometry import box_corners, box_distance_to_polygons

    # A 4 x 2 box heading North at the origin; 2 x 2 boxes: 1 m to its East side, overlapping, corner to corner.
    others = box_corners([4.0, 1.5, 4.0], [0.0, 0.0, 5.0], 0.0, 2.0, 2.0)
    d = box_distance_to_polygons(0.0, 0.0, 0.0, 4.0, 2.0, others)
    assert d == pytest.approx([2.0, 0.0, np.hypot(2.0, 2.0)])


def test_a_batch_records_whether_its_episodes_run_on_past_the_goal(tmp_path):
    spec = BatchSpec("random", 2, ("oracle",), seed=5, run_on=True)
    assert spec.manifest()["run_on"] is True and not spec.loop_config().end_at_goal
    assert BatchSpec.from_manifest(json.loads(json.dumps(spec.manifest()))).run_on
    assert BatchSpec("random", 2, ("oracle",), seed=5).loop_config().end_at_goal
    run_batch(BatchSpec("random", 1, ("oracle",), seed=5, duration_s=20.0), tmp_path / "b", workers=1,
              progress=False)
    proc = cli("batch", "--episodes", 1, "--policies", "oracle", "--seed", 5, "--duration", 20, "--run-on",
               "--quiet", "--resume", "--out", tmp_path / "b")
    assert proc.returncode == 2 and "it differs in run_on" in proc.stderr  # not mixed with ended episodes


def test_the_log_file_is_what_pandas_writes_for_the_log():
    """log.csv is written without pandas (its import is a fifth of a run's start); the bytes are pandas' own for
    the same log: 9 significant digits, NaN as an empty field, the columns in the log's order."""
    import io

    import pandas as pd

    from occ_cosim.evaluation.runner import log_csv
    from occ_cosim.sim.episode import LoopConfig

    res, _ = simulate(make_scenario("random", seed=3), "qmdp", LoopConfig(duration_s=4.0))
    log = dict(res.log)
    log["E_m"] = log["E_m"].copy()
    log["E_m"][:3] = [np.inf, -0.0, 1e-300]  # the odd values too
    buf = io.StringIO()
    pd.DataFrame(log).to_csv(buf, index=False, float_format="%.9g")
    assert np.isnan(log["ped_on_crosswalk"]).sum() == 0 and np.isnan(log["blocked_s_m"]).any()
    assert log_csv(log) == buf.getvalue()
