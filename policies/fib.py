"""The fast informed bound (FIB; Hauskrecht 2000, "Value-function approximations for partially observable Markov
decision processes"): QMDP's value iteration with the observation inside the max,

    Q(s, a) = R(s, a) + gamma sum_o max_a' sum_s' O(o | s') T(s' | s, a) Q(s', a'),

an upper bound on the optimal value that is tighter than QMDP's (QMDP puts the max over a' outside the sum over s',
as if the state were known after one step; FIB only as if the observation were) and values what observations
reveal. Its Q columns are alpha vectors, exported like QMDP's (``policies.qmdp.save_npz``).

``solve_fib`` works on any tabular POMDP (stacked sparse T, row ``a * n + s`` is T(. | s, a); O of shape (n, |O|)).
``solve_fib_observed`` is the same bound for a state (k, h) whose part k the agent observes (its own speed and
station) and part h it does not (the crossing event), with k's transitions K and h's chain P_h independent and
O(o | k', h'): the observation is then (k', o), and since K(k' | k, a) >= 0 comes out of the max,

    Q(k, h, a) = R + gamma sum_k' K(k' | k, a) sum_o max_a' sum_h' P_h(h' | h) O(o | k', h') Q(k', h', a'),

a few dense array operations per iteration instead of one sparse product per observation.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from policies.qmdp import NotConvergedError, QmdpSolution


def _check_gamma(gamma: float) -> None:
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1) (got {gamma!r})")


def solve_fib(T: sp.csr_matrix, R: np.ndarray, O: np.ndarray, gamma: float, terminal: np.ndarray | None = None,
              tol: float = 1e-6, max_iterations: int = 100_000) -> QmdpSolution:
    """FIB on a tabular POMDP, iterated until max |Q_k+1 - Q_k| < tol (``NotConvergedError`` otherwise)."""
    n_s, n_a = R.shape
    if T.shape != (n_a * n_s, n_s):
        raise ValueError(f"T must have shape ({n_a * n_s}, {n_s}) (got {T.shape})")
    _check_gamma(gamma)
    if O.shape[0] != n_s:
        raise ValueError(f"O must have {n_s} rows, one per state (got {O.shape})")
    terminal = np.zeros(n_s, dtype=bool) if terminal is None else np.asarray(terminal, dtype=bool)
    t0 = time.perf_counter()
    T = sp.csr_matrix(T)
    # T with each column s' weighted by O(o | s'), one matrix per observation.
    weighted = [T @ sp.diags(O[:, o]) for o in range(O.shape[1])]
    Q = np.zeros((n_a, n_s))
    for it in range(1, max_iterations + 1):
        future = sum(np.asarray(M @ Q.T).max(axis=1) for M in weighted).reshape(n_a, n_s)
        Q_new = R.T + gamma * future
        Q_new[:, terminal] = 0.0
        residual = float(np.max(np.abs(Q_new - Q)))
        Q = Q_new
        if residual < tol:
            return QmdpSolution(Q, Q.max(axis=0), residual, it, time.perf_counter() - t0)
    raise NotConvergedError(f"FIB did not reach the residual {tol:g} in {max_iterations} iterations "
                            f"(last residual {residual:.3g})")


def solve_fib_observed(K: sp.csr_matrix, P_h: np.ndarray, O: np.ndarray, R: np.ndarray, gamma: float,
                       terminal_k: np.ndarray | None = None, tol: float = 1e-6,
                       max_iterations: int = 100_000) -> QmdpSolution:
    """FIB for states s = k * n_h + h with k observed: K stacked (row ``a * n_k + k`` is K(. | k, a)), P_h (n_h, n_h),
    O (n_k * n_h, |O|) and R (n_k * n_h, |A|) in that state order. The alphas are over the full states."""
    n_h = P_h.shape[0]
    n_s, n_a = R.shape
    n_k = n_s // n_h
    if n_k * n_h != n_s or K.shape != (n_a * n_k, n_k):
        raise ValueError(f"K must have shape ({n_a} x n_k, n_k) with n_k x {n_h} = {n_s} states (got {K.shape})")
    _check_gamma(gamma)
    terminal_k = np.zeros(n_k, dtype=bool) if terminal_k is None else np.asarray(terminal_k, dtype=bool)
    t0 = time.perf_counter()
    O3 = O.reshape(n_k, n_h, -1)                       # O(o | k', h')
    n_o = O3.shape[2]
    # The weights of Q(k', ., a') for each (h, o), fixed: C[k', h', (h, o)] = P_h(h' | h) O(o | k', h').
    C = np.einsum("hH,kHo->kHho", P_h, O3).reshape(n_k, n_h, n_h * n_o)
    R3 = R.T.reshape(n_a, n_k, n_h)
    K = sp.csr_matrix(K)
    Q = np.zeros((n_a, n_k, n_h))
    for it in range(1, max_iterations + 1):
        # Per k': (a', h') @ (h', (h, o)), the max over a', the sum over o.
        G = np.matmul(Q.transpose(1, 0, 2), C)         # (k', a', h x o)
        W = G.max(axis=1).reshape(n_k, n_h, n_o).sum(axis=2)   # (k', h)
        Q_new = R3 + gamma * np.asarray(K @ W).reshape(n_a, n_k, n_h)
        Q_new[:, terminal_k, :] = 0.0
        residual = float(np.max(np.abs(Q_new - Q)))
        Q = Q_new
        if residual < tol:
            alpha = Q.reshape(n_a, n_s)
            return QmdpSolution(alpha, alpha.max(axis=0), residual, it, time.perf_counter() - t0)
    raise NotConvergedError(f"FIB did not reach the residual {tol:g} in {max_iterations} iterations "
                            f"(last residual {residual:.3g})")
