"""``occ-cosim bench``: speed measurements written as a JSON report (goals are checked here, never in tests)."""

from __future__ import annotations

import json
import os
import platform
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from occ_cosim.core.atomic import write_text


def _stats_ms(samples_s) -> dict:
    a = np.asarray(samples_s) * 1e3
    return {"median": round(float(np.median(a)), 4), "p99": round(float(np.percentile(a, 99)), 4),
            "n": int(a.size)}


def bench_qmdp(site) -> dict:
    from policies.belief import DiscreteBeliefFilter
    from policies.pomdp import CrosswalkPomdp
    from policies.qmdp import solve_qmdp

    solve_s, vi_s = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        model = CrosswalkPomdp()
        sol = solve_qmdp(model.T, model.R, model.params.gamma, model.terminal)
        solve_s.append(time.perf_counter() - t0)
        vi_s.append(sol.solve_s)
    filt = DiscreteBeliefFilter(model.T, model.O)
    rng = np.random.default_rng(0)
    b = filt.initial()
    upd, act = [], []
    for k in range(2000):
        a, o = int(rng.integers(model.n_actions)), int(rng.integers(model.n_obs))
        t0 = time.perf_counter()
        b = filt.update(b, a, o)
        t1 = time.perf_counter()
        int(np.argmax(sol.alpha @ b))
        t2 = time.perf_counter()
        upd.append(t1 - t0)
        act.append(t2 - t1)
    return {
        "qmdp_solve_s": round(float(np.median(solve_s)), 4),
        "qmdp_value_iteration_s": round(float(np.median(vi_s)), 4),
        "qmdp_iterations": sol.iterations,
        "belief_update_ms": _stats_ms(upd),
        "policy_action_ms": _stats_ms(act),
        "goals": {"qmdp_solve_s": "< 0.5", "belief_update_ms.median": "< 0.2", "policy_action_ms.median": "< 0.05"},
    }


def _study_footprints(roadmap, parked, persons):
    from occ_cosim.world.footprints import KIND_PERSON, KIND_VEHICLE, Footprints

    s = [parked.center[0]] + [p[0] for p in persons]
    l = [parked.center[1]] + [p[1] for p in persons]
    n = len(persons)
    return Footprints.from_path(roadmap, ["parked"] + [f"p{k}" for k in range(n)], [KIND_VEHICLE] + [KIND_PERSON] * n,
                                s, l, [parked.length_m] + [1.0] * n, [parked.width_m] + [1.0] * n)


def _random_footprints(roadmap, rng, n):
    from occ_cosim.world.footprints import KIND_PERSON, KIND_VEHICLE, Footprints

    person = rng.random(n) < 0.5
    return Footprints.from_path(roadmap, [f"o{k}" for k in range(n)], np.where(person, KIND_PERSON, KIND_VEHICLE),
                                rng.uniform(3.0, 70.0, n), rng.uniform(-7.0, 7.0, n),
                                np.where(person, 0.5, rng.uniform(3.5, 6.0, n)),
                                np.where(person, 0.5, rng.uniform(1.7, 2.3, n)), rng.uniform(-0.3, 0.3, n))


def bench_grid(site) -> dict:
    """Per-grid time (tiles, counts and detection) along the study's drive and for crowded scenes."""
    from occ_cosim.perception.occupancy import OcclusionGrid
    from occ_cosim.world.scenario import study_scene
    from occ_cosim.world.sumo_world import start_pose

    roadmap = site.map
    frame, scene = roadmap.frame, study_scene(roadmap)
    grid = OcclusionGrid(site.grid, roadmap)
    poses = [start_pose(frame, s, 0.0 if s < 8 else 2.6) for s in np.linspace(0.0, 20.0, 41)]

    def timed(footprints_list, repeats):
        samples = []
        for _ in range(repeats):
            for pose, fp in zip(poses, footprints_list):
                t0 = time.perf_counter()
                grid.compute(pose.e_m, pose.n_m, pose.psi_rad, fp)
                samples.append(time.perf_counter() - t0)
        return _stats_ms(samples)

    study = _study_footprints(roadmap, scene.parked, [scene.hidden_sl, scene.exposed_sl])
    rng = np.random.default_rng(0)
    report = {"grid_ms": {"study_scene": timed([study] * len(poses), 25)}}
    for n in (10, 50):
        report["grid_ms"][f"occluders_{n}"] = timed([_random_footprints(roadmap, rng, n) for _ in poses], 10)
    report["goals"] = {"grid_ms.study_scene.median": "< 0.15", "grid_ms.occluders_50.median": "< 1",
                       "growth": "at most linear in the occluders"}
    return report


def bench_mpc(site) -> dict:
    """The lateral MPC at the X1's 100 Hz on a realistic drive: from rest round the study's parked vehicle at the
    full desired speed and on along the road (15 s, 1500 steps). Timed per control step: the QP's data plus its
    solve, with the default solver (DAQP on the condensed QP) and with OSQP on the sparse one."""
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.evaluation.runner import drive
    from occ_cosim.vehicle.mpc import MpcParams
    from occ_cosim.vehicle.plant import Vehicle

    config = LoopConfig(mpc_period_s=0.01)
    res, summary = drive(1.0, False, config, site=site)
    res_stop, summary_stop = drive(1.0, True, config, site=site)
    res_osqp, summary_osqp = drive(1.0, False, config, site=site, mpc=MpcParams(solver="osqp"))
    veh = Vehicle(frame=site.map.frame)
    veh.reset(ux_mps=8.0)
    samples = []
    for k in range(3000):
        t0 = time.perf_counter()
        veh.step(0.02 * np.sin(0.01 * k), 0.5, 0.01)
        samples.append(time.perf_counter() - t0)
    return {
        "mpc_step_ms": _stats_ms(res.mpc_solve_ms / 1e3),
        "mpc_step_ms_stop_at_crosswalk": _stats_ms(res_stop.mpc_solve_ms / 1e3),
        "mpc_step_ms_osqp": _stats_ms(res_osqp.mpc_solve_ms / 1e3),
        "mpc_failures": summary["mpc_failures"] + summary_stop["mpc_failures"],
        "mpc_failures_osqp": summary_osqp["mpc_failures"],
        "vehicle_step_us": {k: (round(v * 1e3, 2) if k != "n" else v) for k, v in _stats_ms(samples).items()},
        "drive_wall_s_100hz_mpc": round(summary["wall_s"], 3),
        "goals": {"mpc_step_ms.median": "< 0.2", "mpc_step_ms.p99": "< 1"},
    }


def bench_episode(site) -> dict:
    """A 15 s hidden-pedestrian QMDP run in SUMO, where its time goes, and bare libsumo stepping of the scene."""
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.world.scenario import make_scenario
    from occ_cosim.world.sumo_world import SumoWorld, start_pose

    scenario = make_scenario("hidden", roadmap=site.map)
    simulate(scenario, "qmdp", LoopConfig(duration_s=2.0), site=site)  # warm: imports, the solved QMDP file
    walls, loops, stages = [], [], []
    for _ in range(9):
        t0 = time.perf_counter()
        res, _ = simulate(scenario, "qmdp", LoopConfig(), site=site)
        walls.append(time.perf_counter() - t0)
        loops.append(res.wall_s)
        stages.append(res.timing_s)
    k = int(np.argsort(walls)[len(walls) // 2])
    oracle_walls = []  # an episode that drives all the time (round the parked vehicle, then the stop)
    for _ in range(7):
        t0 = time.perf_counter()
        simulate(scenario, "oracle", LoopConfig(), site=site)
        oracle_walls.append(time.perf_counter() - t0)
    pose = start_pose(site.map.frame)
    steps = []
    with SumoWorld(scenario, pose, roadmap=site.map) as world:
        for _ in range(1500):
            t0 = time.perf_counter()
            world.step(pose)
            steps.append(time.perf_counter() - t0)
    wall = float(np.median(walls))
    return {
        "episode_wall_s": round(wall, 4),
        "episode_wall_s_range": [round(min(walls), 4), round(max(walls), 4)],
        "episode_loop_s": round(float(np.median(loops)), 4),
        "realtime_factor": round(15.0 / wall, 1),
        "episode_wall_s_hidden_oracle": round(float(np.median(oracle_walls)), 4),
        "episode_wall_s_hidden_oracle_range": [round(min(oracle_walls), 4), round(max(oracle_walls), 4)],
        "episode_profile_s": {name: round(v, 4) for name, v in stages[k].items()},
        "episode_profile_note": "one episode, median of 9: SUMO steps (with reading footprints back), perception "
                                "(grid and detection), policy, lateral MPC (update and solve), vehicle; rest is "
                                "the loop (speed control, logging); episode_wall_s adds SUMO start and close",
        "sumo_step_ms": _stats_ms(steps),
        "goals": {"episode_wall_s": "< 0.08", "episode_wall_s_hidden_oracle": "< 0.12"},
    }


def bench_batch(site, n_episodes: int = 240) -> dict:
    """Throughput of the batch's local process pool with 1 and 2 workers, each timed twice in the order 1, 2, 2, 1
    (a second batch runs a few per cent faster than the first) and summed: over the whole batch (pool start
    included), and steady (after each worker's first episode, so process start and imports are left out). The
    process's forkserver is started first, untimed: it starts once per batch, and the first pool would pay it
    alone. Episodes end at the goal (about 0.05 s each here), so a batch of a few dozen would measure the pool's
    start and its last episode more than its throughput."""
    from occ_cosim.evaluation.batch import BatchSpec, pool_results
    from policies.study_qmdp import load_or_solve

    load_or_solve()
    spec = BatchSpec("random", n_episodes, ("qmdp",), seed=100, duration_s=15.0, **site.record())
    warm = BatchSpec("random", 1, ("qmdp",), seed=99, duration_s=15.0, **site.record())
    for _ in pool_results(warm.manifest(), warm.tasks(), 1):
        pass
    whole_s, steady_s, first = {1: 0.0, 2: 0.0}, {1: 0.0, 2: 0.0}, {1: [], 2: []}
    for workers in (1, 2, 2, 1):
        t0 = time.perf_counter()
        arrivals = []
        for row, _ in pool_results(spec.manifest(), spec.tasks(), workers):
            if row["status"] != "ok":  # a failed episode is no throughput
                raise RuntimeError(f"bench batch: episode {row['episode']} failed: {row['error']}")
            arrivals.append(time.perf_counter() - t0)
        whole_s[workers] += arrivals[-1]
        steady_s[workers] += arrivals[-1] - arrivals[workers - 1]
        first[workers].append(arrivals[0])
    whole = {w: 2 * n_episodes / whole_s[w] for w in whole_s}
    steady = {w: 2 * (n_episodes - w) / steady_s[w] for w in steady_s}
    return {
        "batch_episodes_per_s": {"1_worker": round(whole[1], 3), "2_workers": round(whole[2], 3)},
        "batch_episodes_per_s_steady": {"1_worker": round(steady[1], 3), "2_workers": round(steady[2], 3)},
        "speedup_2_workers": round(whole[2] / whole[1], 3),
        "speedup_2_workers_steady": round(steady[2] / steady[1], 3),
        # A worker's first episode: the pool's process start, imports, compiled kernels from their cache, SUMO start.
        "first_episode_s": {"1_worker": [round(x, 3) for x in first[1]], "2_workers": [round(x, 3) for x in first[2]]},
        "episodes": n_episodes,
        "goals": {"speedup_2_workers": ">= 1.9", "speedup_2_workers_steady": ">= 1.9"},
    }


def bench_pomdp(site) -> dict:
    """The learned crossing POMDP (policies.crossing_pomdp): building it and each offline solver, medians of 3."""
    from policies.crossing_pomdp import CrossingPomdp
    from policies.learned import load_observation, solve

    observation = load_observation()
    build_s, times = [], {"qmdp": [], "fib": []}
    iterations = {}
    for _ in range(3):
        t0 = time.perf_counter()
        model = CrossingPomdp(observation)
        model.T, model.R, model.O  # noqa: B018  (built lazily: build them now)
        build_s.append(time.perf_counter() - t0)
        for solver in times:
            t0 = time.perf_counter()
            sol = solve(model, solver)
            times[solver].append(time.perf_counter() - t0)
            iterations[solver] = sol.iterations
    return {"states": model.n_states, "build_s": round(float(np.median(build_s)), 4),
            **{f"{k}_solve_s": round(float(np.median(v)), 4) for k, v in times.items()},
            **{f"{k}_iterations": v for k, v in iterations.items()},
            "goals": {"qmdp_solve_s": "< 0.5", "fib_solve_s": "< 0.5"}}


def _timed_process(cmd: list[str], env: dict | None = None) -> tuple[float, str]:
    """A whole process's wall time (start to exit) and its standard error."""
    import subprocess

    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"bench startup: {' '.join(cmd[:4])} ... failed: {proc.stderr.strip()[-300:]}")
    return wall, proc.stderr


def _imports_by_package_ms(importtime_log: str) -> dict[str, float]:
    """``python -X importtime``'s self times summed by top-level package, largest first (the first eight)."""
    totals: dict[str, float] = {}
    for line in importtime_log.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        fields = [f.strip() for f in line[len("import time:"):].split("|")]
        if not fields[0].isdigit():
            continue  # the header
        top = fields[2].split(".")[0]
        totals[top] = totals.get(top, 0.0) + int(fields[0]) / 1000.0
    return {k: round(v, 1) for k, v in sorted(totals.items(), key=lambda kv: -kv[1])[:8]}


def _bytecode_current(source: Path) -> bool:
    """Whether ``source`` has a bytecode cache that Python will use: this interpreter's magic number and, for a
    timestamp cache, the source's modification time and size as they are now (PEP 552's header)."""
    import importlib.util

    try:
        head = Path(importlib.util.cache_from_source(str(source))).read_bytes()[:16]
    except OSError:
        return False
    if len(head) < 16 or head[:4] != importlib.util.MAGIC_NUMBER:
        return False
    if int.from_bytes(head[4:8], "little") & 1:
        return True  # a hash-based cache: checked against the source's hash when imported, if at all
    st = source.stat()
    return (int.from_bytes(head[8:12], "little") == int(st.st_mtime) & 0xFFFFFFFF
            and int.from_bytes(head[12:16], "little") == st.st_size & 0xFFFFFFFF)


def project_bytecode_cached(roots: list[Path] | None = None) -> float:
    """The share of the modules under ``roots`` (default: this project's packages, ``occ_cosim`` and ``policies``)
    with a current bytecode cache on disk. Where ``PYTHONDONTWRITEBYTECODE`` is set, an editable checkout's never
    is written, and every process compiles the modules again (docs/design.md, "How fast")."""
    if roots is None:
        import policies

        roots = [Path(__file__).resolve().parents[1], Path(policies.__file__).resolve().parent]
    sources = [p for root in roots for p in Path(root).rglob("*.py")]
    cached = sum(_bytecode_current(p) for p in sources)
    return round(cached / len(sources), 3) if sources else 1.0


def bench_startup(site, repeats: int = 3) -> dict:
    """Whole processes timed from outside: ``occ-cosim run`` of the hidden scene with QMDP (imports, compiled kernels
    from their cache, SUMO start, the 15 s episode, the figure, the files) against a bare libsumo process stepping
    the same network for 15 s; medians of ``repeats`` with their ranges, and where a run's imports go."""
    import sys
    import tempfile

    from occ_cosim.world.network import VTYPES_FILE, sumo_binary

    bare = [sys.executable, "-c", "import libsumo; libsumo.start([%r, '-n', %r, '-a', %r, '--no-step-log', 'true', "
            "'--step-length', '0.1']); [libsumo.simulationStep() for _ in range(150)]; libsumo.close()"
            % (sumo_binary("sumo"), str(site.net_file), str(VTYPES_FILE))]
    runs, bares, imports = [], [], {}
    with tempfile.TemporaryDirectory() as tmp:
        route = ["--route", site.route_spec] if site.route_spec else []
        for k in range(repeats + 1):  # the first run warms the compiled kernels' cache and the solved-model cache
            cmd = [sys.executable, "-X", "importtime", "-m", "occ_cosim.cli", "run", "--scenario", "hidden",
                   "--policy", "qmdp", "--quiet", "--site", site.ref, *route, "--out", f"{tmp}/run{k}"]
            wall, err = _timed_process(cmd)
            if k:
                runs.append(wall)
                imports = _imports_by_package_ms(err)
            bares.append(_timed_process(bare)[0])
    run_s, bare_s = float(np.median(runs)), float(np.median(bares[1:]))
    return {
        "run_process_s": round(run_s, 3), "run_process_s_range": [round(min(runs), 3), round(max(runs), 3)],
        "bare_libsumo_process_s": round(bare_s, 3),
        "bare_libsumo_process_s_range": [round(min(bares[1:]), 3), round(max(bares[1:]), 3)],
        "run_over_bare": round(run_s / bare_s, 2),
        "run_imports_ms_by_package": imports,
        "project_bytecode_cached": project_bytecode_cached(),
        "PYTHONDONTWRITEBYTECODE": bool(os.environ.get("PYTHONDONTWRITEBYTECODE")),
        "note": "imports are timed with python -X importtime in the same runs (their own overhead included); "
                "where the project's bytecode is not cached, each run compiles it (about 0.15 s here)",
        "goals": {"run_over_bare": "<= 3"},
    }


def speed_reference_ms(repeats: int = 15) -> float:
    """A fixed workload of this project's kind (Python arithmetic with a small numpy call every tenth step), the
    median of ``repeats`` runs in ms: the machine's speed at the time. This machine's speed drifts by up to 2x within
    a day, so reports from different times compare after dividing each figure by the reference measured with it."""
    vec = np.arange(8.0)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        acc = 0.0
        for k in range(20000):
            acc += (k + 1.0) ** 0.5 * 0.5
            if k % 10 == 0:
                acc += float(np.dot(vec, vec))
        samples.append(time.perf_counter() - t0)
    return round(float(np.median(samples)) * 1e3, 3)


SECTIONS = {"qmdp": bench_qmdp, "pomdp": bench_pomdp, "grid": bench_grid, "mpc": bench_mpc,
            "episode": bench_episode, "batch": bench_batch, "startup": bench_startup}


def run(out: Path, only: list[str] | None = None, progress: bool = False, site=None) -> dict:
    """The sections named in ``only`` (default all) on ``site`` (default: the default site), as a JSON report."""
    from occ_cosim.world.site import default_site

    site = site or default_site()
    names = only or list(SECTIONS)
    report = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                          "processor": platform.processor() or platform.machine()}}
    all_cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    from tqdm import tqdm

    @contextmanager
    def on_one_core(pin: bool):
        # Single-process measures run pinned to one core ("on one core", and no migration between cores, which
        # here adds up to 30 % of noise); the batch section uses them all.
        if pin:
            os.sched_setaffinity(0, {max(all_cpus)})
        try:
            yield
        finally:
            if pin:
                os.sched_setaffinity(0, all_cpus)

    with on_one_core(all_cpus is not None):
        report["machine"]["speed_reference_ms_before"] = speed_reference_ms()
    for name in tqdm(names, unit="section", desc="bench", disable=not progress):
        pinned = all_cpus is not None and name != "batch"
        t0 = time.perf_counter()
        with on_one_core(pinned):
            report[name] = SECTIONS[name](site)
        report[name]["section_wall_s"] = round(time.perf_counter() - t0, 3)
        report[name]["pinned_to_one_core"] = pinned
    with on_one_core(all_cpus is not None):
        report["machine"]["speed_reference_ms_after"] = speed_reference_ms()
    report["machine"]["speed_reference_note"] = ("a fixed Python and numpy workload (bench.speed_reference_ms), "
                                                 "before and after the sections: the machine's speed then; divide "
                                                 "by it to compare reports from different times")
    write_text(out, json.dumps(report, indent=2) + "\n")
    return report
