"""``qmdp``: the study's POMDP solved with QMDP, run with the study's discrete belief filter."""

from __future__ import annotations

import functools
import math
from dataclasses import fields
from pathlib import Path

import numpy as np

from policies.base import PolicyInput, SpeedPolicy, grid_weights
from policies.belief import DiscreteBeliefFilter
from policies.cache import QMDP_TOL, cache_dir, cached_alpha
from policies.pomdp import CrosswalkPomdp, CrosswalkPomdpParams
from policies.qmdp import solve_qmdp


def default_qmdp_path(params: CrosswalkPomdpParams) -> Path:
    return cache_dir() / f"qmdp-{params.digest()}.npz"


@functools.lru_cache(maxsize=8)
def _model(params: CrosswalkPomdpParams) -> CrosswalkPomdp:
    """One model per parameter set and process (its matrices are only ever read): a batch worker builds it once."""
    return CrosswalkPomdp(params)


def load_or_solve(params: CrosswalkPomdpParams | None = None, path: Path | None = None):
    """The model and its alpha vectors: read from ``path`` when it was solved for these parameters, otherwise
    solved now and written there (a missing or stale file is re-solved, never silently used).

    A cached file that cannot be read (truncated by a full disk or a kill, overwritten with something else) is
    re-solved and replaced, with one warning line (logged as WARNING on ``policies.cache``; with no logging
    configured Python prints the bare line on standard error). If the solution cannot be written back (a read-only
    cache), it is used unsaved, with a warning too."""
    model = _model(params or CrosswalkPomdpParams())
    path = Path(path) if path is not None else default_qmdp_path(model.params)
    return model, cached_alpha(model, path, model.params.digest(), "QMDP",
                               lambda: solve_qmdp(model.T, model.R, model.params.gamma, model.terminal, tol=QMDP_TOL))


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
        w_v = grid_weights(speed_mps, 1.0, m.n_v)
        w_d = grid_weights(s_m, m.params.d_step_m, m.n_d)
        return (w_v[:, None, None] * w_d[None, :, None] * p_c[None, None, :]).ravel()
