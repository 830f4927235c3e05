"""The persons the loop tracks (docs/perception.md, "The persons the loop tracks"): each person's place and size in
the path frame, with a velocity from its last two sightings, and which pedestrians the speed controller knows of.

A perceiving car knows a pedestrian from the moment it detects it on a crosswalk, with that crosswalk and its last
sighting, and forgets it only on evidence: it sees the pedestrian off the crosswalk; or, while it cannot see it,
the pedestrian's last sighting carried on at its last velocity has left the crosswalk; or every tile of the crosswalk
where it could be by now (its predicted place grown by ``V_PERSON_MAX_MPS`` times the time since, and its own half
size) is in plain view and free (the car would see it there). SUMO's truth about who is on a crosswalk reaches only
a ground-truth policy (the oracle)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from occ_cosim.perception.occupancy import FREE, GridResult, Observation, OcclusionGrid
from occ_cosim.world.footprints import Footprints
from policies.base import PersonSeen

V_PERSON_MAX_MPS = 2.5  # how fast a hidden pedestrian may have moved from where it was predicted (the families' top)
GLIMPSE_GAP_S = 2.0     # a lone sighting this soon after a measured one keeps its velocity (``_remembered``)


@dataclass(frozen=True)
class KnownPedestrian:
    """A pedestrian the speed controller stops for: the crosswalk it is on and when and where it was last seen."""

    crosswalk: int               # index into the map's crosswalks
    last: PersonSeen | None      # its last sighting (None for a ground-truth policy, which needs none)
    t_s: float                   # when


class PersonTracker:
    """Tracks the persons of each perception step for a policy that sees (``ground_truth`` False) or knows
    (True: the oracle) them; ``grid`` (the loop's occlusion grid) tells where the car can see."""

    def __init__(self, roadmap, dt_s: float, ground_truth: bool, grid: OcclusionGrid | None = None,
                 window_steps: int = 1, least_squares: bool = False) -> None:
        self.map, self.frame, self.dt_s, self.ground_truth, self.grid = (roadmap, roadmap.frame, dt_s, ground_truth,
                                                                          grid)
        # Each person's sightings of the last ``window_steps`` SUMO steps: (step, s, l). One step back (perfect
        # detection): the velocity from the last two sightings, in consecutive steps. More (sightings that drop
        # out or wander, ``perception.faults``): from the last two within the window, or with ``least_squares``
        # (noisy positions) the slope of the line fitted through all of them.
        self.window_steps, self.least_squares = window_steps, least_squares
        self._history: dict[str, list[tuple[int, float, float]]] = {}
        self._walking: dict[str, tuple[float, PersonSeen]] = {}  # each detected pedestrian's last measured sighting

    def persons(self, fp: Footprints, idx: np.ndarray, step: int,
                offsets: np.ndarray | None = None) -> dict[str, PersonSeen]:
        """The persons ``idx`` of ``fp`` sighted at SUMO step ``step``, in the path frame (their positions moved by
        ``offsets`` (n, 2), the sensor's noise, if given), each with its velocity from its sightings (0 at the
        first)."""
        self._forget_before(step - self.window_steps)
        if idx.size == 0:
            return {}
        s, l = self.frame.to_path(fp.center_e_m[idx], fp.center_n_m[idx])
        s, l = np.atleast_1d(s), np.atleast_1d(l)
        if offsets is not None:
            s, l = s + offsets[:, 0], l + offsets[:, 1]
        out = {}
        for j, i in enumerate(idx):
            pid, sj, lj = fp.ids[i], float(s[j]), float(l[j])
            hist = self._history.setdefault(pid, [])
            hist.append((step, sj, lj))
            vs, vl = self._velocity(hist)
            # SUMO reports a person's footprint aligned with its heading; in the path frame its extent along s
            # is its width when it walks across the road. The larger side bounds both ways.
            size = float(max(fp.length_m[i], fp.width_m[i]))
            out[pid] = PersonSeen(pid, sj, lj, size, size, vs, vl, bool(fp.crosswalk_idx[i] >= 0), len(hist) > 1)
        return out

    def _velocity(self, hist: list[tuple[int, float, float]]) -> tuple[float, float]:
        if len(hist) < 2:
            return 0.0, 0.0
        if self.least_squares and len(hist) > 2:
            h = np.asarray(hist)
            t = (h[:, 0] - h[:, 0].mean()) * self.dt_s
            den = float(t @ t)
            return float(t @ (h[:, 1] - h[:, 1].mean())) / den, float(t @ (h[:, 2] - h[:, 2].mean())) / den
        (k0, s0, l0), (k1, s1, l1) = hist[-2], hist[-1]
        dt = (k1 - k0) * self.dt_s
        return (s1 - s0) / dt, (l1 - l0) / dt

    def _forget_before(self, step: int) -> None:
        """Drop the sightings older than ``step`` (and the persons left with none)."""
        for pid in list(self._history):
            hist = [h for h in self._history[pid] if h[0] >= step]
            if hist:
                self._history[pid] = hist
            else:
                del self._history[pid]

    def know(self, known: dict[str, KnownPedestrian], t_s: float, obs: Observation | None,
             seen: dict[str, PersonSeen], on_crosswalk: dict[str, int],
             grid: GridResult | None = None) -> dict[str, KnownPedestrian]:
        """The pedestrians the speed controller knows of after a perception step at ``t_s``: for a ground-truth
        policy everyone on a crosswalk (``on_crosswalk``, SUMO's truth); otherwise those detected on one now (the
        crosswalk their seen footprint overlaps) and those known before that the evidence has not cleared
        (``_still_there``)."""
        if self.ground_truth:
            return {pid: KnownPedestrian(cw, None, t_s) for pid, cw in on_crosswalk.items()}
        if obs is None:
            return dict(known)
        out = {pid: KnownPedestrian(on_crosswalk[pid], self._remembered(pid, seen[pid], t_s), t_s)
               for pid in obs.detected_ids}
        visible = set(obs.visible_ids)
        for pid, k in known.items():
            if pid not in out and pid not in visible and self._still_there(k, t_s, grid):
                out[pid] = k
        return out

    def _remembered(self, pid: str, q: PersonSeen, t_s: float) -> PersonSeen:
        """The sighting a detected pedestrian is remembered by. A lone one (back in view for a step, no velocity
        measured) within ``GLIMPSE_GAP_S`` of a measured one keeps that velocity: a pedestrian glimpsed as she walks
        out of view again would otherwise be remembered standing, and kept for as long as the car cannot see her
        place (docs/policies.md, "What the speed controller knows")."""
        if q.v_measured:
            self._walking[pid] = (t_s, q)
            return q
        was = self._walking.get(pid)
        if was is None or t_s - was[0] > GLIMPSE_GAP_S:
            return q
        return replace(q, v_s_mps=was[1].v_s_mps, v_l_mps=was[1].v_l_mps)

    def _still_there(self, k: KnownPedestrian, t_s: float, grid: GridResult | None) -> bool:
        """A known pedestrian the car does not see now: still on its crosswalk unless its last sighting, carried
        on at its last velocity, has left the crosswalk's box, or every tile of the box within reach of that
        prediction is in view and free."""
        dt = t_s - k.t_s
        s, l = k.last.s_m + k.last.v_s_mps * dt, k.last.l_m + k.last.v_l_mps * dt
        box, half = self.map.crosswalks[k.crosswalk].box, 0.5 * k.last.width_m
        if not (box.s_min - half <= s <= box.s_max + half and box.l_min - half <= l <= box.l_max + half):
            return False
        if grid is None or self.grid is None:
            return True
        # Where it could be: the prediction grown by its own half size and how far it could have strayed, within
        # the crosswalk's box (grown by its half size), sampled at half the tile size.
        reach = half + V_PERSON_MAX_MPS * dt
        step = 0.5 / self.grid.spec.tiles_per_m
        s_lo, s_hi = max(s - reach, box.s_min - half), min(s + reach, box.s_max + half)
        l_lo, l_hi = max(l - reach, box.l_min - half), min(l + reach, box.l_max + half)
        ss = np.linspace(s_lo, s_hi, max(2, int(np.ceil((s_hi - s_lo) / step)) + 1))
        ll = np.linspace(l_lo, l_hi, max(2, int(np.ceil((l_hi - l_lo) / step)) + 1))
        states = self.grid.states_at(grid, *np.meshgrid(ss, ll, indexing="ij"))
        return not np.all(states == FREE)
