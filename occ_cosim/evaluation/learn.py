"""``occ-cosim learn``: the crossing POMDP's observation model estimated by Monte Carlo in SUMO (docs/policies.md,
"pomdp").

It runs the ``occluded`` family (seeded, episode i with seed S + i) with a behaviour policy (``reach`` by default:
it approaches slowly where pedestrians can hide, so the close range is well sampled) and takes, at every decision
instant (0.5 s) before the ego has cleared the crosswalk, one sample of what the car perceives (recorded from the
behaviour policy's own input): the front bumper's station relative to the crosswalk's near edge (in ``X_BIN_M``
bins), the three unobservable counts (whole grid, road, ego lane) in 10 linear bins each and what it sees at the
crosswalk (``policies.crossing_pomdp.seen_at_crosswalk``); and the crossing event C from SUMO's ground truth at that
instant (2: somebody on the crosswalk, 1: somebody off the road within ``NEAR_M`` of it, 0: nobody). It counts the
observation frequencies per (distance bin, C) for each count, and C's transitions between consecutive samples.

Then, for each count, P(observation | distance bin, C) is the frequency smoothed towards that C's frequency over all
distances (``SMOOTHING`` pseudo-samples), and the count kept is the one whose observation tells most about C: the
largest mutual information I(observation; C | distance bin) (the choice measured, not assumed; ``--count`` forces
one). C's transition matrix is the transition frequencies with one pseudo-count per entry. The result is an
``ObservationModel`` ``.npz`` with its provenance (episodes, seed, family parameters, behaviour policy, the
information of each count, sample numbers) and digest.

Samples are kept per episode in ``<out>.samples/samples.csv``, appended as episodes finish (all cores, or Ray), so a
killed run resumes (``--resume``) without losing or repeating one, and a run resumed with another ``--episodes``
extends it (or uses its first episodes only); the counts are integers summed in episode order, so the model is the
same bit for bit whatever the number of workers. An episode that fails is a row with its error, left out of the
model and counted (``failed`` in the result, ``episodes_ok`` in the provenance); a resumed run tries it again. The
behaviour policy must see only what the car sees (not the oracle).
"""

from __future__ import annotations

import functools
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from occ_cosim.core.atomic import check_can_make, write_text
from occ_cosim.sim.episode import COUNT_FIELDS
from occ_cosim.world.scenario import OccludedParams, default_duration_s, without_unset_traffic
from occ_cosim.world.site import DEFAULT_SITE, load_site, site_ref, without_default_site
from policies.crossing_pomdp import (N_C, N_SEEN, NEAR_M, CrossingPomdpParams, ObservationModel, count_bin,
                                     distance_bin, seen_at_crosswalk)
from policies.baseline import CALIBRATED_COUNT_MAX, REFERENCE_COUNTS, site_count_max

COUNTS = tuple(COUNT_FIELDS)  # whole, road, ego_lane
# Each count's range on Fremont Road: twice its value from the study's start pose in the study's scene, the
# baseline's rule; on another site scaled as the baseline's is (``count_ranges``).
COUNT_MAX = {name: 2.0 * REFERENCE_COUNTS[name] for name in COUNTS}
N_COUNT_BINS = 10
_MODEL = CrossingPomdpParams()  # the model the samples are for: its distances and decision period
X_MIN_M, X_BIN_M = _MODEL.x_min_m, 2.0  # distance bins from the model's farthest station to its goal
SMOOTHING = 5.0                 # pseudo-samples towards C's distribution over all distances
DECISION_PERIOD_S = _MODEL.decision_period_s
COLUMNS = ["episode", "policy", "scenario", "seed", "status", "error", "samples"]


class LearnError(ValueError):
    pass


@dataclass(frozen=True)
class LearnSpec:
    episodes: int = 1000
    seed: int = 0
    policy: str = "reach"                     # the behaviour policy
    duration_s: float | None = None           # None: the family's 30 s
    occluded: OccludedParams = field(default_factory=OccludedParams)
    x_goal_m: float = _MODEL.x_goal_m
    site: str = DEFAULT_SITE                  # where the episodes run (occ_cosim.world.site): a model is a site's
    route: str | None = None
    perception: str = "none"                  # perception faults the behaviour policy sees through (LoopConfig)

    def __post_init__(self) -> None:
        from policies.registry import parse_policy_spec
        from occ_cosim.perception.faults import PerceptionFaults

        object.__setattr__(self, "site", site_ref(self.site, self.route, LearnError))

        if not (isinstance(self.episodes, int) and 1 <= self.episodes <= 10_000_000):
            raise LearnError(f"episodes must be an integer in [1, 10000000] (got {self.episodes!r})")
        if not (isinstance(self.seed, int) and 0 <= self.seed <= 2 ** 31 - 1 - self.episodes):
            raise LearnError(f"seed must be an integer in [0, {2 ** 31 - 1 - self.episodes}] (got {self.seed!r})")
        try:
            name, _, _ = parse_policy_spec(self.policy)
        except ValueError as exc:
            raise LearnError(f"policy: {exc}") from None
        from policies.registry import policy_class

        if policy_class(name).knows_ground_truth:
            raise LearnError(f"policy: the behaviour policy must see only what the car sees (got {name!r}, which "
                             f"knows every pedestrian: the samples' observations would be ground truth)")
        if self.duration_s is None:
            object.__setattr__(self, "duration_s", default_duration_s("occluded"))
        try:
            object.__setattr__(self, "perception", PerceptionFaults.parse(self.perception).spec)
            self.loop_config()  # the latency against the loop's SUMO step
        except ValueError as exc:
            raise LearnError(str(exc)) from None

    def loop_config(self):
        from occ_cosim.perception.faults import PerceptionFaults
        from occ_cosim.sim.episode import LoopConfig

        return LoopConfig(duration_s=self.duration_s, end_at_goal=True,
                          perception=PerceptionFaults.parse(self.perception))

    @property
    def count_max(self) -> dict:
        return count_ranges(self.site, self.route)

    @property
    def x_edges_m(self) -> np.ndarray:
        n = int(math.ceil((self.x_goal_m - X_MIN_M) / X_BIN_M - 1e-9))
        return X_MIN_M + X_BIN_M * np.arange(n + 1)

    def manifest(self) -> dict:
        # What the stored samples' flat indices mean: a resume with other values would misread them.
        samples = {"counts": list(COUNTS), "count_max": self.count_max, "n_count_bins": N_COUNT_BINS,
                   "x_min_m": X_MIN_M, "x_bin_m": X_BIN_M, "n_c": N_C, "n_seen": N_SEEN, "near_m": NEAR_M,
                   "decision_period_s": DECISION_PERIOD_S,
                   "end_at_goal": True}  # the episodes end at the goal (none of the samples lie beyond it)
        d = without_default_site(asdict(self))
        if d["perception"] == "none":  # perfect perception: as the manifests written before the option
            del d["perception"]
        d["occluded"] = without_unset_traffic(d["occluded"])
        return {"format": 1, "kind": "learn", "scenario": "occluded", **d, "samples": samples}

    @classmethod
    def from_manifest(cls, d: dict) -> "LearnSpec":
        return cls(episodes=d["episodes"], seed=d["seed"], policy=d["policy"], duration_s=d["duration_s"],
                   occluded=OccludedParams(**d["occluded"]), x_goal_m=d["x_goal_m"],
                   site=d.get("site", DEFAULT_SITE), route=d.get("route"),
                   perception=d.get("perception", "none"))


def _row(manifest: dict, episode: int, policy: str, status: str = "", error: str = "") -> dict:
    return {"episode": str(episode), "policy": policy, "scenario": "occluded",
            "seed": str(int(manifest["seed"]) + episode), "status": status, "error": error, "samples": ""}


class _Recording:
    """The behaviour policy, recording at every ``DECISION_PERIOD_S`` instant what the car sees: the front bumper's
    station relative to the next crosswalk, the three counts and ``seen_at_crosswalk`` of the persons it sees."""

    def __init__(self, inner, near_m: float) -> None:
        self.inner, self.near_m, self.samples = inner, near_m, []
        self.name, self.knows_ground_truth = inner.name, inner.knows_ground_truth
        self.decision_period_s = inner.decision_period_s

    def reset(self) -> None:
        self.inner.reset()

    def command(self, obs):
        k = obs.t_s / DECISION_PERIOD_S
        if obs.roadmap is not None and obs.counts is not None and obs.car is not None and abs(k - round(k)) < 1e-6:
            front = obs.s_m + obs.car.body.cg_to_front_m
            cw = obs.roadmap.next_crosswalk(front, obs.car.body.length_m)
            if cw is not None:
                self.samples.append((obs.t_s, front - cw.near_s_m, dict(obs.counts),
                                     seen_at_crosswalk(obs.persons, cw.box, obs.roadmap.road, self.near_m)))
        return self.inner.command(obs)


@functools.lru_cache(maxsize=8)
def count_ranges(site_ref: str, route: str | None = None) -> dict:
    """Each count's range on a site: Fremont Road's (``COUNT_MAX``) scaled by the site's whole-grid count from the
    study's start pose in the study's scene there over Fremont's, as the baseline's calibration is
    (``policies.baseline.site_count_max``; on Fremont Road the ratio is exactly 1)."""
    from occ_cosim.perception.occupancy import OcclusionGrid

    site = load_site(site_ref, route)
    ratio = site_count_max(OcclusionGrid(site.grid, site.map), site.map) / CALIBRATED_COUNT_MAX
    return {name: COUNT_MAX[name] * ratio for name in COUNTS}


def episode_samples(res, samples, x_edges_m: np.ndarray, count_max: dict) -> tuple[np.ndarray, np.ndarray]:
    """One episode's counts: (len(COUNTS), distance bins, N_C, N_SEEN x N_COUNT_BINS) observation frequencies and
    the (N_C, N_C) transitions of C between consecutive samples, C from SUMO's ground truth at each sample's
    instant (2: somebody on the crosswalk, 1: somebody off the road within NEAR_M of it, 0: nobody); each count
    binned over ``count_max`` (its range on the site, ``count_ranges``)."""
    from occ_cosim.sim.metrics import crosswalk_presence

    t = np.asarray(res.log["t_s"])
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    on, near = crosswalk_presence(res, NEAR_M)
    n_x = len(x_edges_m) - 1
    hist = np.zeros((len(COUNTS), n_x, N_C, N_SEEN * N_COUNT_BINS), dtype=np.int64)
    trans = np.zeros((N_C, N_C), dtype=np.int64)
    prev = None
    for t_s, x, counts, seen in samples:
        if x >= x_edges_m[-1]:
            prev = None
            continue
        k = min(int(round(t_s / dt)), len(t) - 1)
        c = 2 if on[k] else 1 if near[k] else 0
        xb = int(distance_bin(x_edges_m, x))
        for j, name in enumerate(COUNTS):
            hist[j, xb, c, count_bin(counts[name], count_max[name], N_COUNT_BINS) + N_COUNT_BINS * seen] += 1
        if prev is not None:
            trans[prev, c] += 1
        prev = c
    return hist, trans


def learn_episode(manifest: dict, episode: int, policy: str) -> tuple[dict, float]:
    """One episode's samples as a row (sparse counts as JSON), and its wall time; errors become a failed row."""
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.world.scenario import make_scenario

    row = _row(manifest, episode, policy)
    t0 = time.perf_counter()
    try:
        spec = LearnSpec.from_manifest(manifest)
        site = load_site(spec.site, spec.route)
        scenario = make_scenario("occluded", seed=spec.seed + episode, occluded_params=spec.occluded,
                                 roadmap=site.map)
        recorders = []

        def wrap(p):
            recorders.append(_Recording(p, NEAR_M))
            return recorders[-1]

        res, _ = simulate(scenario, policy, spec.loop_config(), wrap=wrap, site=site)
        hist, trans = episode_samples(res, recorders[0].samples, spec.x_edges_m, spec.count_max)
        nz = np.flatnonzero(hist)
        row["samples"] = json.dumps({"hist": [[int(i), int(hist.flat[i])] for i in nz],
                                     "trans": trans.ravel().tolist()}, separators=(",", ":"))
        row["status"] = "ok"
    except Exception as exc:  # recorded, the run goes on
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc}".replace("\n", " ")[:500]
    return row, time.perf_counter() - t0


def _summed(rows: list[dict], shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    n_c = shape[2]
    hist = np.zeros(shape, dtype=np.int64)
    trans = np.zeros(n_c * n_c, dtype=np.int64)
    for r in sorted(rows, key=lambda r: int(r["episode"])):
        if r["status"] != "ok":
            continue
        d = json.loads(r["samples"])
        for i, n in d["hist"]:
            hist.flat[i] += n
        trans += np.asarray(d["trans"], dtype=np.int64)
    return hist, trans.reshape(n_c, n_c)


def smoothed(hist_c: np.ndarray) -> np.ndarray:
    """P(o | distance bin, C) from counts (bins, N_C, n_obs): each row's frequencies with ``SMOOTHING`` pseudo-samples
    from C's distribution over all distances (itself with one pseudo-sample per observation)."""
    pooled = hist_c.sum(axis=0) + 1.0                                   # (N_C, n_obs)
    pooled = pooled / pooled.sum(axis=1, keepdims=True)
    num = hist_c + SMOOTHING * pooled[None]
    return num / num.sum(axis=2, keepdims=True)


def mutual_information(hist_c: np.ndarray, p_obs: np.ndarray) -> float:
    """I(observation; C | distance bin) in bits, the bins and C weighted by how often they were sampled."""
    n = hist_c.sum(axis=2)                                              # (bins, N_C)
    total = n.sum()
    if total == 0:
        return 0.0
    w = n / total                                                       # P(bin, C)
    p_c_given_x = n / np.maximum(n.sum(axis=1, keepdims=True), 1)
    p_o_given_x = np.einsum("xc,xco->xo", p_c_given_x, p_obs)
    ratio = np.where(p_obs > 0, p_obs / np.maximum(p_o_given_x[:, None, :], 1e-300), 1.0)
    return float(np.sum(w[:, :, None] * p_obs * np.log2(ratio)))


def build_model(spec: LearnSpec, rows: list[dict], count: str | None = None):
    x_edges = spec.x_edges_m
    hist, trans = _summed(rows, (len(COUNTS), len(x_edges) - 1, N_C, N_SEEN * N_COUNT_BINS))
    info = {}
    models = {}
    for j, name in enumerate(COUNTS):
        p_obs = smoothed(hist[j].astype(float))
        models[name] = p_obs
        info[name] = mutual_information(hist[j].astype(float), p_obs)
    chosen = count or max(COUNTS, key=lambda k: info[k])
    p_c = (trans + 1.0) / (trans.sum(axis=1, keepdims=True) + N_C)  # one pseudo-count per transition
    ok = [r for r in rows if r["status"] == "ok"]
    provenance = {"episodes": spec.episodes, "episodes_ok": len(ok), "seed": spec.seed, "scenario": "occluded",
                  **without_default_site({"site": spec.site, "route": spec.route}),
                  "occluded": asdict(spec.occluded), "policy": spec.policy, "duration_s": spec.duration_s,
                  "perception": spec.perception,
                  "count": chosen, "count_chosen_by": "forced" if count else "largest mutual information",
                  "mutual_information_bits": {k: round(v, 6) for k, v in info.items()},
                  "samples": {f"C={c}": int(hist[0, :, c].sum()) for c in range(N_C)}, "near_m": NEAR_M,
                  "transitions": trans.tolist(), "smoothing": SMOOTHING, "x_bin_m": X_BIN_M}
    model = ObservationModel(models[chosen], x_edges, chosen, spec.count_max[chosen], N_COUNT_BINS, p_c,
                             DECISION_PERIOD_S, NEAR_M, json.dumps(provenance, sort_keys=True))
    return model, provenance


def samples_dir(out: Path) -> Path:
    return out.with_name(out.name + ".samples")


def learn(spec: LearnSpec, out: Path, workers: int | None = None, executor: str = "local",
          ray_address: str | None = None, resume: bool = False, progress: bool = True,
          count: str | None = None) -> dict:
    """Run (or resume) the episodes, then write the model to ``out`` (complete or absent)."""
    from occ_cosim.evaluation.batch import Appender, check_executor, csv_text, read_rows, run_tasks, running

    out = Path(out)
    if out.suffix != ".npz":  # before any episode runs: the model's file is an .npz archive
        raise LearnError(f"out must be a .npz file, the model's (got {str(out)!r})")
    if count is not None and count not in COUNTS:
        raise LearnError(f"count must be one of {', '.join(COUNTS)} (got {count!r})")
    workers = check_executor(executor, workers, LearnError)
    work = samples_dir(out)
    check_can_make(work, LearnError, folder=True)
    manifest_path, samples_path = work / "learn.json", work / "samples.csv"
    mine = json.loads(json.dumps(spec.manifest()))
    if manifest_path.exists():
        if not resume:
            raise LearnError(f"out: {work} holds the samples of an earlier run (pass --resume to continue it, or "
                             f"choose another output)")
        old = json.loads(manifest_path.read_text())
        # The same run with more (or fewer) episodes is the same run: its episodes are seeds S + i either way.
        diff = sorted(k for k in set(old) | set(mine) if k != "episodes" and old.get(k) != mine.get(k))
        if diff:
            raise LearnError(f"out: {work} holds another run's samples (it differs in {', '.join(diff)})")
    elif work.exists() and any(work.iterdir()):
        raise LearnError(f"out: {work} holds files but no learn.json: not a run to resume or to replace")
    with running(executor, workers, ray_address):
        work.mkdir(parents=True, exist_ok=True)
        write_text(manifest_path, json.dumps(mine, indent=2) + "\n")
        rows = read_rows(samples_path)
        if any(r["status"] != "ok" for r in rows):  # a resumed run tries its failed episodes again
            rows = [r for r in rows if r["status"] == "ok"]
            write_text(samples_path, csv_text(rows, COLUMNS))
        done = {int(r["episode"]) for r in rows}
        todo = [(i, spec.policy) for i in range(spec.episodes) if i not in done]
        appender = Appender(samples_path, COLUMNS)
        t0 = time.perf_counter()
        try:
            run_tasks(mine, todo, workers, executor, lambda row, _: appender.add(row), spec.episodes, len(done),
                      samples_path, progress, "learn", learn_episode, _row)
        finally:
            appender.close()
    rows = read_rows(samples_path)
    if len({r["episode"] for r in rows}) != len(rows):
        raise LearnError(f"{samples_path} holds a repeated episode; it was written by more than one run")
    rows = [r for r in rows if int(r["episode"]) < spec.episodes]  # a resumed run may ask for fewer
    model, provenance = build_model(spec, rows, count)
    model.save(out)
    return {"out": str(out), "digest": model.digest(), "episodes_run": len(todo),
            "failed": sum(r["status"] == "failed" for r in rows), "wall_s": time.perf_counter() - t0,
            "count": model.count, "mutual_information_bits": provenance["mutual_information_bits"],
            "p_c": np.round(model.p_c, 4).tolist(), "samples": provenance["samples"]}
