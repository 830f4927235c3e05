"""The position-aware crossing POMDP (docs/policies.md, "pomdp"), with an observation model learned in SUMO.

The study's model (``policies.pomdp``) measures distance along the whole path, charges the not-yielding penalty for
any non-zero speed anywhere while a pedestrian crosses, and assumes a uniform observation model, so its tile count
carries no information. This one:

- **States (V, X, C):** speed V in {0, 1, ..., v_max} m/s; X the front bumper's station relative to the near edge
  of the next crosswalk (from the map) on a grid from x_min to x_goal (``x_step_m``, finer, ``x_fine_step_m``, in
  the last ``x_fine_m`` before the near edge), where x_goal is the crosswalk's
  length plus the ego's (its rear bumper past the far edge: the goal, terminal); a car farther away than x_min is
  at x_min. C, the crossing event that matters for yielding: 0 nobody, 1 somebody about to step on (off the road
  within ``NEAR_M`` of the crosswalk), 2 somebody on it (``occ_cosim.sim.metrics.crosswalk_presence``). Indexed
  ``s = (iv * n_x + ix) * N_C + c``.
- **Actions:** speed scales {0, 0.1, ..., 1}, as the study's, and ``STOP``: a stop line at the crosswalk's near edge
  (a speed scale of 0 only lets the speed decay, by the P law, too slowly to stop short of a line at low speed).
- **Dynamics** over one decision period: the speed controller's law, proportional with gain ``speed_gain_per_s``
  towards ``scale x v_max`` within its acceleration cap and braking limit, or its stop profile for ``STOP``
  (integrated in small steps), split onto the grid by linear interpolation in V and X; C a Markov chain with the
  learned transition matrix (a pedestrian comes near, steps on, leaves).
- **Rewards:** ``reward_goal`` on reaching x_goal; ``reward_not_yielding`` when the front bumper crosses the near edge
  (X from below 0 to 0 or more) with somebody on the crosswalk (C = 2 after the step): from C = 1 (about to step on)
  that is the learned chance of stepping on within the period, from C = 0 nearly nothing.
- **Observations:** the learned model's (count bin, seen) pairs, seen = what the car sees at the crosswalk
  (``seen_at_crosswalk``: nobody, somebody near its kerb, somebody on it), O(o | X, C) from its distance bins (the
  same for every speed). The car knows its own speed and station: the policy conditions its belief on them (the
  belief that matters is the one in C), and FIB treats them as observed (``policies.fib.solve_fib_observed``).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from occ_cosim.core.params import check_ranges
from policies.pomdp import _split, stacked_transitions  # the same split onto a grid, the same assembly

MODEL_FORMAT = 7           # of the POMDP: bump when the meaning of its arrays changes
OBSERVATION_FORMAT = 2     # of the learned observation model's file
SUBSTEPS = 10              # the speed law's integration steps per decision period
STOP = -1.0                # the action "stop at the crosswalk's near edge" (a stop line, not a scale)


class StaleModelError(ValueError):
    """A learned observation model file that cannot be used: unreadable, of another format, or altered."""


N_C = 3                    # crossing event C: 0 nobody, 1 somebody about to step on, 2 somebody on the crosswalk
N_SEEN = 3                 # what the car sees at the crosswalk: 0 nobody, 1 somebody near its kerb, 2 somebody on it
NEAR_M = 2.0               # off the road this close to the crosswalk: about to step on (C = 1; seen: 1)


def seen_at_crosswalk(persons, crosswalk_box, road_box, near_m: float = NEAR_M) -> int:
    """What the car sees at a crosswalk (``N_SEEN`` classes) from the persons it sees (``PersonSeen``: centre and size
    in the path frame): 2 if one is on it, else 1 if one is off the road within ``near_m`` of it, else 0. The
    policy and the learner (``occ-cosim learn``) both call this, on the same input."""
    seen = 0
    for q in persons:
        if q.on_crosswalk:
            return 2
        on_road = road_box.s_min <= q.s_m <= road_box.s_max and road_box.l_min <= q.l_m <= road_box.l_max
        if on_road:
            continue
        ds = max(crosswalk_box.s_min - (q.s_m + 0.5 * q.length_m), (q.s_m - 0.5 * q.length_m) - crosswalk_box.s_max,
                 0.0)
        dl = max(crosswalk_box.l_min - (q.l_m + 0.5 * q.width_m), (q.l_m - 0.5 * q.width_m) - crosswalk_box.l_max,
                 0.0)
        if math.hypot(ds, dl) <= near_m:
            seen = 1
    return seen


def distance_bin(x_edges_m: np.ndarray, x_m):
    """The distance bin(s) of stations x (front bumper to the near edge) between the edges; outside, the first or
    last."""
    return np.clip(np.searchsorted(x_edges_m, x_m, side="right") - 1, 0, len(x_edges_m) - 2)


def count_bin(n_unobservable: float, count_max: float, n_bins: int) -> int:
    """The count's bin: ``n_bins`` linear bins over [0, count_max], the last one open."""
    return int(min(max(math.floor(n_unobservable * n_bins / count_max), 0), n_bins - 1))


@dataclass(frozen=True, eq=False)  # identity: it holds arrays, and a loaded file is one object per process
class ObservationModel:
    """P(count bin, seen | distance bin, C), learned by ``occ-cosim learn`` (or uniform, for tests).

    ``p_obs`` has shape (n_x_bins, N_C, N_SEEN x n_count_bins): distance bins with edges ``x_edges_m`` (front bumper
    to the near edge; a station outside falls in the first or last bin), C, observation ``bin + n_count_bins x
    seen`` (``seen_at_crosswalk``); the count is ``count`` (``whole``, ``road`` or ``ego_lane``) in
    ``n_count_bins`` linear bins over [0, ``count_max``]. ``p_c`` (N_C x N_C) is C's transition matrix per decision
    period, ``near_m`` the kerb distance of C = 1 and of seen = 1."""

    p_obs: np.ndarray
    x_edges_m: np.ndarray
    count: str
    count_max: float
    n_count_bins: int
    p_c: np.ndarray
    decision_period_s: float
    near_m: float = NEAR_M
    provenance: str = "{}"  # JSON: how it was learned

    def __post_init__(self) -> None:
        p = np.asarray(self.p_obs, dtype=float)
        if p.ndim != 3 or p.shape[1] != N_C or p.shape[2] != N_SEEN * self.n_count_bins \
                or len(self.x_edges_m) != p.shape[0] + 1:
            raise ValueError(f"ObservationModel.p_obs must have shape (len(x_edges_m) - 1, {N_C}, {N_SEEN} x "
                             f"n_count_bins) (got {p.shape})")
        if not (np.all(np.isfinite(p)) and np.all(p >= 0.0) and np.allclose(p.sum(axis=2), 1.0)):
            raise ValueError("ObservationModel.p_obs must hold probability distributions over the observations")
        c = np.asarray(self.p_c, dtype=float)
        if c.shape != (N_C, N_C) or not (np.all(c >= 0.0) and np.allclose(c.sum(axis=1), 1.0)):
            raise ValueError(f"ObservationModel.p_c must be a {N_C} x {N_C} transition matrix (got {c.shape})")

    @classmethod
    def uniform(cls, x_edges_m=(-40.0, 8.0), count: str = "road", count_max: float = 4260.0, n_count_bins: int = 10,
                p_c=((0.95, 0.05, 0.0), (0.2, 0.6, 0.2), (0.1, 0.0, 0.9)),
                decision_period_s: float = 0.5) -> "ObservationModel":
        n, n_o = len(x_edges_m) - 1, N_SEEN * n_count_bins
        return cls(np.full((n, N_C, n_o), 1.0 / n_o), np.asarray(x_edges_m, dtype=float), count, count_max,
                   n_count_bins, np.asarray(p_c, dtype=float), decision_period_s)

    def x_bin(self, x_m) -> np.ndarray:
        return distance_bin(self.x_edges_m, x_m)

    def observation_index(self, n_unobservable: float, seen: int) -> int:
        return count_bin(n_unobservable, self.count_max, self.n_count_bins) + self.n_count_bins * int(seen)

    def digest(self) -> str:
        h = hashlib.sha256()
        for a in (self.p_obs, self.x_edges_m, self.p_c):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(json.dumps([OBSERVATION_FORMAT, self.count, self.count_max, self.n_count_bins,
                             self.decision_period_s, self.near_m, self.provenance]).encode())
        return h.hexdigest()[:16]

    def save(self, path: Path) -> None:
        """As ``.npz`` without pickles, complete or absent, with the digest that ``load`` checks."""
        from occ_cosim.core.atomic import atomic_path

        with atomic_path(path) as tmp, open(tmp, "wb") as fh:  # a file, not a name: numpy would append .npz to it
            np.savez(fh, p_obs=self.p_obs, x_edges_m=self.x_edges_m, count=np.array(self.count),
                     count_max=np.float64(self.count_max), n_count_bins=np.int64(self.n_count_bins),
                     p_c=np.asarray(self.p_c, dtype=float), decision_period_s=np.float64(self.decision_period_s),
                     near_m=np.float64(self.near_m), provenance=np.array(self.provenance),
                     format=np.int64(OBSERVATION_FORMAT), digest=np.array(self.digest()))

    @classmethod
    def load(cls, path: Path) -> "ObservationModel":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                if "format" not in z.files or int(z["format"]) != OBSERVATION_FORMAT:
                    raise StaleModelError(f"{path}: a learned observation model of another format (expected "
                                          f"{OBSERVATION_FORMAT}); learn it again with occ-cosim learn")
                model = cls(np.array(z["p_obs"]), np.array(z["x_edges_m"]), str(z["count"]), float(z["count_max"]),
                            int(z["n_count_bins"]), np.array(z["p_c"]), float(z["decision_period_s"]),
                            float(z["near_m"]), str(z["provenance"]))
                digest = str(z["digest"])
        except StaleModelError:
            raise
        except Exception as exc:  # a missing, truncated or foreign file: one line, no traceback from the zip reader
            raise StaleModelError(f"{path}: not a learned observation model ({type(exc).__name__}: "
                                  f"{' '.join(str(exc).split())})") from None
        if model.digest() != digest:
            raise StaleModelError(f"{path}: its arrays do not match its digest (altered since it was learned)")
        return model


@dataclass(frozen=True)
class CrossingPomdpParams:
    v_max_mps: float = 10.0           # speed grid 0..v_max step 1 (also the desired speed)
    x_min_m: float = -40.0            # front bumper this far before the near edge, or farther
    x_step_m: float = 1.0
    x_fine_m: float = -6.0            # from here to the near edge the grid is finer: where the car stops short of it
    x_fine_step_m: float = 0.25       # (the stop margin is 1 m: on a 1 m grid half a stopped car is "on" the edge)
    crosswalk_length_m: float = 3.0   # along the path: our map's crosswalk (another map's may need another model)
    body_length_m: float = 4.6        # the ego's (occ_cosim.core.params.EgoBody)
    decision_period_s: float = 0.5
    speed_gain_per_s: float = 1.0     # the speed controller's (occ_cosim.vehicle.speed.SpeedParams.kp_per_s)
    a_accel_mps2: float = 2.0         # its acceleration cap
    a_brake_mps2: float = 7.0         # its braking limit
    a_comf_mps2: float = 2.5          # its stop profile's comfortable deceleration
    stop_margin_m: float = 1.0        # the front bumper stops this far before a stop line
    gamma: float = 0.95
    reward_goal: float = 100.0
    reward_not_yielding: float = -1000.0
    observation_digest: str = ""      # the learned observation model's: part of what identifies the model

    def __post_init__(self) -> None:
        check_ranges(self, (("v_max_mps", 1.0, 40.0), ("x_min_m", -500.0, -1.0), ("x_step_m", 0.1, 5.0),
                            ("x_fine_m", -500.0, 0.0), ("x_fine_step_m", 0.05, 5.0),
                            ("crosswalk_length_m", 0.5, 50.0), ("body_length_m", 1.0, 20.0),
                            ("decision_period_s", 0.05, 5.0), ("speed_gain_per_s", 0.01, 20.0),
                            ("a_accel_mps2", 0.1, 10.0), ("a_brake_mps2", 0.1, 15.0), ("a_comf_mps2", 0.1, 10.0),
                            ("stop_margin_m", 0.0, 20.0), ("gamma", 0.0, 0.999999),
                            ("reward_goal", 0.0, 1e6), ("reward_not_yielding", -1e7, 0.0)))
        if abs(self.v_max_mps - round(self.v_max_mps)) > 1e-9:
            raise ValueError(f"v_max_mps must be a whole number of m/s (got {self.v_max_mps!r})")

    @property
    def x_goal_m(self) -> float:
        """The rear bumper past the far edge, rounded up to the grid."""
        need = self.crosswalk_length_m + self.body_length_m
        return math.ceil(need / self.x_step_m - 1e-9) * self.x_step_m

    def digest(self) -> str:
        blob = json.dumps({"format": MODEL_FORMAT, **asdict(self)}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


class CrossingPomdp:
    """The model: spaces, the kinematic transitions K and C's chain (and their product T), O, R, terminal states."""

    def __init__(self, observation: ObservationModel, params: CrossingPomdpParams | None = None) -> None:
        p = params or CrossingPomdpParams()
        if abs(observation.decision_period_s - p.decision_period_s) > 1e-9:
            raise ValueError(f"the observation model was learned for decisions every {observation.decision_period_s:g}"
                             f" s, the POMDP decides every {p.decision_period_s:g} s")
        self.params = p = replace(p, observation_digest=observation.digest())
        self.observation = observation
        self.speeds = np.arange(0.0, p.v_max_mps + 0.5, 1.0)
        fine = max(p.x_fine_m, p.x_min_m)
        self.positions = np.round(np.concatenate([
            np.arange(p.x_min_m, fine - 1e-9, p.x_step_m), np.arange(fine, -1e-9, p.x_fine_step_m),
            np.arange(0.0, p.x_goal_m + 1e-9, p.x_step_m)]), 9)
        n_x = len(self.positions)
        # Speed scales, then the stop line at the crosswalk's near edge (STOP, exported as -1).
        self.actions = np.append(np.round(np.linspace(0.0, 1.0, 11), 10), STOP)
        self.n_v, self.n_x = len(self.speeds), n_x
        self.n_k = self.n_v * self.n_x                       # kinematic cells (V, X), k = iv * n_x + ix
        self.n_states = N_C * self.n_k
        self.n_actions = len(self.actions)
        self.n_obs = N_SEEN * observation.n_count_bins
        iv, ix, c = np.meshgrid(np.arange(self.n_v), np.arange(self.n_x), np.arange(N_C), indexing="ij")
        self._iv, self._ix, self._c = iv.ravel(), ix.ravel(), c.ravel()
        self.states = np.stack([self.speeds[self._iv], self.positions[self._ix], self._c.astype(float)], axis=1)
        self.terminal_k = (np.arange(self.n_k) % self.n_x) == self.n_x - 1
        self.terminal = np.repeat(self.terminal_k, N_C)
        self.P_c = np.asarray(observation.p_c, dtype=float)

    # -- kinematics -------------------------------------------------------------------------------------------------
    def _step(self, v: np.ndarray, x: np.ndarray, action: float) -> tuple[np.ndarray, np.ndarray]:
        """Speed and distance run after one decision period: the speed law towards scale x v_max, or, for STOP, the
        speed controller's stop at the near edge (its comfortable curve sqrt(2 a_comf (d - margin)) with the curve's
        own deceleration fed forward, and at least the braking that stops the car before the stop line when above
        it; a car more than 0.5 m past the near edge drives on, as the loop drops the stop there)."""
        p = self.params
        dt = p.decision_period_s / SUBSTEPS
        v = v.astype(float).copy()
        x = x.astype(float).copy()
        run = np.zeros_like(v)
        for _ in range(SUBSTEPS):
            if action == STOP:
                d = -x - p.stop_margin_m                      # to where the front bumper stops
                stopping = x <= 0.5                           # the loop drops a stop 0.5 m behind the bumper
                v_des = np.where(stopping, np.sqrt(2.0 * p.a_comf_mps2 * np.maximum(d, 0.0)), p.v_max_mps)
                ff = np.where(stopping & (v_des > 0.0), -p.a_comf_mps2, 0.0)
                a = p.speed_gain_per_s * (v_des - v) + ff
                late = stopping & (v > v_des)
                a = np.where(late, np.minimum(a, -v * v / (2.0 * np.maximum(-x, 0.05))), a)
            else:
                a = p.speed_gain_per_s * (action * p.v_max_mps - v)
            a = np.clip(a, -p.a_brake_mps2, p.a_accel_mps2)
            v_new = np.clip(v + a * dt, 0.0, p.v_max_mps)
            step = 0.5 * (v + v_new) * dt
            run += step
            x += step
            v = v_new
        return v, run

    @cached_property
    def K(self) -> sp.csr_matrix:
        """Kinematic transitions stacked: row ``a * n_k + k`` is K(. | k, a); terminal cells absorb."""
        p = self.params
        k_idx = np.arange(self.n_k)
        v = self.speeds[k_idx // self.n_x]
        x = self.positions[k_idx % self.n_x]
        rows, cols, vals = [], [], []
        live = ~self.terminal_k
        for a, action in enumerate(self.actions):
            v_next, run = self._step(v, x, action)
            x_next = np.minimum(x + run, p.x_goal_m)
            v_lo, v_hi, w_v = _split(v_next, 1.0, self.n_v)
            x_lo, x_hi, w_x = _split_on(x_next, self.positions)
            for iv_n, wv in ((v_lo, 1.0 - w_v), (v_hi, w_v)):
                for ix_n, wx in ((x_lo, 1.0 - w_x), (x_hi, w_x)):
                    w = wv * wx
                    keep = (w > 0.0) & live
                    rows.append(a * self.n_k + k_idx[keep])
                    cols.append((iv_n * self.n_x + ix_n)[keep])
                    vals.append(w[keep])
        return stacked_transitions(rows, cols, vals, self.terminal_k, self.n_actions)

    @cached_property
    def T(self) -> sp.csr_matrix:
        """All transitions stacked, row ``a * n_states + s`` is T(. | s, a): K times C's chain (terminal states
        absorb, C kept)."""
        live = sp.diags(np.tile(~self.terminal, self.n_actions).astype(float))
        absorb = sp.vstack([sp.diags(self.terminal.astype(float))] * self.n_actions)  # C kept there
        T = (live @ sp.kron(self.K, sp.csr_matrix(self.P_c)) + absorb).tocsr()
        T.eliminate_zeros()
        T.sort_indices()
        return T

    # -- rewards ----------------------------------------------------------------------------------------------------
    @cached_property
    def R(self) -> np.ndarray:
        """Expected immediate reward R(s, a), shape (n_states, n_actions); zero in terminal states."""
        p = self.params
        K = self.K
        x_next = self.positions[K.indices % self.n_x]
        k_of_row = np.repeat(np.arange(K.shape[0]), np.diff(K.indptr)) % self.n_k
        x_now = self.positions[k_of_row % self.n_x]
        goal = sp.csr_matrix((K.data * self.terminal_k[K.indices], K.indices, K.indptr), shape=K.shape)
        enter = sp.csr_matrix((K.data * ((x_now < 0.0) & (x_next >= 0.0)), K.indices, K.indptr), shape=K.shape)
        p_goal = np.asarray(goal.sum(axis=1)).reshape(self.n_actions, self.n_k)     # (A, n_k)
        p_enter = np.asarray(enter.sum(axis=1)).reshape(self.n_actions, self.n_k)
        R = np.zeros((self.n_actions, self.n_k, N_C))
        R += p.reward_goal * p_goal[:, :, None]
        R += p.reward_not_yielding * p_enter[:, :, None] * self.P_c[None, None, :, 2]  # somebody on it as it enters
        R[:, self.terminal_k, :] = 0.0
        return R.reshape(self.n_actions, self.n_states).T.copy()

    # -- observations -----------------------------------------------------------------------------------------------
    @cached_property
    def O(self) -> np.ndarray:
        """O(o | s'), shape (n_states, n_obs): the learned model at the state's distance bin and C."""
        xb = self.observation.x_bin(self.positions[self._ix])
        return np.ascontiguousarray(self.observation.p_obs[xb, self._c])

    def arrays_digest(self) -> str:
        """A digest of the matrices themselves (K, R, O): a change to how they are built makes solved alphas stale
        even where nobody bumped ``MODEL_FORMAT``."""
        h = hashlib.sha256()
        for a in (self.K.data, self.K.indices, self.K.indptr, self.R, self.O, self.P_c):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:16]

    def position_index(self, x_m: float) -> float:
        """The (fractional) grid position of station x relative to the near edge, clipped to the grid."""
        lo, hi, w = _split_on(np.array([float(x_m)]), self.positions)
        return float(lo[0] + w[0])


def _split_on(x: np.ndarray, grid: np.ndarray):
    """Linear-interpolation split of values onto an increasing, possibly uneven grid: (lower index, upper, weight
    up); values outside the grid go to its ends."""
    n = len(grid)
    lo = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, n - 1)
    hi = np.minimum(lo + 1, n - 1)
    span = np.where(hi > lo, grid[hi] - grid[lo], 1.0)
    w = np.where(hi > lo, np.clip((x - grid[lo]) / span, 0.0, 1.0), 0.0)
    return lo, hi, w
