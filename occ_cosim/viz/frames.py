"""``frames.npz``: what a run directory keeps, besides its log, to draw the run again step by step (docs/replay.md):
at every SUMO step the persons' and the other vehicles' footprints and the grid's unobservable tiles (packed bits,
with the sensor's pose and the grid's spec), and the MPC plans with their envelope."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occ_cosim.perception.occupancy import GridSpec

FORMAT = 1


def _ragged(tracks: list[dict], ks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corners (m, 4, 2), ids (m,) and offsets (len(ks) + 1,) of the tracks' footprints at each SUMO step in ks."""
    by_k = {int(tr["k"]): tr for tr in tracks}
    corners, ids, offsets = [], [], [0]
    for k in ks:
        tr = by_k.get(int(k))
        if tr is not None:
            corners.append(np.asarray(tr["corners"], dtype=float))
            ids.extend(tr["ids"])
        offsets.append(len(ids))
    return (np.concatenate(corners) if corners else np.zeros((0, 4, 2)), np.array(ids, dtype=str),
            np.array(offsets, dtype=np.int64))


def save_frames(path: Path, res) -> None:
    """Write ``res``'s per-step record (an ``EpisodeResult``) as ``frames.npz``."""
    ks = np.array([f["k"] for f in res.grid_frames], dtype=np.int64)
    p_corners, p_ids, p_off = _ragged(res.person_tracks, ks)
    v_corners, v_ids, v_off = _ragged(res.vehicle_tracks, ks)
    spec = res.grid_spec or GridSpec()
    plans = res.plans
    arrays = {
        "format": np.array(FORMAT), "k": ks,
        "sensor": np.array([f["sensor"] for f in res.grid_frames], dtype=float).reshape(-1, 3),
        "unobservable_bits": (np.stack([f["unobservable"] for f in res.grid_frames])
                              if res.grid_frames else np.zeros((0, 0), dtype=np.uint8)),
        "grid_n_ahead": np.array(spec.n_ahead), "grid_n_lateral": np.array(spec.n_lateral),
        "grid_tiles_per_m": np.array(spec.tiles_per_m), "grid_align": np.array(spec.align),
        "person_corners": p_corners, "person_ids": p_ids, "person_offsets": p_off,
        "vehicle_corners": v_corners, "vehicle_ids": v_ids, "vehicle_offsets": v_off,
        "plan_t_s": np.array([pl["t_s"] for pl in plans], dtype=float),
    }
    for key in ("s_m", "e_m", "e_min_m", "e_max_m"):
        arrays[f"plan_{key}"] = (np.stack([np.asarray(pl[key], dtype=float) for pl in plans])
                                 if plans else np.zeros((0, 0)))
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


@dataclass(frozen=True)
class Frames:
    k: np.ndarray                  # (n,) log row of each SUMO step
    sensor: np.ndarray             # (n, 3) sensor east, north, grid heading
    unobservable: np.ndarray       # (n, n_ahead, n_lateral) bool
    grid_spec: GridSpec
    persons: list[tuple[tuple[str, ...], np.ndarray]]   # per step: ids, corners (m, 4, 2)
    vehicles: list[tuple[tuple[str, ...], np.ndarray]]
    plan_t_s: np.ndarray
    plan: dict[str, np.ndarray]    # s_m, e_m, e_min_m, e_max_m: (n_plans, n_nodes)

    def plan_at(self, t_s: float) -> dict[str, np.ndarray] | None:
        """The last plan recorded at or before ``t_s``."""
        j = int(np.searchsorted(self.plan_t_s, t_s + 1e-9)) - 1
        return None if j < 0 else {key: v[j] for key, v in self.plan.items()}


def _split(corners: np.ndarray, ids: np.ndarray, offsets: np.ndarray) -> list[tuple[tuple[str, ...], np.ndarray]]:
    return [(tuple(ids[a:b]), corners[a:b]) for a, b in zip(offsets[:-1], offsets[1:])]


def load_frames(path: Path) -> Frames:
    with np.load(path, allow_pickle=False) as z:
        if int(z["format"]) != FORMAT:
            raise ValueError(f"{path}: frames format {int(z['format'])}, this version reads {FORMAT}")
        spec = GridSpec(int(z["grid_n_ahead"]), int(z["grid_n_lateral"]), float(z["grid_tiles_per_m"]),
                        str(z["grid_align"]))
        n_tiles = spec.n_ahead * spec.n_lateral
        bits = z["unobservable_bits"]
        unobs = (np.unpackbits(bits, axis=1, count=n_tiles).astype(bool).reshape(-1, spec.n_ahead, spec.n_lateral)
                 if bits.size else np.zeros((0, spec.n_ahead, spec.n_lateral), dtype=bool))
        return Frames(z["k"], z["sensor"], unobs, spec,
                      _split(z["person_corners"], z["person_ids"], z["person_offsets"]),
                      _split(z["vehicle_corners"], z["vehicle_ids"], z["vehicle_offsets"]),
                      z["plan_t_s"], {key: z[f"plan_{key}"] for key in ("s_m", "e_m", "e_min_m", "e_max_m")})
