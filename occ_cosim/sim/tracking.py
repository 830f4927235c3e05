"""The persons the loop tracks (docs/perception.md, "The persons the loop tracks"): each person's place and size in
the path frame, with a velocity from its last two sightings, and which pedestrians the speed controller knows of."""

from __future__ import annotations

import numpy as np

from occ_cosim.world.footprints import Footprints
from policies.base import PersonSeen


class PersonTracker:
    """Tracks the persons of each perception step for a policy that sees (``ground_truth`` False) or knows
    (True: the oracle) them."""

    def __init__(self, frame, dt_s: float, ground_truth: bool) -> None:
        self.frame, self.dt_s, self.ground_truth = frame, dt_s, ground_truth

    def persons(self, fp: Footprints, idx: np.ndarray, before: dict[str, PersonSeen]) -> dict[str, PersonSeen]:
        """Persons in the path frame, each with its velocity from its previous position in ``before`` (0 when it
        has none there)."""
        if idx.size == 0:
            return {}
        s, l = self.frame.to_path(fp.center_e_m[idx], fp.center_n_m[idx])
        s, l = np.atleast_1d(s), np.atleast_1d(l)
        out = {}
        for j, i in enumerate(idx):
            pid, prev = fp.ids[i], before.get(fp.ids[i])
            vs = (s[j] - prev.s_m) / self.dt_s if prev is not None else 0.0
            vl = (l[j] - prev.l_m) / self.dt_s if prev is not None else 0.0
            # SUMO reports a person's footprint aligned with its heading; in the path frame its extent along s
            # is its width when it walks across the road. The larger side bounds both ways.
            size = float(max(fp.length_m[i], fp.width_m[i]))
            out[pid] = PersonSeen(pid, float(s[j]), float(l[j]), size, size, float(vs), float(vl),
                                  bool(fp.crosswalk_idx[i] >= 0))
        return out

    def know(self, known: frozenset[str], detected_ids, on_crosswalk: dict[str, int]) -> frozenset[str]:
        """The pedestrians the speed controller knows of: all on a crosswalk for a ground-truth policy; otherwise
        a detected pedestrian stays known while it is on the crosswalk."""
        on = on_crosswalk.keys()
        if self.ground_truth:
            return frozenset(on)
        return frozenset((known | set(detected_ids)) & on)
