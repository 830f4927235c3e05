"""Lateral model predictive path tracker after Brown, Funke, Erlien and Gerdes (SPEC section 5).

States q = [Uy, r, dpsi, e], input: the steer angle delta. Per node the single-track model is linearised with the
longitudinal speed as a parameter and the Fiala tyres as affine forces about an operating slip: the short-step
nodes about the current measured state, the long-step nodes about straight-ahead steady state (the path is
straight), as StanfordASL/Pigeon.jl does on the X1.

Time grid: ``n_short`` steps of ``dt_short_s`` (zero-order hold on delta) then ``n_long`` steps of ``dt_long_s``
(first-order hold); the first long step is Erlien's correction step, which keeps the long-step nodes at fixed
absolute times between solves. The horizon is fixed in time (about 4.1 s), so its length in metres grows with the
speed: the study's speed-dependent horizon. Each step is discretised by the exponential of its augmented hold matrix:
computed for the short and the correction step; interpolated in a table over the speed for the fixed long steps,
which depend on the speed only.

Constraints: the stable handling envelope (rear slip within the sliding slip, yaw rate within mu g / Ux, each
softened by a slack), the environmental envelope (e between the road edges and the obstacles' sides, widened by half
the car's width plus a buffer, softened by a heavily weighted slack), steering angle and slew limits (hard). Costs
are weights over tolerances squared, multiplied by each step's length (the slew cost divided by it), slacks
penalised linearly (exact penalty).

The QP is built once with OSQP and its sparsity pattern never changes: each solve updates P, A and the vectors in
place and warm-starts. A solve that does not end OSQP_SOLVED is never applied: the previous plan, shifted to the
current time, is used instead and the result says ``fallback``, so the speed controller brakes.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp

from occ_cosim.geometry import PathBox, PathFrame, wrap_angle
from occ_cosim.params import EgoBody, check_ranges
from occ_cosim.scenario import EGO_LANE_L, OPPOSING_LANE_L
from occ_cosim.vehicle import G_MPS2, R, UX, UY, VehicleParams, derated_max, fiala_lateral, fiala_stiffness

NQ = 4  # Uy, r, dpsi, e
_DEG10 = math.radians(10.0)


_TABLE_DU = 0.05      # m/s between the speeds of the long-step table
_TABLE_UMAX = 40.0    # m/s, the table's top speed


def _augmented(v: VehicleParams, U, cf, cr, fy0f, fy0r, dt) -> np.ndarray:
    """The augmented matrices (n, 7, 7) over [Uy, r, dpsi, e | delta, delta ramp, 1] of n steps, scaled by each
    step's length, whose exponentials give Phi, the zero- and first-order-hold input columns and the offset."""
    m, iz, a, b = v.mass_kg, v.iz_kgm2, v.a_m, v.b_m
    M = np.zeros((len(U), 7, 7))
    M[:, 0, 0] = -(cf + cr) / (m * U)
    M[:, 0, 1] = -(a * cf - b * cr) / (m * U) - U
    M[:, 1, 0] = -(a * cf - b * cr) / (iz * U)
    M[:, 1, 1] = -(a * a * cf + b * b * cr) / (iz * U)
    M[:, 2, 1] = 1.0
    M[:, 3, 0] = 1.0
    M[:, 3, 2] = U
    M[:, 0, 4] = cf / m
    M[:, 1, 4] = a * cf / iz
    M[:, 0, 6] = (fy0f + fy0r) / m
    M[:, 1, 6] = (a * fy0f - b * fy0r) / iz
    M[:, :4, :] *= np.asarray(dt)[:, None, None]
    M[:, 4, 5] = 1.0  # delta ramps by (delta_{k+1} - delta_k) over the normalised step
    return M


def _straight_ahead(v: VehicleParams, U: np.ndarray, dt_s: float) -> np.ndarray:
    """Augmented matrices of steps linearised about straight-ahead steady state (stiffness C_alpha, no offset)."""
    n = len(U)
    return _augmented(v, U, np.full(n, v.c_alpha_front_npr), np.full(n, v.c_alpha_rear_npr), np.zeros(n),
                      np.zeros(n), np.full(n, dt_s))


@functools.lru_cache(maxsize=8)
def _long_step_table(v: VehicleParams, dt_long_s: float, ux_min_mps: float) -> tuple[np.ndarray, np.ndarray]:
    u = np.arange(ux_min_mps, _TABLE_UMAX + _TABLE_DU, _TABLE_DU)
    M = _straight_ahead(v, u, dt_long_s)
    return u, np.concatenate([expm_batch(M[i:i + 64]) for i in range(0, len(u), 64)])


def expm_batch(M: np.ndarray, order: int = 10) -> np.ndarray:
    """Matrix exponentials of a stack (n, k, k): scaling and squaring with a Taylor polynomial in Horner form,
    one common scaling for the stack. scipy.linalg.expm loops over a stack in Python, which costs more here than
    the QP solve."""
    norm = float(np.abs(M).sum(axis=-2).max()) if M.size else 0.0  # the largest 1-norm in the stack
    squarings = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    X = M / (2.0 ** squarings)
    eye = np.eye(M.shape[-1])
    E = eye + X / order
    for j in range(order - 1, 0, -1):
        E = eye + (X @ E) / j
    for _ in range(squarings):
        E = E @ E
    return E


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

    def __post_init__(self) -> None:
        check_ranges(self, (("n_short", 1, 100), ("n_long", 1, 100), ("max_iter", 10, 100000)), integer=True)
        check_ranges(self, (("dt_short_s", 1e-3, 0.1), ("dt_long_s", 0.01, 1.0), ("obstacle_buffer_m", 0.0, 3.0),
                            ("edge_buffer_m", 0.0, 3.0), ("obstacle_s_buffer_m", 0.0, 10.0),
                            ("block_slack_m", 0.0, 10.0), ("ux_min_mps", 0.1, 5.0), ("eps_abs", 1e-8, 1.0), ("eps_rel", 1e-8, 1.0),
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


@dataclass
class _Plan:
    t_s: np.ndarray
    delta_rad: np.ndarray
    z: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)


class LateralMpc:
    """Build once; call ``solve`` at the control rate."""

    def __init__(self, params: MpcParams | None = None, vehicle: VehicleParams | None = None,
                 body: EgoBody | None = None, frame: PathFrame | None = None) -> None:
        self.p = p = params or MpcParams()
        self._path_heading = (frame or PathFrame()).heading_rad
        self.v = vehicle or VehicleParams()
        self.body = body or EgoBody()
        self.N = N = p.n_steps
        n_nodes = N + 1
        # Variable layout: q_0..q_N, delta_0..delta_N, then per node the slacks sigma_env, sigma_beta, sigma_r.
        self.i_delta = NQ * n_nodes
        self.i_senv = self.i_delta + n_nodes
        self.i_sbeta = self.i_senv + n_nodes
        self.i_sr = self.i_sbeta + n_nodes
        self.n_var = self.i_sr + n_nodes
        self._build_pattern()
        self._plan: _Plan | None = None
        self.road_e_min = EGO_LANE_L[0] + 0.5 * self.body.width_m + p.edge_buffer_m
        self.road_e_max = OPPOSING_LANE_L[1] - 0.5 * self.body.width_m - p.edge_buffer_m

    # -- the fixed sparsity pattern --------------------------------------------------------------------------------
    def _build_pattern(self) -> None:
        N = self.N
        n_nodes = N + 1
        rows, cols = [], []
        r = 0
        # Initial state: q_0 = measured.
        for i in range(NQ):
            rows.append(r + i); cols.append(i)
        r += NQ
        self.r_dyn = r
        # Dynamics: Phi q_k + G0 delta_k + G1 delta_{k+1} - q_{k+1} = -gamma_c (dense 4x4 and 4x1 blocks).
        for k in range(N):
            for i in range(NQ):
                for j in range(NQ):
                    rows.append(r + NQ * k + i); cols.append(NQ * k + j)
                rows.append(r + NQ * k + i); cols.append(self.i_delta + k)
                rows.append(r + NQ * k + i); cols.append(self.i_delta + k + 1)
                rows.append(r + NQ * k + i); cols.append(NQ * (k + 1) + i)
        r += NQ * N
        self.r_delta = r  # steering bounds (node 0's also carries the slew from the applied steer)
        for k in range(n_nodes):
            rows.append(r + k); cols.append(self.i_delta + k)
        r += n_nodes
        self.r_slew = r
        for k in range(N):
            rows += [r + k, r + k]; cols += [self.i_delta + k, self.i_delta + k + 1]
        r += N
        self.r_env = r  # e + s_env >= e_min ; e - s_env <= e_max
        for k in range(n_nodes):
            rows += [r + 2 * k, r + 2 * k, r + 2 * k + 1, r + 2 * k + 1]
            cols += [NQ * k + 3, self.i_senv + k, NQ * k + 3, self.i_senv + k]
        r += 2 * n_nodes
        self.r_hand = r  # (Uy - b r)/U +- s_beta within the sliding slip ; r +- s_r within mu g / U
        for k in range(n_nodes):
            for m in range(2):
                rows += [r + 4 * k + m] * 3
                cols += [NQ * k + 0, NQ * k + 1, self.i_sbeta + k]
            for m in range(2, 4):
                rows += [r + 4 * k + m] * 2
                cols += [NQ * k + 1, self.i_sr + k]
        r += 4 * n_nodes
        self.r_slack = r
        for k in range(3 * n_nodes):
            rows.append(r + k); cols.append(self.i_senv + k)
        r += 3 * n_nodes
        self.n_con = r
        rows, cols = np.asarray(rows), np.asarray(cols)
        # CSC data order of the entries as listed: OSQP's update takes values in that order.
        A = sp.csc_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=(self.n_con, self.n_var))
        A.sort_indices()
        self._a_order = A.data.astype(np.int64) - 1  # CSC position -> index in our list
        self._A_pattern = A
        # Cost pattern (upper triangle): diagonal of dpsi and e per node, delta tridiagonal.
        prow, pcol = [], []
        for k in range(n_nodes):
            prow += [NQ * k + 2, NQ * k + 3]; pcol += [NQ * k + 2, NQ * k + 3]
        for k in range(n_nodes):
            prow.append(self.i_delta + k); pcol.append(self.i_delta + k)
        for k in range(N):
            prow.append(self.i_delta + k); pcol.append(self.i_delta + k + 1)
        P = sp.csc_matrix((np.arange(1, len(prow) + 1, dtype=float), (prow, pcol)), shape=(self.n_var, self.n_var))
        P.sort_indices()
        self._p_order = P.data.astype(np.int64) - 1
        self._P_pattern = P
        self._solver: osqp.OSQP | None = None
        self._pvals = np.zeros(len(prow))
        self._foh = np.arange(N) >= self.p.n_short
        self._init_values()
        self._init_bounds()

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

    # -- per-solve numbers ------------------------------------------------------------------------------------------
    def _discretise(self, ux_nodes: np.ndarray, dts: np.ndarray, x_meas) -> tuple:
        """Phi (N,4,4), G0, G1 (N,4), gamma_c (N,4) for each step."""
        v, p, N = self.v, self.p, self.N
        m, a, b = v.mass_kg, v.a_m, v.b_m
        L = v.wheelbase_m
        fzf, fzr = m * G_MPS2 * b / L, m * G_MPS2 * a / L
        ns = p.n_short
        nl = N - ns
        # Rows of the stack: 0 the short step (all short steps share it: the current speed and slips, as Pigeon
        # does), 1 the correction step, 2.. the fixed long steps. Long steps are linearised about straight-ahead
        # steady state (cornering stiffness C_alpha, no force offset), so they depend on the speed only and come
        # from a table over the speed, interpolated linearly (0.05 m/s apart: the error is far below OSQP's
        # tolerance); the short and the correction step are exponentiated here.
        U = np.empty(nl + 1)
        U[0] = max(x_meas[UX], p.ux_min_mps)
        U[1:] = np.maximum(ux_nodes[ns:N], p.ux_min_mps)
        cf = np.full(2, v.c_alpha_front_npr)
        cr = np.full(2, v.c_alpha_rear_npr)
        fy0f = np.zeros(2)  # constant parts of the affine tyre forces: Fy = fy0 - C alpha
        fy0r = np.zeros(2)
        u0 = U[0]
        af = math.atan2(x_meas[UY] + a * x_meas[R], u0) - self._delta_applied
        ar = math.atan2(x_meas[UY] - b * x_meas[R], u0)
        fmax_f, fmax_r = derated_max(v.mu_front, fzf, 0.0), derated_max(v.mu_rear, fzr, 0.0)
        cf[0] = max(fiala_stiffness(af, v.c_alpha_front_npr, fmax_f), 0.05 * v.c_alpha_front_npr)
        cr[0] = max(fiala_stiffness(ar, v.c_alpha_rear_npr, fmax_r), 0.05 * v.c_alpha_rear_npr)
        fy0f[0] = fiala_lateral(af, v.c_alpha_front_npr, fmax_f) + cf[0] * af
        fy0r[0] = fiala_lateral(ar, v.c_alpha_rear_npr, fmax_r) + cr[0] * ar
        E = np.empty((nl + 1, 7, 7))
        E[:2] = expm_batch(_augmented(v, U[:2], cf, cr, fy0f, fy0r, np.array([p.dt_short_s, dts[ns]])))
        if nl > 1:
            u_grid, table = _long_step_table(v, p.dt_long_s, p.ux_min_mps)
            pos = (U[2:] - u_grid[0]) / _TABLE_DU
            if pos.max() < len(u_grid) - 1:
                i0 = pos.astype(np.int64)
                w = (pos - i0)[:, None, None]
                E[2:] = (1.0 - w) * table[i0] + w * table[i0 + 1]
            else:  # beyond the table: exact
                E[2:] = expm_batch(_straight_ahead(v, U[2:], p.dt_long_s))
        idx = np.concatenate([np.zeros(ns, dtype=np.int64), np.arange(1, nl + 1)])
        E = E[idx]
        phi, g1, g2, gc = E[:, :4, :4], E[:, :4, 4], E[:, :4, 5], E[:, :4, 6]
        g_next = np.where(self._foh[:, None], g2, 0.0)  # zero-order hold on the short steps
        g_now = g1 - g_next
        return phi, g_now, g_next, gc

    def envelope(self, s_nodes: np.ndarray, e_now_m: float, obstacles: list[PathBox]):
        """Bounds on the centre of gravity's e at each node, from the road edges and the obstacles' sides."""
        p, body = self.p, self.body
        e_min = np.full(len(s_nodes), self.road_e_min)
        e_max = np.full(len(s_nodes), self.road_e_max)
        half_w = 0.5 * body.width_m + p.obstacle_buffer_m
        front = s_nodes + body.cg_to_front_m + p.obstacle_s_buffer_m
        rear = s_nodes - (body.length_m - body.cg_to_front_m) - p.obstacle_s_buffer_m
        for ob in obstacles:
            hit = (front >= ob.s_min) & (rear <= ob.s_max)
            if not hit.any():
                continue
            if 0.5 * (ob.l_min + ob.l_max) <= e_now_m:   # on our right: stay left of it
                e_min = np.where(hit, np.maximum(e_min, ob.l_max + half_w), e_min)
            else:
                e_max = np.where(hit, np.minimum(e_max, ob.l_min - half_w), e_max)
        return e_min, e_max

    def _init_bounds(self) -> None:
        """Constraint bounds in row order with the constant parts filled (``solve`` fills the rest)."""
        v, N = self.v, self.N
        lo, hi = np.full(self.n_con, -np.inf), np.full(self.n_con, np.inf)
        lo[self.r_delta:self.r_slew], hi[self.r_delta:self.r_slew] = -v.delta_max_rad, v.delta_max_rad
        fzr = v.mass_kg * G_MPS2 * v.a_m / v.wheelbase_m
        alpha_sl = math.atan(3.0 * v.mu_rear * fzr / v.c_alpha_rear_npr)
        lo[self.r_hand + 4:self.r_slack:4] = -alpha_sl   # rows per node: slip low, slip high, yaw low, yaw high
        hi[self.r_hand + 5:self.r_slack:4] = alpha_sl    # (node 0 unbounded)
        lo[self.r_slack:] = 0.0
        self._lo, self._hi = lo, hi
        assert self.r_hand + 4 * (N + 1) == self.r_slack

    def _init_values(self) -> None:
        """The constraint values in pattern order, constants filled once; ``_values`` fills the rest."""
        N = self.N
        parts = [np.ones(NQ), np.tile([0.0] * 6 + [-1.0], N * NQ), np.ones(N + 1), np.tile([-1.0, 1.0], N),
                 np.tile([1.0, 1.0, 1.0, -1.0], N + 1),
                 np.tile([0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 1.0, 1.0, 1.0, -1.0], N + 1), np.ones(3 * (N + 1))]
        self._vals = np.concatenate(parts)
        o = NQ
        self._dyn_view = self._vals[o:o + N * NQ * 7].reshape(N, NQ, 7)
        o += N * NQ * 7 + (N + 1) + 2 * N + 4 * (N + 1)
        self._hand_view = self._vals[o:o + 10 * (N + 1)].reshape(N + 1, 10)

    def _values(self, phi, g_now, g_next, Un, dts) -> tuple[np.ndarray, np.ndarray]:
        v, p, N = self.v, self.p, self.N
        dyn, hand = self._dyn_view, self._hand_view
        dyn[:, :, :4] = phi
        dyn[:, :, 4] = g_now
        dyn[:, :, 5] = g_next
        inv_u = 1.0 / Un
        hand[:, 0] = hand[:, 3] = inv_u
        hand[:, 1] = hand[:, 4] = -v.b_m * inv_u
        a_vals = self._vals[self._a_order]
        pv = self._pvals
        pv[0] = pv[1] = 0.0  # node 0 is the measurement
        pv[2:2 * (N + 1):2] = 2.0 * p.q_dpsi * dts  # a node's weight: the length of the step that ends at it
        pv[3:2 * (N + 1):2] = 2.0 * p.q_e * dts
        rd = 2.0 * p.r_ddelta / dts
        o = 2 * (N + 1)
        diag = pv[o:o + N + 1]
        diag[:] = 1e-9  # keeps P positive on delta
        diag[:-1] += rd
        diag[1:] += rd
        pv[o + N + 1:] = -rd
        return a_vals, pv[self._p_order]

    # -- solve ------------------------------------------------------------------------------------------------------
    def solve(self, t_s: float, x, delta_applied_rad: float, ux_nodes: np.ndarray | None = None,
              obstacles: list[PathBox] | tuple = ()) -> MpcResult:
        """One MPC step from the plant state ``x`` (vehicle state list) with the steer now applied.
        ``ux_nodes``: the speed expected at each node (N + 1 values; default: the current speed throughout)."""
        t0 = time.perf_counter()
        p, v, N = self.p, self.v, self.N
        self._delta_applied = delta_applied_rad
        dts = self.time_steps(t_s)
        t_nodes = t_s + np.concatenate([[0.0], np.cumsum(dts)])
        if ux_nodes is None:
            ux_nodes = np.full(N + 1, max(x[UX], 0.0))
        ux_nodes = np.asarray(ux_nodes, dtype=float)
        s_nodes = x[6] + np.concatenate([[0.0], np.cumsum(0.5 * (ux_nodes[:-1] + ux_nodes[1:]) * dts)])
        phi, g_now, g_next, gc = self._discretise(ux_nodes, dts, x)
        Un = np.maximum(ux_nodes, p.ux_min_mps)  # each node's speed in the linear model
        a_vals, p_vals = self._values(phi, g_now, g_next, Un, dts)
        e_min, e_max = self.envelope(s_nodes, x[7], list(obstacles))
        dpsi = wrap_angle(x[3] - self._path_heading)
        lo, hi = self._lo, self._hi  # constant parts set once in _init_bounds; the rest filled here
        lo[:NQ] = hi[:NQ] = (x[UY], x[R], dpsi, x[7])
        lo[self.r_dyn:self.r_delta] = hi[self.r_dyn:self.r_delta] = -gc.ravel()
        dmax, slew0 = v.delta_max_rad, v.delta_rate_max_radps * p.dt_short_s
        lo[self.r_delta] = max(-dmax, delta_applied_rad - slew0)
        hi[self.r_delta] = min(dmax, delta_applied_rad + slew0)
        np.multiply(dts, -v.delta_rate_max_radps, out=lo[self.r_slew:self.r_env])
        np.multiply(dts, v.delta_rate_max_radps, out=hi[self.r_slew:self.r_env])
        lo[self.r_env + 2:self.r_hand:2] = e_min[1:]  # node 0 is the measurement: unbounded
        hi[self.r_env + 3:self.r_hand:2] = e_max[1:]
        r_max = (v.mu_rear * G_MPS2) / Un[1:]
        lo[self.r_hand + 6:self.r_slack:4] = -r_max
        hi[self.r_hand + 7:self.r_slack:4] = r_max
        w_node = np.concatenate([[0.0], dts])
        q = np.zeros(self.n_var)
        q[self.i_senv:self.i_sbeta] = p.w_env * np.maximum(w_node, p.dt_short_s)
        q[self.i_sbeta:self.i_sr] = p.w_beta * w_node
        q[self.i_sr:] = p.w_r * w_node
        if self._solver is None:
            self._solver = osqp.OSQP()
            P = self._P_pattern.copy(); P.data = p_vals
            A = self._A_pattern.copy(); A.data = a_vals
            self._solver.setup(P, q, A, lo, hi, warm_starting=True, polishing=False, verbose=False,
                               eps_abs=p.eps_abs, eps_rel=p.eps_rel, max_iter=p.max_iter,
                               check_termination=p.check_termination,
                               adaptive_rho_interval=p.adaptive_rho_interval)
        else:
            self._solver.update(Px=p_vals, Ax=a_vals, q=q, l=lo, u=hi)
            if self._plan is not None and p.shift_warm_start:
                self._solver.warm_start(x=self._shifted_primal(t_nodes), y=self._plan.y)
        res = self._solver.solve(raise_error=False)
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED and np.all(np.isfinite(res.x))
        solve_ms = 1e3 * (time.perf_counter() - t0)
        if ok:
            z = res.x
            delta_plan = z[self.i_delta:self.i_senv].copy()
            e_plan = z[3:NQ * (N + 1):NQ].copy()
            senv = z[self.i_senv:self.i_sbeta]
            self._plan = _Plan(t_nodes, delta_plan, z.copy(), res.y.copy())
            delta_now = float(np.clip(delta_plan[0], lo[self.r_delta], hi[self.r_delta]))
            slack_max = float(senv.max())
            blocked = self._blocked(s_nodes, senv, obstacles)
        else:
            delta_plan, e_plan = self._shifted_plan(t_nodes, delta_applied_rad), np.full(N + 1, np.nan)
            delta_now = float(np.clip(delta_plan[0], lo[self.r_delta], hi[self.r_delta]))
            slack_max, blocked = float("nan"), None
            if self._plan is not None:  # restart from the last good iterate, not from a diverged one
                self._solver.warm_start(x=self._plan.z, y=self._plan.y)
        return MpcResult(delta_now, not ok, res.info.status, solve_ms, t_nodes, s_nodes, e_plan, delta_plan,
                         e_min, e_max, slack_max, blocked)

    def _blocked(self, s_nodes, senv, obstacles) -> float | None:
        """The near edge of the first obstacle the plan cannot clear: the env slack exceeds ``block_slack_m``
        there (a smaller slack eats into the buffer but still passes; it is normal when the car is close)."""
        bad = np.flatnonzero(senv > self.p.block_slack_m)
        if bad.size == 0 or not obstacles:
            return None
        s_bad = s_nodes[bad[0]] + self.body.cg_to_front_m + self.p.obstacle_s_buffer_m
        ahead = [ob.s_min for ob in obstacles if ob.s_max >= s_nodes[0] and ob.s_min <= s_bad + 1e-9]
        return min(ahead) if ahead else None

    def _shifted_primal(self, t_nodes: np.ndarray) -> np.ndarray:
        """The last solution moved to the new nodes' times (states, steer and slacks interpolated in time): a
        better start than the unshifted one when the MPC runs slower than its short steps."""
        plan, N = self._plan, self.N
        z = plan.z
        per_node = np.concatenate([z[:NQ * (N + 1)].reshape(N + 1, NQ),
                                   z[self.i_delta:].reshape(4, N + 1).T], axis=1)      # (N + 1, 8)
        idx = np.clip(np.searchsorted(plan.t_s, t_nodes, side="right") - 1, 0, N - 1)
        w = np.clip((t_nodes - plan.t_s[idx]) / (plan.t_s[idx + 1] - plan.t_s[idx]), 0.0, 1.0)[:, None]
        moved = (1.0 - w) * per_node[idx] + w * per_node[idx + 1]
        return np.concatenate([moved[:, :NQ].ravel(), moved[:, NQ:].T.ravel()])

    def _shifted_plan(self, t_nodes: np.ndarray, delta_applied_rad: float) -> np.ndarray:
        if self._plan is None:
            return np.full(len(t_nodes), delta_applied_rad)
        return np.interp(t_nodes, self._plan.t_s, self._plan.delta_rad)

    def planned_delta(self, t_s: float) -> float:
        """The last good plan's steer at time t (held between solves when the MPC runs slower than control)."""
        if self._plan is None:
            return 0.0
        return float(np.interp(t_s, self._plan.t_s, self._plan.delta_rad))
