"""The lateral MPC's QP condensed onto the steer plan and solved by DAQP's dual active-set method (docs/model.md).

The sparse QP of ``occ_cosim.vehicle.mpc`` (states, steer and slacks as variables, the dynamics as equality rows)
has 248 variables and 464 rows. Its states are affine in the steer plan, q_k = c_k + S_k delta (``condense``), so
the same problem has the 31 steer values as its only variables: a dense QP with 120 rows (slew hard; the
environmental, rear-slip and yaw-rate envelopes soft). DAQP softens a row with an exact linear penalty on its
violation (its soft constraints with linear weights), which is what the sparse QP's slacks are: one slack shared
by a row's two sides costs what DAQP charges for the side violated. Where the envelope is empty (an obstacle on each
side closer than the car's width) the shared slack puts the car midway; the row is then bounded on both sides by
that midpoint, whose penalty, |e - mid|, differs from the shared slack's only by a constant.

DAQP keeps its working set between solves, so each solve starts from the last plan's active constraints: a few
iterations, each a rank-one update of a 31 x 31 factorisation. Its solution is exact (to rounding), where OSQP's is
within its tolerances.
"""

from __future__ import annotations

import numpy as np

from occ_cosim.core import compiled

__all__ = ["CondensedQp"]

SOFT = 8               # DAQP's sense flag for a soft row
_RHO_SOFT = 1e8        # DAQP's reciprocal quadratic weight on soft violations: the linear weight governs
_INF = 1e30            # DAQP's "no bound"


class CondensedQp:
    """The condensed QP of one horizon length, set up on the first solve and updated in place afterwards."""

    def __init__(self, n_steps: int) -> None:
        import daqp  # imported here: a user who selects OSQP does not need it loaded

        self._daqp = daqp
        self.n_steps, self.n_nodes = n_steps, n_steps + 1
        n, ns = self.n_nodes, n_steps
        # Rows of A: slew (hard), then per node 1..n_steps env, slip, yaw (soft); the steer bounds are simple bounds.
        self.n_rows = 4 * ns
        self.H, self.f = np.zeros((n, n)), np.zeros(n)
        self.A = np.zeros((self.n_rows, n))
        idx = np.arange(ns)
        self.A[idx, idx] = -1.0
        self.A[idx, idx + 1] = 1.0
        self.upper = np.full(n + self.n_rows, _INF)
        self.lower = np.full(n + self.n_rows, -_INF)
        self.sense = np.zeros(n + self.n_rows, dtype=np.intc)
        self.sense[n + ns:] = SOFT
        self.weights = np.zeros(n + self.n_rows)  # linear penalty per unit violation of each soft row
        self.rho = np.full(n + self.n_rows, _RHO_SOFT)
        self._model = None
        self.iterations = 0

    def solve(self) -> tuple[np.ndarray, int]:
        """Solve with the H, f, A, bounds and weights written since the last call; returns (steer plan, DAQP's exit
        flag: 1 optimal, 2 optimal with a soft row violated, negative failed). A warm solve that fails is tried once
        more from a fresh set-up (its working set may be what failed); after a failure the next solve sets up
        afresh."""
        warm = self._model is not None
        x, flag = self._solve_once()
        if flag <= 0 and warm:
            self._model = None
            x, flag = self._solve_once()
        if flag <= 0:
            self._model = None
        return x, flag

    def _solve_once(self) -> tuple[np.ndarray, int]:
        # The buffers are allocated once in their shapes: DAQP's update skips an array of another shape silently.
        if self._model is None:
            self._model = self._daqp.Model()
            flag, _ = self._model.setup(self.H, self.f, self.A, self.upper, self.lower, self.sense)
        else:
            flag = self._model.update(H=self.H, f=self.f, A=self.A, bupper=self.upper, blower=self.lower)
        if flag < 0:
            return np.full(self.n_nodes, np.nan), int(flag)
        self._model.soft_weights(rho_l=self.rho, rho_u=self.rho, w_l=self.weights, w_u=self.weights)
        x, _, flag, info = self._model.solve()
        self.iterations = int(info["iterations"])
        return x, int(flag)


def condense(phi: np.ndarray, g0: np.ndarray, g1: np.ndarray, gamma: np.ndarray,
             q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, c): the states at every node as q_k = c_k + S_k delta, S (nodes, 4, nodes), c (nodes, 4), from the step
    matrices (q_{k+1} = phi q_k + g0 delta_k + g1 delta_{k+1} + gamma) and the measured state q0."""
    return compiled.condense(phi, g0, g1, gamma, np.ascontiguousarray(q0, dtype=float))
