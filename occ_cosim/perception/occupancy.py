"""Perception: the geometric occlusion grid and the observations the policies use (docs/perception.md).

The grid has ``n_ahead`` x ``n_lateral`` square tiles (210 x 48 at 3 tiles per metre: 70 m ahead, 8 m to each
side). Tile (i, j) has its centre (i + 0.5) / 3 m ahead of the sensor and (j - 23.5) / 3 m to its left; the grid
is aligned with the road heading (the study) or, as an option, with the car's heading. The sensor is the roof lidar
above the ego's centre of gravity.

Each tile is decided exactly for its centre from the footprint polygons of every actor except the ego (persons
occlude too): occupied when the centre lies inside (or on) a footprint, unobservable when the segment from the
sensor to the centre crosses a footprint, free otherwise.

How it is computed without a per-tile loop: seen from a sensor outside a convex footprint, the set of points whose
segment from the sensor crosses the footprint (its shadow, the footprint included) is itself convex: strictly inside
the cone spanned by the footprint's two silhouette corners and strictly beyond each edge that faces the sensor. A
convex region meets each row of tiles in one interval of columns, found with one division per row and half-plane;
the union over footprints is a difference array summed along the rows. Cost: O(footprints x rows) plus one pass over
the tiles, so it grows linearly with the number of occluders.

Pedestrian detection: a person whose footprint overlaps the crosswalk is detected when part of its footprint is
visible and in range. It is decided on ``detection_samples`` points spread along each edge of the footprint: a point
is visible when it lies in no other footprint's shadow (if a boundary point is visible, so is the point where its
ray first meets the person) and in range when it lies in the grid's rectangle.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from occ_cosim.core import compiled
from occ_cosim.world.footprints import Footprints
from occ_cosim.core.params import GridSpec, check_ranges  # noqa: F401  (GridSpec: the grid's layout, site data)
from occ_cosim.world.roadmap import RoadMap
from occ_cosim.world.site import default_map

FREE, OCCUPIED, UNOBSERVABLE = compiled.FREE, compiled.OCCUPIED, compiled.UNOBSERVABLE


@dataclass(frozen=True)
class Observation:
    """Tile counts and detection for one grid, as the policies and the log use them."""

    n_free: int
    n_occupied: int
    n_unobservable: int           # whole grid (the study)
    n_unobservable_road: int      # tiles over the drivable road (both lanes)
    n_unobservable_ego_lane: int
    ped_detected: bool            # some person on the crosswalk is detected
    detected_ids: tuple[str, ...]  # the persons on a crosswalk that are detected
    visible_ids: tuple[str, ...] = ()  # every person detected, wherever it is (a lidar sees sidewalks too)

    def as_dict(self) -> dict:
        return {"n_free": self.n_free, "n_occupied": self.n_occupied, "n_unobservable": self.n_unobservable,
                "n_unobservable_road": self.n_unobservable_road,
                "n_unobservable_ego_lane": self.n_unobservable_ego_lane, "ped_detected": self.ped_detected}


@dataclass(frozen=True)
class GridResult:
    tiles: np.ndarray             # (n_ahead, n_lateral) int8: FREE, OCCUPIED, UNOBSERVABLE
    observation: Observation
    sensor_e_m: float
    sensor_n_m: float
    heading_rad: float            # of the grid's "ahead" axis (Gerdes heading)


def _grid_to_world(sensor_e_m: float, sensor_n_m: float, heading_rad: float, x, y):
    """Grid-frame points (x ahead, y left of the sensor) in the world frame (east, north)."""
    fe, fn = -math.sin(heading_rad), math.cos(heading_rad)
    return sensor_e_m + x * fe - y * fn, sensor_n_m + x * fn + y * fe


class OcclusionGrid:
    """Computes grids for one grid spec; build once, call ``compute`` every perception step."""

    def __init__(self, spec: GridSpec | None = None, roadmap: RoadMap | None = None) -> None:
        self.spec = spec = spec or GridSpec()
        self.map = roadmap or default_map()
        self.frame = self.map.frame
        self._x = (np.arange(spec.n_ahead) + 0.5) / spec.tiles_per_m                       # ahead of the sensor
        self._y = (np.arange(spec.n_lateral) - 0.5 * (spec.n_lateral - 1)) / spec.tiles_per_m  # left of it
        k = spec.detection_samples
        self._edge_frac = (np.arange(k) + 0.5) / k  # points along each edge, corners excluded (ties)

    # -- frames -----------------------------------------------------------------------------------------------------
    def grid_heading(self, ego_psi_rad: float) -> float:
        return self.frame.heading_rad if self.spec.align == "road" else ego_psi_rad

    def to_grid(self, sensor_e_m: float, sensor_n_m: float, heading_rad: float, points_en: np.ndarray) -> np.ndarray:
        """World points (..., 2) -> grid frame (x ahead, y left of the sensor)."""
        fe, fn = -math.sin(heading_rad), math.cos(heading_rad)
        rot = np.array([[fe, -fn], [fn, fe]])  # columns: ahead, left
        return (points_en - (sensor_e_m, sensor_n_m)) @ rot

    def footprints_in_grid(self, sensor_e_m: float, sensor_n_m: float, heading_rad: float,
                           footprints: Footprints) -> np.ndarray:
        """Footprint corners (n, 4, 2) in the grid frame, counter-clockwise (``compiled.grid_polygons``, as
        ``compute`` has them)."""
        fp = footprints
        return compiled.grid_polygons(*(np.ascontiguousarray(v, dtype=float) for v in (
            fp.center_e_m, fp.center_n_m, fp.psi_rad, fp.length_m, fp.width_m)), float(sensor_e_m), float(sensor_n_m),
            float(heading_rad))

    def tile_world_coords(self, sensor_e_m: float, sensor_n_m: float, heading_rad: float):
        """Tile centres in the world frame (east, north), each (n_ahead, n_lateral)."""
        return _grid_to_world(sensor_e_m, sensor_n_m, heading_rad, self._x[:, None], self._y[None, :])

    def tile_path_coords(self, sensor_e_m: float, sensor_n_m: float, heading_rad: float):
        """Tile centres in the path frame, each (n_ahead, n_lateral)."""
        return self.frame.to_path(*self.tile_world_coords(sensor_e_m, sensor_n_m, heading_rad))

    def tiles_path_coords_at(self, result: GridResult, i: np.ndarray, j: np.ndarray):
        """Path-frame centres (s, l) of the tiles (i ahead, j lateral) of ``result``, each of i's shape."""
        return self.frame.to_path(*_grid_to_world(result.sensor_e_m, result.sensor_n_m, result.heading_rad,
                                                  self._x[i], self._y[j]))

    def states_at(self, result: GridResult, s_m, l_m) -> np.ndarray:
        """The states of the tiles of ``result`` under path points (s, l) (arrays of one shape); -1 outside the
        grid."""
        e, n = self.frame.to_world(s_m, l_m)
        xy = self.to_grid(result.sensor_e_m, result.sensor_n_m, result.heading_rad,
                          np.stack([np.asarray(e, dtype=float), np.asarray(n, dtype=float)], axis=-1))
        i = np.floor(xy[..., 0] * self.spec.tiles_per_m).astype(np.int64)
        j = np.rint(xy[..., 1] * self.spec.tiles_per_m + 0.5 * (self.spec.n_lateral - 1)).astype(np.int64)
        inside = (i >= 0) & (i < self.spec.n_ahead) & (j >= 0) & (j < self.spec.n_lateral)
        out = np.full(i.shape, -1, dtype=np.int64)
        out[inside] = result.tiles[i[inside], j[inside]]
        return out

    def state_at(self, result: GridResult, s_m: float, l_m: float) -> int | None:
        """The state of the tile under one path point; None outside the grid."""
        v = int(self.states_at(result, s_m, l_m))
        return None if v < 0 else v

    # -- the grid ---------------------------------------------------------------------------------------------------
    def tiles(self, polygons_grid: np.ndarray, regions: "_Regions | None" = None) -> np.ndarray:
        """Tile states for footprints already in the grid frame, shape (n, 4, 2), counter-clockwise."""
        spec = self.spec
        if len(polygons_grid) == 0:
            return np.zeros((spec.n_ahead, spec.n_lateral), dtype=np.int8)
        r = regions or _Regions(polygons_grid)
        # The sensor inside a footprint: every segment starts in it, so only the footprints themselves count.
        first = r.n if r.sensor_inside else 0
        return compiled.tiles(r.normals, r.c, r.n, first, self._x, spec.n_lateral, spec.tiles_per_m,
                                 r.sensor_inside)

    # -- detection --------------------------------------------------------------------------------------------------
    def detected(self, polygons_grid: np.ndarray, candidates: np.ndarray,
                 regions: "_Regions | None" = None) -> np.ndarray:
        """For each candidate index into ``polygons_grid``: is part of that footprint visible and in range?"""
        candidates = np.asarray(candidates, dtype=np.int64)
        if candidates.size == 0:
            return np.zeros(0, dtype=bool)
        r = regions or _Regions(polygons_grid)
        if r.sensor_inside:  # a footprint around the sensor hides everything
            return np.zeros(len(candidates), dtype=bool)
        return compiled.detected(polygons_grid, candidates, r.normals, r.c, self._edge_frac, self.spec.ahead_m,
                                    self.spec.half_width_m)

    # -- everything for one step ------------------------------------------------------------------------------------
    def compute(self, sensor_e_m: float, sensor_n_m: float, ego_psi_rad: float, footprints: Footprints) -> GridResult:
        heading = self.grid_heading(ego_psi_rad)
        cand = footprints.person_idx
        if self.spec.align == "road":  # the whole step in one compiled call (the same arithmetic as below)
            tiles, counts, seen = self._observe(sensor_e_m, sensor_n_m, heading, footprints, cand)
            n_free, n_occupied, n_unobs, n_road, n_lane = (int(v) for v in counts)
        else:
            polys = self.footprints_in_grid(sensor_e_m, sensor_n_m, heading, footprints)
            regions = _Regions(polys) if len(polys) else None
            tiles = self.tiles(polys, regions)
            n_free, n_occupied, n_unobs, n_road, n_lane = self._counts(tiles, sensor_e_m, sensor_n_m, heading)
            seen = self.detected(polys, cand, regions)
        visible = tuple(footprints.ids[k] for k, v in zip(cand, seen) if v)
        ids = tuple(footprints.ids[k] for k, v in zip(cand, seen) if v and footprints.crosswalk_idx[k] >= 0)
        obs = Observation(int(n_free), int(n_occupied), int(n_unobs), n_road, n_lane, bool(ids), ids, visible)
        return GridResult(tiles, obs, sensor_e_m, sensor_n_m, heading)

    def _observe(self, sensor_e_m: float, sensor_n_m: float, heading: float, fp: Footprints, cand: np.ndarray):
        """``compiled.observe``: tiles, counts (as ``_counts``) and detection (as ``detected``) of a road-aligned
        grid, footprints to counts in one call."""
        spec = self.spec
        s0, l0 = self.frame.to_path(sensor_e_m, sensor_n_m)  # the sensor in the path frame
        road, lane = self._count_boxes
        return compiled.observe(fp.center_e_m, fp.center_n_m, fp.psi_rad, fp.length_m, fp.width_m, cand,
                                float(sensor_e_m), float(sensor_n_m), float(heading), self._x, spec.n_lateral,
                                spec.tiles_per_m, self._edge_frac, spec.ahead_m, spec.half_width_m, float(s0),
                                float(l0), self._y, road, lane)

    @functools.cached_property
    def _count_boxes(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The road and the ego lane as (s_min, s_max, l_min, l_max), the regions ``_counts`` counts over."""
        return tuple((float(b.s_min), float(b.s_max), float(b.l_min), float(b.l_max))
                     for b in (self.map.road, self.map.ego_lane))

    def _counts(self, tiles: np.ndarray, sensor_e_m: float, sensor_n_m: float, heading: float):
        """Tiles per state, then the unobservable ones over the drivable road and over the ego lane."""
        road, lane = self.map.road, self.map.ego_lane
        if self.spec.align == "road":
            # Rows and columns map to s and l directly: the road and the lane are rectangles of whole tiles.
            s0, l0 = self.frame.to_path(sensor_e_m, sensor_n_m)
            rows = np.searchsorted(s0 + self._x, [road.s_min, road.s_max], side="left")
            ly = l0 + self._y
            road_cols = np.searchsorted(ly, [road.l_min, road.l_max], side="left")
            lane_cols = np.searchsorted(ly, [lane.l_min, lane.l_max], side="left")
            return tuple(int(v) for v in compiled.count_states(tiles, rows, road_cols, lane_cols))
        none = np.zeros(2, dtype=np.int64)
        n_free, n_occupied, n_unobs = compiled.count_states(tiles, none, none, none)[:3]
        unobs = tiles == UNOBSERVABLE
        s, l = self.tile_path_coords(sensor_e_m, sensor_n_m, heading)
        on_road = (l >= road.l_min) & (l < road.l_max) & (s >= road.s_min) & (s < road.s_max)
        in_lane = on_road & (l >= lane.l_min) & (l < lane.l_max)
        return (int(n_free), int(n_occupied), int(n_unobs), int(np.count_nonzero(unobs & on_road)),
                int(np.count_nonzero(unobs & in_lane)))


class _Regions:
    """The convex regions of one grid, as half-planes (normal . p >= offset, or > for strict), six per region:
    rows [0, n) are the footprints' shadows (strict), rows [n, 2n) the footprints themselves (closed), padded with
    half-planes that always hold.

    A footprint's shadow, seen from a sensor at the origin outside it, is the set of points whose segment from the
    sensor crosses it: strictly inside the cone spanned by its two silhouette corners and strictly beyond each of its
    edges that face the sensor (offset > 0). Edges that do not face the sensor get 0 . p > -1, which always holds.
    The silhouette corners (smallest and largest angle from the sensor, about the footprint's centre) are found here
    with numpy's arctan2; the half-planes are built by ``compiled.regions``.
    """

    def __init__(self, polys: np.ndarray) -> None:
        self.n = len(polys)
        polys = np.ascontiguousarray(polys, dtype=np.float64)
        self.normals, self.c, self.sensor_inside = compiled.regions(polys, *compiled.silhouette(polys))
