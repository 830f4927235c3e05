"""``qmdp``: the study's POMDP solved with QMDP, run with the study's discrete belief filter."""

from __future__ import annotations

import functools
from dataclasses import fields
from pathlib import Path

import numpy as np

from policies.base import PolicyInput, SpeedCommand, SpeedPolicy, grid_weights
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

    def updated_belief(self, obs: PolicyInput) -> np.ndarray:
        """The belief after the last action and this observation (the study's filter; ``kinematics="measured"``
        then conditions it on the measured speed and station)."""
        belief = self.belief
        if self.last_action is not None:
            o = self.model.observation_index(obs.n_unobservable, obs.ped_detected)
            belief = self.filter.update(belief, self.last_action, o)
        if self.kinematics == "measured":
            belief = self._condition_on_kinematics(belief, obs.speed_mps, obs.s_m)
        return belief

    def action(self, belief: np.ndarray) -> int:
        """QMDP's action for a belief: the best alpha vector's."""
        return int(np.argmax(self.alpha @ belief))

    def command(self, obs: PolicyInput) -> SpeedCommand:
        """Update the belief, act on it; the command carries the belief in a crossing for the log."""
        self.belief = self.updated_belief(obs)
        self.last_action = self.action(self.belief)
        return SpeedCommand(float(self.model.actions[self.last_action]), p_crossing=self.crossing_probability)

    def scale(self, obs: PolicyInput) -> float:
        return self.command(obs).scale

    @property
    def crossing_probability(self) -> float:
        """The belief that a pedestrian is crossing (C = 1)."""
        return float(self.belief[1::2].sum())

    @property
    def decision_period_s(self) -> float:
        return self.model.params.decision_period_s

    def _condition_on_kinematics(self, belief: np.ndarray, speed_mps: float, s_m: float) -> np.ndarray:
        m = self.model
        p_c = np.array([belief[0::2].sum(), belief[1::2].sum()])
        w_v = grid_weights(speed_mps, 1.0, m.n_v)
        w_d = grid_weights(s_m, m.params.d_step_m, m.n_d)
        return (w_v[:, None, None] * w_d[None, :, None] * p_c[None, None, :]).ravel()
