"""The lateral MPC's prediction model: the single-track model linearised and discretised per step (docs/model.md).

States q = [Uy, r, dpsi, e], input: the steer angle delta. Per step the model is linear with the longitudinal speed
as a parameter and the Fiala tyres as affine forces about an operating slip: the short steps about the measured
state (all of them: the current speed and slips, as StanfordASL/Pigeon.jl does), the long steps about straight-ahead
steady state (cornering stiffness C_alpha, no force offset; the path is straight).

A step is discretised exactly by the exponential of its augmented hold matrix. The short steps hold delta (zero-order
hold), the long ones ramp it (first-order hold). The long steps of fixed length depend on the speed only, so they
come from a table over the speed, interpolated linearly; the short and the correction step are exponentiated per
solve.

Everything here is a function of its arguments: no solver, no state kept between calls (the table is a cache).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from occ_cosim.core import compiled
from occ_cosim.vehicle.plant import G_MPS2, VehicleParams, VehicleState, derated_max, fiala_lateral, fiala_stiffness

NQ = 4  # q = [Uy, r, dpsi, e]
Q_UY, Q_YAW_RATE, Q_DPSI, Q_E = range(NQ)  # their indices

TABLE_DU = 0.05      # m/s between the speeds of the long-step table
TABLE_UMAX = 40.0    # m/s, the table's top speed


class StepMatrices(NamedTuple):
    """One row per step k: q_{k+1} = phi q_k + g0 delta_k + g1 delta_{k+1} + gamma."""

    phi: np.ndarray    # (n, 4, 4)
    g0: np.ndarray     # (n, 4)
    g1: np.ndarray     # (n, 4), zero on the zero-order-hold steps
    gamma: np.ndarray  # (n, 4), the affine tyre forces' offset


def augmented_matrices(v: VehicleParams, ux, cf, cr, fy0f, fy0r, dt) -> np.ndarray:
    """The augmented matrices (n, 7, 7) over [Uy, r, dpsi, e | delta, delta ramp, 1] of n steps at speeds ``ux``,
    scaled by each step's length, whose exponentials give Phi, the zero- and first-order-hold input columns and the
    offset. Tyre forces: Fy = fy0 - C alpha per axle."""
    per_step = [np.ascontiguousarray(arr, dtype=float) for arr in (ux, cf, cr, fy0f, fy0r, dt)]
    if any(arr.shape != per_step[0].shape for arr in per_step) or per_step[0].ndim != 1:
        raise ValueError("augmented_matrices: ux, cf, cr, fy0f, fy0r and dt must be 1-D arrays of one length")
    return compiled.augmented_matrices(v.mass_kg, v.iz_kgm2, v.a_m, v.b_m, *per_step)  # numpy's arithmetic, compiled


def straight_ahead(v: VehicleParams, ux: np.ndarray, dt_s: float) -> np.ndarray:
    """Augmented matrices of steps linearised about straight-ahead steady state (stiffness C_alpha, no offset)."""
    n = len(ux)
    return augmented_matrices(v, ux, np.full(n, v.c_alpha_front_npr), np.full(n, v.c_alpha_rear_npr), np.zeros(n),
                              np.zeros(n), np.full(n, dt_s))


@functools.lru_cache(maxsize=8)
def long_step_table(v: VehicleParams, dt_long_s: float, ux_min_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """(speeds, exponentials of the straight-ahead augmented matrices at those speeds) for a long step."""
    u = np.arange(ux_min_mps, TABLE_UMAX + TABLE_DU, TABLE_DU)
    M = straight_ahead(v, u, dt_long_s)
    return u, np.concatenate([expm_batch(M[i:i + 64]) for i in range(0, len(u), 64)])


def expm_batch(M: np.ndarray, order: int = 10) -> np.ndarray:
    """Matrix exponentials of a stack (n, k, k): scaling and squaring with a Taylor polynomial in Horner form,
    one common scaling for the stack (compiled: scipy.linalg.expm loops over a stack in Python, and numpy's
    per-call overhead on 7 x 7 matrices costs more here than the QP solve)."""
    return compiled.expm_stack(np.ascontiguousarray(M, dtype=float), order)


def affine_tyres(v: VehicleParams, x: VehicleState, delta_applied_rad: float,
                 ux_mps: float) -> tuple[float, float, float, float]:
    """(cf, cr, fy0f, fy0r): each axle's Fiala force linearised about the slip of the measured state with the
    steer now applied, Fy = fy0 - C alpha. The stiffness is floored at 5 % of C_alpha so that a saturated tyre still
    leaves the model controllable."""
    m, a, b = v.mass_kg, v.a_m, v.b_m
    wheelbase = v.wheelbase_m
    fzf, fzr = m * G_MPS2 * b / wheelbase, m * G_MPS2 * a / wheelbase
    af = math.atan2(x.uy_mps + a * x.yaw_rate_radps, ux_mps) - delta_applied_rad
    ar = math.atan2(x.uy_mps - b * x.yaw_rate_radps, ux_mps)
    fmax_f, fmax_r = derated_max(v.mu_front, fzf, 0.0), derated_max(v.mu_rear, fzr, 0.0)
    cf = max(fiala_stiffness(af, v.c_alpha_front_npr, fmax_f), 0.05 * v.c_alpha_front_npr)
    cr = max(fiala_stiffness(ar, v.c_alpha_rear_npr, fmax_r), 0.05 * v.c_alpha_rear_npr)
    fy0f = fiala_lateral(af, v.c_alpha_front_npr, fmax_f) + cf * af
    fy0r = fiala_lateral(ar, v.c_alpha_rear_npr, fmax_r) + cr * ar
    return cf, cr, fy0f, fy0r


def discretise(v: VehicleParams, x: VehicleState, delta_applied_rad: float, ux_nodes: np.ndarray, dts: np.ndarray,
               *, n_short: int, dt_long_s: float, ux_min_mps: float) -> StepMatrices:
    """The step matrices of the horizon: ``dts`` the step lengths (``n_short`` short ones, then the correction
    step, then long steps of ``dt_long_s``), ``ux_nodes`` the speed expected at each node (the long steps take the
    speed at their start), floored at ``ux_min_mps``, below which the linear model is ill-defined."""
    n_steps = len(dts)
    n_long = n_steps - n_short
    # Rows of the stack: 0 the short step (all short steps share it), 1 the correction step, 2.. the long steps.
    ux = np.empty(n_long + 1)
    ux[0] = max(x.ux_mps, ux_min_mps)
    ux[1:] = np.maximum(ux_nodes[n_short:n_steps], ux_min_mps)
    cf = np.full(2, v.c_alpha_front_npr)
    cr = np.full(2, v.c_alpha_rear_npr)
    fy0f = np.zeros(2)
    fy0r = np.zeros(2)
    cf[0], cr[0], fy0f[0], fy0r[0] = affine_tyres(v, x, delta_applied_rad, ux[0])
    E = np.empty((n_long + 1, 7, 7))
    E[:2] = expm_batch(augmented_matrices(v, ux[:2], cf, cr, fy0f, fy0r, np.array([dts[0], dts[n_short]])))
    if n_long > 1:
        # 0.05 m/s apart, the linear interpolation's error is far below OSQP's tolerance.
        u_grid, table = long_step_table(v, dt_long_s, ux_min_mps)
        pos = (ux[2:] - u_grid[0]) / TABLE_DU
        if pos.max() < len(u_grid) - 1:
            compiled.interpolate_rows(table, pos, E[2:])
        else:  # beyond the table: exact
            E[2:] = expm_batch(straight_ahead(v, ux[2:], dt_long_s))
    return StepMatrices(*compiled.step_matrices(E, n_short, NQ))
