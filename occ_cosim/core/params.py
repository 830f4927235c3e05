"""Ego body geometry shared by the SUMO bridge, perception and metrics (docs/frames.md), and the range check
every configuration dataclass runs at construction."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occ_cosim.core.geometry import box_corners


def check_ranges(obj, ranges, integer: bool = False, error: type[Exception] = ValueError) -> None:
    """For each (field, lo, hi): the field of ``obj`` lies in [lo, hi] (and is an integer, if asked), else a one-line
    error naming the class, the field and the range."""
    owner = type(obj).__name__
    for name, lo, hi in ranges:
        v = getattr(obj, name)
        if integer:
            if not (isinstance(v, int) and lo <= v <= hi):
                raise error(f"{owner}.{name} must be an integer in [{lo}, {hi}] (got {v!r})")
        elif not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
            raise error(f"{owner}.{name} must be in [{lo:g}, {hi:g}] (got {v!r})")


@dataclass(frozen=True)
class EgoBody:
    """The ego car's footprint relative to its centre of gravity (metres).

    Defaults: the study's figure draws a = 1.24 m, b = 1.61 m and a body of about 4.6 m x 1.85 m; the overhangs are
    split evenly, so the front bumper is a + (4.6 - a - b) / 2 = 2.115 m ahead of the centre of gravity.
    """

    length_m: float = 4.6
    width_m: float = 1.85
    cg_to_front_m: float = 2.115

    def __post_init__(self) -> None:
        check_ranges(self, (("length_m", 2.0, 8.0), ("width_m", 1.0, 3.0)))
        if not (math.isfinite(self.cg_to_front_m) and 0.0 < self.cg_to_front_m < self.length_m):
            raise ValueError(f"EgoBody.cg_to_front_m must be in (0, {self.length_m:g}) (got {self.cg_to_front_m!r})")

    @property
    def cg_to_center_m(self) -> float:
        """Signed distance from the centre of gravity forward to the body's geometric centre."""
        return self.cg_to_front_m - 0.5 * self.length_m

    def center(self, cg_e_m, cg_n_m, psi_rad):
        """The footprint's geometric centre (E, N) for centres of gravity and Gerdes headings."""
        off = self.cg_to_center_m
        return cg_e_m - off * np.sin(psi_rad), cg_n_m + off * np.cos(psi_rad)

    def corners(self, cg_e_m, cg_n_m, psi_rad) -> np.ndarray:
        """The footprint's corners (..., 4, 2) for centres of gravity (E, N) and Gerdes headings: (4, 2) for
        scalars, (n, 4, 2) for arrays of n."""
        cg_e_m, cg_n_m, psi_rad = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (cg_e_m, cg_n_m, psi_rad)))
        corners = box_corners(*self.center(cg_e_m, cg_n_m, psi_rad), psi_rad, self.length_m, self.width_m)
        return corners.reshape(cg_e_m.shape + (4, 2))  # box_corners makes a scalar a batch of one


@dataclass(frozen=True)
class GridSpec:
    """The occlusion grid's layout (docs/perception.md): tiles ahead and across, tiles per metre, the alignment and
    the detection test's samples. A site's data (its extent), used by perception."""

    n_ahead: int = 210
    n_lateral: int = 48
    tiles_per_m: float = 3.0
    align: str = "road"          # "road": the study's road-aligned grid; "car": aligned with the ego's heading
    detection_samples: int = 16  # points per footprint edge for the detection test

    def __post_init__(self) -> None:
        if self.align not in ("road", "car"):
            raise ValueError(f"GridSpec.align must be one of road, car (got {self.align!r})")
        check_ranges(self, (("n_ahead", 1, 10000), ("n_lateral", 2, 10000), ("detection_samples", 2, 10000)),
                     integer=True)
        check_ranges(self, (("tiles_per_m", 0.1, 100.0),))

    @property
    def ahead_m(self) -> float:
        return self.n_ahead / self.tiles_per_m

    @property
    def half_width_m(self) -> float:
        return 0.5 * self.n_lateral / self.tiles_per_m
