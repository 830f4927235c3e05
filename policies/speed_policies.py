"""Speed policies behind one small interface (docs/policies.md).

A policy turns what the car perceives into a speed command: ``reset()`` before an episode, then ``command(obs)``
once per decision period, which by default is the speed scale in [0, 1] of ``scale(obs)``; a policy may also give
the speed controller a stop line (the front bumper stops before it) or a speed cap. ``knows_ground_truth`` tells the
longitudinal controller whether it may use SUMO's ground truth about pedestrians (the oracle) or only detected
pedestrians (the others). A new policy is one small subclass.
"""

from __future__ import annotations

import functools
import logging
import math
import os
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from policies.belief import DiscreteBeliefFilter
from policies.pomdp import CrosswalkPomdp, CrosswalkPomdpParams
from policies.qmdp import CorruptExportError, load_alpha, save_npz, solve_qmdp

log = logging.getLogger(__name__)

QMDP_TOL = 1e-6


@dataclass(frozen=True)
class PersonSeen:
    """A person the car sees (or, for a ground-truth policy, knows of): footprint centre and size in the path frame,
    and its velocity estimated from the last two sightings (0 when first seen)."""

    id: str
    s_m: float
    l_m: float
    length_m: float
    width_m: float
    v_s_mps: float = 0.0
    v_l_mps: float = 0.0
    on_crosswalk: bool = False


@dataclass(frozen=True)
class PolicyInput:
    """What a policy sees at one decision: the ego's speed and station, and the perception's observation: the
    unobservable count the loop is set to show (``LoopConfig.count``) and the detection flag; for policies that want
    more, all three counts (``counts``), the whole grid (``grid``: an ``occupancy.GridResult``, with ``grid_model``
    the ``OcclusionGrid`` that made it), the persons seen, the map, the ego's state (``vehicle.VehicleState``) and
    the lateral plan's stations and offsets (``plan_s_m``, ``plan_e_m``; empty before the first plan)."""

    speed_mps: float
    s_m: float
    n_unobservable: int
    ped_detected: bool
    t_s: float = 0.0
    grid: object | None = None
    grid_model: object | None = None
    persons: tuple[PersonSeen, ...] = ()
    roadmap: object | None = None
    ego: object | None = None
    plan_s_m: tuple[float, ...] = ()
    plan_e_m: tuple[float, ...] = ()
    counts: dict | None = None  # every unobservable count by name (whole, road, ego_lane), whichever one is shown


@dataclass(frozen=True)
class SpeedCommand:
    """A policy's command to the speed controller: the scale of the desired speed, and optionally a stop line
    (path station the front bumper must stop before) and a speed cap (m/s) for the front bumper, from now on or
    from station ``cap_s_m`` on, approached on a braking curve at ``cap_decel_mps2`` (default: the controller's
    comfortable deceleration, as for a stop), up to station ``cap_end_s_m`` (default: for ever). The end tells the
    loop's predictions of the ego's track (the wait for a gap in the oncoming traffic) where the car speeds up again."""

    scale: float = 1.0
    stop_s_m: float | None = None
    v_cap_mps: float | None = None
    cap_s_m: float | None = None
    cap_decel_mps2: float | None = None
    cap_end_s_m: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and 0.0 <= self.scale <= 1.0):
            raise ValueError(f"SpeedCommand.scale must be in [0, 1] (got {self.scale!r})")
        if self.stop_s_m is not None and not math.isfinite(self.stop_s_m):
            raise ValueError(f"SpeedCommand.stop_s_m must be finite (got {self.stop_s_m!r})")
        if self.v_cap_mps is not None and not (math.isfinite(self.v_cap_mps) and self.v_cap_mps >= 0.0):
            raise ValueError(f"SpeedCommand.v_cap_mps must be >= 0 (got {self.v_cap_mps!r})")
        if self.cap_s_m is not None and (self.v_cap_mps is None or not math.isfinite(self.cap_s_m)):
            raise ValueError("SpeedCommand.cap_s_m must be finite and comes with v_cap_mps")
        if self.cap_decel_mps2 is not None and not (math.isfinite(self.cap_decel_mps2) and self.cap_decel_mps2 > 0):
            raise ValueError(f"SpeedCommand.cap_decel_mps2 must be > 0 (got {self.cap_decel_mps2!r})")
        if self.cap_end_s_m is not None and (self.v_cap_mps is None or not math.isfinite(self.cap_end_s_m)
                                             or (self.cap_s_m is not None and self.cap_end_s_m < self.cap_s_m)):
            raise ValueError("SpeedCommand.cap_end_s_m must be finite, not before cap_s_m, and comes with v_cap_mps")


class SpeedPolicy:
    name = "base"
    knows_ground_truth = False
    settings: dict[str, type] = {}  # what ``name:key=value`` may set, with each value's type

    @classmethod
    def from_settings(cls, **settings) -> "SpeedPolicy":
        """The policy for settings parsed from a spec (by default: the constructor's keywords)."""
        return cls(**settings)

    @classmethod
    def validate(cls, **settings) -> None:
        """Raise ValueError for settings out of range (by default: build the policy, which is cheap)."""
        cls.from_settings(**settings)

    @property
    def decision_period_s(self) -> float | None:
        """The decision period the policy was built for (None: any); the loop refuses a different one."""
        return None

    def reset(self) -> None:
        """Forget everything from the previous episode."""

    def scale(self, obs: PolicyInput) -> float:
        raise NotImplementedError

    def command(self, obs: PolicyInput) -> SpeedCommand:
        """The speed command for this decision; by default the scale alone."""
        return SpeedCommand(float(self.scale(obs)))

    def crossing_probability(self) -> float:
        """The policy's belief that a pedestrian is crossing (NaN: it holds none); logged as ``p_crossing``."""
        return math.nan


class OraclePolicy(SpeedPolicy):
    """Full speed; the longitudinal controller knows every pedestrian on the crosswalk, seen or not."""

    name = "oracle"
    knows_ground_truth = True

    def scale(self, obs: PolicyInput) -> float:
        return 1.0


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

    The study's literal setting stays available: ``baseline:count_max=1800`` (``STUDY_COUNT_MAX``)."""

    name = "baseline"
    settings = {"count_max": float, "n_bins": int}

    def __init__(self, count_max: float = CALIBRATED_COUNT_MAX, n_bins: int = 10) -> None:
        if not (math.isfinite(count_max) and count_max > 0):
            raise ValueError(f"count_max must be > 0 (got {count_max!r})")
        if not (isinstance(n_bins, int) and n_bins >= 2):
            raise ValueError(f"n_bins must be an integer >= 2 (got {n_bins!r})")
        self.count_max, self.n_bins = float(count_max), n_bins

    def bin(self, n_unobservable: float) -> int:
        return int(min(max(math.floor(n_unobservable * self.n_bins / self.count_max), 0), self.n_bins - 1))

    def scale(self, obs: PolicyInput) -> float:
        return (self.n_bins - 1 - self.bin(obs.n_unobservable)) / (self.n_bins - 1)


def default_qmdp_path(params: CrosswalkPomdpParams) -> Path:
    cache = Path(os.environ.get("OCC_COSIM_CACHE", Path.home() / ".cache" / "occ-cosim"))
    return cache / f"qmdp-{params.digest()}.npz"


@functools.lru_cache(maxsize=8)
def _model(params: CrosswalkPomdpParams) -> CrosswalkPomdp:
    """One model per parameter set and process (its matrices are only ever read): a batch worker builds it once."""
    return CrosswalkPomdp(params)


def _load_alpha(path: Path, digest: str, shape: tuple[int, int]):
    """``load_alpha``, remembered per process for the file as it is now (its size and modification time): a file
    rewritten or damaged since is read again."""
    try:
        st = path.stat()
    except OSError:
        return load_alpha(path, digest, shape=shape)
    return _load_alpha_cached(str(path), st.st_mtime_ns, st.st_size, digest, shape)


@functools.lru_cache(maxsize=8)
def _load_alpha_cached(path: str, mtime_ns: int, size: int, digest: str, shape: tuple[int, int]):
    alpha = load_alpha(Path(path), digest, shape=shape)
    if alpha is not None:
        alpha.setflags(write=False)
    return alpha


def load_or_solve(params: CrosswalkPomdpParams | None = None, path: Path | None = None):
    """The model and its alpha vectors: read from ``path`` when it was solved for these parameters, otherwise
    solved now and written there (a missing or stale file is re-solved, never silently used).

    A cached file that cannot be read (truncated by a full disk or a kill, overwritten with something else) is
    re-solved and replaced, with one warning line (logged as WARNING on ``policies.speed_policies``; with no logging
    configured Python prints the bare line on standard error). If the solution cannot be written back (a read-only
    cache), it is used unsaved, with a warning too."""
    model = _model(params or CrosswalkPomdpParams())
    path = Path(path) if path is not None else default_qmdp_path(model.params)
    return model, cached_alpha(model, path, model.params.digest(), "QMDP",
                               lambda: solve_qmdp(model.T, model.R, model.params.gamma, model.terminal, tol=QMDP_TOL))


def cached_alpha(model, path: Path, digest: str, what: str, solve, solver: str = "qmdp") -> np.ndarray:
    """A model's alpha vectors from the export at ``path`` made for ``digest``, or ``solve()``d and exported there
    (``load_or_solve``'s rules: a stale file is re-solved, an unreadable one too with a warning, an unwritable cache
    used unsaved)."""
    try:
        alpha = _load_alpha(path, digest, (model.n_actions, model.n_states))
    except CorruptExportError as exc:
        log.warning("occ-cosim: warning: the cached %s model %s; re-solving it", what, exc)
        alpha = None
    if alpha is None:
        solution = solve()
        try:
            save_npz(path, model, solution, QMDP_TOL, digest=digest, solver=solver)
        except OSError as exc:
            log.warning("occ-cosim: warning: cannot write the solved %s model to %s (%s: %s); using it unsaved",
                        what, path, type(exc).__name__, " ".join(str(exc).split()))
        alpha = solution.alpha
    return alpha


class QmdpPolicy(SpeedPolicy):
    """QMDP over the crosswalk POMDP with the study's discrete belief filter.

    ``kinematics="study"`` runs Algorithm 1 as published: the belief over (V, D, C) starts uniform and only the
    observations (tile-count bin, detection) update it. ``kinematics="measured"`` (ours) also conditions the
    belief on the measured speed and station, which the car knows, keeping the filtered belief in C.
    """

    name = "qmdp"
    # The belief mode and any field of the POMDP's parameters.
    settings = {"kinematics": str, **{f.name: type(f.default) for f in fields(CrosswalkPomdpParams)}}

    @classmethod
    def from_settings(cls, **settings) -> "QmdpPolicy":
        model = {k: settings.pop(k) for k in list(settings) if k != "kinematics"}
        return cls(CrosswalkPomdpParams(**model) if model else None, **settings)

    @classmethod
    def validate(cls, **settings) -> None:  # without solving the model
        CrosswalkPomdpParams(**{k: v for k, v in settings.items() if k != "kinematics"})
        cls._check_kinematics(settings.get("kinematics", "study"))

    @staticmethod
    def _check_kinematics(kinematics: str) -> None:
        if kinematics not in ("study", "measured"):
            raise ValueError(f"kinematics must be one of study, measured (got {kinematics!r})")

    def __init__(self, params: CrosswalkPomdpParams | None = None, path: Path | None = None,
                 kinematics: str = "study") -> None:
        self._check_kinematics(kinematics)
        self.model, self.alpha = load_or_solve(params, path)
        self.filter = DiscreteBeliefFilter(self.model.T, self.model.O)
        self.kinematics = kinematics
        self.reset()

    def reset(self) -> None:
        self.belief = self.filter.initial()
        self.last_action: int | None = None

    def observe(self, obs: PolicyInput) -> None:
        if self.last_action is not None:
            o = self.model.observation_index(obs.n_unobservable, obs.ped_detected)
            self.belief = self.filter.update(self.belief, self.last_action, o)
        if self.kinematics == "measured":
            self.belief = self._condition_on_kinematics(obs.speed_mps, obs.s_m)

    def scale(self, obs: PolicyInput) -> float:
        self.observe(obs)
        self.last_action = int(np.argmax(self.alpha @ self.belief))
        return float(self.model.actions[self.last_action])

    def crossing_probability(self) -> float:
        return float(self.belief[1::2].sum())

    @property
    def decision_period_s(self) -> float:
        return self.model.params.decision_period_s

    def _condition_on_kinematics(self, speed_mps: float, s_m: float) -> np.ndarray:
        m = self.model
        p_c = np.array([self.belief[0::2].sum(), self.belief[1::2].sum()])
        w_v = _grid_weights(speed_mps, 1.0, m.n_v)
        w_d = _grid_weights(s_m, m.params.d_step_m, m.n_d)
        return (w_v[:, None, None] * w_d[None, :, None] * p_c[None, None, :]).ravel()


def _grid_weights(x: float, step: float, n: int) -> np.ndarray:
    pos = min(max(x / step, 0.0), n - 1)
    lo = min(int(math.floor(pos)), n - 1)
    w = np.zeros(n)
    if lo == n - 1:
        w[lo] = 1.0
    else:
        w[lo], w[lo + 1] = 1.0 - (pos - lo), pos - lo
    return w


from policies.learned import PomdpPolicy  # noqa: E402  (they build on the classes above)
from policies.reach import ReachPolicy  # noqa: E402

POLICIES = {"oracle": OraclePolicy, "baseline": BaselinePolicy, "qmdp": QmdpPolicy, "reach": ReachPolicy,
            "pomdp": PomdpPolicy}


def make_policy(name: str, **settings) -> SpeedPolicy:
    if name not in POLICIES:
        raise ValueError(f"policy must be one of {', '.join(POLICIES)} (got {name!r})")
    return POLICIES[name].from_settings(**settings)


def parse_policy_spec(spec: str) -> tuple[str, dict, dict]:
    """``name[:key=value[:key=value...]]`` -> (name, the policy's settings, loop settings).

    Keys: ``count`` (whole, road, ego_lane: which unobservable count the policy sees; a loop setting) for any
    policy, and those the policy class declares in ``settings``: ``count_max``, ``n_bins`` for the baseline;
    ``kinematics`` and any CrosswalkPomdpParams field for QMDP. Examples: ``baseline:count_max=6000``,
    ``qmdp:kinematics=measured:p_cross=0.001``, ``baseline:count=ego_lane``.
    """
    name, *pairs = spec.strip().split(":")
    if name not in POLICIES:
        raise ValueError(f"policy must be one of {', '.join(POLICIES)} (got {name!r})")
    allowed = POLICIES[name].settings
    settings, loop = {}, {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise ValueError(f"policy {spec!r}: settings are key=value (got {pair!r})")
        if key == "count":
            loop["count"] = value
        elif key in allowed:
            settings[key] = allowed[key](value)
        else:
            keys = sorted(set(allowed) | {"count"})
            raise ValueError(f"policy {spec!r}: unknown setting {key!r} (allowed: {', '.join(keys)})")
    POLICIES[name].validate(**settings)
    return name, settings, loop
