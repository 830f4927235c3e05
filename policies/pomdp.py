"""The study's occluded-crosswalk POMDP (docs/policies.md) as sparse arrays.

States (V, D, C): speed V in {0, 1, ..., 10} m/s, distance along the path D in {0, 0.5, ..., 60} m, crossing event
C in {0, 1}: 11 x 121 x 2 = 2662 states, indexed ``s = (iv * n_d + id) * 2 + c``. Actions: speed scales
{0, 0.1, ..., 1.0}. Observations: the unobservable-tile count in 10 linear bins over [0, count_max], times
pedestrian detected no/yes: ``o = bin + 10 * detected``.

Dynamics over one decision period ``dt``: the speed follows the first-order response of proportional speed
control with gain ``k`` towards ``scale * v_des``,
``v' = v_t + (v - v_t) exp(-k dt)``, ``d' = d + v_t dt + (v - v_t)(1 - exp(-k dt)) / k``, and neither lands on the
coarse grid: the probability is split over the neighbouring grid points by linear interpolation in V and in D
(the car never reverses: v' >= 0, d' >= d). C is a Markov chain: a pedestrian starts crossing with probability
``p_cross`` per decision period and, once crossing, stands still (``p_cross_end`` = 0, the study) or finishes
with probability ``p_cross_end``.

Rewards (expected over the transition): +100 on reaching D = 60 m (the states at D = 60 are terminal, value 0);
-50 for a non-zero scale while C = 1 (not yielding); -5 while V > 6 m/s and C = 1 (driving fast while a crossing
pedestrian, unseen by construction of the POMDP, is there). Our reading of the study's "-5 for driving faster than
6 m/s while a crossing pedestrian cannot be seen": the POMDP state holds no visibility, so the penalty is charged
in the states where a crossing pedestrian exists.

Observation model (the study's): uniform over all 20 observations when C = 0; when C = 1 the ten "detected"
observations are favoured by 30 %: weight 1.3 against 1.0 for the ten others.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

MODEL_FORMAT = 1  # bump when the meaning of the arrays changes: older exports are then stale


@dataclass(frozen=True)
class CrosswalkPomdpParams:
    v_max_mps: float = 10.0          # speed grid 0..v_max step 1 (also the desired speed v_des)
    d_max_m: float = 60.0            # end of the path
    d_step_m: float = 0.5
    decision_period_s: float = 0.5
    speed_gain_per_s: float = 1.0    # proportional speed-control gain k (1/s)
    p_cross: float = 0.005           # per decision period, C: 0 -> 1
    p_cross_end: float = 0.0         # per decision period, C: 1 -> 0 (0: the pedestrian stands still)
    gamma: float = 0.95
    reward_goal: float = 100.0
    reward_not_yielding: float = -50.0
    reward_fast_unseen: float = -5.0
    fast_speed_mps: float = 6.0
    detect_favour: float = 0.3       # C = 1: "detected" observations weigh 1 + detect_favour
    count_max: float = 1800.0        # unobservable-tile count bin range
    n_count_bins: int = 10

    def __post_init__(self) -> None:
        checks = (("v_max_mps", 1.0, 40.0), ("d_max_m", 1.0, 500.0), ("d_step_m", 0.05, 5.0),
                  ("decision_period_s", 0.05, 5.0), ("speed_gain_per_s", 0.01, 20.0), ("p_cross", 0.0, 1.0),
                  ("p_cross_end", 0.0, 1.0), ("gamma", 0.0, 0.999999), ("detect_favour", 0.0, 10.0),
                  ("count_max", 1.0, 1e6), ("fast_speed_mps", 0.0, 40.0), ("n_count_bins", 1, 1000))
        for name, lo, hi in checks:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}] (got {v!r})")
        if abs(self.v_max_mps - round(self.v_max_mps)) > 1e-9:
            raise ValueError(f"v_max_mps must be a whole number of m/s (got {self.v_max_mps!r})")
        n = self.d_max_m / self.d_step_m
        if abs(n - round(n)) > 1e-9:
            raise ValueError(f"d_max_m must be a multiple of d_step_m (got {self.d_max_m!r}, {self.d_step_m!r})")

    def digest(self) -> str:
        """Identifies the model: a file solved for other parameters (or an older format) is stale."""
        blob = json.dumps({"format": MODEL_FORMAT, **asdict(self)}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


class CrosswalkPomdp:
    """The model: spaces, sparse transitions T, observations O, rewards R and terminal states."""

    def __init__(self, params: CrosswalkPomdpParams | None = None) -> None:
        self.params = p = params or CrosswalkPomdpParams()
        self.speeds = np.arange(0.0, p.v_max_mps + 0.5, 1.0)
        self.distances = np.round(np.arange(0.0, p.d_max_m + 0.5 * p.d_step_m, p.d_step_m), 9)
        self.actions = np.round(np.linspace(0.0, 1.0, 11), 10)
        self.n_v, self.n_d = len(self.speeds), len(self.distances)
        self.n_states = self.n_v * self.n_d * 2
        self.n_actions = len(self.actions)
        self.n_obs = 2 * p.n_count_bins
        iv, id_, c = np.meshgrid(np.arange(self.n_v), np.arange(self.n_d), np.arange(2), indexing="ij")
        self._iv, self._id, self._c = iv.ravel(), id_.ravel(), c.ravel()
        self.states = np.stack([self.speeds[self._iv], self.distances[self._id], self._c.astype(float)], axis=1)
        self.terminal = self._id == self.n_d - 1

    def state_index(self, iv, id_, c):
        return (np.asarray(iv) * self.n_d + np.asarray(id_)) * 2 + np.asarray(c)

    # -- transitions ----------------------------------------------------------------------------------------------
    @cached_property
    def T(self) -> sp.csr_matrix:
        """All transitions stacked: row ``a * n_states + s`` is T(. | s, a); shape (n_actions * n_states, n_states)."""
        p = self.params
        rows, cols, vals = [], [], []
        s_idx = np.arange(self.n_states)
        v = self.states[:, 0]
        d = self.states[:, 1]
        c = self._c
        decay = math.exp(-p.speed_gain_per_s * p.decision_period_s)
        for a, scale in enumerate(self.actions):
            v_t = scale * p.v_max_mps
            v_next = np.clip(v_t + (v - v_t) * decay, 0.0, p.v_max_mps)
            d_next = d + np.maximum(v_t * p.decision_period_s + (v - v_t) * (1.0 - decay) / p.speed_gain_per_s, 0.0)
            d_next = np.minimum(d_next, p.d_max_m)
            v_lo, v_hi, w_v = _split(v_next, 1.0, self.n_v)
            d_lo, d_hi, w_d = _split(d_next, p.d_step_m, self.n_d)
            c_stay = np.where(c == 0, 1.0 - p.p_cross, 1.0 - p.p_cross_end)
            for iv_n, wv in ((v_lo, 1.0 - w_v), (v_hi, w_v)):
                for id_n, wd in ((d_lo, 1.0 - w_d), (d_hi, w_d)):
                    for c_next, wc in ((c, c_stay), (1 - c, 1.0 - c_stay)):
                        w = wv * wd * wc
                        keep = (w > 0.0) & ~self.terminal
                        rows.append(a * self.n_states + s_idx[keep])
                        cols.append(self.state_index(iv_n, id_n, c_next)[keep])
                        vals.append(w[keep])
        # Terminal states are absorbing (their value is forced to zero by the solver).
        return stacked_transitions(rows, cols, vals, self.terminal, self.n_actions)

    # -- rewards ----------------------------------------------------------------------------------------------------
    @cached_property
    def R(self) -> np.ndarray:
        """Expected immediate reward R(s, a), shape (n_states, n_actions); zero in terminal states."""
        p = self.params
        reach = np.asarray(self.T[:, self.terminal].sum(axis=1)).reshape(self.n_actions, self.n_states).T
        R = p.reward_goal * reach
        crossing = self._c == 1
        R[crossing, 1:] += p.reward_not_yielding
        R[crossing & (self.states[:, 0] > p.fast_speed_mps), :] += p.reward_fast_unseen
        R[self.terminal, :] = 0.0
        return R

    # -- observations -----------------------------------------------------------------------------------------------
    @cached_property
    def O(self) -> np.ndarray:
        """O(o | s'), shape (n_states, n_obs); the same for every action."""
        p = self.params
        nb = p.n_count_bins
        O = np.full((self.n_states, self.n_obs), 1.0 / self.n_obs)
        crossing_row = np.concatenate([np.ones(nb), np.full(nb, 1.0 + p.detect_favour)])
        O[self._c == 1] = crossing_row / crossing_row.sum()
        return O

    def count_bin(self, n_unobservable: float) -> int:
        p = self.params
        return int(min(max(math.floor(n_unobservable / (p.count_max / p.n_count_bins)), 0), p.n_count_bins - 1))

    def observation_index(self, n_unobservable: float, ped_detected: bool) -> int:
        return self.count_bin(n_unobservable) + self.params.n_count_bins * int(bool(ped_detected))


def stacked_transitions(rows: list, cols: list, vals: list, terminal: np.ndarray, n_actions: int) -> sp.csr_matrix:
    """The stacked transition matrix (row ``a * n + s`` is T(. | s, a), n = len(terminal)) from the entries of the
    live states' rows (row, column, probability arrays; repeated entries add up), the terminal states absorbing in
    every action."""
    n = len(terminal)
    t_idx = np.flatnonzero(terminal)
    rows = [*rows, *(a * n + t_idx for a in range(n_actions))]
    cols, vals = [*cols, *[t_idx] * n_actions], [*vals, *[np.ones(t_idx.size)] * n_actions]
    T = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_actions * n, n))
    T.sum_duplicates()
    T.sort_indices()
    return T


def _split(x: np.ndarray, step: float, n: int):
    """Linear-interpolation split of values onto a grid 0, step, ..., (n-1) step: (lower index, upper, weight up)."""
    pos = np.clip(x / step, 0.0, n - 1)
    lo = np.minimum(np.floor(pos + 1e-9).astype(int), n - 1)
    hi = np.minimum(lo + 1, n - 1)
    w = np.where(hi > lo, pos - lo, 0.0)
    return lo, hi, np.clip(w, 0.0, 1.0)
