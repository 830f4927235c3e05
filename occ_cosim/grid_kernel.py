"""The occlusion grid's inner loops, compiled with numba (docs/perception.md, "How fast").

These are the per-row interval fill and the detection test of ``occ_cosim.occupancy``, written as plain loops: the
same floating-point operations in the same order as the numpy formulation they replace, so the tiles are the same bit
for bit, without allocating (regions x half-planes x rows) temporaries. The transcendental functions (the corners'
angles) stay in numpy, whose SIMD versions may round differently from the C library's.

A region is an intersection of six half-planes ``n . p >= c`` (``> c`` where strict); rows [0, n) of the region
arrays are the footprints' shadows (strict), rows [n, 2n) the footprints themselves (closed).
"""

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
    out = np.empty((n_rows, n_lateral), dtype=np.int8)
    for i in range(n_rows):
        s_sum, o_sum = 0, 0
        for j in range(n_lateral):
            s_sum += shade[i, j]
            o_sum += occupy[i, j]
            if inside:
                out[i, j] = OCCUPIED if o_sum > 0 else UNOBSERVABLE
            elif o_sum > 0:
                out[i, j] = OCCUPIED
            elif s_sum > 0:
                out[i, j] = UNOBSERVABLE
            else:
                out[i, j] = FREE
    return out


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
