"""The hot inner loops, compiled with numba (docs/design.md, "How fast"): the occlusion grid's per-row interval fill,
its detection test and tile counts (``occ_cosim.perception.occupancy``), the footprints' corners and crosswalk test
(``occ_cosim.world.footprints``), the vehicle's RK4 step (``occ_cosim.vehicle.plant``) and the lateral MPC's
per-solve elementwise work (``occ_cosim.vehicle.mpc_model``, ``occ_cosim.vehicle.mpc``).

Each is written as plain loops doing the same floating-point operations in the same order as the numpy or Python
code it replaced, so results are the same bit for bit, without numpy's per-call overhead on small arrays or its
(regions x half-planes x rows) temporaries (numba contracts no multiply-add into a fused one). The vehicle step
replaced Python's ``math`` calls and makes the same C-library calls. The grid's whole step (``observe``) and SUMO's
footprints (``sumo_footprints``) also take over numpy's ``sin``, ``cos``, ``arctan2`` and ``radians`` with the C
library's: on x86-64 without AVX-512 (this project's machines) numpy's float64 versions are the C library's, equal on
a million values each; on a CPU with AVX-512 numpy calls Intel's SVML for some of them, which can round the last bit
differently, so there results can differ from the earlier numpy code's by rounding (each code stays deterministic).
One exception: the crosswalk test projects the crosswalk's corners with a plain multiply and add where the old numpy
code's matrix product went through BLAS, which fuses them; the two differ only for a box within about 1e-12 m of a
crosswalk's edge (and the old answer there also depended on how many boxes were tested together).

In the grid, a region is an intersection of six half-planes ``n . p >= c`` (``> c`` where strict); rows [0, n) of
the region arrays are the footprints' shadows (strict), rows [n, 2n) the footprints themselves (closed)."""

from __future__ import annotations

import math

import numba
import numpy as np

FREE, OCCUPIED, UNOBSERVABLE = 0, 1, 2


@numba.njit(cache=True)
def regions(polys, va_idx, vb_idx):
    """The half-planes of every footprint's shadow and of the footprint itself (see ``occupancy._Regions``).
    ``polys`` (n, 4, 2) counter-clockwise in the grid frame; ``va_idx``/``vb_idx`` its silhouette corners.
    Returns normals (2n, 6, 2), offsets (2n, 6) and whether the sensor is inside a footprint."""
    n = polys.shape[0]
    normals = np.zeros((2 * n, 6, 2))
    c = np.full((2 * n, 6), -1.0)
    inside = False
    for i in range(n):
        all_behind = True
        for k in range(4):
            k1 = (k + 1) % 4
            ex = polys[i, k1, 0] - polys[i, k, 0]
            ey = polys[i, k1, 1] - polys[i, k, 1]
            nx, ny = -ey, ex  # inward normal of a counter-clockwise polygon
            ck = nx * polys[i, k, 0] + ny * polys[i, k, 1]
            normals[n + i, k, 0], normals[n + i, k, 1], c[n + i, k] = nx, ny, ck
            if ck > 0.0:  # the edge faces the sensor: the shadow lies beyond it (else 0 . p > -1 always holds)
                normals[i, 2 + k, 0], normals[i, 2 + k, 1], c[i, 2 + k] = nx, ny, ck
            if not ck <= 0.0:  # as numpy's all(offsets <= 0): a NaN offset does not put the sensor inside
                all_behind = False
        inside = inside or all_behind
        ax_, ay_ = polys[i, va_idx[i], 0], polys[i, va_idx[i], 1]
        bx_, by_ = polys[i, vb_idx[i], 0], polys[i, vb_idx[i], 1]
        normals[i, 0, 0], normals[i, 0, 1], c[i, 0] = -ay_, ax_, 0.0   # cross(va, p) > 0
        normals[i, 1, 0], normals[i, 1, 1], c[i, 1] = by_, -bx_, 0.0   # cross(p, vb) > 0
    return normals, c, inside


@numba.njit(cache=True)
def tiles(normals, c, n_shadows, first, x, n_lateral, tiles_per_m, inside):
    """Tile states from the regions ``first`` on (all, or only the footprints when the sensor is inside one):
    per row, each region's interval of columns, counted in difference arrays and summed along the row."""
    shade, occupy = _intervals(normals, c, n_shadows, first, x, n_lateral, tiles_per_m)
    out = np.empty((x.shape[0], n_lateral), dtype=np.int8)
    for i in range(x.shape[0]):
        s_sum, o_sum = 0, 0
        for j in range(n_lateral):
            s_sum += shade[i, j]
            o_sum += occupy[i, j]
            out[i, j] = _state(s_sum, o_sum, inside)
    return out


@numba.njit(cache=True, inline="always")
def _state(s_sum, o_sum, inside):
    if inside:
        return OCCUPIED if o_sum > 0 else UNOBSERVABLE
    if o_sum > 0:
        return OCCUPIED
    return UNOBSERVABLE if s_sum > 0 else FREE


@numba.njit(cache=True)
def _intervals(normals, c, n_shadows, first, x, n_lateral, tiles_per_m):
    """The regions' intervals of columns per row as difference arrays (n_rows, n_lateral + 1): the shadows', the
    footprints'."""
    n_rows = x.shape[0]
    centre = 0.5 * (n_lateral - 1)
    n_regions = normals.shape[0]
    shade = np.zeros((n_rows, n_lateral + 1), dtype=np.int64)
    occupy = np.zeros((n_rows, n_lateral + 1), dtype=np.int64)
    for r in range(first, n_regions):
        strict = r < n_shadows
        for i in range(n_rows):
            lo, hi, ok = -np.inf, np.inf, True
            for k in range(6):
                nx, ny = normals[r, k, 0], normals[r, k, 1]
                rhs = c[r, k] - nx * x[i]
                if ny > 0:
                    lo = max(lo, rhs / ny)
                elif ny < 0:
                    hi = min(hi, rhs / ny)
                elif not (rhs < 0 or (rhs == 0 and not strict)):  # ny == 0: the whole row or none of it
                    ok = False
                    break
            if not ok:
                continue
            v_lo = min(max(lo * tiles_per_m + centre, -1.0), float(n_lateral))
            v_hi = min(max(hi * tiles_per_m + centre, -1.0), float(n_lateral))
            j_lo = max(math.floor(v_lo) + 1 if strict else math.ceil(v_lo), 0)
            j_hi = min(math.ceil(v_hi) - 1 if strict else math.floor(v_hi), n_lateral - 1)
            if j_lo > j_hi:
                continue
            target = shade if strict else occupy
            target[i, int(j_lo)] += 1
            target[i, int(j_hi) + 1] -= 1
    return shade, occupy


@numba.njit(cache=True)
def tiles_counted(normals, c, n_shadows, first, x, n_lateral, tiles_per_m, inside, rows, cols_a, cols_b):
    """``tiles`` and ``count_states`` of its result in one pass over the tiles."""
    shade, occupy = _intervals(normals, c, n_shadows, first, x, n_lateral, tiles_per_m)
    out = np.empty((x.shape[0], n_lateral), dtype=np.int8)
    n_free, n_occupied, n_unobs, n_a, n_b = 0, 0, 0, 0, 0
    for i in range(x.shape[0]):
        in_rows = rows[0] <= i < rows[1]
        s_sum, o_sum = 0, 0
        for j in range(n_lateral):
            s_sum += shade[i, j]
            o_sum += occupy[i, j]
            v = _state(s_sum, o_sum, inside)
            out[i, j] = v
            if v == FREE:
                n_free += 1
            elif v == OCCUPIED:
                n_occupied += 1
            else:
                n_unobs += 1
                if in_rows:
                    if cols_a[0] <= j < cols_a[1]:
                        n_a += 1
                    if cols_b[0] <= j < cols_b[1]:
                        n_b += 1
    return out, np.array([n_free, n_occupied, n_unobs, n_a, n_b], dtype=np.int64)


@numba.njit(cache=True)
def detected(polys, candidates, normals, c, edge_frac, ahead_m, half_width_m):
    """For each candidate footprint: is some point along its edges in range and in no other footprint's shadow?"""
    n = polys.shape[0]
    out = np.zeros(candidates.shape[0], dtype=np.bool_)
    for ci in range(candidates.shape[0]):
        q = candidates[ci]
        seen = False
        for k in range(4):
            k1 = (k + 1) % 4
            ex = polys[q, k1, 0] - polys[q, k, 0]
            ey = polys[q, k1, 1] - polys[q, k, 1]
            for f in range(edge_frac.shape[0]):
                px = polys[q, k, 0] + edge_frac[f] * ex
                py = polys[q, k, 1] + edge_frac[f] * ey
                if not (px >= 0.0 and px <= ahead_m and abs(py) <= half_width_m):
                    continue
                hidden = False
                for p in range(n):
                    if p == q:
                        continue  # a person does not hide itself
                    inside_all = True
                    for h in range(6):
                        if not (px * normals[p, h, 0] + py * normals[p, h, 1] - c[p, h] > 0.0):
                            inside_all = False
                            break
                    if inside_all:
                        hidden = True
                        break
                if not hidden:
                    seen = True
                    break
            if seen:
                break
        out[ci] = seen
    return out


@numba.njit(cache=True)
def count_states(tiles, rows, cols_a, cols_b):
    """The tiles per state (free, occupied, unobservable) over the whole grid, and the unobservable ones in rows
    [rows[0], rows[1]) of columns [cols_a[0], cols_a[1]) and of columns [cols_b[0], cols_b[1])."""
    out = np.zeros(5, dtype=np.int64)
    for i in range(tiles.shape[0]):
        in_rows = rows[0] <= i < rows[1]
        for j in range(tiles.shape[1]):
            v = tiles[i, j]
            out[v] += 1
            if v == UNOBSERVABLE and in_rows:
                if cols_a[0] <= j < cols_a[1]:
                    out[3] += 1
                if cols_b[0] <= j < cols_b[1]:
                    out[4] += 1
    return out


@numba.njit(cache=True)
def grid_polygons(center_e, center_n, psi, length, width, sensor_e, sensor_n, heading):
    """Footprint corners (n, 4, 2) in the grid frame (x ahead of the sensor along ``heading``, y to its left),
    counter-clockwise (``OcclusionGrid.footprints_in_grid``)."""
    fe, fn = -math.sin(heading), math.cos(heading)
    n = center_e.shape[0]
    out = np.empty((n, 4, 2))
    corner_a = (1.0, -1.0, -1.0, 1.0)  # front-left, rear-left, rear-right, front-right
    corner_b = (1.0, 1.0, -1.0, -1.0)
    for i in range(n):
        de, dn = center_e[i] - sensor_e, center_n[i] - sensor_n
        cx, cy = de * fe + dn * fn, dn * fe - de * fn
        rel = psi[i] - heading
        cos_r, sin_r = math.cos(rel), math.sin(rel)
        half_l, half_w = 0.5 * length[i], 0.5 * width[i]
        for k in range(4):
            a, b = corner_a[k] * half_l, corner_b[k] * half_w
            out[i, k, 0] = cx + a * cos_r - b * sin_r
            out[i, k, 1] = cy + a * sin_r + b * cos_r
    return out


@numba.njit(cache=True)
def silhouette(polys):
    """Each footprint's silhouette corners seen from the sensor (the origin): the corners of smallest and largest
    angle about the footprint's centre (as numpy's argmin and argmax: the first of equals, the first NaN)."""
    n = polys.shape[0]
    va, vb = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    two_pi = 2 * math.pi
    for i in range(n):
        theta_c = math.atan2(0.5 * (polys[i, 0, 1] + polys[i, 2, 1]), 0.5 * (polys[i, 0, 0] + polys[i, 2, 0]))
        lo, hi, nan_at = math.inf, -math.inf, -1
        for k in range(4):
            rel = math.atan2(polys[i, k, 1], polys[i, k, 0]) - theta_c
            rel = (rel + math.pi) % two_pi - math.pi
            if math.isnan(rel):
                if nan_at < 0:
                    nan_at = k
            elif nan_at < 0:
                if rel < lo:
                    lo, va[i] = rel, k
                if rel > hi:
                    hi, vb[i] = rel, k
        if nan_at >= 0:
            va[i] = vb[i] = nan_at
    return va, vb


@numba.njit(cache=True)
def _count_below(offset, x, v):
    """numpy's searchsorted(offset + x, v, side="left") for an ascending ``x``."""
    k = 0
    for i in range(x.shape[0]):
        if offset + x[i] < v:
            k += 1
    return k


@numba.njit(cache=True)
def observe(center_e, center_n, psi, length, width, candidates, sensor_e, sensor_n, heading, x, n_lateral,
            tiles_per_m, edge_frac, ahead_m, half_width_m, s0, l0, y, road, lane):
    """One road-aligned grid from the footprints (``OcclusionGrid.compute``): its tiles, the counts (free, occupied,
    unobservable; unobservable over the road and over the ego lane: ``road`` and ``lane`` are (s_min, s_max, l_min,
    l_max), the sensor at path station ``s0`` and offset ``l0``) and which candidates are detected."""
    polys = grid_polygons(center_e, center_n, psi, length, width, sensor_e, sensor_n, heading)
    va, vb = silhouette(polys)
    normals, c, inside = regions(polys, va, vb)
    n = polys.shape[0]
    rows = np.array([_count_below(s0, x, road[0]), _count_below(s0, x, road[1])])
    road_cols = np.array([_count_below(l0, y, road[2]), _count_below(l0, y, road[3])])
    lane_cols = np.array([_count_below(l0, y, lane[2]), _count_below(l0, y, lane[3])])
    out, counts = tiles_counted(normals, c, n, n if inside else 0, x, n_lateral, tiles_per_m, inside, rows,
                                road_cols, lane_cols)
    if inside or candidates.shape[0] == 0:  # a footprint around the sensor hides everything
        seen = np.zeros(candidates.shape[0], dtype=np.bool_)
    else:
        seen = detected(polys, candidates, normals, c, edge_frac, ahead_m, half_width_m)
    return out, counts, seen


@numba.njit(cache=True)
def box_corners(center_e, center_n, fwd_e, fwd_n, half_length, half_width):
    """Corners (n, 4, 2) of boxes given by centre, unit heading and half sizes, counter-clockwise from the
    front-left corner (front-left, rear-left, rear-right, front-right)."""
    n = center_e.shape[0]
    out = np.empty((n, 4, 2))
    signs = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))
    for i in range(n):
        a_e, a_n = half_length[i] * fwd_e[i], half_length[i] * fwd_n[i]       # half the length ahead
        b_e, b_n = half_width[i] * -fwd_n[i], half_width[i] * fwd_e[i]       # half the width to the left
        for k in range(4):
            a, b = signs[k]
            out[i, k, 0] = center_e[i] + a * a_e + b * b_e
            out[i, k, 1] = center_n[i] + a * a_n + b * b_n
    return out


@numba.njit(cache=True)
def crosswalk_index(corners, origin_e, origin_n, dir_e, dir_n, left_e, left_n, boxes):
    """For each box (n, 4, 2) in the world frame: the index of the first crosswalk box (k, 4: s_min, s_max,
    l_min, l_max in the path frame) it overlaps, -1 for none. Separating axes in the path frame: the crosswalk's
    (its bounding box), then the box's own two edge normals."""
    n = corners.shape[0]
    out = np.full(n, -1, dtype=np.int8)
    pts = np.empty((4, 2))
    for i in range(n):
        for c in range(4):
            de, dn = corners[i, c, 0] - origin_e, corners[i, c, 1] - origin_n
            pts[c, 0] = de * dir_e + dn * dir_n
            pts[c, 1] = de * left_e + dn * left_n
        s_lo, s_hi = min(pts[0, 0], pts[1, 0], pts[2, 0], pts[3, 0]), max(pts[0, 0], pts[1, 0], pts[2, 0], pts[3, 0])
        l_lo, l_hi = min(pts[0, 1], pts[1, 1], pts[2, 1], pts[3, 1]), max(pts[0, 1], pts[1, 1], pts[2, 1], pts[3, 1])
        for k in range(boxes.shape[0]):
            s_min, s_max, l_min, l_max = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3]
            if not (s_hi > s_min and s_lo < s_max and l_hi > l_min and l_lo < l_max):
                continue
            cw = ((s_min, l_min), (s_max, l_min), (s_max, l_max), (s_min, l_max))
            ok = True
            for c1 in (1, 3):  # the box's edges from corner 0: their normals are its axes
                ex, ey = pts[c1, 0] - pts[0, 0], pts[c1, 1] - pts[0, 1]
                ax, ay = -ey, ex
                b_lo, b_hi, w_lo, w_hi = np.inf, -np.inf, np.inf, -np.inf
                for c in range(4):
                    pb = pts[c, 0] * ax + pts[c, 1] * ay
                    pw = cw[c][0] * ax + cw[c][1] * ay
                    b_lo, b_hi, w_lo, w_hi = min(b_lo, pb), max(b_hi, pb), min(w_lo, pw), max(w_hi, pw)
                if not (b_hi > w_lo and b_lo < w_hi):
                    ok = False
                    break
            if ok:
                out[i] = k
                break
    return out



@numba.njit(cache=True)
def sumo_footprints(rows, origin_e, origin_n, dir_e, dir_n, left_e, left_n, boxes):
    """Footprints from SUMO's reports (``SumoWorld.footprints``): ``rows`` (n, 6) of front position (E, N), SUMO
    angle (degrees), length, width, speed. Returns the centres (E, N), the Gerdes headings wrapped to (-pi, pi],
    the corners (n, 4, 2) and each box's crosswalk (``crosswalk_index``)."""
    n = rows.shape[0]
    ce, cn, psi = np.empty(n), np.empty(n), np.empty(n)
    fwd_e, fwd_n, half_l, half_w = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        a = -math.radians(rows[i, 2])
        fe, fn = -math.sin(a), math.cos(a)
        # Both vehicles and persons are reported by their front: the body extends `length` behind it.
        ce[i] = rows[i, 0] - 0.5 * rows[i, 3] * fe
        cn[i] = rows[i, 1] - 0.5 * rows[i, 3] * fn
        psi[i] = math.atan2(math.sin(a), math.cos(a))
        fwd_e[i], fwd_n[i] = -math.sin(psi[i]), math.cos(psi[i])
        half_l[i], half_w[i] = 0.5 * rows[i, 3], 0.5 * rows[i, 4]
    corners = box_corners(ce, cn, fwd_e, fwd_n, half_l, half_w)
    return ce, cn, psi, corners, crosswalk_index(corners, origin_e, origin_n, dir_e, dir_n, left_e, left_n, boxes)


@numba.njit(cache=True)
def path_bounds(corners, origin_e, origin_n, dir_e, dir_n, left_e, left_n):
    """(n, 4): each box's (n, 4, 2 world corners) smallest path-frame box: s_min, s_max, l_min, l_max
    (``geometry.path_boxes``; ``PathFrame.to_path``'s arithmetic)."""
    n = corners.shape[0]
    out = np.empty((n, 4))
    for i in range(n):
        finite = True
        for c in range(4):
            de, dn = corners[i, c, 0] - origin_e, corners[i, c, 1] - origin_n
            s, l = de * dir_e + dn * dir_n, de * left_e + dn * left_n
            finite = finite and math.isfinite(s) and math.isfinite(l)
            if c == 0:
                out[i, 0], out[i, 1], out[i, 2], out[i, 3] = s, s, l, l
            else:
                out[i, 0], out[i, 1] = min(out[i, 0], s), max(out[i, 1], s)
                out[i, 2], out[i, 3] = min(out[i, 2], l), max(out[i, 3], l)
        if not finite:  # as numpy's min and max: a NaN corner makes the box NaN (PathBox refuses it)
            out[i, :] = np.nan
    return out

# -- the vehicle: the single-track model with Fiala tyres, one RK4 step (occ_cosim.vehicle.plant is the reference) --
# The parameters, packed in this order (``VehicleParams`` fields, then gravity and the path's heading) by
# ``vehicle.Vehicle._packed``.
VEHICLE_FIELDS = ("mass_kg", "iz_kgm2", "a_m", "b_m", "h_cg_m", "drive_front_frac", "brake_front_frac",
                  "slip_ux_min_mps", "c_alpha_front_npr", "c_alpha_rear_npr", "mu_front", "mu_rear")
(V_MASS, V_IZ, V_A, V_B, V_H_CG, V_DRIVE_FRONT, V_BRAKE_FRONT, V_SLIP_UX_MIN, V_C_FRONT, V_C_REAR, V_MU_FRONT,
 V_MU_REAR, V_G, V_HEADING) = range(len(VEHICLE_FIELDS) + 2)


@numba.njit(cache=True)
def _fiala_lateral(alpha, c_alpha, fy_max):
    if fy_max <= 0.0:
        return 0.0
    t = math.tan(alpha)
    x = abs(t) * c_alpha / (3.0 * fy_max)
    if x >= 1.0:
        return -math.copysign(fy_max, alpha)
    return -c_alpha * t * (1.0 - x + x * x / 3.0)


@numba.njit(cache=True)
def _derated_max(mu, fz, fx):
    cap = mu * fz
    return math.sqrt(cap * cap - fx * fx) if abs(fx) < cap else 0.0


@numba.njit(cache=True)
def vehicle_derivatives(x, delta, ax, p, out):
    uy, r, ux, psi = x[0], x[1], x[2], x[3]
    mass = p[V_MASS]
    fx = mass * ax
    if ux <= 0.0 and fx < 0.0:
        fx = 0.0
    if fx >= 0.0:
        fxf, fxr = p[V_DRIVE_FRONT] * fx, (1.0 - p[V_DRIVE_FRONT]) * fx
    else:
        fxf, fxr = p[V_BRAKE_FRONT] * fx, (1.0 - p[V_BRAKE_FRONT]) * fx
    a, b = p[V_A], p[V_B]
    wheelbase = a + b
    fzf = (mass * p[V_G] * b - p[V_H_CG] * fx) / wheelbase
    fzr = (mass * p[V_G] * a + p[V_H_CG] * fx) / wheelbase
    ux_slip = max(ux, p[V_SLIP_UX_MIN])
    alpha_f = math.atan2(uy + a * r, ux_slip) - delta
    alpha_r = math.atan2(uy - b * r, ux_slip)
    fyf = _fiala_lateral(alpha_f, p[V_C_FRONT], _derated_max(p[V_MU_FRONT], fzf, fxf))
    fyr = _fiala_lateral(alpha_r, p[V_C_REAR], _derated_max(p[V_MU_REAR], fzr, fxr))
    cd, sd = math.cos(delta), math.sin(delta)
    fy_front = fyf * cd + fxf * sd
    out[0] = (fy_front + fyr) / mass - r * ux
    out[1] = (a * fy_front - b * fyr) / p[V_IZ]
    out[2] = (fxf * cd - fyf * sd + fxr) / mass + r * uy
    out[3] = r
    sp, cp = math.sin(psi), math.cos(psi)
    out[4] = ux * cp - uy * sp
    out[5] = -ux * sp - uy * cp
    dpsi = psi - p[V_HEADING]
    out[6] = ux * math.cos(dpsi) - uy * math.sin(dpsi)
    out[7] = ux * math.sin(dpsi) + uy * math.cos(dpsi)


@numba.njit(cache=True)
def vehicle_rk4(x, delta, ax, dt, p):
    """One RK4 step of the state (8,) in ``VehicleState``'s order with the commands held."""
    k1, k2, k3, k4, xs = np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(8)
    vehicle_derivatives(x, delta, ax, p, k1)
    for i in range(8):
        xs[i] = x[i] + 0.5 * dt * k1[i]
    vehicle_derivatives(xs, delta, ax, p, k2)
    for i in range(8):
        xs[i] = x[i] + 0.5 * dt * k2[i]
    vehicle_derivatives(xs, delta, ax, p, k3)
    for i in range(8):
        xs[i] = x[i] + dt * k3[i]
    vehicle_derivatives(xs, delta, ax, p, k4)
    h6 = dt / 6.0
    out = np.empty(8)
    for i in range(8):
        out[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return out



@numba.njit(cache=True)
def vehicle_advance(state, delta, ax, dt, p, blend_low, blend_high, wheelbase, b_m):
    """``Vehicle.step`` after the actuator limits, for a car not at rest with the brakes on: the RK4 step (up to the
    instant it comes to rest inside the step, then no reverse and no residual lateral motion), then the low-speed
    blend towards the kinematic single-track model. Returns the new state as a tuple, and whether it is finite."""
    x = np.empty(8)
    for i in range(8):
        x[i] = state[i]
    xn = vehicle_rk4(x, delta, ax, dt, p)
    if xn[2] <= 0.0:  # ux
        if x[2] > 0.0:
            xn = vehicle_rk4(x, delta, ax, dt * x[2] / (x[2] - xn[2]), p)
        xn[2], xn[0], xn[1] = 0.0, 0.0, 0.0
    w = (xn[2] - blend_low) / (blend_high - blend_low)
    if w < 1.0:
        if w < 0.0:
            w = 0.0
        r_kin = math.tan(delta) * xn[2] / wheelbase
        xn[1], xn[0] = w * xn[1] + (1.0 - w) * r_kin, w * xn[0] + (1.0 - w) * r_kin * b_m
    finite = True
    for i in range(8):
        if not math.isfinite(xn[i]):
            finite = False
    return (xn[0], xn[1], xn[2], xn[3], xn[4], xn[5], xn[6], xn[7]), finite

# -- the lateral MPC's per-solve data (occ_cosim.vehicle.mpc_model, occ_cosim.vehicle.mpc) ---------------------------
# Elementwise only: the matrix products of the exponentials stay numpy's (BLAS), whose rounding a loop would not match.
@numba.njit(cache=True)
def augmented_matrices(m, iz, a, b, ux, cf, cr, fy0f, fy0r, dt):
    """``mpc_model.augmented_matrices``: (n, 7, 7), rows 0 to 3 scaled by each step's length."""
    n = ux.shape[0]
    M = np.zeros((n, 7, 7))
    for k in range(n):
        u = ux[k]
        M[k, 0, 0] = -(cf[k] + cr[k]) / (m * u)
        M[k, 0, 1] = -(a * cf[k] - b * cr[k]) / (m * u) - u
        M[k, 1, 0] = -(a * cf[k] - b * cr[k]) / (iz * u)
        M[k, 1, 1] = -(a * a * cf[k] + b * b * cr[k]) / (iz * u)
        M[k, 2, 1] = 1.0
        M[k, 3, 0] = 1.0
        M[k, 3, 2] = u
        M[k, 0, 4] = cf[k] / m
        M[k, 1, 4] = a * cf[k] / iz
        M[k, 0, 6] = (fy0f[k] + fy0r[k]) / m
        M[k, 1, 6] = (a * fy0f[k] - b * fy0r[k]) / iz
        for i in range(4):
            for j in range(7):
                M[k, i, j] *= dt[k]
        M[k, 4, 5] = 1.0
    return M


@numba.njit(cache=True)
def interpolate_rows(table, pos, out):
    """out[k] = the table linearly interpolated at fractional row pos[k] (pos >= 0, below the last row)."""
    for k in range(pos.shape[0]):
        i0 = int(pos[k])
        w = pos[k] - i0
        for i in range(table.shape[1]):
            for j in range(table.shape[2]):
                out[k, i, j] = (1.0 - w) * table[i0, i, j] + w * table[i0 + 1, i, j]


@numba.njit(cache=True)
def step_matrices(E, n_short, nq):
    """(phi, g0, g1, gamma) of every step from the exponentials E: row 0 the short step (all ``n_short`` share it),
    then one row per later step; columns nq, nq + 1, nq + 2 the hold, ramp and offset. The short steps hold delta:
    their ramp column is 0."""
    n = n_short + E.shape[0] - 1
    phi, g0, g1, gamma = np.empty((n, nq, nq)), np.empty((n, nq)), np.empty((n, nq)), np.empty((n, nq))
    for k in range(n):
        r = 0 if k < n_short else k - n_short + 1
        for i in range(nq):
            for j in range(nq):
                phi[k, i, j] = E[r, i, j]
            ramp = 0.0 if k < n_short else E[r, i, nq + 1]
            g1[k, i] = ramp
            g0[k, i] = E[r, i, nq] - ramp
            gamma[k, i] = E[r, i, nq + 2]
    return phi, g0, g1, gamma


@numba.njit(cache=True)
def shifted_primal(plan_t, plan_z, t_nodes, node_of_var, col_of_var, var_at):
    """``mpc._shifted_primal``: each variable interpolated in time between the last plan's nodes around it."""
    n_steps = plan_t.shape[0] - 1
    idx = np.empty(t_nodes.shape[0], dtype=np.int64)
    w = np.empty(t_nodes.shape[0])
    for i in range(t_nodes.shape[0]):
        j = min(max(np.searchsorted(plan_t, t_nodes[i], side="right") - 1, 0), n_steps - 1)
        idx[i] = j
        w[i] = min(max((t_nodes[i] - plan_t[j]) / (plan_t[j + 1] - plan_t[j]), 0.0), 1.0)
    out = np.empty(node_of_var.shape[0])
    for v in range(node_of_var.shape[0]):
        i0, wv, c = idx[node_of_var[v]], w[node_of_var[v]], col_of_var[v]
        out[v] = (1.0 - wv) * plan_z[var_at[i0, c]] + wv * plan_z[var_at[i0 + 1, c]]
    return out


@numba.njit(cache=True)
def condense(phi, g0, g1, gamma, q0):
    """``mpc_condensed.condense``: S_{k+1} = phi_k S_k + g0_k e_k' + g1_k e_{k+1}', c_{k+1} = phi_k c_k + gamma_k,
    from S_0 = 0, c_0 = q0."""
    n_steps, nq = phi.shape[0], phi.shape[1]
    n = n_steps + 1
    S = np.zeros((n, nq, n))
    c = np.zeros((n, nq))
    c[0] = q0
    for k in range(n_steps):
        for i in range(nq):
            acc = gamma[k, i]
            for j in range(nq):
                acc += phi[k, i, j] * c[k, j]
            c[k + 1, i] = acc
            for col in range(k + 1):  # S_k is zero beyond column k
                acc = 0.0
                for j in range(nq):
                    acc += phi[k, i, j] * S[k, j, col]
                S[k + 1, i, col] = acc
            S[k + 1, i, k] += g0[k, i]
            S[k + 1, i, k + 1] += g1[k, i]
    return S, c


@numba.njit(cache=True)
def condensed_qp(S, c, dts, ux_model, e_min, e_max, cost, limits, H, f, A, lower, upper, weights):
    """``LateralMpc._solve_condensed``'s QP from the condensed states (S, c): the cost H, f, the rows A (slew, then
    per node 1..n env, rear slip, yaw rate) with their bounds after the simple bounds on the steer, and the soft
    rows' linear weights. ``cost`` = (q_dpsi, q_e, r_ddelta, w_env, w_beta, w_r, dt_short_s); ``limits`` =
    (delta_max, delta_rate_max, steer-now low, steer-now high, b_m, rear sliding slip, mu_rear g). An empty
    envelope (e_min > e_max) is bounded on both sides by its midpoint."""
    n_steps, n = dts.shape[0], dts.shape[0] + 1
    q_dpsi, q_e, r_ddelta, w_env, w_beta, w_r, dt_short = cost
    dmax, rate_max, lo0, hi0, b, alpha_sl, mu_g = limits
    H[:, :] = 0.0
    f[:] = 0.0
    for k in range(1, n):  # S_k is zero beyond column k
        w_dpsi, w_e = 2.0 * q_dpsi * dts[k - 1], 2.0 * q_e * dts[k - 1]
        for i in range(k + 1):
            si_d, si_e = S[k, 2, i], S[k, 3, i]
            f[i] += w_dpsi * si_d * c[k, 2] + w_e * si_e * c[k, 3]
            for j in range(i, k + 1):
                H[i, j] += w_dpsi * si_d * S[k, 2, j] + w_e * si_e * S[k, 3, j]
    for i in range(n):
        H[i, i] += 1e-9
    for k in range(n_steps):
        rd = 2.0 * r_ddelta / dts[k]
        H[k, k] += rd
        H[k + 1, k + 1] += rd
        H[k, k + 1] -= rd
    for i in range(n):
        for j in range(i):
            H[i, j] = H[j, i]
    # The simple bounds on the steer, then the slew rows (hard).
    for i in range(n):
        lower[i], upper[i] = -dmax, dmax
    lower[0], upper[0] = lo0, hi0
    for k in range(n_steps):
        lower[n + k], upper[n + k] = -rate_max * dts[k], rate_max * dts[k]
    # The soft rows, per node 1..n_steps.
    for k in range(1, n):
        r_env, r_slip, r_yaw = n_steps + k - 1, 2 * n_steps + k - 1, 3 * n_steps + k - 1
        inv_u = 1.0 / ux_model[k]
        for j in range(n):
            A[r_env, j] = S[k, 3, j]
            A[r_slip, j] = (S[k, 0, j] - b * S[k, 1, j]) * inv_u
            A[r_yaw, j] = S[k, 1, j]
        lo, hi = e_min[k], e_max[k]
        if lo > hi:
            lo = hi = 0.5 * (lo + hi)
        lower[n + r_env], upper[n + r_env] = lo - c[k, 3], hi - c[k, 3]
        slip0 = (c[k, 0] - b * c[k, 1]) * inv_u
        lower[n + r_slip], upper[n + r_slip] = -alpha_sl - slip0, alpha_sl - slip0
        r_max = mu_g * inv_u
        lower[n + r_yaw], upper[n + r_yaw] = -r_max - c[k, 1], r_max - c[k, 1]
        weights[n + r_env] = w_env * max(dts[k - 1], dt_short)
        weights[n + r_slip] = w_beta * dts[k - 1]
        weights[n + r_yaw] = w_r * dts[k - 1]


@numba.njit(cache=True)
def _matmul_into(A, B, out):
    """out = A @ B for small square matrices (out distinct from A and B)."""
    k = A.shape[0]
    for i in range(k):
        for j in range(k):
            acc = 0.0
            for m in range(k):
                acc += A[i, m] * B[m, j]
            out[i, j] = acc


@numba.njit(cache=True)
def expm_stack(M, order):
    """``mpc_model.expm_batch``: scaling and squaring with a Taylor polynomial in Horner form, one common scaling."""
    n, k = M.shape[0], M.shape[1]
    norm = 0.0
    for s in range(n):
        for j in range(k):
            col = 0.0
            for i in range(k):
                col += abs(M[s, i, j])
            norm = max(norm, col)
    squarings = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    scale = 1.0 / 2.0 ** squarings
    out = np.empty_like(M)
    E = np.empty((k, k))
    XE = np.empty((k, k))
    for s in range(n):
        X = M[s] * scale
        for i in range(k):
            for j in range(k):
                E[i, j] = X[i, j] / order + (1.0 if i == j else 0.0)
        for d in range(order - 1, 0, -1):
            _matmul_into(X, E, XE)
            for i in range(k):
                for j in range(k):
                    E[i, j] = XE[i, j] / d + (1.0 if i == j else 0.0)
        for _ in range(squarings):
            _matmul_into(E, E, XE)
            E[:, :] = XE
        out[s] = E
    return out


@numba.njit(cache=True)
def predict_speeds(ux, v_ref, dts, kp, a_brake, a_accel):
    """``SpeedController.predict``: the P law towards a constant reference, the speed floored at 0."""
    out = np.empty(dts.shape[0] + 1)
    v = out[0] = ux
    for k in range(dts.shape[0]):
        a = min(max(kp * (v_ref - v), -a_brake), a_accel)
        v = max(v + a * dts[k], 0.0)
        out[k + 1] = v
    return out


@numba.njit(cache=True)
def cells_covered(quads, cs, cl):
    """(m, len(cs), len(cl)): which centres of the regular grid ``cs`` x ``cl`` (both ascending) each convex
    quadrilateral of ``quads`` (m, 4, 2) covers, either winding, edges included (the metrics' conflict areas)."""
    m, ns, nl = quads.shape[0], cs.shape[0], cl.shape[0]
    out = np.zeros((m, ns, nl), dtype=np.bool_)
    for q in range(m):
        s_lo, s_hi = quads[q, :, 0].min(), quads[q, :, 0].max()
        l_lo, l_hi = quads[q, :, 1].min(), quads[q, :, 1].max()
        i0, i1 = np.searchsorted(cs, s_lo), np.searchsorted(cs, s_hi, side="right")
        j0, j1 = np.searchsorted(cl, l_lo), np.searchsorted(cl, l_hi, side="right")
        for i in range(i0, i1):
            for j in range(j0, j1):
                pos = neg = True
                for k in range(4):
                    k1 = (k + 1) % 4
                    ex, ey = quads[q, k1, 0] - quads[q, k, 0], quads[q, k1, 1] - quads[q, k, 1]
                    cross = ex * (cl[j] - quads[q, k, 1]) - ey * (cs[i] - quads[q, k, 0])
                    pos = pos and cross >= -1e-12
                    neg = neg and cross <= 1e-12
                out[q, i, j] = pos or neg
    return out


@numba.njit(cache=True)
def boxes_distance_to_polygons(center_e, center_n, fwd_e, fwd_n, half_length, half_width, polys):
    """Distance from box i (centre, unit heading, half sizes) to convex polygon i of ``polys`` (n, k, 2), 0 when
    they overlap: ``geometry.boxes_distance_to_polygons``'s numpy arithmetic per pair, in the box's own frame (the
    polygon's vertices to the box, the box's corners to the polygon's edges, and the separating-axis test)."""
    n, k = polys.shape[0], polys.shape[1]
    out = np.empty(n)
    bx = np.array([half_length, -half_length, -half_length, half_length])
    by = np.array([half_width, half_width, -half_width, -half_width])
    x = np.empty(k)
    y = np.empty(k)
    for i in range(n):
        fe, fn = fwd_e[i], fwd_n[i]
        nan = False
        for j in range(k):
            de, dn = polys[i, j, 0] - center_e[i], polys[i, j, 1] - center_n[i]
            x[j] = de * fe + dn * fn
            y[j] = dn * fe - de * fn
            nan = nan or x[j] != x[j] or y[j] != y[j]
        if nan:  # as numpy's: every comparison with NaN fails, no axis separates, the distance is 0
            out[i] = 0.0
            continue
        d_vert = np.inf
        for j in range(k):
            dx, dy = max(abs(x[j]) - half_length, 0.0), max(abs(y[j]) - half_width, 0.0)
            d_vert = min(d_vert, math.sqrt(dx * dx + dy * dy))
        d_edge = np.inf
        sep = x.min() > half_length or x.max() < -half_length or y.min() > half_width or y.max() < -half_width
        for j in range(k):
            j1 = (j + 1) % k
            abx, aby = x[j1] - x[j], y[j1] - y[j]
            den = max(abx * abx + aby * aby, 1e-300)
            for c in range(4):
                t = min(max(((bx[c] - x[j]) * abx + (by[c] - y[j]) * aby) / den, 0.0), 1.0)
                dx, dy = bx[c] - (x[j] + t * abx), by[c] - (y[j] + t * aby)
                d_edge = min(d_edge, math.sqrt(dx * dx + dy * dy))
            if not sep:  # the polygon's edge normal as an axis
                nx, ny = -aby, abx
                p_lo, p_hi = np.inf, -np.inf
                for m in range(k):
                    v = x[m] * nx + y[m] * ny
                    p_lo, p_hi = min(p_lo, v), max(p_hi, v)
                b_lo, b_hi = np.inf, -np.inf
                for c in range(4):
                    v = bx[c] * nx + by[c] * ny
                    b_lo, b_hi = min(b_lo, v), max(b_hi, v)
                sep = p_hi < b_lo or b_hi < p_lo
        out[i] = min(d_vert, d_edge) if sep else 0.0
    return out


@numba.njit(cache=True)
def corner_intrudes(s_nodes, e_plan, dpsi_plan, s_lo, s_hi, bound, left, x_m, slack):
    """``LateralMpc._corner_intrudes``: whether, at a node after the first, the body's corner ``x_m`` ahead of the
    centre of gravity along the path lies within [s_lo, s_hi] with its offset e + x dpsi more than ``slack`` beyond
    ``bound`` (above it for an obstacle on the left, below it on the right), and farther beyond it than the corner
    is now (node 0)."""
    now = e_plan[0] + x_m * dpsi_plan[0] - bound if left else bound - (e_plan[0] + x_m * dpsi_plan[0])
    limit = max(slack, now)
    for k in range(1, s_nodes.shape[0]):
        s_c = s_nodes[k] + x_m
        if s_c < s_lo or s_c > s_hi:
            continue
        e_c = e_plan[k] + x_m * dpsi_plan[k]
        if (e_c - bound if left else bound - e_c) > limit:
            return True
    return False
