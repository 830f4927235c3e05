"""Footprints of the actors other than the ego: the plain data that SUMO's bridge hands to perception, control
and metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from occ_cosim.geometry import PathFrame, box_corners
from occ_cosim.scenario import CROSSWALK

KIND_VEHICLE = 0
KIND_PERSON = 1


@dataclass(frozen=True)
class Footprints:
    """The actors other than the ego, as parallel arrays (one entry per actor).

    ``center_e_m``, ``center_n_m``: footprint centre (world); ``psi_rad``: Gerdes heading; ``length_m`` along the
    heading, ``width_m`` across; ``kind``: KIND_VEHICLE or KIND_PERSON; ``on_crosswalk``: the footprint overlaps the
    crosswalk's road part.
    """

    ids: tuple[str, ...]
    kind: np.ndarray
    center_e_m: np.ndarray
    center_n_m: np.ndarray
    psi_rad: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    on_crosswalk: np.ndarray

    @classmethod
    def from_path(cls, frame: PathFrame, ids, kind, s_m, l_m, length_m, width_m, rel_heading_rad=0.0,
                  on_crosswalk=None) -> "Footprints":
        """Footprints given in the path frame: centres (s, l), heading relative to the road, sizes."""
        s_m, l_m, length_m, width_m, rel = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float))
                                                                for v in (s_m, l_m, length_m, width_m,
                                                                          rel_heading_rad)))
        e, n = frame.to_world(s_m, l_m)
        e, n = np.atleast_1d(e), np.atleast_1d(n)
        psi = frame.heading_rad + rel
        if on_crosswalk is None:
            on_crosswalk = boxes_overlap_crosswalk(frame, box_corners(e, n, psi, length_m, width_m))
        return cls(tuple(ids), np.broadcast_to(np.asarray(kind, dtype=np.int8), e.shape).copy(), e, n, psi,
                   length_m.copy(), width_m.copy(), np.asarray(on_crosswalk, dtype=bool))

    def __len__(self) -> int:
        return len(self.ids)

    def corners(self) -> np.ndarray:
        """Footprint corners, shape (n, 4, 2), counter-clockwise (front-left, rear-left, rear-right, front-right)."""
        return box_corners(self.center_e_m, self.center_n_m, self.psi_rad, self.length_m, self.width_m)

    def select(self, mask: np.ndarray) -> "Footprints":
        idx = np.flatnonzero(mask)
        return Footprints(tuple(self.ids[i] for i in idx), self.kind[idx], self.center_e_m[idx],
                          self.center_n_m[idx], self.psi_rad[idx], self.length_m[idx], self.width_m[idx],
                          self.on_crosswalk[idx])


def boxes_overlap_crosswalk(frame: PathFrame, corners_en: np.ndarray) -> np.ndarray:
    """Whether each oriented box (n, 4, 2) overlaps the crosswalk's road part (separating-axis test)."""
    if len(corners_en) == 0:
        return np.zeros(0, dtype=bool)
    s, l = frame.to_path(corners_en[..., 0], corners_en[..., 1])
    pts = np.stack([s, l], axis=-1)  # (n, 4, 2) in the path frame, where the crosswalk is axis-aligned
    cw = np.array([[CROSSWALK.s_min, CROSSWALK.l_min], [CROSSWALK.s_max, CROSSWALK.l_min],
                   [CROSSWALK.s_max, CROSSWALK.l_max], [CROSSWALK.s_min, CROSSWALK.l_max]])
    overlap = (pts[..., 0].max(1) > CROSSWALK.s_min) & (pts[..., 0].min(1) < CROSSWALK.s_max) \
        & (pts[..., 1].max(1) > CROSSWALK.l_min) & (pts[..., 1].min(1) < CROSSWALK.l_max)
    for edge in (pts[:, 1] - pts[:, 0], pts[:, 3] - pts[:, 0]):  # the boxes' own axes
        axis = np.stack([-edge[:, 1], edge[:, 0]], axis=-1)
        proj_box = np.einsum("nkd,nd->nk", pts, axis)
        proj_cw = cw @ axis.T  # (4, n)
        overlap &= (proj_box.max(1) > proj_cw.min(0)) & (proj_box.min(1) < proj_cw.max(0))
    return overlap
