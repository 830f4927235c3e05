"""Frames and shapes: the study's world frame, the path frame, heading conventions and oriented boxes.

World frame: x = East, y = North (metres), the study's figure frame, kept absolute in the SUMO network.
Path frame: ``s`` along the ego lane centre from P0 in direction u, ``l`` to the left of travel (docs/frames.md).
Headings: ``psi_rad`` is the Gerdes-lab heading, measured from North counter-clockwise (towards West), so the
direction of travel is (E, N) = (-sin psi, cos psi). SUMO's angle is navigational: degrees from North, clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occ_cosim.core import compiled

@dataclass(frozen=True)
class PathFrame:
    """Straight path frame: world (E, N) <-> path (s, l). A site's (``occ_cosim.world.site``): the study's origin and
    direction are the fremont site's data."""

    origin_e_m: float
    origin_n_m: float
    dir_e: float
    dir_n: float

    def __post_init__(self) -> None:
        norm = math.hypot(self.dir_e, self.dir_n)
        if not (norm > 0.0 and math.isfinite(norm)):
            raise ValueError("PathFrame.dir: must be a finite non-zero vector")
        # Normalise once: the study's direction has 7 significant digits only.
        object.__setattr__(self, "dir_e", self.dir_e / norm)
        object.__setattr__(self, "dir_n", self.dir_n / norm)

    @property
    def left_e(self) -> float:
        return -self.dir_n

    @property
    def left_n(self) -> float:
        return self.dir_e

    @property
    def heading_rad(self) -> float:
        """Gerdes-lab heading psi of the path direction (from North, counter-clockwise)."""
        return math.atan2(-self.dir_e, self.dir_n)

    def to_world(self, s_m, l_m):
        """Path (s, l) -> world (E, N); works on scalars and arrays."""
        if type(s_m) is float and type(l_m) is float:  # the same arithmetic without numpy's per-call cost
            return (self.origin_e_m + s_m * self.dir_e + l_m * self.left_e,
                    self.origin_n_m + s_m * self.dir_n + l_m * self.left_n)
        s_m = np.asarray(s_m, dtype=float)
        l_m = np.asarray(l_m, dtype=float)
        e_m = self.origin_e_m + s_m * self.dir_e + l_m * self.left_e
        n_m = self.origin_n_m + s_m * self.dir_n + l_m * self.left_n
        return _unwrap(e_m), _unwrap(n_m)

    def to_path(self, e_m, n_m):
        """World (E, N) -> path (s, l); works on scalars and arrays."""
        if type(e_m) is float and type(n_m) is float:  # the same arithmetic without numpy's per-call cost
            de, dn = e_m - self.origin_e_m, n_m - self.origin_n_m
            return de * self.dir_e + dn * self.dir_n, de * self.left_e + dn * self.left_n
        de = np.asarray(e_m, dtype=float) - self.origin_e_m
        dn = np.asarray(n_m, dtype=float) - self.origin_n_m
        s_m = de * self.dir_e + dn * self.dir_n
        l_m = de * self.left_e + dn * self.left_n
        return _unwrap(s_m), _unwrap(l_m)

    def heading_error_rad(self, psi_rad: float) -> float:
        """Heading relative to the path, wrapped to (-pi, pi]."""
        return wrap_angle(psi_rad - self.heading_rad)


def _unwrap(a: np.ndarray):
    return float(a) if a.ndim == 0 else a


def wrap_angle(a_rad: float) -> float:
    return (a_rad + math.pi) % (2.0 * math.pi) - math.pi


def psi_to_sumo_angle_deg(psi_rad: float) -> float:
    """Gerdes heading (from North, counter-clockwise) -> SUMO navigational angle (from North, clockwise) in [0, 360)."""
    return (-math.degrees(psi_rad)) % 360.0


def sumo_angle_to_psi(angle_deg: float) -> float:
    return wrap_angle(-math.radians(angle_deg))


def heading_unit(psi_rad: float) -> tuple[float, float]:
    """Direction of travel (E, N) for a Gerdes heading."""
    return -math.sin(psi_rad), math.cos(psi_rad)


def box_corners(center_e_m, center_n_m, psi_rad, length_m, width_m) -> np.ndarray:
    """Corners (n, 4, 2) of oriented boxes given by centre, Gerdes heading and size; counter-clockwise from the
    front-left corner (front-left, rear-left, rear-right, front-right)."""
    center_e_m, center_n_m, psi_rad, length_m, width_m = (
        np.atleast_1d(np.asarray(v, dtype=float)) for v in (center_e_m, center_n_m, psi_rad, length_m, width_m))
    shape = np.broadcast_shapes(center_e_m.shape, center_n_m.shape, psi_rad.shape, length_m.shape, width_m.shape)
    parts = (center_e_m, center_n_m, -np.sin(psi_rad), np.cos(psi_rad), 0.5 * length_m, 0.5 * width_m)
    if len(shape) != 1 or any(v.shape != shape for v in parts):
        parts = [np.ascontiguousarray(np.broadcast_to(v, shape)).ravel() for v in parts]
    return compiled.box_corners(*parts).reshape(shape + (4, 2))


@dataclass(frozen=True)
class PathBox:
    """An axis-aligned box in the path frame (a footprint aligned with the road). ``v_s_mps``: its speed along s,
    for a moving vehicle predicted at constant speed along its lane (0: it stands)."""

    s_min: float
    s_max: float
    l_min: float
    l_max: float
    v_s_mps: float = 0.0

    def __post_init__(self) -> None:
        vals = (self.s_min, self.s_max, self.l_min, self.l_max, self.v_s_mps)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError("PathBox: bounds must be finite")
        if not (self.s_max > self.s_min and self.l_max > self.l_min):
            raise ValueError("PathBox: need s_max > s_min and l_max > l_min")

    @property
    def center(self) -> tuple[float, float]:
        return 0.5 * (self.s_min + self.s_max), 0.5 * (self.l_min + self.l_max)

    @property
    def length_m(self) -> float:
        return self.s_max - self.s_min

    @property
    def width_m(self) -> float:
        return self.l_max - self.l_min

    def overlaps(self, other: "PathBox") -> bool:
        return (self.s_min < other.s_max and other.s_min < self.s_max
                and self.l_min < other.l_max and other.l_min < self.l_max)

    def as_dict(self, ndigits: int = 4) -> dict:
        return {k: round(getattr(self, k), ndigits) for k in ("s_min", "s_max", "l_min", "l_max")}


def path_boxes(frame: PathFrame, corners_en: np.ndarray, v_s_mps) -> tuple[PathBox, ...]:
    """The smallest path-frame box around each footprint's corners (n, 4, 2), moving along s at its ``v_s_mps``."""
    bounds = compiled.path_bounds(np.ascontiguousarray(corners_en, dtype=float).reshape(-1, 4, 2), frame.origin_e_m,
                                  frame.origin_n_m, frame.dir_e, frame.dir_n, frame.left_e, frame.left_n).tolist()
    return tuple(PathBox(a, b, c, d, float(v)) for (a, b, c, d), v in zip(bounds, v_s_mps))


def box_distance_to_polygons(center_e_m: float, center_n_m: float, psi_rad: float, length_m: float, width_m: float,
                             polys_en: np.ndarray) -> np.ndarray:
    """Distance from one oriented box to each convex polygon (n, k, 2), 0 when they overlap."""
    polys_en = np.asarray(polys_en, dtype=float)
    n = len(polys_en)
    return boxes_distance_to_polygons(np.full(n, center_e_m), np.full(n, center_n_m), np.full(n, -math.sin(psi_rad)),
                                      np.full(n, math.cos(psi_rad)), length_m, width_m, polys_en)


def boxes_distance_to_polygons(center_e_m: np.ndarray, center_n_m: np.ndarray, fwd_e: np.ndarray, fwd_n: np.ndarray,
                               length_m: float, width_m: float, polys_en: np.ndarray) -> np.ndarray:
    """Distance from box i to convex polygon i (n, k, 2), 0 when they overlap: boxes of one size, each given by its
    centre and its unit heading (fwd_e, fwd_n), all pairs at once (``compiled.boxes_distance_to_polygons``: worked
    in each box's own frame, where half the work is trivial)."""
    polys = np.ascontiguousarray(polys_en, dtype=np.float64)
    n = len(polys)
    parts = [np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)))
             for v in (center_e_m, center_n_m, fwd_e, fwd_n)]
    return compiled.boxes_distance_to_polygons(*parts, 0.5 * length_m, 0.5 * width_m, polys)
