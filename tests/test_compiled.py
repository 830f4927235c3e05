"""The compiled inner loops (occ_cosim.core.compiled) against plain references: the same numbers bit for bit."""

import numpy as np
import pytest

from occ_cosim.core import compiled
from occ_cosim.world.footprints import crosswalk_index
from occ_cosim.core.geometry import box_corners
from occ_cosim.world.site import default_map
from occ_cosim.vehicle.plant import Vehicle, VehicleState


def test_vehicle_step_is_the_python_reference_bit_for_bit():
    """The compiled RK4 step, and the whole motion of a step (coming to rest inside it, the low-speed blend), against
    plain Python: exactly equal, on every regime (fast, near rest, braking to rest within the step)."""
    rng = np.random.default_rng(11)
    veh = Vehicle()
    p, regimes = veh.p, set()
    for _ in range(3000):
        x = VehicleState(*(rng.normal(size=8) * [1.0, 0.5, 8.0, 1.0, 50.0, 50.0, 30.0, 2.0]))
        if rng.random() < 0.2:  # near rest, where the slip speed floor and the brake hold act
            x = x._replace(ux_mps=abs(x.ux_mps) * 0.01)
        delta, ax, dt = rng.normal() * 0.3, rng.normal() * 4.0, float(rng.choice([0.01, 0.003, 0.1]))
        rk4 = VehicleState._make(compiled.vehicle_rk4(np.array(x), delta, ax, dt, veh._packed).tolist())
        assert rk4 == veh.rk4_reference(x, delta, ax, dt)
        xn, finite = compiled.vehicle_advance(x, delta, ax, dt, veh._packed, p.kin_blend_low_mps,
                                              p.kin_blend_high_mps, p.wheelbase_m, p.b_m)
        assert finite and VehicleState._make(xn) == veh._advance(x, delta, ax, dt)
        regimes.add("rest" if xn[2] == 0.0 else "blend" if xn[2] < p.kin_blend_high_mps else "dynamic")
    assert regimes == {"rest", "blend", "dynamic"}


def _corners_reference(e, n, psi, length, width):
    fe, fn = -np.sin(psi), np.cos(psi)
    out = np.empty(e.shape + (4, 2))
    for k, (a, b) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        out[..., k, 0] = e + a * 0.5 * length * fe + b * 0.5 * width * -fn
        out[..., k, 1] = n + a * 0.5 * length * fn + b * 0.5 * width * fe
    return out


def _crosswalk_reference(roadmap, corners):
    """The separating-axis test written with numpy over all boxes, as the kernel replaced it except for one line: the
    crosswalk's corners are projected with a plain multiply and add, not a BLAS matrix product (which fuses them, so
    the old code's answer could differ within about 1e-12 m of an edge; see occ_cosim/core/compiled.py)."""
    s, l = roadmap.frame.to_path(corners[..., 0], corners[..., 1])
    pts = np.stack([s, l], axis=-1)
    out = np.full(len(corners), -1, dtype=np.int8)
    for k in range(len(roadmap.crosswalks) - 1, -1, -1):
        b = roadmap.crosswalks[k].box
        cw = np.array([[b.s_min, b.l_min], [b.s_max, b.l_min], [b.s_max, b.l_max], [b.s_min, b.l_max]])
        hit = (pts[..., 0].max(1) > b.s_min) & (pts[..., 0].min(1) < b.s_max) \
            & (pts[..., 1].max(1) > b.l_min) & (pts[..., 1].min(1) < b.l_max)
        for e in (pts[:, 1] - pts[:, 0], pts[:, 3] - pts[:, 0]):
            axis = np.stack([-e[:, 1], e[:, 0]], axis=-1)
            proj = np.einsum("nkd,nd->nk", pts, axis)
            proj_cw = cw[:, :1] * axis[:, 0] + cw[:, 1:] * axis[:, 1]
            hit &= (proj.max(1) > proj_cw.min(0)) & (proj.min(1) < proj_cw.max(0))
        out[hit] = k
    return out


def test_box_corners_and_crosswalk_test_match_their_numpy_references():
    roadmap = default_map()
    rng = np.random.default_rng(5)
    cw = roadmap.crosswalk.box
    n = 4000
    s = rng.uniform(cw.s_min - 4.0, cw.s_max + 4.0, n)
    l = rng.uniform(cw.l_min - 3.0, cw.l_max + 3.0, n)
    e, north = roadmap.frame.to_world(s, l)
    psi = rng.uniform(-np.pi, np.pi, n)
    length, width = rng.uniform(0.3, 6.0, n), rng.uniform(0.3, 2.5, n)
    corners = box_corners(e, north, psi, length, width)
    np.testing.assert_array_equal(corners, _corners_reference(e, north, psi, length, width))
    got = crosswalk_index(roadmap, corners)
    np.testing.assert_array_equal(got, _crosswalk_reference(roadmap, corners))
    assert 0.2 < np.mean(got >= 0) < 0.9  # both outcomes are exercised


@pytest.mark.parametrize("n_rows, r0, r1", [(1, 0, 1), (7, 0, 7), (7, 2, 5), (7, 3, 3)])
def test_tile_counts_split_by_state_and_rectangle(n_rows, r0, r1):
    rng = np.random.default_rng(n_rows + r0)
    tiles = rng.integers(0, 3, size=(n_rows, 9)).astype(np.int8)
    rows, a, b = np.array([r0, r1]), np.array([2, 5]), np.array([4, 9])
    got = compiled.count_states(tiles, rows, a, b)
    unobs = tiles == compiled.UNOBSERVABLE
    assert list(got[:3]) == [int(np.sum(tiles == v)) for v in range(3)]
    assert got[3] == unobs[r0:r1, 2:5].sum() and got[4] == unobs[r0:r1, 4:9].sum()


def test_a_footprint_around_the_sensor_hides_every_tile_it_does_not_cover():
    from occ_cosim.perception.occupancy import FREE, OCCUPIED, UNOBSERVABLE, GridSpec, OcclusionGrid

    grid = OcclusionGrid(GridSpec(n_ahead=30, n_lateral=12, tiles_per_m=1.0))
    around = np.array([[[2.0, 1.0], [-2.0, 1.0], [-2.0, -1.0], [2.0, -1.0]]])   # the sensor at its centre
    other = np.array([[[12.0, 3.0], [10.0, 3.0], [10.0, 1.0], [12.0, 1.0]]])
    tiles = grid.tiles(np.concatenate([around, other]))
    x, y = grid._x[:, None], grid._y[None, :]
    in_around = (x <= 2.0) & (np.abs(y) <= 1.0)
    in_other = (x >= 10.0) & (x <= 12.0) & (y >= 1.0) & (y <= 3.0)
    assert np.array_equal(tiles == OCCUPIED, in_around | in_other)
    assert np.all(tiles[~(in_around | in_other)] == UNOBSERVABLE)
    assert not grid.detected(np.concatenate([around, other]), np.array([1])).any()
    nan_box = np.full((1, 4, 2), np.nan)  # a non-finite footprint does not put the sensor inside
    assert (grid.tiles(np.concatenate([other, nan_box])) == FREE).any()  # inside, no tile would be free


def test_the_mpc_writes_to_osqp_what_its_public_update_would():
    """LateralMpc._update feeds OSQP's compiled solver directly; a second solver fed through the public
    osqp.OSQP.update with the same data and warm start gives the same solution bit for bit."""
    import osqp

    from occ_cosim.vehicle.mpc import LateralMpc, MpcParams, _shifted_primal
    from occ_cosim.vehicle.plant import VehicleState

    mpc = LateralMpc(MpcParams(solver="osqp"))
    lay = mpc.layout
    public = None
    x = VehicleState(0.0, 0.0, 6.0, mpc._path_heading, 0.0, 0.0, 0.0, 0.3)
    for k in range(8):
        t = 0.1 * k
        plan_before = mpc._plan
        res = mpc.solve(t, x._replace(lat_m=0.3 - 0.03 * k), 0.0)
        assert not res.fallback
        if public is None:
            public = osqp.OSQP()
            public.setup(lay.P.copy(), lay.lin_cost, lay.A.copy(), lay.l, lay.u, warm_starting=True, polishing=False,
                         verbose=False, eps_abs=mpc.p.eps_abs, eps_rel=mpc.p.eps_rel, max_iter=mpc.p.max_iter,
                         check_termination=mpc.p.check_termination,
                         adaptive_rho_interval=mpc.p.adaptive_rho_interval)
        else:
            public.update(Px=lay.P.data, Ax=lay.A.data, q=lay.lin_cost, l=lay.l, u=lay.u)
            public.warm_start(x=_shifted_primal(lay, plan_before, res.t_nodes_s), y=plan_before.y)
        got = public.solve(raise_error=False)
        assert np.array_equal(got.x, mpc._plan.z)


def _augmented_reference(v, ux, cf, cr, fy0f, fy0r, dt):
    """The numpy code ``compiled.augmented_matrices`` replaced."""
    m, iz, a, b = v.mass_kg, v.iz_kgm2, v.a_m, v.b_m
    M = np.zeros((len(ux), 7, 7))
    M[:, 0, 0] = -(cf + cr) / (m * ux)
    M[:, 0, 1] = -(a * cf - b * cr) / (m * ux) - ux
    M[:, 1, 0] = -(a * cf - b * cr) / (iz * ux)
    M[:, 1, 1] = -(a * a * cf + b * b * cr) / (iz * ux)
    M[:, 2, 1] = 1.0
    M[:, 3, 0] = 1.0
    M[:, 3, 2] = ux
    M[:, 0, 4] = cf / m
    M[:, 1, 4] = a * cf / iz
    M[:, 0, 6] = (fy0f + fy0r) / m
    M[:, 1, 6] = (a * fy0f - b * fy0r) / iz
    M[:, :4, :] *= np.asarray(dt)[:, None, None]
    M[:, 4, 5] = 1.0
    return M


def test_the_mpc_models_per_solve_kernels_match_their_numpy_references():
    """The augmented matrices, the long-step table's interpolation and the split into step matrices."""
    from occ_cosim.vehicle.mpc_model import NQ, augmented_matrices
    from occ_cosim.vehicle.plant import VehicleParams

    v, rng = VehicleParams(), np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 30))
        ux = rng.uniform(0.5, 40.0, n)
        cf, cr = rng.uniform(0.05, 1.0, (2, n)) * [[v.c_alpha_front_npr], [v.c_alpha_rear_npr]]
        fy0f, fy0r, dt = rng.normal(0.0, 2000.0, n), rng.normal(0.0, 2000.0, n), rng.uniform(0.001, 0.3, n)
        assert np.array_equal(augmented_matrices(v, ux, cf, cr, fy0f, fy0r, dt),
                              _augmented_reference(v, ux, cf, cr, fy0f, fy0r, dt))
        table, pos = rng.normal(size=(50, 7, 7)), rng.uniform(0.0, 48.999, n)
        out = np.empty((n, 7, 7))
        compiled.interpolate_rows(table, pos, out)
        i0 = pos.astype(np.int64)
        w = (pos - i0)[:, None, None]
        assert np.array_equal(out, (1.0 - w) * table[i0] + w * table[i0 + 1])
        n_short = int(rng.integers(1, 12))
        E = rng.normal(size=(n + 1, 7, 7))
        E = E[np.concatenate([np.zeros(n_short, dtype=np.int64), np.arange(1, n + 1)])]
        phi, g0, g1, gamma = compiled.step_matrices(E[n_short - 1:], n_short, NQ)
        ramp = E[:, :NQ, 5].copy()
        ramp[:n_short] = 0.0
        assert np.array_equal(phi, E[:, :NQ, :NQ]) and np.array_equal(g1, ramp)
        assert np.array_equal(g0, E[:, :NQ, 4] - ramp) and np.array_equal(gamma, E[:, :NQ, 6])


def test_the_shifted_warm_start_matches_its_numpy_reference():
    from occ_cosim.vehicle.mpc import LateralMpc, _Plan, _shifted_primal

    lay, rng = LateralMpc().layout, np.random.default_rng(4)
    for _ in range(200):
        t0 = rng.uniform(0.0, 30.0)
        plan_t = t0 + np.concatenate([[0.0], np.cumsum(rng.uniform(0.005, 0.3, lay.n_steps))])
        plan = _Plan(plan_t, np.zeros(lay.n_nodes), rng.normal(size=lay.n_var), np.zeros(1))
        t_nodes = plan_t + rng.uniform(-0.2, 0.5)
        idx = np.clip(np.searchsorted(plan.t_s, t_nodes, side="right") - 1, 0, lay.n_steps - 1)
        w = np.clip((t_nodes - plan.t_s[idx]) / (plan.t_s[idx + 1] - plan.t_s[idx]), 0.0, 1.0)
        node, col = lay.node_of_var, lay.col_of_var
        ref = (1.0 - w[node]) * plan.z[lay.var_at[idx[node], col]] + w[node] * plan.z[lay.var_at[idx[node] + 1, col]]
        assert np.array_equal(_shifted_primal(lay, plan, t_nodes), ref)


def test_the_plans_steer_between_solves_is_numpys_interpolation_bit_for_bit():
    """``mpc.interp`` (plain Python at every control step) against ``np.interp``: inside, outside, on the nodes, over
    uneven and nearly coincident node times and steers of every scale."""
    from occ_cosim.vehicle.mpc import interp

    rng = np.random.default_rng(5)
    for _ in range(3000):
        n = int(rng.integers(2, 32))
        xp = np.cumsum(rng.choice([0.01, 0.02, 0.1, 1e-9], n)) + rng.uniform(-5, 5)
        fp = rng.normal(size=n) * rng.choice([1e-3, 1.0, 1e3])
        for x in [*rng.uniform(xp[0] - 0.05, xp[-1] + 0.05, 4), xp[0], xp[-1], xp[n // 2]]:
            assert interp(float(x), xp.tolist(), fp.tolist()) == float(np.interp(x, xp, fp))


def _boxes_distance_reference(ce, cn, fe, fn, length, width, polys):
    """The metrics' box-to-polygon distance as numpy computed it before the kernel (each box in its own frame)."""
    fe, fn = fe[:, None], fn[:, None]
    d = polys - np.stack([ce, cn], axis=-1)[:, None, :]
    x, y = d[..., 0] * fe + d[..., 1] * fn, d[..., 1] * fe - d[..., 0] * fn
    hl, hw = 0.5 * length, 0.5 * width
    dx, dy = np.maximum(np.abs(x) - hl, 0.0), np.maximum(np.abs(y) - hw, 0.0)
    d_vert = np.sqrt(dx * dx + dy * dy).min(axis=-1)
    pts = np.stack([x, y], axis=-1)
    box = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    nxt = np.roll(pts, -1, axis=-2)
    p, a, b = box[None, :, None, :], pts[:, None, :, :], nxt[:, None, :, :]
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    dd = p - (a + t[..., None] * ab)
    d_edge = np.sqrt(np.sum(dd * dd, axis=-1)).min(axis=(-2, -1))
    sep = (x.min(-1) > hl) | (x.max(-1) < -hl) | (y.min(-1) > hw) | (y.max(-1) < -hw)
    edges = nxt - pts
    normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)
    pp = np.einsum("nid,nkd->nki", pts, normals)
    pb = np.einsum("id,nkd->nki", box, normals)
    sep |= ((pp.max(-1) < pb.min(-1)) | (pb.max(-1) < pp.min(-1))).any(-1)
    return np.where(sep, np.minimum(d_vert, d_edge), 0.0)


def test_box_to_polygon_distance_matches_its_numpy_reference():
    """The metrics' footprint distances (compiled) against the numpy code they replaced, bit for bit: random pairs,
    overlapping ones and pairs placed exactly touching or a hair apart (where the separating-axis test decides)."""
    from occ_cosim.core.geometry import boxes_distance_to_polygons

    rng = np.random.default_rng(5)
    n = 20000
    ce, cn = rng.normal(size=n) * 3.0, rng.normal(size=n) * 3.0
    psi = rng.uniform(-np.pi, np.pi, n)
    fe, fn = -np.sin(psi), np.cos(psi)
    length, width = 4.7, 1.9
    pe, pn = rng.normal(size=n) * 3.0, rng.normal(size=n) * 3.0
    polys = box_corners(pe, pn, rng.uniform(-np.pi, np.pi, n), rng.uniform(0.3, 6.0, n), rng.uniform(0.3, 2.5, n))
    # A quarter placed touching the box's front (axis-aligned with it) or 1e-13 m ahead of it.
    t = slice(0, n // 4)
    gap = np.where(rng.random(n // 4) < 0.5, 0.0, 1e-13)
    ahead = 0.5 * length + gap + 0.25
    polys[t] = box_corners(ce[t] + ahead * fe[t], cn[t] + ahead * fn[t], psi[t], np.full(n // 4, 0.5),
                           np.full(n // 4, 0.5))
    polys[-3:, 1, 0] = np.nan  # a NaN corner (corrupted data) is a distance of 0, as numpy's arithmetic gives
    got = boxes_distance_to_polygons(ce, cn, fe, fn, length, width, polys)
    want = _boxes_distance_reference(ce, cn, fe, fn, length, width, polys)
    assert np.all(want[-3:] == 0.0)
    assert np.array_equal(got, want)
    assert (want == 0.0).sum() > n // 10 and (want > 0.0).sum() > n // 2  # both kinds of pair are there
