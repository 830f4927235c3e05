"""Solved models kept on disk and per process: alpha vectors exported once per model digest and solver, read back
by every later run and batch worker (a stale file is re-solved, never silently used)."""

from __future__ import annotations

import functools
import logging
import os
from pathlib import Path

import numpy as np

from policies.qmdp import CorruptExportError, load_alpha, save_npz

log = logging.getLogger(__name__)

QMDP_TOL = 1e-6  # the Bellman residual every solve is run to


def cache_dir() -> Path:
    """Where solved models are kept: ``$OCC_COSIM_CACHE``, else ``~/.cache/occ-cosim``."""
    return Path(os.environ.get("OCC_COSIM_CACHE", Path.home() / ".cache" / "occ-cosim"))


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
