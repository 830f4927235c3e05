"""Footprints of the actors other than the ego: the plain data that SUMO's bridge hands to perception, control
and metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from occ_cosim.geometry import box_corners
from occ_cosim.roadmap import RoadMap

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
        cw = crosswalk_index(roadmap, box_corners(e, n, psi, length_m, width_m))
        return cls(tuple(ids), np.broadcast_to(np.asarray(kind, dtype=np.int8), e.shape).copy(), e, n, psi,
                   length_m.copy(), width_m.copy(), cw)

    def __len__(self) -> int:
        return len(self.ids)

    def corners(self) -> np.ndarray:
        """Footprint corners, shape (n, 4, 2), counter-clockwise (front-left, rear-left, rear-right, front-right)."""
        return box_corners(self.center_e_m, self.center_n_m, self.psi_rad, self.length_m, self.width_m)

    def select(self, mask: np.ndarray) -> "Footprints":
        idx = np.flatnonzero(mask)
        return Footprints(tuple(self.ids[i] for i in idx), self.kind[idx], self.center_e_m[idx],
                          self.center_n_m[idx], self.psi_rad[idx], self.length_m[idx], self.width_m[idx],
                          self.crosswalk_idx[idx], None if self.speed_mps is None else self.speed_mps[idx])


def crosswalk_index(roadmap: RoadMap, corners_en: np.ndarray) -> np.ndarray:
    """For each oriented box (n, 4, 2): the index of the first of the map's crosswalks it overlaps, -1 for none
    (separating-axis test in the path frame, where a crosswalk is an axis-aligned box)."""
    out = np.full(len(corners_en), -1, dtype=np.int8)
    if len(corners_en) == 0:
        return out
    s, l = roadmap.frame.to_path(corners_en[..., 0], corners_en[..., 1])
    pts = np.stack([s, l], axis=-1)  # (n, 4, 2)
    axes = [np.stack([-e[:, 1], e[:, 0]], axis=-1) for e in (pts[:, 1] - pts[:, 0], pts[:, 3] - pts[:, 0])]
    for k in range(len(roadmap.crosswalks) - 1, -1, -1):  # the first crosswalk wins
        b = roadmap.crosswalks[k].box
        cw = np.array([[b.s_min, b.l_min], [b.s_max, b.l_min], [b.s_max, b.l_max], [b.s_min, b.l_max]])
        overlap = (pts[..., 0].max(1) > b.s_min) & (pts[..., 0].min(1) < b.s_max) \
            & (pts[..., 1].max(1) > b.l_min) & (pts[..., 1].min(1) < b.l_max)
        for axis in axes:  # the boxes' own axes
            proj_box = np.einsum("nkd,nd->nk", pts, axis)
            proj_cw = cw @ axis.T  # (4, n)
            overlap &= (proj_box.max(1) > proj_cw.min(0)) & (proj_box.min(1) < proj_cw.max(0))
        out[overlap] = k
    return out
