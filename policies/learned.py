"""``pomdp``: the position-aware crossing POMDP with the observation model learned in SUMO (docs/policies.md,
"pomdp"), solved offline by QMDP (``pomdp``) or the fast informed bound (``pomdp:solver=fib``), run online with the
study's discrete belief filter.

Every decision period (0.5 s) the policy finds the next crosswalk on the map that the ego has not cleared, updates its
belief with the observation (the learned model's count and the detection flag) after its last action, conditions
the belief on its own measured speed and station relative to the crosswalk (the car knows them; what it does not know
is C), and takes argmax_a alpha_a . b. With no crosswalk ahead it drives at full speed. The solved alphas are
cached like the study's QMDP (``~/.cache/occ-cosim``, or ``OCC_COSIM_CACHE``), keyed by the model's digest (which
includes the learned file's) and the solver; the learned file itself is checked against its own digest and format.
"""

from __future__ import annotations

import functools
import hashlib
import os
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from occ_cosim.core.params import EgoBody
from policies.belief import DiscreteBeliefFilter
from policies.crossing_pomdp import (N_C, STOP, CrossingPomdp, CrossingPomdpParams, ObservationModel, StaleModelError,
                                     seen_at_crosswalk)
from policies.fib import solve_fib_observed
from policies.qmdp import solve_qmdp
from policies.cache import QMDP_TOL, cached_alpha
from policies.base import PolicyInput, SpeedCommand, SpeedPolicy, grid_weights as _grid_weights

DEFAULT_OBSERVATION_MODEL = Path(__file__).parent / "data" / "crossing_observation.npz"
SOLVERS = ("qmdp", "fib")
_PARAM_SETTINGS = ("gamma", "reward_goal", "reward_not_yielding", "v_max_mps", "x_min_m", "x_step_m", "x_fine_m",
                   "x_fine_step_m")


@functools.lru_cache(maxsize=8)
def _observation(path: str, mtime_ns: int, size: int) -> ObservationModel:
    return ObservationModel.load(Path(path))


def load_observation(path: Path | None = None) -> ObservationModel:
    """The learned observation model at ``path`` (default: the one shipped with the package), read once per process
    for the file as it is now."""
    path = Path(path or DEFAULT_OBSERVATION_MODEL)
    try:
        st = path.stat()
    except OSError:
        raise StaleModelError(f"{path}: no learned observation model there (learn one with occ-cosim learn)") \
            from None
    return _observation(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=8)
def _crossing_model(observation: ObservationModel, params: CrossingPomdpParams) -> CrossingPomdp:
    return CrossingPomdp(observation, params)


def export_digest(model: CrossingPomdp, solver: str) -> str:
    """Identifies a solved export: the model's parameters (with the learned file's digest), its matrices and the
    solver."""
    return hashlib.sha256(f"{model.params.digest()}:{model.arrays_digest()}:{solver}".encode()).hexdigest()[:16]


def default_path(model: CrossingPomdp, solver: str) -> Path:
    cache = Path(os.environ.get("OCC_COSIM_CACHE", Path.home() / ".cache" / "occ-cosim"))
    return cache / f"pomdp-{solver}-{export_digest(model, solver)}.npz"


def solve(model: CrossingPomdp, solver: str):
    """The model solved now by ``solver`` (qmdp or fib)."""
    p = model.params
    if solver == "qmdp":
        return solve_qmdp(model.T, model.R, p.gamma, model.terminal, tol=QMDP_TOL)
    return solve_fib_observed(model.K, model.P_c, model.O, model.R, p.gamma, model.terminal_k, tol=QMDP_TOL)


def load_or_solve(solver: str = "qmdp", observation: ObservationModel | None = None,
                  params: CrossingPomdpParams | None = None, path: Path | None = None):
    """The model and its alphas, from the cache when solved for exactly this model and solver, else solved now."""
    model = _crossing_model(observation or load_observation(), params or CrossingPomdpParams())
    path = Path(path) if path is not None else default_path(model, solver)
    alpha = cached_alpha(model, path, export_digest(model, solver), f"pomdp ({solver})",
                         lambda: solve(model, solver), solver=solver)
    return model, alpha


class PomdpPolicy(SpeedPolicy):
    name = "pomdp"
    settings = {"solver": str, "model": str,
                **{f.name: float for f in fields(CrossingPomdpParams) if f.name in _PARAM_SETTINGS}}

    @classmethod
    def validate(cls, **settings) -> None:  # without solving
        cls._check_solver(settings.get("solver", "qmdp"))
        try:
            load_observation(settings.get("model"))
        except StaleModelError as exc:
            raise ValueError(f"model: {exc}") from None
        CrossingPomdpParams(**{k: v for k, v in settings.items() if k in _PARAM_SETTINGS})

    @staticmethod
    def _check_solver(solver: str) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)} (got {solver!r})")

    def __init__(self, solver: str = "qmdp", model: str | None = None, **params) -> None:
        self._check_solver(solver)
        # The model is solved here, before any loop (a batch's parent solves it into the cache for its workers), for
        # the project's car; the loop's car is checked against it at each decision.
        body = EgoBody()
        base = CrossingPomdpParams(body_length_m=body.length_m)
        self.model, self.alpha = load_or_solve(solver, load_observation(model), replace(base, **params))
        self.filter = DiscreteBeliefFilter(self.model.T, self.model.O)
        self._default_body = body
        self.reset()

    def reset(self) -> None:
        self.belief = self.filter.initial()
        self.last_action: int | None = None
        self._crosswalk = None  # the one the belief is about

    @property
    def decision_period_s(self) -> float:
        return self.model.params.decision_period_s

    def scale(self, obs: PolicyInput) -> float:
        return self.command(obs).scale

    def command(self, obs: PolicyInput) -> SpeedCommand:
        body = obs.car.body if obs.car is not None else self._default_body
        if abs(body.length_m - self.model.params.body_length_m) > 1e-9:
            raise ValueError(f"pomdp: its model is for a car {self.model.params.body_length_m:g} m long; this car is "
                             f"{body.length_m:g} m")
        front = obs.s_m + body.cg_to_front_m
        cw = None if obs.roadmap is None else obs.roadmap.next_crosswalk(front, body.length_m)
        x = None if cw is None else front - cw.near_s_m
        if x is None or x >= self.model.params.x_goal_m:  # no crosswalk ahead: the last belief is what it holds
            self.last_action = None
            return SpeedCommand(1.0, p_crossing=self.crossing_probability)
        if cw is not self._crosswalk:  # a new crosswalk: the belief starts again from b0
            self._crosswalk, self.belief, self.last_action = cw, self.filter.initial(), None
        m = self.model
        n = (obs.counts or {}).get(m.observation.count, obs.n_unobservable)
        seen = seen_at_crosswalk(obs.persons, cw.box, obs.roadmap.road, m.observation.near_m)
        o = m.observation.observation_index(n, seen)
        # The car knows its speed and station: the belief that matters is the one in C, held at the measured cell.
        w_v = _grid_weights(obs.speed_mps, 1.0, m.n_v)
        w_x = _grid_weights(m.position_index(x), 1.0, m.n_x)
        at = (w_v[:, None, None] * w_x[None, :, None]).ravel()        # over (V, X), broadcast over C below
        if self.last_action is not None:  # the study's filter after the last action, then the measured cell
            p_c = self.filter.update(self.belief, self.last_action, o).reshape(-1, N_C).sum(axis=0)
        else:  # the first observation weighs b0's uniform C at the measured cell
            weighted = (at[:, None] * np.full(N_C, 1.0 / N_C)).ravel() * m.O[:, o]
            p_c = weighted.reshape(-1, N_C).sum(axis=0)
            p_c = p_c / p_c.sum() if p_c.sum() > 0.0 else np.full(N_C, 1.0 / N_C)
        self.belief = (at[:, None] * p_c[None, :]).ravel()
        self.last_action = int(np.argmax(self.alpha @ self.belief))
        action = float(m.actions[self.last_action])
        if action == STOP:
            return SpeedCommand(1.0, stop_s_m=cw.near_s_m, p_crossing=self.crossing_probability)
        return SpeedCommand(action, p_crossing=self.crossing_probability)

    @property
    def crossing_probability(self) -> float:
        """The belief that somebody is on the crosswalk or about to step on."""
        return float(1.0 - self.belief[0::N_C].sum())

