"""QMDP (after QMDP.jl): value iteration on the fully observable MDP, Q columns as alpha vectors.

``solve_qmdp`` works on any tabular problem given as stacked sparse transitions (row ``a * n + s`` is T(. | s, a)),
expected rewards R (n x |A|), a discount and a terminal mask. It iterates ``Q = R + gamma T V`` with V forced to zero
in terminal states until the Bellman residual max|V_k+1 - V_k| falls below ``tol``, and raises
``NotConvergedError`` instead of returning an unconverged policy.
"""

from __future__ import annotations

import json
import os
import time
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp


class NotConvergedError(RuntimeError):
    pass


class CorruptExportError(ValueError):
    """A ``qmdp.npz`` that exists but cannot be read back (truncated, overwritten, not an export): one line naming
    the file and what is wrong with it."""


@dataclass(frozen=True)
class QmdpSolution:
    alpha: np.ndarray        # (n_actions, n_states): alpha_a(s) = Q(s, a)
    value: np.ndarray        # (n_states,) V(s) = max_a Q(s, a)
    residual: float          # final Bellman residual max|V_k+1 - V_k|
    iterations: int
    solve_s: float

    def action(self, belief: np.ndarray) -> int:
        """argmax_a alpha_a . b (the lowest index on ties)."""
        return int(np.argmax(self.alpha @ belief))

    def value_of(self, belief: np.ndarray) -> float:
        return float(np.max(self.alpha @ belief))

    def bellman_residual(self, T: sp.csr_matrix, R: np.ndarray, gamma: float, terminal: np.ndarray) -> float:
        """max |alpha - (R + gamma T max_a alpha)|: how far the exported alphas are from the Bellman equation."""
        return float(np.max(np.abs(self.alpha - _q_backup(T, R, gamma, terminal, self.alpha.max(axis=0)))))


def _q_backup(T, R, gamma, terminal, V):
    n_s, n_a = R.shape
    Q = R.T + gamma * (T @ V).reshape(n_a, n_s)
    Q[:, terminal] = 0.0
    return Q


def solve_qmdp(T: sp.csr_matrix, R: np.ndarray, gamma: float, terminal: np.ndarray | None = None,
               tol: float = 1e-6, max_iterations: int = 100_000) -> QmdpSolution:
    n_s, n_a = R.shape
    if T.shape != (n_a * n_s, n_s):
        raise ValueError(f"T must have shape ({n_a * n_s}, {n_s}) (got {T.shape})")
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1) (got {gamma!r})")
    terminal = np.zeros(n_s, dtype=bool) if terminal is None else np.asarray(terminal, dtype=bool)
    t0 = time.perf_counter()
    T = sp.csr_matrix(T)
    V = np.zeros(n_s)
    for it in range(1, max_iterations + 1):
        Q = _q_backup(T, R, gamma, terminal, V)
        V_new = Q.max(axis=0)
        residual = float(np.max(np.abs(V_new - V)))
        V = V_new
        if residual < tol:
            # One more backup so that the exported alphas are consistent with the returned V.
            Q = _q_backup(T, R, gamma, terminal, V)
            return QmdpSolution(Q, Q.max(axis=0), residual, it, time.perf_counter() - t0)
    raise NotConvergedError(f"value iteration did not reach the Bellman residual {tol:g} in {max_iterations} "
                            f"iterations (last residual {residual:.3g})")


def save_npz(path: Path, model, solution: QmdpSolution, tol: float, digest: str | None = None,
             solver: str = "qmdp") -> None:
    """Export alphas and the model without pickles (docs/policies.md): another tool can check them. ``digest``
    identifies the export (default: the model's parameters' digest), ``solver`` says which solver made it."""
    T = model.T
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.tmp-{os.getpid()}.npz")  # unique: workers may solve at once
    try:
        np.savez(tmp, alpha=solution.alpha, gamma=np.float64(model.params.gamma), R=model.R, O=model.O,
                 T_data=T.data, T_indices=T.indices, T_indptr=T.indptr, T_shape=np.array(T.shape, dtype=np.int64),
                 states=model.states, actions=model.actions, terminal=model.terminal,
                 residual=np.float64(solution.residual), tol=np.float64(tol),
                 iterations=np.int64(solution.iterations),
                 params_json=np.array(json.dumps(model.params.__dict__, sort_keys=True)),
                 solver=np.array(solver), model_digest=np.array(digest or model.params.digest()))
        tmp.replace(path)  # complete or absent
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_alpha(path: Path, digest: str, shape: tuple[int, int] | None = None) -> np.ndarray | None:
    """The alphas of an export made for the model with ``digest``; None when missing or stale (made for another
    model). A file that exists but is unreadable (truncated, garbage, not an npz, alphas of the wrong shape or not
    finite) raises ``CorruptExportError``: the caller re-solves, it never gets a traceback from the zip reader."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
        if head != b"PK\x03\x04":  # empty, garbage, a bare .npy array: np.load would try it as a pickle
            raise ValueError("not an npz archive" + ("" if head else " (an empty file)"))
        with np.load(path, allow_pickle=False) as z:
            if "model_digest" not in z.files or str(z["model_digest"]) != digest:
                return None
            alpha = np.array(z["alpha"])
    except (OSError, ValueError, EOFError, KeyError, TypeError, zipfile.BadZipFile, zlib.error) as exc:
        raise CorruptExportError(f"{path}: unreadable ({type(exc).__name__}: {_one_line(exc)})") from None
    if alpha.ndim != 2 or alpha.dtype.kind != "f" or (shape is not None and alpha.shape != tuple(shape)) \
            or not np.all(np.isfinite(alpha)):
        raise CorruptExportError(f"{path}: unreadable (alpha has shape {alpha.shape} and dtype {alpha.dtype}; "
                                 f"expected finite floats of shape {shape})")
    return alpha


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or "no message"
