"""Batch evaluation over seeded scenarios (docs/metrics.md): episodes x policies on local processes or Ray
tasks, rows appended as episodes finish, resumable, with Wilson 95 % intervals per policy.

Episode ``i`` of a batch with seed ``S`` runs the scenario drawn with seed ``S + i``, the same for every policy
(paired comparison). libsumo holds one simulation per process, so parallel episodes run in processes: a local
process pool (the default, all cores) or Ray tasks on a cluster (``executor="ray"``), each task one episode.

Files in the output directory:
- ``batch.json``: what the batch is (scenario, episodes, policies, seed, loop and flow settings) and the code that
  began it (``code_fingerprint``); a directory holding another batch's rows, or rows of other code, is refused.
- ``episodes.csv``: one row per (episode, policy). Appended, flushed and synced as each episode finishes, so a killed
  batch loses at most the episodes in flight; ``resume`` skips the rows present (a torn last line is dropped). A
  batch stopped by SIGINT or SIGTERM ends its workers, says how many rows it wrote and exits with 130 or 143;
  its workers end with it however it ends (``occ_cosim.evaluation.workers``, docs/metrics.md "Stopping a batch").
  When the batch completes, the file is rewritten sorted by (episode, policy), so its bytes do not depend on the
  number of workers or the executor. Failed episodes are rows with ``status = failed`` and the error.
- ``timings.csv``: wall time per episode (kept apart: it differs from run to run).
- ``summary.csv``, ``summary.md``: per scenario family and policy, the rates with Wilson 95 % intervals and means
  with spread; ``summary.png``: the rates with their intervals and the time-to-goal distributions
  (``occ_cosim.viz.batch_figures``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

from occ_cosim.core.atomic import check_can_make, write_text
from occ_cosim.core.stats import wilson
from occ_cosim.perception.faults import PerceptionFaults
from occ_cosim.sim.episode import LoopConfig
from occ_cosim.world.scenario import (SCENARIO_NAMES, OccludedParams, RandomFlowParams, default_duration_s, make_scenario,
                                      without_unset_traffic)
from occ_cosim.world.site import DEFAULT_SITE, load_site, site_ref, without_default_site
from occ_cosim.evaluation.workers import (SINGLE_THREAD_ENV, Interrupted, process_pool, signals_held, stop_on_signals,
                              take_stop_signals)

KEY_COLUMNS = ["episode", "policy", "scenario", "seed", "status", "error"]
METRIC_COLUMNS = ["collision", "avoidable_collision", "collision_speed_mps", "collision_sumo_reported",
                  "collision_vehicle", "yield_violation", "failed_to_yield", "passed_stopped_vehicle",
                  "unavoidable_conflicts", "persons_on_crosswalk", "crossed_in_front", "entered_lane_in_front",
                  "min_person_distance_m",
                  "pet_min_s", "ttc_min_s", "pass_speed_mps", "reached_goal",
                  "time_to_goal_s", "deadlock", "final_s_m", "final_l_m", "final_front_s_m", "final_speed_mps",
                  "peak_decel_mps2", "rms_jerk_mps3", "peak_abs_e_m", "min_parked_clearance_m",
                  "min_vehicle_clearance_m", "mpc_failures", "n_persons", "parked_s_min_m", "parked_length_m"]
COLUMNS = KEY_COLUMNS + METRIC_COLUMNS
RATES = ["collision", "avoidable_collision", "collision_vehicle", "yield_violation", "failed_to_yield",
         "passed_stopped_vehicle", "reached_goal", "deadlock"]
MEANS = ["time_to_goal_s", "collision_speed_mps", "min_person_distance_m", "pet_min_s", "ttc_min_s", "pass_speed_mps",
         "peak_decel_mps2", "rms_jerk_mps3", "min_parked_clearance_m", "min_vehicle_clearance_m",
         "persons_on_crosswalk", "unavoidable_conflicts"]


class BatchError(ValueError):
    """Bad input to a batch (its spec, workers, executor, output directory or Ray address), always raised before
    anything is written."""


class BatchRunError(RuntimeError):
    """A batch that failed while running (a local Ray that would not start, an episodes file written by two
    batches)."""


RAN_ON_BEFORE_THE_OPTION = True  # a batch.json without run_on was written when every episode ran to its duration


@dataclass(frozen=True)
class BatchSpec:
    scenario: str = "random"
    episodes: int = 20
    policies: tuple[str, ...] = ("oracle", "baseline", "qmdp")
    seed: int = 0
    duration_s: float | None = None  # None: the scenario family's default (15 s; occluded 30 s)
    flow: RandomFlowParams = field(default_factory=RandomFlowParams)
    occluded: OccludedParams = field(default_factory=OccludedParams)  # the occluded family's parameters
    site: str = DEFAULT_SITE       # a shipped site's name or a network or site file (occ_cosim.world.site)
    route: str | None = None       # FROM_EDGE,TO_EDGE for a network file whose route is not the default one
    run_on: bool = False           # run every episode to its duration, not only to the goal (LoopConfig.end_at_goal)
    perception: str = "none"       # perception faults, latency=S,dropout=P,noise=M (LoopConfig.perception)

    def __post_init__(self) -> None:
        from policies.registry import parse_policy_spec

        object.__setattr__(self, "site", site_ref(self.site, self.route, BatchError))

        if self.scenario not in SCENARIO_NAMES:
            raise BatchError(f"scenario must be one of {', '.join(SCENARIO_NAMES)} (got {self.scenario!r})")
        if not (isinstance(self.episodes, int) and 1 <= self.episodes <= 10_000_000):
            raise BatchError(f"episodes must be an integer in [1, 10000000] (got {self.episodes!r})")
        if not self.policies:
            raise BatchError("policies must name at least one policy")
        for p in self.policies:
            try:
                _, _, loop = parse_policy_spec(p)
                LoopConfig(**loop)
            except ValueError as exc:
                raise BatchError(f"policies: {exc}") from None
        if len(set(self.policies)) != len(self.policies):
            raise BatchError(f"policies must not repeat (got {','.join(self.policies)})")
        if not (isinstance(self.seed, int) and 0 <= self.seed <= 2 ** 31 - 1 - self.episodes):
            raise BatchError(f"seed must be an integer in [0, {2 ** 31 - 1 - self.episodes}] (got {self.seed!r})")
        if self.duration_s is None:
            object.__setattr__(self, "duration_s", default_duration_s(self.scenario))
        try:
            faults = PerceptionFaults.parse(self.perception)
            LoopConfig(duration_s=self.duration_s, perception=faults)  # validates the duration and the latency
        except ValueError as exc:
            raise BatchError(str(exc)) from None
        object.__setattr__(self, "perception", faults.spec)  # one spelling in the manifest

    def loop_config(self) -> LoopConfig:
        return LoopConfig(duration_s=self.duration_s, end_at_goal=not self.run_on,
                          perception=PerceptionFaults.parse(self.perception))

    def manifest(self) -> dict:
        d = asdict(self)
        d["policies"] = list(self.policies)
        if self.scenario != "occluded":  # only the occluded family's manifest holds its parameters
            del d["occluded"]
        if d["perception"] == "none":  # perfect perception: as the manifests written before the option
            del d["perception"]
        for family in ("flow", "occluded"):
            if family in d:
                d[family] = without_unset_traffic(d[family])
        return {"format": 1, **without_default_site(d)}

    @classmethod
    def from_manifest(cls, d: dict) -> "BatchSpec":
        d = dict(d)
        d.pop("format", None)
        return cls(scenario=d["scenario"], episodes=d["episodes"], policies=tuple(d["policies"]), seed=d["seed"],
                   duration_s=d["duration_s"], flow=RandomFlowParams(**d["flow"]),
                   occluded=OccludedParams(**d.get("occluded", {})), site=d.get("site", DEFAULT_SITE),
                   route=d.get("route"), run_on=bool(d.get("run_on", RAN_ON_BEFORE_THE_OPTION)),
                   perception=d.get("perception", "none"))

    def tasks(self) -> list[tuple[int, str]]:
        return [(i, p) for i in range(self.episodes) for p in self.policies]


# -- one episode (runs in a worker process) ----------------------------------------------------------------------------
def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


# Fault injection for the tests: episodes listed here (comma-separated) kill their worker process, as a crash in
# native code (libsumo, OSQP) would.
CRASH_ENV = "OCC_COSIM_CRASH_EPISODES"


def _row(manifest: dict, episode: int, policy: str, status: str = "", error: str = "") -> dict:
    row = {c: "" for c in COLUMNS}
    row.update(episode=str(episode), policy=policy, scenario=manifest["scenario"],
               seed=str(int(manifest["seed"]) + episode), status=status, error=error)
    return row


def run_episode(manifest: dict, episode: int, policy: str) -> tuple[dict, float]:
    """One episode as a row of strings, and its wall time. Errors become a failed row, never an exception."""
    from occ_cosim.evaluation.runner import simulate

    if str(episode) in os.environ.get(CRASH_ENV, "").split(","):
        os._exit(70)
    seed = int(manifest["seed"]) + episode
    row = _row(manifest, episode, policy)
    t0 = time.perf_counter()
    try:
        spec = BatchSpec.from_manifest(manifest)
        site = load_site(spec.site, spec.route)
        scenario = make_scenario(spec.scenario, seed=seed, flow_params=spec.flow, occluded_params=spec.occluded,
                                 roadmap=site.map)
        _, m = simulate(scenario, policy, spec.loop_config(), site=site)
        m["n_persons"] = len(scenario.persons)
        m["parked_s_min_m"] = scenario.parked.s_min if scenario.parked else None
        m["parked_length_m"] = scenario.parked.length_m if scenario.parked else None
        row.update({c: _cell(m.get(c)) for c in METRIC_COLUMNS})
        row["status"] = "ok"
    except Exception as exc:  # recorded, the batch goes on
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc}".replace("\n", " ")[:500]
    return row, time.perf_counter() - t0


# -- files ----------------------------------------------------------------------------------------------------------
def read_rows(path: Path) -> list[dict]:
    """Rows of an episodes file; a torn last line (a batch killed mid-write) is dropped from the file."""
    if not path.exists():
        return []
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        with open(path, "r+b") as fh:
            fh.truncate(cut)
        data = data[:cut]
    rows = list(csv.DictReader(io.StringIO(data.decode())))
    return [r for r in rows if r.get("status") in ("ok", "failed")]


def csv_text(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


class Appender:
    """Appends rows to a CSV file, each flushed and synced to disk before the next."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        new = not path.exists() or path.stat().st_size == 0
        if not new:
            with open(path, newline="") as fh:
                header = next(csv.reader(fh), [])
            if header != list(columns):  # written by an older version: its rows under today's columns, new ones empty
                write_text(path, csv_text(read_rows(path), list(columns)))
        self.fh = open(path, "a", newline="")
        self.w = csv.DictWriter(self.fh, fieldnames=columns, lineterminator="\n")
        if new:
            self.w.writeheader()
            self._sync()

    def _sync(self) -> None:
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def add(self, row: dict) -> None:
        self.w.writerow(row)
        self._sync()

    def close(self) -> None:
        self.fh.close()


# -- executors ------------------------------------------------------------------------------------------------------
def pool_results(manifest: dict, tasks, workers: int, fn=None, failed_row=None):
    """Yields (row, wall_s) as episodes finish, from a pool of ``workers`` processes. ``fn(manifest, episode,
    policy)`` runs one (default ``run_episode``; ``occ-cosim learn`` passes its own), ``failed_row(manifest,
    episode, policy, status=, error=)`` is the row of one whose process died (default ``_row``)."""
    fn, failed_row = fn or run_episode, failed_row or _row
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    queue = list(tasks)
    queue.reverse()  # pop() from the end takes them in order
    suspects: list = []
    while queue or suspects:
        if suspects:
            # The pool broke: a worker died. Each episode that was in flight runs again alone in a fresh process;
            # the one that kills its process again is recorded as failed, the others as they come.
            task = suspects.pop(0)
            with process_pool(1) as pool:
                try:
                    yield pool.submit(fn, manifest, *task).result()
                except BrokenProcessPool:
                    yield failed_row(manifest, *task, status="failed",
                               error="the worker process died running this episode (a crash or a kill)"), 0.0
            continue
        with process_pool(workers) as pool:
            pending: dict = {}
            while queue and len(pending) < 2 * workers:  # a short queue: a killed batch has few in flight
                task = queue.pop()
                pending[pool.submit(fn, manifest, *task)] = task
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    task = pending.pop(f)
                    try:
                        result = f.result()
                    except BrokenProcessPool:
                        suspects.append(task)
                        continue
                    yield result
                    if queue and not suspects:
                        nxt = queue.pop()
                        try:
                            pending[pool.submit(fn, manifest, *nxt)] = nxt
                        except BrokenProcessPool:  # it broke meanwhile: the failed future is still to come
                            queue.append(nxt)
        suspects.sort()


def ray_connect(workers: int, address: str | None) -> bool:
    """Connect to the Ray cluster at ``address``, or start a local Ray of ``workers`` CPUs; True if we started it
    (and so must shut it down). Done before anything is written, so a failed connection leaves nothing behind."""
    try:
        import ray
    except ImportError as exc:
        raise BatchError("executor ray needs the ray package: pip install 'occ-cosim[ray]'") from exc
    if ray.is_initialized():
        return False
    env = {"env_vars": {var: "1" for var in SINGLE_THREAD_ENV}}
    if os.environ.get("PYTHONPATH"):  # a user's policy module named as module:Class imports in the tasks too
        env["env_vars"]["PYTHONPATH"] = os.environ["PYTHONPATH"]
    try:
        if address:
            ray.init(address=address, log_to_driver=False, runtime_env=env)
        else:
            # A local Ray for this run. address="local" says so explicitly: with no address, ray.init first looks
            # for a cluster to join (RAY_ADDRESS, then the address file /tmp/ray/ray_current_cluster that `ray start`
            # leaves behind, even once that cluster has died) and then refuses num_cpus ("When connecting to an
            # existing cluster, num_cpus and num_gpus must not be provided").
            ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     runtime_env=env)
    except Exception as exc:
        reason = f"({type(exc).__name__}: {exc})".replace("\n", " ")
        if address:
            raise BatchError(f"ray-address: cannot reach Ray at {address} {reason}"[:400]) from None
        raise BatchRunError(f"cannot start a local Ray {reason}"[:400]) from None
    return True


@contextmanager
def running(executor: str, workers: int, ray_address: str | None):
    """A batch's (or ``occ-cosim learn``'s) run: SIGINT and SIGTERM raise ``workers.Interrupted`` inside, and a local
    Ray started for it (``executor="ray"`` without an address) is shut down when it ends."""
    with stop_on_signals():
        started_ray = ray_connect(workers, ray_address) if executor == "ray" else False
        if executor == "ray":
            take_stop_signals()
        try:
            yield
        finally:
            if started_ray:
                import ray

                ray.shutdown()


def ray_results(manifest: dict, tasks, fn=None, failed_row=None):
    """Yields (row, wall_s) as the episodes' Ray tasks finish (one task per episode; ``fn`` and ``failed_row`` as
    for ``pool_results``)."""
    import ray

    failed_row = failed_row or _row
    remote = ray.remote(num_cpus=1, max_retries=0)(fn or run_episode)
    task_of = {remote.remote(manifest, *t): t for t in tasks}
    pending = list(task_of)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(done[0])
            except (ray.exceptions.RayError, OSError) as exc:  # the task's worker died: recorded, the batch goes on
                error = f"the Ray task failed ({type(exc).__name__}): {exc}".replace("\n", " ")[:500]
                yield failed_row(manifest, *task_of[done[0]], status="failed", error=error), 0.0
    except BaseException:
        # Stopped (a signal, the consumer gone): the tasks not yet done are cancelled, the running ones interrupted
        # (not forced: a forced cancel racing a task's completion crashed Ray 2.61's driver). A driver that dies
        # without this, by SIGKILL, has its tasks cleaned up by Ray itself (docs/metrics.md, "Stopping a batch").
        for ref in pending:
            ray.cancel(ref)
        raise


def append_results(source, write, total: int, done: int, path: Path, progress: bool, desc: str) -> None:
    """``write(row, wall_s)`` for each result of ``source`` (``pool_results`` or ``ray_results``) as it comes, with a
    progress bar from ``done`` of ``total``. A stop signal ends the source's episodes in flight and raises
    ``Interrupted`` saying how many of the ``total`` rows ``path`` holds."""
    from tqdm import tqdm

    bar = tqdm(total=total, initial=done, unit="episode", disable=not progress, desc=desc)
    try:
        for row, wall_s in source:
            with signals_held():  # a stop signal waits till the row is on disk, whole, and counted
                write(row, wall_s)
                done += 1
            bar.update(1)
    except Interrupted as stop:
        stop.written = f"{done} of {total} rows in {path}"
        raise
    finally:
        source.close()  # at once: the pool's workers or Ray's tasks end now, not when the generator is collected
        bar.close()


# -- the batch ------------------------------------------------------------------------------------------------------
def code_fingerprint() -> str:
    """A hash of the code that runs the episodes (every ``.py`` file of ``occ_cosim`` and ``policies``, by relative
    path and content; 12 hex digits). ``batch.json`` records it, and a batch resumes only with the code that began
    it: rows of two versions of the loop or a policy would read as one batch."""
    import hashlib

    import occ_cosim
    import policies

    digest = hashlib.sha1()
    for package in (occ_cosim, policies):
        root = Path(package.__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            digest.update(f"{package.__name__}/{path.relative_to(root).as_posix()}\n".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def prepare_out(spec: BatchSpec, out: Path, resume: bool) -> None:
    """Check the output directory before anything is written to it."""
    check_can_make(out, BatchError, folder=True)
    manifest_path = out / "batch.json"
    holds_rows = (out / "episodes.csv").exists()
    if manifest_path.exists() or holds_rows:
        if not resume:
            raise BatchError(f"out: {out} already holds a batch (pass --resume to continue it, or choose another "
                             f"directory)")
        try:
            old = json.loads(manifest_path.read_text())
        except (OSError, ValueError):
            raise BatchError(f"out: {out} holds episode rows without a readable batch.json; refusing to mix batches")
        old.setdefault("run_on", RAN_ON_BEFORE_THE_OPTION)
        code = old.pop("code", None)
        mine = json.loads(json.dumps(spec.manifest()))  # as it reads back from batch.json (tuples -> lists)
        diff = sorted(k for k in set(old) | set(mine) if old.get(k) != mine.get(k))
        if diff:
            raise BatchError(f"out: {out} holds another batch's rows (it differs in {', '.join(diff)}); choose another "
                             f"directory")
        this = code_fingerprint()
        if code != this:
            raise BatchError(f"out: {out} was begun by other code (code {code or 'not recorded'}, this is "
                             f"{this}): its rows and new ones would mix two versions; resume with that "
                             f"code, or choose another directory")
    elif resume and out.exists() and any(out.iterdir()):
        raise BatchError(f"out: {out} holds files but no batch to resume")


def check_executor(executor: str, workers: int | None, error: type[ValueError] | None = None) -> int:
    """The number of workers (None: all local cores), after checking the executor and the count; ``error`` is the
    class of the one-line error (a batch's or learn's)."""
    error = error or BatchError
    if executor not in ("local", "ray"):
        raise error(f"executor must be one of local, ray (got {executor!r})")
    if workers is None:
        workers = os.cpu_count() or 1
    if not (isinstance(workers, int) and 1 <= workers <= 4096):
        raise error(f"workers must be an integer in [1, 4096] (got {workers!r})")
    return workers


def run_tasks(manifest: dict, tasks, workers: int, executor: str, write, total: int, done: int, path: Path,
              progress: bool, desc: str, fn=None, failed_row=None) -> None:
    """Run ``tasks`` on the executor and ``write(row, wall_s)`` each result as it comes (``append_results``); ``fn``
    and ``failed_row`` as for ``pool_results`` (``occ-cosim learn`` runs its own episodes on this machinery)."""
    source = (pool_results(manifest, tasks, workers, fn, failed_row) if executor == "local"
              else ray_results(manifest, tasks, fn, failed_row))
    append_results(source, write, total, done, path, progress, desc)


def run_batch(spec: BatchSpec, out: Path, workers: int | None = None, executor: str = "local",
              ray_address: str | None = None, resume: bool = False, progress: bool = True) -> dict:
    out = Path(out)
    workers = check_executor(executor, workers)
    prepare_out(spec, out, resume)
    with running(executor, workers, ray_address):
        return _run(spec, out, workers, executor, progress)


def run_batches(specs: dict[str, BatchSpec], out: Path, workers: int | None = None,
                executor: str = "local", ray_address: str | None = None, resume: bool = False,
                progress: bool = True) -> dict[str, list[dict]]:
    """Several batches one after another, batch NAME in ``out / NAME`` (the evaluation's families, the robustness
    study's fault settings), each announced on stderr; their rows by name. SIGINT or SIGTERM stops at the batch it
    hits (``Interrupted``, with ``batch`` its name)."""
    import sys

    rows_of = {}
    for name, spec in specs.items():
        print(f"{name}: {spec.episodes} episodes x {len(spec.policies)} policies", file=sys.stderr)
        try:
            run_batch(spec, out / name, workers, executor, ray_address, resume, progress=progress)
        except Interrupted as stop:
            stop.batch = name
            raise
        rows_of[name] = read_rows(out / name / "episodes.csv")
    return rows_of


def _run(spec: BatchSpec, out: Path, workers: int, executor: str, progress: bool) -> dict:
    """The batch proper, once the output directory has been checked (and Ray reached)."""
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "batch.json").exists():
        write_text(out / "batch.json", json.dumps({**spec.manifest(), "code": code_fingerprint()}, indent=2) + "\n")
    from occ_cosim.evaluation.runner import site_policy
    from policies.registry import parse_policy_spec

    site = load_site(spec.site, spec.route)
    for p in spec.policies:  # build each policy once here: a QMDP solves into the cache, workers only read it
        name, settings, _ = parse_policy_spec(p)
        site_policy(site, name, settings)
    episodes_path = out / "episodes.csv"
    done = {(int(r["episode"]), r["policy"]) for r in read_rows(episodes_path)}
    todo = [t for t in spec.tasks() if t not in done]
    manifest = spec.manifest()
    rows_out = Appender(episodes_path, COLUMNS)
    times_out = Appender(out / "timings.csv", ["episode", "policy", "wall_s"])
    t0 = time.perf_counter()

    def write(row: dict, wall_s: float) -> None:
        rows_out.add(row)
        times_out.add({"episode": row["episode"], "policy": row["policy"], "wall_s": f"{wall_s:.4f}"})

    try:
        run_tasks(manifest, todo, workers, executor, write, len(spec.tasks()), len(done), episodes_path, progress,
                  f"batch {spec.scenario}")
    finally:
        rows_out.close()
        times_out.close()
    elapsed = time.perf_counter() - t0
    rows = read_rows(episodes_path)
    keys = [(int(r["episode"]), r["policy"]) for r in rows]
    if len(set(keys)) != len(keys):
        raise BatchRunError(f"episodes.csv in {out} holds a repeated episode; it was written by more than one batch")
    order = {p: k for k, p in enumerate(spec.policies)}
    rows.sort(key=lambda r: (int(r["episode"]), order[r["policy"]]))
    write_text(episodes_path, csv_text(rows, COLUMNS))
    table = summarize(rows)
    write_text(out / "summary.csv", table.to_csv(index=False))
    write_text(out / "summary.md", summary_markdown(table, spec))
    from occ_cosim.viz.batch_figures import save_figure

    save_figure(out / "summary.png", [("", rows)], f"{spec.scenario}: {spec.episodes} episodes, seed {spec.seed}")
    return {"episodes_run": len(todo), "rows": len(rows), "wall_s": elapsed,
            "failed": sum(r["status"] == "failed" for r in rows)}


# -- tables ---------------------------------------------------------------------------------------------------------
def summarize(rows: list[dict]):
    import numpy as np
    import pandas as pd

    out = []
    by = {}
    for r in rows:
        by.setdefault((r["scenario"], r["policy"]), []).append(r)
    for (scenario, policy), rs in by.items():
        ok = [r for r in rs if r["status"] == "ok"]
        rec = {"scenario": scenario, "policy": policy, "episodes": len(ok), "failed": len(rs) - len(ok)}
        for name in RATES:
            k = sum(r.get(name, "") == "True" for r in ok)  # (a batch from before a metric has no column for it)
            lo, hi = wilson(k, len(ok))
            rec[f"{name}_rate"], rec[f"{name}_lo95"], rec[f"{name}_hi95"] = (k / len(ok) if ok else math.nan), lo, hi
        for name in MEANS:
            vals = np.array([float(r[name]) for r in ok if r.get(name, "") != ""])
            rec[f"{name}_mean"] = float(vals.mean()) if vals.size else math.nan
            rec[f"{name}_std"] = float(vals.std(ddof=1)) if vals.size > 1 else math.nan
            rec[f"{name}_n"] = int(vals.size)
        out.append(rec)
    return pd.DataFrame(out)


def summary_markdown(table, spec: BatchSpec) -> str:
    lines = [f"# Batch: {spec.scenario}, {spec.episodes} episodes x {len(spec.policies)} policies, seed {spec.seed}",
             "", f"Episode i uses scenario seed {spec.seed} + i; {spec.duration_s:g} s each. Rates with Wilson 95 % "
             "intervals; means +- standard deviation over the episodes where the value exists (n)."
             + (f" Perception faults: {spec.perception}." if spec.perception != "none" else ""), "",
             "| policy | episodes | failed | " + " | ".join(RATES) + " | " + " | ".join(MEANS) + " |",
             "|---|---|---|" + "---|" * (len(RATES) + len(MEANS))]
    for _, r in table.iterrows():
        lines.append(f"| {r['policy']} | {r['episodes']} | {r['failed']} | " + " | ".join(table_cells(r)) + " |")
    return "\n".join(lines) + "\n"


def table_cells(r) -> list[str]:
    """A summary row's rates (with their intervals) and means (with their spread), as Markdown cells."""
    rates = [f"{100 * r[f'{n}_rate']:.1f} % [{100 * r[f'{n}_lo95']:.1f}, {100 * r[f'{n}_hi95']:.1f}]"
             if r["episodes"] else "-" for n in RATES]
    means = [f"{r[f'{n}_mean']:.2f} +- {r[f'{n}_std']:.2f} (n={r[f'{n}_n']})" if r[f"{n}_n"] > 1
             else (f"{r[f'{n}_mean']:.2f} (n=1)" if r[f"{n}_n"] == 1 else "-") for n in MEANS]
    return rates + means
