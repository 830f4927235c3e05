"""Figures: the occupancy grid as the study draws it, and (later) the run overview."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: figures go to files
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from occ_cosim.footprints import KIND_PERSON, KIND_VEHICLE, Footprints  # noqa: E402
from occ_cosim.geometry import heading_unit  # noqa: E402
from occ_cosim.occupancy import FREE, GridResult, OcclusionGrid  # noqa: E402
from occ_cosim.params import EgoBody  # noqa: E402
from occ_cosim.scenario import EGO_LANE_L, OPPOSING_LANE_L, ROAD_S  # noqa: E402

# The study's colours: free drivable black, occupied white, unknown grey; free tiles off the road dark grey.
GRID_CMAP = ListedColormap(["black", "white", "0.55", "0.22"])
_FREE_OFF_ROAD = 3


def draw_grid(ax, result: GridResult, grid: OcclusionGrid, footprints: Footprints, ego_psi_rad: float,
              ego_body: EgoBody | None = None) -> None:
    """The grid in its own frame (x ahead of the sensor, y to its left), with the ego and the footprints."""
    spec = grid.spec
    s, l = grid.tile_path_coords(result.sensor_e_m, result.sensor_n_m, result.heading_rad)
    on_road = (l >= EGO_LANE_L[0]) & (l < OPPOSING_LANE_L[1]) & (s >= ROAD_S[0]) & (s < ROAD_S[1])
    img = np.where((result.tiles == FREE) & ~on_road, _FREE_OFF_ROAD, result.tiles)
    half = spec.half_width_m
    ax.imshow(img.T, origin="lower", cmap=GRID_CMAP, vmin=0, vmax=3, interpolation="nearest",
              extent=(0.0, spec.ahead_m, -half, half), aspect="equal")
    body = ego_body or EgoBody()
    fe, fn = heading_unit(ego_psi_rad)
    d = body.cg_to_center_m
    ego = Footprints(("ego",), np.array([KIND_VEHICLE], dtype=np.int8),
                     np.array([result.sensor_e_m + d * fe]), np.array([result.sensor_n_m + d * fn]),
                     np.array([ego_psi_rad]), np.array([body.length_m]), np.array([body.width_m]),
                     np.array([False]))
    _outline(ax, grid.footprints_in_grid(result.sensor_e_m, result.sensor_n_m, result.heading_rad, ego)[0],
             "deepskyblue", "ego")
    polys = grid.footprints_in_grid(result.sensor_e_m, result.sensor_n_m, result.heading_rad, footprints)
    for k, poly in enumerate(polys):
        person = footprints.kind[k] == KIND_PERSON
        seen = footprints.ids[k] in result.observation.detected_ids
        _outline(ax, poly, "limegreen" if seen else ("orangered" if person else "gold"), None)
    ax.plot([0.0], [0.0], marker="+", color="deepskyblue", markersize=8)
    ax.set_xlim(-3.0, spec.ahead_m)
    ax.set_ylim(-half, half)
    ax.set_xlabel("ahead of the sensor (m)")
    ax.set_ylabel("left (m)")
    o = result.observation
    ax.set_title(f"unobservable {o.n_unobservable} (road {o.n_unobservable_road}, ego lane "
                 f"{o.n_unobservable_ego_lane}); pedestrian detected: {'yes' if o.ped_detected else 'no'}",
                 fontsize=9)


def _outline(ax, poly: np.ndarray, color: str, label: str | None) -> None:
    closed = np.vstack([poly, poly[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color=color, linewidth=1.2, label=label)


def save_grid_png(path: Path, result: GridResult, grid: OcclusionGrid, footprints: Footprints,
                  ego_psi_rad: float, ego_body: EgoBody | None = None) -> None:
    fig, ax = plt.subplots(figsize=(12, 3.2), dpi=120)
    draw_grid(ax, result, grid, footprints, ego_psi_rad, ego_body)
    fig.tight_layout()
    _save(fig, path)


def _save(fig, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
