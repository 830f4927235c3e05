"""The discrete belief filter (the study's Algorithm 1, docs/policies.md).

b0 is uniform; after action a and observation o, b'(s') is proportional to O(o | s') sum_s T(s' | s, a) b(s).
When the observation has zero probability under the predicted belief (the normaliser is zero), the filter does
not divide by it: it keeps the prediction (the observation carries no usable information) and counts the event in
``zero_probability_updates``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


# id(T) -> (T, its transposed blocks): a model is loaded once per process, a filter is built per episode.
_TRANSPOSED: dict[int, tuple[sp.csr_matrix, list[sp.csr_matrix]]] = {}


def _transposed_blocks(T: sp.csr_matrix, n_states: int, n_actions: int) -> list[sp.csr_matrix]:
    """Per action, the transposed block T_a^T in CSR (prediction = T_a^T b is one sparse mat-vec), made once per
    transition matrix."""
    hit = _TRANSPOSED.get(id(T))
    if hit is None or hit[0] is not T:
        if len(_TRANSPOSED) >= 16:
            _TRANSPOSED.clear()
        hit = _TRANSPOSED[id(T)] = (T, [sp.csr_matrix(T[a * n_states:(a + 1) * n_states].T)
                                        for a in range(n_actions)])
    return hit[1]


class DiscreteBeliefFilter:
    def __init__(self, T: sp.csr_matrix, O: np.ndarray) -> None:
        self.n_states, self.n_obs = O.shape
        self.n_actions = T.shape[0] // self.n_states
        if T.shape != (self.n_actions * self.n_states, self.n_states):
            raise ValueError(f"T must have shape (n_actions * {self.n_states}, {self.n_states}) (got {T.shape})")
        self._Tt = _transposed_blocks(T, self.n_states, self.n_actions)
        self._O = np.ascontiguousarray(O.T)  # (n_obs, n_states): row o is O(o | .)
        self.zero_probability_updates = 0

    def initial(self) -> np.ndarray:
        return np.full(self.n_states, 1.0 / self.n_states)

    def predict(self, belief: np.ndarray, action: int) -> np.ndarray:
        return self._Tt[action] @ belief

    def update(self, belief: np.ndarray, action: int, observation: int) -> np.ndarray:
        if not 0 <= action < self.n_actions:
            raise ValueError(f"action must be in [0, {self.n_actions - 1}] (got {action!r})")
        if not 0 <= observation < self.n_obs:
            raise ValueError(f"observation must be in [0, {self.n_obs - 1}] (got {observation!r})")
        predicted = self.predict(belief, action)
        posterior = self._O[observation] * predicted
        total = posterior.sum()
        if not total > 0.0:
            self.zero_probability_updates += 1
            return predicted / predicted.sum()
        return posterior / total
