"""Lateral model predictive path tracker after Brown, Funke, Erlien and Gerdes (docs/model.md).

States q = [Uy, r, dpsi, e], input: the steer angle delta. The prediction model, the single-track model linearised
per step with the longitudinal speed as a parameter and the Fiala tyres affine about an operating slip, lives in
``occ_cosim.vehicle.mpc_model``; this module poses and solves the QP.

Time grid: ``n_short`` steps of ``dt_short_s`` (zero-order hold on delta) then ``n_long`` steps of ``dt_long_s``
(first-order hold); the first long step is Erlien's correction step, which keeps the long-step nodes at fixed
absolute times between solves. The horizon is fixed in time (about 4.1 s), so its length in metres grows with the
speed: the study's speed-dependent horizon.

Constraints: the stable handling envelope (rear slip within the sliding slip, yaw rate within mu g / Ux, each
softened by a slack), the environmental envelope (e between the road edges and the obstacles' sides, widened by half
the car's width plus a buffer, softened by a heavily weighted slack), steering angle and slew limits (hard). Costs
are weights over tolerances squared, multiplied by each step's length (the slew cost divided by it), slacks
penalised linearly (exact penalty).

The QP is built once with OSQP and its sparsity pattern never changes: ``QpLayout`` names its variable blocks and
constraint blocks, each of which knows its rows and where its entries sit in the CSC data of A (or P), so each solve
writes the changing values by name, in place, and warm-starts. A solve is applied when OSQP ends it solved, or
stops it (iteration limit, or solved inaccurate) with an iterate that meets every constraint row within ``eps_abs``
(its cost's distance from the optimum unbounded): a plan that keeps the car's dynamics, limits and envelope is
better than the last one shifted on. Otherwise the previous plan, shifted to the current time, is used instead and
the result says ``fallback``, so the speed controller brakes.
"""

from __future__ import annotations

import bisect
import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp

from occ_cosim.core import compiled
from occ_cosim.core.geometry import PathBox, PathFrame, wrap_angle
from occ_cosim.vehicle.mpc_condensed import CondensedQp, condense
from occ_cosim.vehicle.mpc_model import NQ, Q_DPSI, Q_E, Q_UY, Q_YAW_RATE, discretise, expm_batch
from occ_cosim.core.params import EgoBody, check_ranges
from occ_cosim.world.site import default_map
from occ_cosim.vehicle.plant import G_MPS2, VehicleParams, VehicleState
from occ_cosim.vehicle.speed import STOP_BEHIND_M

__all__ = ["LateralMpc", "MpcParams", "MpcResult", "QpLayout", "expm_batch"]

SOLVERS = ("daqp", "osqp")
_DEG10 = math.radians(10.0)
_OSQP_INFTY = float(osqp.constant("OSQP_INFTY"))


@dataclass(frozen=True)
class MpcParams:
    n_short: int = 10
    dt_short_s: float = 0.01
    n_long: int = 20
    dt_long_s: float = 0.2
    correction_step: bool = True
    q_dpsi: float = 1.0 / _DEG10 ** 2          # 1 / (10 deg)^2
    q_e: float = 1.0                           # 1 / (1 m)^2
    r_ddelta: float = 0.01 / _DEG10 ** 2       # 0.01 / (10 deg)^2
    w_beta: float = 50.0 / _DEG10              # rear-slip slack, per rad
    w_r: float = 50.0                          # yaw-rate slack, per rad/s
    w_env: float = 1000.0                      # environmental slack, per metre (heavy: an exact penalty)
    obstacle_buffer_m: float = 0.5             # beyond half the car's width, to an obstacle's side
    edge_buffer_m: float = 0.2                 # beyond half the car's width, to the road's edge
    obstacle_s_buffer_m: float = 0.5           # ahead of and behind the car's body along s
    block_slack_m: float = 0.3                 # env slack beyond which the plan cannot clear an obstacle
    ux_min_mps: float = 1.0                    # the linear model's speed floor (ill-defined below, as in Pigeon)
    eps_abs: float = 1e-3
    eps_rel: float = 1e-3
    max_iter: int = 4000
    check_termination: int = 10                # OSQP: test convergence every this many iterations
    shift_warm_start: bool = True              # warm-start from the last solution moved to the new node times
    # OSQP's default (0) picks the rho-update interval from the measured setup time, which would make the
    # solution, and so the log, depend on the machine's load: a fixed interval keeps runs reproducible.
    adaptive_rho_interval: int = 25
    # "daqp": the QP condensed onto the steer plan, DAQP's active set (occ_cosim.vehicle.mpc_condensed; the default,
    # about 0.1 ms a solve); "osqp": the sparse QP, OSQP's ADMM (about 0.5 ms). docs/model.md has the measurements.
    solver: str = "daqp"

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"MpcParams.solver must be one of {', '.join(SOLVERS)} (got {self.solver!r})")
        check_ranges(self, (("n_short", 1, 100), ("n_long", 1, 100), ("max_iter", 10, 100000)), integer=True)
        check_ranges(self, (("dt_short_s", 1e-3, 0.1), ("dt_long_s", 0.01, 1.0), ("obstacle_buffer_m", 0.0, 3.0),
                            ("edge_buffer_m", 0.0, 3.0), ("obstacle_s_buffer_m", 0.0, 10.0),
                            ("block_slack_m", 0.0, 10.0), ("ux_min_mps", 0.1, 5.0), ("eps_abs", 1e-8, 1.0),
                            ("eps_rel", 1e-8, 1.0),
                            ("q_dpsi", 0.0, 1e6), ("q_e", 0.0, 1e6), ("r_ddelta", 1e-9, 1e6),
                            ("w_beta", 0.0, 1e7), ("w_r", 0.0, 1e7), ("w_env", 0.0, 1e7)))
        if self.dt_long_s < self.dt_short_s:
            raise ValueError("MpcParams.dt_long_s must be at least dt_short_s")

    @property
    def n_steps(self) -> int:
        return self.n_short + self.n_long


@dataclass(frozen=True)
class MpcResult:
    delta_rad: float               # the steer command for now
    fallback: bool                 # True: the QP was not solved and the shifted previous plan is applied
    status: str
    solve_ms: float                # matrix update plus solve
    t_nodes_s: np.ndarray          # absolute times of the nodes
    s_nodes_m: np.ndarray          # predicted centre-of-gravity s at each node
    e_plan_m: np.ndarray
    delta_plan_rad: np.ndarray
    e_min_m: np.ndarray            # the environmental envelope (centre of gravity)
    e_max_m: np.ndarray
    env_slack_max_m: float
    blocked_s_m: float | None = None  # near edge of an obstacle the plan cannot clear (None: the plan is clear)


_DAQP_STATUS = {1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
                -4: "iteration limit", -5: "nonconvex", -6: "initial working set overdetermined"}
_STOPPED_EARLY = (osqp.SolverStatus.OSQP_MAX_ITER_REACHED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


def _usable(info, eps_abs: float) -> bool:
    """Solved, or stopped early with a primal iterate within ``eps_abs`` of every constraint row (OSQP's unscaled
    primal residual; the cost's optimality is not known). Round a long parked vehicle close ahead the solver can
    stall; the stale plan then steered the car back into its lane beside the vehicle (random seed 20340505)."""
    return info.status_val == osqp.SolverStatus.OSQP_SOLVED or (info.status_val in _STOPPED_EARLY
                                                                  and info.prim_res <= eps_abs)


@dataclass
class _Plan:
    t_s: np.ndarray
    delta_rad: np.ndarray
    z: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)

    @functools.cached_property
    def as_lists(self) -> tuple[list[float], list[float]]:
        """Its times and steers as Python lists (``interp``, at every control step between solves)."""
        return self.t_s.tolist(), self.delta_rad.tolist()


def interp(x: float, xp: list[float], fp: list[float]) -> float:
    """``float(np.interp(x, xp, fp))`` for one finite x and an ascending xp, in plain Python: numpy's own arithmetic
    (its slope, then slope * (x - xp[j]) + fp[j]; an x on a node gives that node's value), without its per-call
    overhead on a scalar (5 us at every control step)."""
    if x < xp[0]:
        return fp[0]
    if x >= xp[-1]:
        return fp[-1]
    j = bisect.bisect_right(xp, x) - 1  # xp[j] <= x < xp[j + 1]
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if math.isnan(out):  # numpy's fallback for an infinite slope
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(out) and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


# -- the QP's layout ------------------------------------------------------------------------------------------------
class Entries:
    """Some entries of a sparse matrix, by their positions in its CSC ``data``, indexed like the term that declared
    them: ``entries[...] = values`` writes them in place."""

    __slots__ = ("data", "pos")

    def __init__(self, data: np.ndarray, pos: np.ndarray) -> None:
        self.data, self.pos = data, pos

    def __setitem__(self, key, values) -> None:
        self.data[self.pos[key]] = values

    def __getitem__(self, key) -> np.ndarray:
        return self.data[self.pos[key]]


class Variable:
    """A block of QP variables (one per node, or per node and state) and its columns."""

    def __init__(self, start: int, shape: tuple[int, ...]) -> None:
        self.shape = shape
        self.sl = slice(start, start + math.prod(shape))
        self.cols = np.arange(self.sl.start, self.sl.stop).reshape(shape)
        self.lin_cost: np.ndarray | None = None  # its part of the linear cost (a view), bound by the layout

    def of(self, z: np.ndarray) -> np.ndarray:
        """This block of a primal vector (a view, in the block's shape)."""
        return z[self.sl].reshape(self.shape)


class Block:
    """Constraint rows (or, for the cost, none) and the matrix entries they hold as named terms, each a (row, col)
    array in the shape the term is indexed by. Once the matrix is assembled every term is an attribute of the block
    (``Entries`` into the matrix's data) and ``lo``, ``hi`` are views of the bounds on the block's rows."""

    def __init__(self, rows: slice | None = None) -> None:
        self.rows = rows
        self.row_ids = np.arange(rows.start, rows.stop, rows.step or 1) if rows is not None else None
        self.terms: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.lo: np.ndarray | None = None
        self.hi: np.ndarray | None = None

    def term(self, name: str, rows, cols, value: float = 0.0) -> None:
        """Declare entries (rows, cols, broadcast together) with an initial value; 0 for those set per solve."""
        if name in self.terms or hasattr(self, name):
            raise ValueError(f"Block term {name!r} clashes")
        self.terms[name] = tuple(np.array(a) for a in np.broadcast_arrays(rows, cols, value))


def _assemble(blocks, shape: tuple[int, int]) -> sp.csc_matrix:
    """The CSC matrix of the blocks' terms with their initial values; binds each term to its positions in data."""
    terms = [(blk, name, *rcv) for blk in blocks for name, rcv in blk.terms.items()]
    rows = np.concatenate([r.ravel() for _, _, r, _, _ in terms])
    cols = np.concatenate([c.ravel() for _, _, _, c, _ in terms])
    n = len(rows)
    # Number the entries 1..n (never 0, which CSC could drop) to find where each lands in data.
    M = sp.csc_matrix((np.arange(1, n + 1, dtype=float), (rows, cols)), shape=shape)
    M.sort_indices()
    if M.nnz != n:
        raise ValueError("QP layout: two terms declare the same entry")
    pos = np.empty(n, dtype=np.int64)
    pos[M.data.astype(np.int64) - 1] = np.arange(n)
    M.data[pos] = np.concatenate([v.ravel() for *_, v in terms])
    o = 0
    for blk, name, r, _, _ in terms:
        setattr(blk, name, Entries(M.data, pos[o:o + r.size].reshape(r.shape)))
        o += r.size
    return M


class _Rows:
    """Hands out constraint rows in order."""

    def __init__(self) -> None:
        self.n = 0

    def take(self, n: int) -> slice:
        self.n += n
        return slice(self.n - n, self.n)

    def interleaved(self, n_nodes: int, k: int) -> list[slice]:
        """k blocks of one row per node, interleaved node by node (node 0's k rows, then node 1's, ...)."""
        r0, self.n = self.n, self.n + k * n_nodes
        return [slice(r0 + i, self.n, k) for i in range(k)]


class QpLayout:
    """The QP  min 1/2 z'Pz + lin_cost'z  s.t.  l <= A z <= u, laid out once.

    Variables, in this order: ``q`` (node, state), ``delta`` (node), then per node the slacks ``s_env``, ``s_beta``
    (rear slip), ``s_r`` (yaw rate). Constraint blocks in row order:
      ``init``      q_0 = the measured state
      ``dyn``       phi q_k + g0 delta_k + g1 delta_{k+1} - q_{k+1} = -gamma     terms phi, g0, g1, next
      ``steer``     delta_k within the steering limit (node 0: also the slew from the applied steer)
      ``slew``      delta_{k+1} - delta_k within the rate limit times the step
      ``env_low``, ``env_high``   e_k +- s_env_k beyond e_min_k / e_max_k (rows interleaved per node)
      ``slip_low``, ``slip_high``, ``yaw_low``, ``yaw_high``   the handling envelope, (Uy - b r)/Ux +- s_beta and
                    r +- s_r within their limits (rows interleaved per node; terms uy, yaw_rate, slack)
      ``slack_nonneg``   every slack >= 0
    The cost block ``cost`` holds P's upper triangle: terms dpsi, e (per node), delta (diagonal), delta_cross.
    """

    def __init__(self, n_steps: int) -> None:
        n_nodes = n_steps + 1
        self.n_steps, self.n_nodes = n_steps, n_nodes
        self.q = Variable(0, (n_nodes, NQ))
        self.delta = Variable(self.q.sl.stop, (n_nodes,))
        self.s_env = Variable(self.delta.sl.stop, (n_nodes,))
        self.s_beta = Variable(self.s_env.sl.stop, (n_nodes,))
        self.s_r = Variable(self.s_beta.sl.stop, (n_nodes,))
        self.variables = (self.q, self.delta, self.s_env, self.s_beta, self.s_r)
        self.n_var = self.s_r.sl.stop
        assert all(var.shape == (n_nodes,) and var.sl.start == self.q.sl.stop + i * n_nodes
                   for i, var in enumerate(self.variables[1:]))
        q, delta = self.q.cols, self.delta.cols

        rows = _Rows()
        self.init = Block(rows.take(NQ))
        self.init.term("q", self.init.row_ids, q[0], 1.0)
        self.dyn = Block(rows.take(NQ * n_steps))
        r = self.dyn.row_ids.reshape(n_steps, NQ)  # [step, state]
        self.dyn.term("phi", r[:, :, None], q[:-1, None, :])
        self.dyn.term("g0", r, delta[:-1, None])
        self.dyn.term("g1", r, delta[1:, None])
        self.dyn.term("next", r, q[1:], -1.0)
        self.steer = Block(rows.take(n_nodes))
        self.steer.term("delta", self.steer.row_ids, delta, 1.0)
        self.slew = Block(rows.take(n_steps))
        self.slew.term("now", self.slew.row_ids, delta[:-1], -1.0)
        self.slew.term("next", self.slew.row_ids, delta[1:], 1.0)
        self.env_low, self.env_high = (Block(s) for s in rows.interleaved(n_nodes, 2))
        for blk, sign in ((self.env_low, 1.0), (self.env_high, -1.0)):
            blk.term("e", blk.row_ids, q[:, Q_E], 1.0)
            blk.term("slack", blk.row_ids, self.s_env.cols, sign)
        self.slip_low, self.slip_high, self.yaw_low, self.yaw_high = (Block(s) for s in rows.interleaved(n_nodes, 4))
        for blk, sign in ((self.slip_low, 1.0), (self.slip_high, -1.0)):
            blk.term("uy", blk.row_ids, q[:, Q_UY])
            blk.term("yaw_rate", blk.row_ids, q[:, Q_YAW_RATE])
            blk.term("slack", blk.row_ids, self.s_beta.cols, sign)
        for blk, sign in ((self.yaw_low, 1.0), (self.yaw_high, -1.0)):
            blk.term("yaw_rate", blk.row_ids, q[:, Q_YAW_RATE], 1.0)
            blk.term("slack", blk.row_ids, self.s_r.cols, sign)
        self.slack_nonneg = Block(rows.take(3 * n_nodes))
        self.slack_nonneg.term("slack", self.slack_nonneg.row_ids,
                        np.concatenate([self.s_env.cols, self.s_beta.cols, self.s_r.cols]), 1.0)
        self.constraints = (self.init, self.dyn, self.steer, self.slew, self.env_low, self.env_high, self.slip_low,
                            self.slip_high, self.yaw_low, self.yaw_high, self.slack_nonneg)
        self.n_con = rows.n
        assert np.array_equal(np.sort(np.concatenate([b.row_ids for b in self.constraints])), np.arange(self.n_con))
        self.A = _assemble(self.constraints, (self.n_con, self.n_var))
        self.l, self.u = np.full(self.n_con, -np.inf), np.full(self.n_con, np.inf)
        for blk in self.constraints:
            blk.lo, blk.hi = self.l[blk.rows], self.u[blk.rows]

        self.cost = Block()
        self.cost.term("dpsi", q[:, Q_DPSI], q[:, Q_DPSI])
        self.cost.term("e", q[:, Q_E], q[:, Q_E])
        self.cost.term("delta", delta, delta)
        self.cost.term("delta_cross", delta[:-1], delta[1:])
        self.P = _assemble((self.cost,), (self.n_var, self.n_var))
        self.lin_cost = np.zeros(self.n_var)
        for var in self.variables:
            var.lin_cost = self.lin_cost[var.sl]

    @functools.cached_property
    def var_at(self) -> np.ndarray:
        """(node, column of the per-node table) -> index in z."""
        return self.per_node(np.arange(self.n_var, dtype=float)).astype(np.int64)

    @functools.cached_property
    def node_of_var(self) -> np.ndarray:
        return self.from_per_node(np.repeat(np.arange(self.n_nodes, dtype=float)[:, None], self.var_at.shape[1],
                                            axis=1)).astype(np.int64)

    @functools.cached_property
    def col_of_var(self) -> np.ndarray:
        return self.from_per_node(np.repeat(np.arange(self.var_at.shape[1], dtype=float)[None, :], self.n_nodes,
                                            axis=0)).astype(np.int64)

    def per_node(self, z: np.ndarray) -> np.ndarray:
        """A primal vector as (node, every variable of the node): states, steer, slacks."""
        # The scalar-per-node blocks follow q back to back (checked in __init__): one reshape takes them all.
        return np.concatenate([self.q.of(z), z[self.q.sl.stop:].reshape(-1, self.n_nodes).T], axis=1)

    def from_per_node(self, per_node: np.ndarray) -> np.ndarray:
        return np.concatenate([per_node[:, :NQ].ravel(), per_node[:, NQ:].T.ravel()])


# -- the controller -------------------------------------------------------------------------------------------------
class LateralMpc:
    """Build once; call ``solve`` at the control rate. ``road``: the drivable road in the path frame, whose
    ``l_min`` and ``l_max`` are the edges the environmental envelope keeps the car within (default: the map's)."""

    def __init__(self, params: MpcParams | None = None, vehicle: VehicleParams | None = None,
                 body: EgoBody | None = None, frame: PathFrame | None = None, *, road: PathBox | None = None) -> None:
        self.p = p = params or MpcParams()
        self._path_heading = (frame or default_map().frame).heading_rad
        self.vehicle = v = vehicle or VehicleParams()
        self.body = body or EgoBody()
        road = road or default_map().road
        self.road_e_min = road.l_min + 0.5 * self.body.width_m + p.edge_buffer_m
        self.road_e_max = road.l_max - 0.5 * self.body.width_m - p.edge_buffer_m
        self.n_steps = p.n_steps
        fzr = v.mass_kg * G_MPS2 * v.a_m / v.wheelbase_m
        self._alpha_sl = math.atan(3.0 * v.mu_rear * fzr / v.c_alpha_rear_npr)  # the rear tyre's sliding slip
        self._solver: osqp.OSQP | None = None
        self._ext = None  # its compiled solver object
        self._condensed: CondensedQp | None = None
        self._plan: _Plan | None = None

    @functools.cached_property
    def layout(self) -> QpLayout:
        """The sparse QP's layout (OSQP's; built on first use: the condensed solve does not need it), with the
        bounds that never change; ``solve`` writes the rest. Node 0 is the measurement: its envelope rows stay
        unbounded (it cannot be helped now)."""
        v, lay = self.vehicle, QpLayout(self.n_steps)
        lay.steer.lo[:], lay.steer.hi[:] = -v.delta_max_rad, v.delta_max_rad
        lay.slip_low.lo[1:] = -self._alpha_sl
        lay.slip_high.hi[1:] = self._alpha_sl
        lay.slack_nonneg.lo[:] = 0.0
        return lay

    # -- the time grid ----------------------------------------------------------------------------------------------
    def time_steps(self, t_s: float) -> np.ndarray:
        p = self.p
        dts = [p.dt_short_s] * p.n_short + [p.dt_long_s] * p.n_long
        if p.correction_step:
            t_short_end = t_s + p.n_short * p.dt_short_s
            # First long node: the next multiple of dt_long at least dt_short past the short steps.
            t_first_long = p.dt_long_s * math.ceil((t_short_end + p.dt_short_s) / p.dt_long_s - 1e-9)
            dts[p.n_short] = t_first_long - t_short_end
        return np.asarray(dts)

    def envelope(self, s_nodes: np.ndarray, e_now_m: float, obstacles: list[PathBox],
                 t_rel_s: np.ndarray | None = None, keep_clear: list[PathBox] | tuple = ()):
        """Bounds on the centre of gravity's e at each node, from the road edges and the obstacles' sides; a moving
        obstacle where it will be at the node's time ``t_rel_s`` from now. A ``keep_clear`` box (a person beside
        the car) bounds e at most to where the car is now: the plan holds its offset rather than swerve away,
        which would swing the rear towards the person."""
        e_min = np.full(len(s_nodes), self.road_e_min)
        e_max = np.full(len(s_nodes), self.road_e_max)
        for ob, hold in [(ob, False) for ob in obstacles] + [(ob, True) for ob in keep_clear]:
            hit = self._alongside(s_nodes, ob, t_rel_s)
            if not hit.any():
                continue
            right, bound = self._side_bound(ob, e_now_m)
            if right:   # on our right: stay left of it
                bound = min(bound, e_now_m) if hold else bound
                e_min = np.where(hit, np.maximum(e_min, bound), e_min)
            else:
                bound = max(bound, e_now_m) if hold else bound
                e_max = np.where(hit, np.minimum(e_max, bound), e_max)
        return e_min, e_max

    def _side_bound(self, ob: PathBox, e_now_m: float) -> tuple[bool, float]:
        """Which side of the car obstacle ``ob`` is on (True: its right, judged from the car's offset now) and the
        bound on the centre of gravity's e beside it: its side plus the car's half width and the buffer."""
        half_w = 0.5 * self.body.width_m + self.p.obstacle_buffer_m
        right = 0.5 * (ob.l_min + ob.l_max) <= e_now_m
        return right, (ob.l_max + half_w if right else ob.l_min - half_w)

    # -- solve ------------------------------------------------------------------------------------------------------
    def solve(self, t_s: float, x: VehicleState, delta_applied_rad: float, ux_nodes: np.ndarray | None = None,
              obstacles: list[PathBox] | tuple = (), keep_clear: list[PathBox] | tuple = ()) -> MpcResult:
        """One MPC step from the plant state ``x`` with the steer now applied.
        ``ux_nodes``: the speed expected at each node (n_steps + 1 values; default: the current speed throughout).
        ``keep_clear``: boxes that bound the envelope no farther than the car's offset now, and are never a reason to
        stop (``blocked_s_m``): the persons beside the car (its speed is the stops' business)."""
        t0 = time.perf_counter()
        p, v, n_nodes = self.p, self.vehicle, self.n_steps + 1
        dts = self.time_steps(t_s)
        t_nodes = t_s + np.concatenate([[0.0], np.cumsum(dts)])
        if ux_nodes is None:
            ux_nodes = np.full(n_nodes, max(x.ux_mps, 0.0))
        ux_nodes = np.asarray(ux_nodes, dtype=float)
        s_nodes = x.s_m + np.concatenate([[0.0], np.cumsum(0.5 * (ux_nodes[:-1] + ux_nodes[1:]) * dts)])
        steps = discretise(v, x, delta_applied_rad, ux_nodes, dts, n_short=p.n_short, dt_long_s=p.dt_long_s,
                           ux_min_mps=p.ux_min_mps)
        ux_model = np.maximum(ux_nodes, p.ux_min_mps)  # each node's speed in the linear model
        t_rel = t_nodes - t_nodes[0]
        e_min, e_max = self.envelope(s_nodes, x.lat_m, list(obstacles), t_rel, keep_clear)
        if p.solver == "daqp":
            ok, status, delta_plan, e_plan, dpsi_plan, senv = self._solve_condensed(x, delta_applied_rad, steps,
                                                                                    ux_model, dts, e_min, e_max)
            z, y = delta_plan, np.zeros(0)  # the condensed QP's primal is the steer plan; DAQP keeps its own warm start
        else:
            ok, status, z, y = self._solve_sparse(x, delta_applied_rad, steps, ux_model, dts, e_min, e_max, t_nodes)
            if ok:
                lay = self.layout
                delta_plan, e_plan, senv = lay.delta.of(z).copy(), lay.q.of(z)[:, Q_E].copy(), lay.s_env.of(z)
                dpsi_plan = lay.q.of(z)[:, Q_DPSI].copy()
        solve_ms = 1e3 * (time.perf_counter() - t0)
        if ok:
            self._plan = _Plan(t_nodes, delta_plan, z.copy(), y.copy())
            slack_max = float(senv.max())
            blocked = self._blocked(s_nodes, senv, obstacles, t_rel, (x.lat_m, e_plan, dpsi_plan), (e_min, e_max))
        else:
            delta_plan, e_plan = _shifted_plan(self._plan, t_nodes, delta_applied_rad), np.full(n_nodes, np.nan)
            slack_max, blocked = float("nan"), None
        lo0, hi0 = self._steer_now_limits(delta_applied_rad)
        delta_now = float(min(max(float(delta_plan[0]), lo0), hi0))
        return MpcResult(delta_now, not ok, status, solve_ms, t_nodes, s_nodes, e_plan, delta_plan,
                         e_min, e_max, slack_max, blocked)

    def _solve_sparse(self, x, delta_applied_rad, steps, ux_model, dts, e_min, e_max, t_nodes):
        """The sparse QP by OSQP: (usable, status, primal, dual)."""
        self._write_costs_and_dynamics(steps, ux_model, dts)
        self._write_bounds(x, delta_applied_rad, steps, ux_model, dts, e_min, e_max)
        info, z, y = self._solve_qp(t_nodes)
        ok = _usable(info, self.p.eps_abs) and bool(np.isfinite(z).all())
        if not ok and self._plan is not None:  # restart from the last good iterate, not from a diverged one
            self._ext.warm_start(self._plan.z, self._plan.y)
        return ok, info.status, z, y

    def _solve_condensed(self, x, delta_applied_rad, steps, ux_model, dts, e_min, e_max):
        """The condensed QP by DAQP (``occ_cosim.vehicle.mpc_condensed``), the same costs and rows as the sparse
        one: (usable, status, steer plan, e plan, heading error plan, env slack per node)."""
        p, v = self.p, self.vehicle
        qp = self._condensed = self._condensed or CondensedQp(self.n_steps)
        dpsi = wrap_angle(x.psi_rad - self._path_heading)
        S, c = condense(steps.phi, steps.g0, steps.g1, steps.gamma, np.array((x.uy_mps, x.yaw_rate_radps, dpsi,
                                                                               x.lat_m)))
        compiled.condensed_qp(S, c, dts, ux_model, e_min, e_max,
                              (p.q_dpsi, p.q_e, p.r_ddelta, p.w_env, p.w_beta, p.w_r, p.dt_short_s),
                              (v.delta_max_rad, v.delta_rate_max_radps, *self._steer_now_limits(delta_applied_rad),
                               v.b_m, self._alpha_sl, v.mu_rear * G_MPS2),
                              qp.H, qp.f, qp.A, qp.lower, qp.upper, qp.weights)
        delta_plan, flag = qp.solve()
        ok = flag > 0 and bool(np.isfinite(delta_plan).all())
        if not ok:  # (CondensedQp sets DAQP up afresh for the next solve)
            return False, _DAQP_STATUS.get(flag, f"daqp exit {flag}"), delta_plan, None, None, None
        e_plan = c[:, Q_E] + S[:, Q_E] @ delta_plan
        dpsi_plan = c[:, Q_DPSI] + S[:, Q_DPSI] @ delta_plan
        senv = np.zeros(self.n_steps + 1)
        senv[1:] = np.maximum(0.0, np.maximum(e_min[1:] - e_plan[1:], e_plan[1:] - e_max[1:]))
        return True, _DAQP_STATUS[flag], delta_plan, e_plan, dpsi_plan, senv

    def _steer_now_limits(self, delta_applied_rad: float) -> tuple[float, float]:
        """Node 0's steer: within the limit and one short step's slew from the steer applied."""
        dmax, slew0 = self.vehicle.delta_max_rad, self.vehicle.delta_rate_max_radps * self.p.dt_short_s
        return max(-dmax, delta_applied_rad - slew0), min(dmax, delta_applied_rad + slew0)

    def _write_costs_and_dynamics(self, steps, ux_model: np.ndarray, dts: np.ndarray) -> None:
        """The QP's matrices for this solve (in their fixed sparsity pattern) and its linear cost."""
        p, v, lay, n_nodes = self.p, self.vehicle, self.layout, self.n_steps + 1
        # A: the dynamics and the rear slip's dependence on the speed.
        lay.dyn.phi[...] = steps.phi
        lay.dyn.g0[...] = steps.g0
        lay.dyn.g1[...] = steps.g1
        inv_u = 1.0 / ux_model
        for blk in (lay.slip_low, lay.slip_high):
            blk.uy[...] = inv_u
            blk.yaw_rate[...] = -v.b_m * inv_u
        # P: a node's weight is the length of the step that ends at it (node 0, the measurement, weighs nothing);
        # the slew cost is over the step's length.
        lay.cost.dpsi[1:] = 2.0 * p.q_dpsi * dts
        lay.cost.e[1:] = 2.0 * p.q_e * dts
        rd = 2.0 * p.r_ddelta / dts
        diag = np.full(n_nodes, 1e-9)  # keeps P positive on delta
        diag[:-1] += rd
        diag[1:] += rd
        lay.cost.delta[...] = diag
        lay.cost.delta_cross[...] = -rd
        # The linear cost: the slacks' exact penalties, per node weighted like the states.
        w_node = np.concatenate([[0.0], dts])
        lay.s_env.lin_cost[:] = p.w_env * np.maximum(w_node, p.dt_short_s)
        lay.s_beta.lin_cost[:] = p.w_beta * w_node
        lay.s_r.lin_cost[:] = p.w_r * w_node

    def _write_bounds(self, x: VehicleState, delta_applied_rad: float, steps, ux_model: np.ndarray, dts: np.ndarray,
                      e_min: np.ndarray, e_max: np.ndarray) -> None:
        """The QP's bounds: the measured state, the dynamics' offsets, steering and slew, the envelopes."""
        v, lay = self.vehicle, self.layout
        dpsi = wrap_angle(x.psi_rad - self._path_heading)
        lay.init.lo[:] = lay.init.hi[:] = (x.uy_mps, x.yaw_rate_radps, dpsi, x.lat_m)
        lay.dyn.lo[:] = lay.dyn.hi[:] = -steps.gamma.ravel()
        lay.steer.lo[0], lay.steer.hi[0] = self._steer_now_limits(delta_applied_rad)
        np.multiply(dts, -v.delta_rate_max_radps, out=lay.slew.lo)
        np.multiply(dts, v.delta_rate_max_radps, out=lay.slew.hi)
        lay.env_low.lo[1:] = e_min[1:]
        lay.env_high.hi[1:] = e_max[1:]
        r_max = (v.mu_rear * G_MPS2) / ux_model[1:]
        lay.yaw_low.lo[1:] = -r_max
        lay.yaw_high.hi[1:] = r_max

    def _solve_qp(self, t_nodes: np.ndarray):
        """Set OSQP up on the first solve, afterwards update it and warm-start it from the last plan moved to the
        new node times; solve. Returns OSQP's info, its primal and its dual."""
        p, lay = self.p, self.layout
        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(lay.P.copy(), lay.lin_cost, lay.A.copy(), lay.l, lay.u, warm_starting=True,
                               polishing=False, verbose=False, eps_abs=p.eps_abs, eps_rel=p.eps_rel,
                               max_iter=p.max_iter, check_termination=p.check_termination,
                               adaptive_rho_interval=p.adaptive_rho_interval)
            self._ext = getattr(self._solver, "_solver", None)  # the compiled solver (see _update)
            if not all(hasattr(self._ext, m) for m in ("update_data_vec", "update_data_mat", "warm_start", "solve")):
                raise RuntimeError(f"osqp {osqp.__version__}: its OSQP wrapper no longer holds the compiled solver "
                                   "as _solver (occ_cosim.vehicle.mpc.LateralMpc._update needs it; osqp 1.x does)")
        else:
            self._update(lay)
            if self._plan is not None and p.shift_warm_start:
                self._ext.warm_start(_shifted_primal(lay, self._plan, t_nodes), self._plan.y)
        self._ext.solve()
        sol = self._ext.solution
        return self._ext.info, sol.x, sol.y

    def _update(self, lay: QpLayout) -> None:
        """The new QP data, written straight to the compiled solver: what ``osqp.OSQP.update`` does for these
        arguments (bounds clipped to OSQP's infinity, then the vectors, then every entry of P and A) without its
        per-call Python bookkeeping (cached constants and derivative data this controller never uses), which cost
        about a fifth of a step."""
        self._ext.update_data_vec(q=lay.lin_cost, l=np.maximum(lay.l, -_OSQP_INFTY), u=np.minimum(lay.u, _OSQP_INFTY))
        self._ext.update_data_mat(P_x=lay.P.data, P_i=None, A_x=lay.A.data, A_i=None)

    def _alongside(self, s_nodes: np.ndarray, ob: PathBox, t_rel_s: np.ndarray | None = None) -> np.ndarray:
        """The nodes at which the car's body (plus the buffer along s) overlaps the obstacle along s (a moving one
        where it will be then, at constant speed)."""
        body, buf = self.body, self.p.obstacle_s_buffer_m
        front = s_nodes + body.cg_to_front_m + buf
        rear = s_nodes - (body.length_m - body.cg_to_front_m) - buf
        shift = ob.v_s_mps * t_rel_s if (ob.v_s_mps and t_rel_s is not None) else 0.0
        return (front >= ob.s_min + shift) & (rear <= ob.s_max + shift)

    def _blocked(self, s_nodes, senv, obstacles, t_rel_s=None, plan=None, env=None) -> float | None:
        """The near edge of the nearest obstacle the plan cannot clear: the env slack exceeds ``block_slack_m`` at
        a node alongside it (a smaller slack eats into the buffer but still passes; it is normal when the car is
        close), or, with ``plan`` = (e now, e plan, heading error plan) given, its front corner does where a stop
        before it still binds (``_FrontCorner``). Judged per obstacle: a plan that swerves off the road before
        an obstacle it cannot pass spends its slack there too, and a node alongside two obstacles counts for both.
        When that edge is behind the bumper (the car beside the obstacle), where a stop binds no more, the stop is
        the next obstacle's whose stop still binds, if the corner counts for it or, with ``env`` = the envelope
        (e_min, e_max) given, the slack at a node alongside it is on its side (``_slack_towards``)."""
        bad = senv > self.p.block_slack_m
        any_bad = bool(bad.any())
        if not any_bad and plan is None:
            return None
        corner = None if plan is None else _FrontCorner(self, s_nodes, *plan)
        blocked = []  # (near edge, obstacle, its slack nodes or None, whether the corner intrudes)
        for ob in obstacles:
            # A standing obstacle only: a stop before a moving one would not stay where it was put.
            if ob.v_s_mps != 0.0 or ob.s_max < s_nodes[0]:
                continue
            hit = bad & self._alongside(s_nodes, ob, t_rel_s) if any_bad else None
            slack = hit is not None and bool(hit.any())
            cornered = corner is not None and corner.intrudes(ob)
            if slack or cornered:
                blocked.append((ob.s_min, ob, hit if slack else None, cornered))
        if not blocked:
            return None
        nearest, binds_from = min(b[0] for b in blocked), s_nodes[0] + self.body.cg_to_front_m - STOP_BEHIND_M
        if nearest >= binds_from:
            return nearest
        # Beside the nearest and heading for the next: the one beside the car must not hide the next one's stop,
        # where its plan goes on into the buffer on the vehicles' side (not where it leans on the road's edge).
        binding = [s for s, ob, hit, cornered in blocked if s >= binds_from
                   and (cornered or (hit is not None and self._slack_towards(ob, hit, plan, env)))]
        return min(binding) if binding else nearest

    def _slack_towards(self, ob: PathBox, hit: np.ndarray, plan, env) -> bool:
        """Whether at a node of ``hit`` the plan's slack is on obstacle ``ob``'s side: its e past the envelope's
        bound on that side by more than ``block_slack_m`` (True without the plan or the envelope to judge by)."""
        if plan is None or env is None:
            return True
        e_now, e_plan, _ = plan
        right, _ = self._side_bound(ob, e_now)
        if right:
            return bool(np.any(hit & (e_plan < env[0] - self.p.block_slack_m)))
        return bool(np.any(hit & (e_plan > env[1] + self.p.block_slack_m)))

    def planned_delta(self, t_s: float) -> float:
        """The last good plan's steer at time t (held between solves when the MPC runs slower than control)."""
        if self._plan is None:
            return 0.0
        return interp(t_s, *self._plan.as_lists)


class _FrontCorner:
    """One plan's front corner against the standing obstacles (``LateralMpc._blocked``): whether it comes more than
    ``block_slack_m`` into an obstacle's buffer beside it, and deeper than it is now. The envelope bounds the centre
    of gravity alone; heading towards an obstacle, the front corner is ``cg_to_front_m`` x dpsi nearer to it
    (docs/model.md, "What the envelope does not hold: close passes"), and a car steering back at its slew limit
    meets the bound nose first. Deeper than now: a car standing with its corner in the buffer is not held there for
    good by a plan that cannot move it. Only a near edge a stop still binds before counts (not more than
    ``STOP_BEHIND_M`` behind the bumper).
    The plan's reach and the corner's lateral range are taken once, so that most of a parked row is passed over
    before the compiled per-node test."""

    def __init__(self, mpc: LateralMpc, s_nodes, e_now_m: float, e_plan, dpsi_plan) -> None:
        self.mpc, self.s_nodes, self.e_now_m, self.e_plan, self.dpsi_plan = mpc, s_nodes, e_now_m, e_plan, dpsi_plan
        p, self.x_m = mpc.p, mpc.body.cg_to_front_m
        self.edge_lo = float(s_nodes[0]) + self.x_m - STOP_BEHIND_M
        self.edge_hi = float(s_nodes[-1]) + self.x_m + p.obstacle_s_buffer_m
        e_c = e_plan[1:] + self.x_m * dpsi_plan[1:]
        self.e_lo, self.e_hi = float(e_c.min()), float(e_c.max())

    def intrudes(self, ob: PathBox) -> bool:
        mpc, p = self.mpc, self.mpc.p
        if not self.edge_lo <= ob.s_min <= self.edge_hi:
            return False
        right, bound = mpc._side_bound(ob, self.e_now_m)
        if (bound - self.e_lo if right else self.e_hi - bound) <= p.block_slack_m:
            return False  # no node's corner comes that far in
        return compiled.corner_intrudes(self.s_nodes, self.e_plan, self.dpsi_plan, ob.s_min - p.obstacle_s_buffer_m,
                                        ob.s_max + p.obstacle_s_buffer_m, bound, not right, self.x_m,
                                        p.block_slack_m)


def _shifted_primal(layout: QpLayout, plan: _Plan, t_nodes: np.ndarray) -> np.ndarray:
    """The last solution moved to the new nodes' times (states, steer and slacks interpolated in time): a better
    start than the unshifted one when the MPC runs slower than its short steps. Each variable is gathered straight
    from the node before and after (``QpLayout.node_of_var``, ``var_at``), the same arithmetic as interpolating the
    per-node table (compiled: ``occ_cosim.core.compiled.shifted_primal``)."""
    return compiled.shifted_primal(plan.t_s, plan.z, t_nodes, layout.node_of_var, layout.col_of_var, layout.var_at)


def _shifted_plan(plan: _Plan | None, t_nodes: np.ndarray, delta_applied_rad: float) -> np.ndarray:
    """The last good plan's steer at the new nodes' times (the applied steer throughout if there is none)."""
    if plan is None:
        return np.full(len(t_nodes), delta_applied_rad)
    return np.interp(t_nodes, plan.t_s, plan.delta_rad)
