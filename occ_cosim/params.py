"""Ego body geometry shared by the SUMO bridge, perception and metrics (SPEC section 2)."""

from __future__ import annotations

import math
from dataclasses import dataclass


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
        for name, lo, hi in (("length_m", 2.0, 8.0), ("width_m", 1.0, 3.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"EgoBody.{name} must be in [{lo:g}, {hi:g}] (got {v!r})")
        if not (math.isfinite(self.cg_to_front_m) and 0.0 < self.cg_to_front_m < self.length_m):
            raise ValueError(f"EgoBody.cg_to_front_m must be in (0, {self.length_m:g}) (got {self.cg_to_front_m!r})")

    @property
    def cg_to_center_m(self) -> float:
        """Signed distance from the centre of gravity forward to the body's geometric centre."""
        return self.cg_to_front_m - 0.5 * self.length_m
