"""Vehicle and controllers: Fiala tyres, the single-track model, the lateral MPC on OSQP, the speed profile, and
``occ-cosim drive`` (no SUMO)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from occ_cosim.sim.episode import LoopConfig
from occ_cosim.vehicle.mpc import LateralMpc, MpcParams, expm_batch
from occ_cosim.evaluation.runner import drive
from occ_cosim.world.site import default_map
from occ_cosim.world.scenario import STUDY_PARKED

CROSSWALK = default_map().crosswalk.box
from occ_cosim.vehicle.speed import SpeedController
from occ_cosim.vehicle.plant import (Vehicle, VehicleError, VehicleParams, derated_max, fiala_inverse, fiala_lateral,
                               fiala_stiffness)

P = VehicleParams()
FZ = 9000.0


# -- tyres -----------------------------------------------------------------------------------------------------------
def test_tyre_slope_at_zero_slip_equals_the_cornering_stiffness():
    h = 1e-6
    fy_max = derated_max(P.mu_front, FZ, 0.0)
    slope = -(fiala_lateral(h, P.c_alpha_front_npr, fy_max) - fiala_lateral(-h, P.c_alpha_front_npr, fy_max)) / (2 * h)
    assert slope == pytest.approx(P.c_alpha_front_npr, rel=1e-4)
    assert fiala_stiffness(0.0, P.c_alpha_front_npr, fy_max) == pytest.approx(P.c_alpha_front_npr)


@pytest.mark.parametrize("fx_n", [0.0, 3000.0, -5000.0])
def test_tyre_force_saturates_at_the_derated_maximum(fx_n):
    fy_max = derated_max(P.mu_front, FZ, fx_n)
    assert fy_max == pytest.approx(math.sqrt((P.mu_front * FZ) ** 2 - fx_n ** 2))
    for alpha in (0.3, 0.6, 1.2):
        assert fiala_lateral(alpha, P.c_alpha_front_npr, fy_max) == pytest.approx(-fy_max)
        assert fiala_lateral(-alpha, P.c_alpha_front_npr, fy_max) == pytest.approx(fy_max)
    alphas = np.linspace(-0.5, 0.5, 2001)
    forces = np.array([fiala_lateral(a, P.c_alpha_front_npr, fy_max) for a in alphas])
    assert np.max(np.abs(forces)) <= fy_max * (1 + 1e-12)
    assert np.all(np.diff(forces) <= 1e-9)  # monotone: more slip never gives less force
    assert derated_max(P.mu_front, FZ, P.mu_front * FZ * 1.01) == 0.0  # all grip used longitudinally


def test_the_fiala_inverse_round_trips():
    fy_max = derated_max(P.mu_rear, FZ, 1000.0)
    for alpha in np.linspace(-0.15, 0.15, 31):
        fy = fiala_lateral(alpha, P.c_alpha_rear_npr, fy_max)
        if abs(fy) < fy_max * (1 - 1e-9):
            assert fiala_inverse(fy, P.c_alpha_rear_npr, fy_max) == pytest.approx(alpha, abs=1e-9)
    with pytest.raises(VehicleError, match="fy_max_n"):
        fiala_inverse(fy_max * 1.1, P.c_alpha_rear_npr, fy_max)


# -- the single-track model ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("ux_mps, delta_rad", [(8.0, 0.01), (15.0, 0.005)])
def test_steady_state_cornering_matches_the_linear_bicycle_with_the_understeer_gradient(ux_mps, delta_rad):
    veh = Vehicle()
    veh.reset(ux_mps=ux_mps)
    veh.delta_rad = delta_rad  # already at the steer: a step, not a slew
    for _ in range(1500):
        veh.step(delta_rad, 2.0 * (ux_mps - veh.state.ux_mps), 0.01)
    L, K = P.wheelbase_m, P.understeer_gradient_radpmps2
    u = veh.state.ux_mps
    r_linear = u * delta_rad / (L + K * u * u)
    assert K > 0  # Niki understeers
    assert veh.state.yaw_rate_radps == pytest.approx(r_linear, rel=0.02)


def test_from_rest_to_10_mps_and_back_to_a_stop_without_nan_or_reversing():
    veh = Vehicle()
    veh.reset()
    s_prev, ux_min, t = 0.0, 0.0, 0.0
    braking_seen = False
    for k in range(3000):
        t = k * 0.01
        ax_cmd = 2.0 if t < 6.0 and veh.state.ux_mps < 10.0 else (-3.0 if t >= 8.0 else 0.0)
        steer = 0.02 * math.sin(0.5 * t)
        f = veh.forces(veh.state, veh.delta_rad, veh.ax_mps2)
        assert f.fxr_n <= 0.0  # front-wheel drive: the rear axle only brakes
        if f.fxf_n < 0.0:
            braking_seen = True
            assert f.fxf_n / (f.fxf_n + f.fxr_n) == pytest.approx(0.70)
        veh.step(steer, ax_cmd, 0.01)
        assert all(math.isfinite(v) for v in veh.state)
        assert veh.state.ux_mps >= 0.0
        assert veh.state.s_m >= s_prev - 1e-9  # never backwards along the path
        s_prev = veh.state.s_m
        ux_min = min(ux_min, veh.state.ux_mps)
    assert braking_seen
    assert veh.state.ux_mps == 0.0 and ux_min == 0.0
    s_stopped = veh.state.s_m
    for _ in range(300):  # held at rest with the brakes on, steering to and fro
        veh.step(0.2, -1.0, 0.01)
    assert veh.state.s_m == s_stopped and veh.state.ux_mps == 0.0


def test_actuator_limits_and_rates_are_applied():
    veh = Vehicle()
    veh.reset(ux_mps=5.0)
    veh.step(1.0, 50.0, 0.01)
    assert veh.delta_rad == pytest.approx(P.delta_rate_max_radps * 0.01)
    assert veh.ax_mps2 == pytest.approx(P.ax_rate_max_mps3 * 0.01)
    for _ in range(500):
        veh.step(1.0, 50.0, 0.01)
    assert veh.delta_rad == pytest.approx(P.delta_max_rad)
    assert veh.ax_mps2 == pytest.approx(P.ax_max_mps2)


def test_non_finite_state_or_inputs_and_unphysical_parameters_are_rejected():
    veh = Vehicle()
    veh.reset()
    with pytest.raises(VehicleError, match="non-finite inputs"):
        veh.step(float("nan"), 0.0, 0.01)
    with pytest.raises(VehicleError, match="non-finite state"):
        veh.reset(ux_mps=float("inf"))
    with pytest.raises(VehicleError, match=r"VehicleParams.mass_kg must be in \[300, 10000\]"):
        VehicleParams(mass_kg=-5.0)
    with pytest.raises(VehicleError, match=r"VehicleParams.mu_front must be in"):
        VehicleParams(mu_front=3.0)
    with pytest.raises(VehicleError, match="dt_s must be in"):
        veh.step(0.0, 0.0, 0.5)


# -- the lateral MPC -------------------------------------------------------------------------------------------------
def test_the_batched_exponential_matches_scipy():
    import scipy.linalg

    rng = np.random.default_rng(3)
    M = rng.normal(size=(5, 7, 7)) * 20
    ref = np.stack([scipy.linalg.expm(m) for m in M])
    assert np.allclose(expm_batch(M), ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_the_long_step_table_matches_the_exact_discretisation():
    from occ_cosim.vehicle.mpc_model import TABLE_DU, augmented_matrices, long_step_table

    u_grid, table = long_step_table(P, 0.2, 1.0)
    U = np.random.default_rng(0).uniform(1.0, 39.0, 100)
    pos = (U - u_grid[0]) / TABLE_DU
    i0 = pos.astype(int)
    w = (pos - i0)[:, None, None]
    interpolated = (1 - w) * table[i0] + w * table[i0 + 1]
    n = len(U)
    exact = expm_batch(augmented_matrices(P, U, np.full(n, P.c_alpha_front_npr), np.full(n, P.c_alpha_rear_npr),
                                          np.zeros(n), np.zeros(n), np.full(n, 0.2)))
    scale = np.abs(exact).max(axis=(1, 2))[:, None, None]
    assert np.all(np.abs(interpolated - exact) <= 1e-4 * scale)


def test_the_qp_layout_writes_each_named_block_where_it_declared_its_entries():
    from occ_cosim.vehicle.mpc import QpLayout

    lay = QpLayout(3)
    rows = np.concatenate([b.row_ids for b in lay.constraints])
    assert sorted(rows) == list(range(lay.n_con))  # every row belongs to exactly one block
    lay.dyn.phi[...] = np.arange(3 * 16).reshape(3, 4, 4) + 1.0
    lay.dyn.g1[...] = -7.0
    A = lay.A.toarray()
    step, i, j = 2, 1, 3
    assert A[lay.dyn.row_ids[4 * step + i], lay.q.cols[step, j]] == 16 * step + 4 * i + j + 1
    assert A[lay.dyn.row_ids[4 * step + i], lay.delta.cols[step + 1]] == -7.0
    assert A[lay.dyn.row_ids[4 * step + i], lay.q.cols[step + 1, i]] == -1.0
    lay.env_high.hi[2] = 1.5  # bounds are views on the block's (interleaved) rows
    assert lay.u[lay.env_high.row_ids[2]] == 1.5 and np.isinf(np.delete(lay.u, lay.env_high.row_ids[2])).all()
    lay.cost.delta_cross[1] = 3.0
    assert lay.P.toarray()[lay.delta.cols[1], lay.delta.cols[2]] == 3.0


def test_the_correction_step_keeps_long_nodes_fixed_in_absolute_time():
    mpc = LateralMpc()
    grids = []
    for t in (0.0, 0.01, 0.05, 0.13, 0.2, 0.37):
        dts = mpc.time_steps(t)
        nodes = t + np.concatenate([[0.0], np.cumsum(dts)])
        long_nodes = nodes[mpc.p.n_short + 1:]
        assert np.allclose(long_nodes / mpc.p.dt_long_s, np.round(long_nodes / mpc.p.dt_long_s))
        assert mpc.p.dt_short_s - 1e-9 <= dts[mpc.p.n_short] < mpc.p.dt_long_s + mpc.p.dt_short_s
        grids.append(set(np.round(long_nodes, 9)))
    assert len(grids[0] & grids[-1]) >= mpc.p.n_long - 3


def _track_offset(e0_m: float, ux_mps: float = 10.0, seconds: float = 8.0):
    veh = Vehicle()
    veh.reset(e_m=e0_m, ux_mps=ux_mps)
    mpc, spd = LateralMpc(), SpeedController()
    es, fails = [], 0
    for k in range(int(seconds / 0.01)):
        t = k * 0.01
        res = mpc.solve(t, veh.state, veh.delta_rad, spd.predict(veh.state.ux_mps, ux_mps, mpc.time_steps(t)))
        fails += res.fallback
        veh.step(res.delta_rad, 1.0 * (ux_mps - veh.state.ux_mps), 0.01)
        es.append(veh.state.lat_m)
    return np.array(es), fails


def test_from_a_1_m_offset_e_decays_without_overshoot_beyond_0_2_m():
    es, fails = _track_offset(1.0)
    assert fails == 0
    assert es.min() > -0.2          # overshoot past the path stays under 0.2 m
    assert abs(es[-1]) < 0.05       # and the offset is gone
    assert es[200] < 0.8            # it does decay (2 s in)


def test_round_the_parked_vehicle_with_clearance_and_back_into_the_ego_lane():
    res, m = drive(1.0, False, LoopConfig(mpc_period_s=0.01))
    assert m["mpc_failures"] == 0
    assert m["min_parked_clearance_m"] >= 0.3
    assert m["peak_abs_e_m"] > STUDY_PARKED.l_max + 0.9  # it did pass through the opposing lane
    assert abs(m["final_l_m"]) < 0.3                      # and came back to the ego lane's centre
    assert m["reached_goal"] and not m["collision"]
    # The car's body never leaves the road.
    assert np.all(res.log["e_m"] < 5.4 - 0.9)


def test_stop_at_crosswalk_stops_the_front_bumper_before_the_crosswalk():
    res, m = drive(1.0, True, LoopConfig(mpc_period_s=0.01))
    assert m["final_front_s_m"] < CROSSWALK.s_min
    assert m["final_front_s_m"] > CROSSWALK.s_min - 3.0   # and close to it, not far short
    assert m["final_speed_mps"] < 0.05
    assert np.all(res.log["front_s_m"] < CROSSWALK.s_min)
    assert m["peak_decel_mps2"] <= 3.5                    # within comfortable deceleration
    assert m["min_parked_clearance_m"] >= 0.3


def test_a_low_speed_cap_makes_the_horizon_too_short_to_plan_round_the_parked_vehicle():
    """The study's QMDP failure (README.md, "The study's six runs"): at 1 m/s the 4.1 s horizon covers about 4 m, the parked vehicle
    enters it too late to steer round, and the car stops behind it. At 2 m/s the car, kinematic at that speed and
    with 18 degrees of steer, still gets round (see the README)."""
    _, slow = drive(0.1, False, LoopConfig(mpc_period_s=0.05, duration_s=25.0))
    assert slow["final_front_s_m"] < STUDY_PARKED.s_min
    assert not slow["reached_goal"] and not slow["collision"]
    assert slow["min_parked_clearance_m"] > 0.0
    _, faster = drive(0.2, False, LoopConfig(mpc_period_s=0.05, duration_s=25.0))
    assert faster["final_s_m"] > STUDY_PARKED.s_max + 5.0


def test_daqp_plans_match_osqp_run_to_a_tight_tolerance_on_qps_recorded_round_the_parked_vehicle():
    """The condensed QP solved by DAQP (the default) against the sparse QP solved by OSQP at eps 1e-8, on the
    inputs of the MPC's solves on a drive round the study's parked vehicle, replayed in order into one DAQP
    controller (its warm working set, as in a run) and every 10th also into a fresh OSQP one: the same steer plan,
    lateral plan, envelope slack and blocked stop. Then the same with a second vehicle beside the parked one,
    leaving no room to pass (an empty envelope: the soft rows violated, the stop asked for)."""
    import dataclasses

    from occ_cosim.core.geometry import PathBox
    from occ_cosim.vehicle import mpc as mpc_module

    calls = []
    solve = mpc_module.LateralMpc.solve

    def record(self, t, x, delta, ux_nodes=None, obstacles=(), keep_clear=()):
        assert not keep_clear  # nobody beside the car in the drive sandbox
        calls.append((t, x, delta, None if ux_nodes is None else np.array(ux_nodes), tuple(obstacles)))
        return solve(self, t, x, delta, ux_nodes, obstacles)

    mpc_module.LateralMpc.solve = record
    try:
        drive(1.0, False, LoopConfig(mpc_period_s=0.01, duration_s=6.0))
    finally:
        mpc_module.LateralMpc.solve = solve
    tight = MpcParams(solver="osqp", eps_abs=1e-8, eps_rel=1e-8, max_iter=100000)
    wall = PathBox(STUDY_PARKED.s_min, STUDY_PARKED.s_max, STUDY_PARKED.l_max + 1.2, STUDY_PARKED.l_max + 2.5)
    for extra, want_blocked in (((), False), ((wall,), True)):
        warm = LateralMpc(dataclasses.replace(tight, solver="daqp"))
        checked = binding = blocked = 0
        for k, (t, x, delta, ux_nodes, obstacles) in enumerate(calls):
            a = warm.solve(t, x, delta, ux_nodes, obstacles + extra)
            assert not a.fallback, (t, a.status)
            if k % 10:
                continue
            b = LateralMpc(tight).solve(t, x, delta, ux_nodes, obstacles + extra)
            assert not b.fallback, (t, b.status)
            assert np.max(np.abs(a.delta_plan_rad - b.delta_plan_rad)) < 1e-5, t
            assert np.max(np.abs(a.e_plan_m - b.e_plan_m)) < 1e-5, t
            assert abs(a.env_slack_max_m - b.env_slack_max_m) < 1e-5, t
            assert a.blocked_s_m == b.blocked_s_m, t
            checked += 1
            binding += bool(np.any(np.abs(a.e_plan_m[1:] - a.e_min_m[1:]) < 1e-6))  # on the envelope's edge
            blocked += a.blocked_s_m is not None
        # Round the parked vehicle the plan rides the envelope's edge; with the wall the envelope is empty there.
        assert checked >= 50 and (binding >= 20 or want_blocked), (checked, binding)
        assert (blocked > 0) == want_blocked, blocked


def test_a_plan_whose_front_corner_eats_the_buffer_is_blocked_though_its_centre_keeps_the_envelope():
    """A standing obstacle ahead, the plan's centre of gravity on its bound (no slack). Parallel to it, the plan
    clears it; heading 0.2 rad towards it, the front corner, 2.1 m ahead, comes 0.42 m into the 0.5 m buffer (more
    than block_slack_m, 0.3), so the plan is blocked at its near edge, on either side; 0.1 rad (0.21 m) still
    passes. The corner does not count where it is not beside the obstacle, nor where it is no deeper than now (a
    car standing there is not held for good), nor once the obstacle's near edge is more than 0.5 m behind the front
    bumper, where a stop no longer binds (it would hide the stop for an obstacle farther on)."""
    from occ_cosim.core.geometry import PathBox

    mpc = LateralMpc(MpcParams())
    body, p = mpc.body, mpc.p
    half_w = 0.5 * body.width_m + p.obstacle_buffer_m
    left, right = PathBox(20.0, 25.0, 1.0, 3.0), PathBox(20.0, 25.0, -3.0, -1.0)
    s_nodes, no_slack = np.linspace(15.0, 30.0, 31), np.zeros(31)

    def blocked(ob, dpsi, s=s_nodes, dpsi_now=0.0):
        e_bound = ob.l_min - half_w if ob is left else ob.l_max + half_w
        heading = np.full(31, dpsi)
        heading[0] = dpsi_now
        return mpc._blocked(s, no_slack, [ob], None, (0.0, np.full(31, e_bound), heading))

    assert blocked(left, 0.0) is None and blocked(right, 0.0) is None
    assert blocked(left, 0.2) == left.s_min and blocked(right, -0.2) == right.s_min
    assert blocked(left, -0.2) is None and blocked(right, 0.2) is None  # heading away from it
    assert blocked(left, 0.1) is None
    assert blocked(left, 0.2, dpsi_now=0.2) is None  # no deeper than the corner is now
    # The whole plan before the obstacle: the front corner is beside it only from s = 20 - 0.5 - 2.115 on.
    assert blocked(left, 0.2, np.linspace(5.0, 17.0, 31)) is None
    assert blocked(left, 0.2, np.linspace(5.0, 17.5, 31)) == left.s_min
    # The front bumper 0.6 m past the near edge: beside it, no stop.
    assert blocked(left, 0.2, np.linspace(20.6 - body.cg_to_front_m, 30.0, 31)) is None
    # Without the plan the rule is the centre's alone, as before.
    assert mpc._blocked(s_nodes, no_slack, [left], None) is None


def test_the_vehicle_beside_the_car_does_not_hide_the_stop_before_the_next_one():
    """Two standing vehicles in a row on the car's left, the car beside the first (its front bumper 3 m past the
    first's near edge) and its plan 0.45 m past the envelope at nodes alongside both. Towards the vehicles, the stop
    must be the second's near edge, which a stop still binds before; the first's, behind the bumper, would bind
    nothing (Fremont dart-out 25100190, `pomdp`, passed the second at 0.09 m so). Where the plan leans the other
    way (on the road's edge), or with only the first in the way, the stop is the first's, as before: reported (so
    that the MPC keeps solving), though the speed profile ignores it."""
    from occ_cosim.core.geometry import PathBox

    mpc = LateralMpc(MpcParams())
    body, p = mpc.body, mpc.p
    first, second = PathBox(20.0, 26.0, 1.0, 3.0), PathBox(29.0, 33.0, 1.0, 3.0)
    s_nodes, slack, flat = np.linspace(23.0 - body.cg_to_front_m, 36.0, 31), np.full(31, 0.45), np.zeros(31)
    e_max = 1.0 - 0.5 * body.width_m - p.obstacle_buffer_m
    env = (np.full(31, -3.0), np.full(31, e_max))
    towards, away = (0.0, np.full(31, e_max + 0.45), flat), (0.0, np.full(31, -3.45), flat)

    def blocked(obstacles, plan=towards, s=s_nodes):
        return mpc._blocked(s, slack, obstacles, None, plan, env)

    assert blocked([first, second]) == second.s_min and blocked([second, first]) == second.s_min
    assert blocked([first, second], away) == first.s_min
    assert blocked([first]) == first.s_min
    # The bumper 0.5 m past the first's near edge or less: a stop before the first still binds, and it is nearer.
    assert blocked([first, second], s=np.linspace(20.4 - body.cg_to_front_m, 36.0, 31)) == first.s_min
    # Without the plan and the envelope the slack is taken to be on the vehicles' side.
    assert mpc._blocked(s_nodes, slack, [first, second], None) == second.s_min


def test_an_unsolved_qp_falls_back_to_the_shifted_plan_and_brakes():
    """max_iter=10: OSQP stops before convergence on most steps. Nothing crashes, no unsolved solution is applied
    (each step is a fallback) and the speed controller brakes while in fallback."""
    from occ_cosim.sim.episode import Episode, FixedScalePolicy
    from occ_cosim.world.scenario import make_scenario

    ep = Episode(make_scenario("empty"), FixedScalePolicy(1.0), None, LoopConfig(mpc_period_s=0.01, duration_s=3.0),
                 mpc=MpcParams(solver="osqp", max_iter=10))
    res = ep.run()
    fb = res.log["mpc_fallback"] > 0.5
    assert fb.sum() > 0
    assert np.all(res.log["ax_cmd_mps2"][fb] <= -ep.speed.p.fallback_brake_mps2 + 1e-9)
    assert np.all(np.isfinite(res.log["delta_rad"]))


def test_which_osqp_ends_the_mpc_applies():
    """Real OSQP on min x^2 s.t. x >= 1: solved is applied; stopped at the iteration limit, only within eps_abs of
    the constraint (its primal residual); a primal infeasible problem (x >= 2 and x <= 1) never."""
    import osqp
    import scipy.sparse as sp
    from occ_cosim.vehicle.mpc import _usable

    def info(A, l, u, **settings):
        s = osqp.OSQP()
        s.setup(sp.csc_matrix([[1.0]]), np.zeros(1), sp.csc_matrix(A), np.array(l), np.array(u), verbose=False,
                **settings)
        return s.solve(raise_error=False).info

    assert info([[1.0]], [1.0], [np.inf]).status_val == osqp.SolverStatus.OSQP_SOLVED
    assert _usable(info([[1.0]], [1.0], [np.inf]), 1e-3)
    early = info([[1.0]], [1.0], [np.inf], max_iter=10, eps_abs=1e-12, eps_rel=1e-12, check_termination=1)
    assert early.status_val == osqp.SolverStatus.OSQP_MAX_ITER_REACHED and early.prim_res > 0.0
    assert _usable(early, 2.0 * early.prim_res) and not _usable(early, 0.5 * early.prim_res)
    infeasible = info([[1.0], [1.0]], [2.0, -np.inf], [np.inf, 1.0])
    assert infeasible.status_val == osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE and not _usable(infeasible, 1e9)


def test_a_solve_stopped_early_but_feasible_is_applied_round_a_long_parked_vehicle_close_ahead():
    """In SUMO, random seed 20340505: a 5.8 m parked vehicle whose rear is 7.8 m ahead of the front bumper, the car
    from rest at full speed. Three solves in a row stop at OSQP's iteration limit with the constraints met (primal
    residual at most 2e-4): taken as failures, the stale plan steered the car back into its lane beside the vehicle
    and it touched it; applied, the car passes it with its clearance."""
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.world.scenario import make_scenario

    res, m = simulate(make_scenario("random", seed=20340505), "oracle", LoopConfig(duration_s=8.0))
    assert m["mpc_failures"] == 0 and not m["collision_vehicle"]
    assert m["min_parked_clearance_m"] > 0.3


def test_mpc_params_out_of_range_are_rejected():
    with pytest.raises(ValueError, match=r"MpcParams.n_long must be an integer in \[1, 100\]"):
        MpcParams(n_long=0)
    with pytest.raises(ValueError, match=r"MpcParams.dt_long_s must be in"):
        MpcParams(dt_long_s=-1.0)


# -- the speed profile -----------------------------------------------------------------------------------------------
def test_the_speed_profile_stops_before_a_known_stop_at_comfortable_deceleration():
    spd = SpeedController()
    p = spd.p
    v, _, _ = spd.profile(0.0, [50.0], horizon_m=100.0)
    assert v == p.v_max_mps
    d = 10.0
    v, slope, nearest = spd.profile(50.0 - p.stop_margin_m - d, [50.0], horizon_m=100.0)
    assert nearest == pytest.approx(d + p.stop_margin_m)
    assert v == pytest.approx(math.sqrt(2 * p.a_comf_mps2 * d))
    assert v * slope == pytest.approx(-p.a_comf_mps2)
    assert spd.profile(50.0 - p.stop_margin_m + 0.1, [50.0], 100.0)[0] == 0.0
    assert spd.profile(0.0, [50.0], horizon_m=30.0)[0] == p.v_max_mps  # beyond the horizon: not yet known


def test_a_stop_known_late_is_braked_for_harder_than_the_comfortable_profile():
    spd = SpeedController()
    ax, v_ref = spd.command(5.0, 48.0, 1.0, [50.0], horizon_m=100.0)  # 2 m before the stop at 5 m/s
    assert v_ref == pytest.approx(math.sqrt(2 * spd.p.a_comf_mps2 * (2.0 - spd.p.stop_margin_m)))
    assert ax <= -5.0 ** 2 / (2 * 2.0) + 1e-9          # enough to stop before it, beyond the comfortable 2.5
    ax_past, _ = spd.command(2.0, 50.2, 1.0, [50.0], horizon_m=100.0)  # the bumper already past the stop line
    assert ax_past == -spd.p.a_brake_mps2


# -- the command -----------------------------------------------------------------------------------------------------
def test_drive_cli_writes_a_complete_run_directory(tmp_path):
    out = tmp_path / "drive"
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "drive", "--stop-at-crosswalk", "--duration", "8",
                           "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["frames.npz", "log.csv", "overview.png", "summary.json"]
    # a drive has no SUMO: its animation has one frame every 0.1 s of the log, without persons or grid
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "animate", str(out), "--every", "2", "--quiet"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    from PIL import Image

    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == 40  # 8 s, a frame every 0.2 s
    summary = json.loads((out / "summary.json").read_text())
    for key in ("min_parked_clearance_m", "final_s_m", "final_front_s_m", "peak_abs_e_m", "mpc_failures",
                "mpc_solve_ms_median", "mpc_solve_ms_p99"):
        assert key in summary
    assert summary["final_front_s_m"] < CROSSWALK.s_min
    import pandas as pd

    log = pd.read_csv(out / "log.csv")
    assert len(log) == 800 and {"t_s", "E_m", "N_m", "psi_rad", "Ux_mps", "s_m", "e_m", "delta_rad",
                                "ax_mps2", "scale"} <= set(log.columns)
    # An existing run directory is not overwritten without --overwrite.
    again = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "drive", "--out", str(out)],
                           capture_output=True, text=True)
    assert again.returncode == 2 and "already exists" in again.stderr
    assert json.loads((out / "summary.json").read_text()) == summary


def test_drive_cli_rejects_a_bad_scale_and_leaves_nothing(tmp_path):
    out = tmp_path / "bad"
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "drive", "--scale", "1.5", "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "--scale must be in [0, 1]" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.iterdir())
