"""Footprints of the actors other than the ego: the plain data that SUMO's bridge hands to perception, control
and metrics."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from occ_cosim.core import compiled
from occ_cosim.core.geometry import box_corners
from occ_cosim.world.roadmap import RoadMap

KIND_VEHICLE = 0
KIND_PERSON = 1


@dataclass(frozen=True)
class Footprints:
    """The actors other than the ego, as parallel arrays (one entry per actor).

    ``center_e_m``, ``center_n_m``: footprint centre (world); ``psi_rad``: Gerdes heading; ``length_m`` along the
    heading, ``width_m`` across; ``kind``: KIND_VEHICLE or KIND_PERSON; ``crosswalk_idx``: the index in the map's
    ``crosswalks`` of the crosswalk the footprint overlaps, -1 for none; ``speed_mps``: a vehicle's along its
    heading, as SUMO reports it, 0 for a person (None: all standing).
    """

    ids: tuple[str, ...]
    kind: np.ndarray
    center_e_m: np.ndarray
    center_n_m: np.ndarray
    psi_rad: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    crosswalk_idx: np.ndarray
    speed_mps: np.ndarray | None = None

    @property
    def on_crosswalk(self) -> np.ndarray:
        return self.crosswalk_idx >= 0

    @classmethod
    def from_path(cls, roadmap: RoadMap, ids, kind, s_m, l_m, length_m, width_m,
                  rel_heading_rad=0.0) -> "Footprints":
        """Footprints given in the path frame: centres (s, l), heading relative to the road, sizes."""
        frame = roadmap.frame
        s_m, l_m, length_m, width_m, rel = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float))
                                                                for v in (s_m, l_m, length_m, width_m,
                                                                          rel_heading_rad)))
        e, n = frame.to_world(s_m, l_m)
        e, n = np.atleast_1d(e), np.atleast_1d(n)
        psi = frame.heading_rad + rel
        corners = box_corners(e, n, psi, length_m, width_m)
        fp = cls(tuple(ids), np.broadcast_to(np.asarray(kind, dtype=np.int8), e.shape).copy(), e, n, psi,
                 length_m.copy(), width_m.copy(), crosswalk_index(roadmap, corners))
        remember_corners(fp, corners)
        return fp

    def __len__(self) -> int:
        return len(self.ids)

    @functools.cached_property
    def person_idx(self) -> np.ndarray:
        """The indices of the persons (computed once: perception, the loop and the log ask every SUMO step)."""
        return np.flatnonzero(self.kind == KIND_PERSON)

    @functools.cached_property
    def vehicle_idx(self) -> np.ndarray:
        """The indices of the vehicles."""
        return np.flatnonzero(self.kind == KIND_VEHICLE)

    def corners(self) -> np.ndarray:
        """Footprint corners, shape (n, 4, 2), counter-clockwise (front-left, rear-left, rear-right, front-right);
        computed once (read-only: the crosswalk test, the MPC's obstacles, the log and the metrics use them)."""
        c = self.__dict__.get("_corners")
        if c is None:
            c = remember_corners(self, box_corners(self.center_e_m, self.center_n_m, self.psi_rad, self.length_m,
                                                   self.width_m))
        return c

    def speed_along_mps(self, heading_rad: float) -> np.ndarray:
        """Each footprint's speed along the direction ``heading_rad`` (the road's: its speed along s)."""
        speed = self.speed_mps if self.speed_mps is not None else np.zeros(len(self))
        return speed * np.cos(self.psi_rad - heading_rad)

    def select(self, mask: np.ndarray) -> "Footprints":
        idx = np.flatnonzero(mask)
        return Footprints(tuple(self.ids[i] for i in idx), self.kind[idx], self.center_e_m[idx],
                          self.center_n_m[idx], self.psi_rad[idx], self.length_m[idx], self.width_m[idx],
                          self.crosswalk_idx[idx], None if self.speed_mps is None else self.speed_mps[idx])


def remember_kinds(fp: Footprints, n_vehicles: int) -> None:
    """Keep the kind indices of footprints listed vehicles first, then persons (as SUMO's bridge lists them), so
    that ``person_idx`` and ``vehicle_idx`` need no search."""
    fp.__dict__["vehicle_idx"] = np.arange(n_vehicles)
    fp.__dict__["person_idx"] = np.arange(n_vehicles, len(fp))


def remember_corners(fp: Footprints, corners: np.ndarray) -> np.ndarray:
    """Keep ``corners`` (those of ``fp``'s boxes, just computed) as its corners, read-only."""
    corners.setflags(write=False)
    fp.__dict__["_corners"] = corners  # a frozen dataclass: its fields stay as they are; this is a cache
    return corners


def crosswalk_index(roadmap: RoadMap, corners_en: np.ndarray) -> np.ndarray:
    """For each oriented box (n, 4, 2): the index of the first of the map's crosswalks it overlaps, -1 for none
    (separating-axis test in the path frame, where a crosswalk is an axis-aligned box)."""
    f, boxes = roadmap.frame, roadmap.crosswalk_boxes
    return compiled.crosswalk_index(np.ascontiguousarray(corners_en, dtype=float).reshape(-1, 4, 2), f.origin_e_m,
                                    f.origin_n_m, f.dir_e, f.dir_n, f.left_e, f.left_n, boxes)
