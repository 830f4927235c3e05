"""``occ-cosim animate RUN_DIR`` and ``run --animate``: the episode as an animation in the overview's overhead style
(docs/replay.md): road, sidewalks, crosswalk, the other vehicles and the pedestrians as SUMO held them, the ego's
footprint and path, its MPC horizon with the envelope, the grid's unobservable tiles, and the speed, its reference
and the scale; one frame per SUMO step (0.1 s), played in real time.

Written with matplotlib's own writers: a GIF with ``PillowWriter`` (Pillow comes with matplotlib) and, when an
``ffmpeg`` is on the path, an MP4 with ``FFMpegWriter``; nothing else to install.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from occ_cosim.core.atomic import atomic_path  # noqa: E402
from occ_cosim.viz.frames import Frames, load_frames  # noqa: E402
from occ_cosim.world.site import recorded_site  # noqa: E402
from occ_cosim.perception.occupancy import OcclusionGrid  # noqa: E402
from occ_cosim.core.params import EgoBody  # noqa: E402
from occ_cosim.viz.plots import draw_map, draw_speeds  # noqa: E402

FPS_DEFAULT = 10.0  # one frame per SUMO step of 0.1 s: real time


class AnimateError(ValueError):
    pass


def _ego_corners(log: dict, k: int, body: EgoBody) -> np.ndarray:
    from occ_cosim.sim.metrics import ego_corners

    return ego_corners({key: log[key][k:k + 1] for key in ("E_m", "N_m", "psi_rad")}, body)[0]


def frame_rows(frames: Frames, n_rows: int, every: int) -> np.ndarray:
    """The log rows the animation shows: every ``every``-th SUMO step (every 0.1 s of the log without SUMO)."""
    rows = frames.k if frames.k.size else np.arange(0, n_rows, 10)
    return rows[::every]


def animate_run(run_dir: Path, every: int = 1, fps: float = FPS_DEFAULT, mp4: bool = True,
                dpi: float = 80.0, progress: bool = False) -> list[Path]:
    """Write ``animation.gif`` (and ``animation.mp4`` where ffmpeg is installed) into ``run_dir``; returns them."""
    import pandas as pd

    run_dir = Path(run_dir)
    for name in ("log.csv", "summary.json", "frames.npz"):
        if not (run_dir / name).is_file():
            raise AnimateError(f"RUN_DIR: {run_dir} has no {name} (a run directory written by 'occ-cosim run')")
    if not (isinstance(every, int) and 1 <= every <= 1000):
        raise AnimateError(f"every (--every) must be an integer in [1, 1000] (got {every!r})")
    if not (0.5 <= fps <= 100.0):
        raise AnimateError(f"fps (--fps) must be in [0.5, 100] (got {fps!r})")
    log = {c: v.to_numpy() for c, v in pd.read_csv(run_dir / "log.csv").items()}
    summary = json.loads((run_dir / "summary.json").read_text())
    frames = load_frames(run_dir / "frames.npz")
    rows = frame_rows(frames, len(log["t_s"]), every)
    writers = [("animation.gif", animation.PillowWriter(fps=fps))]
    if mp4 and animation.writers.is_available("ffmpeg"):
        writers.append(("animation.mp4", animation.FFMpegWriter(fps=fps, codec="h264")))
    from tqdm import tqdm

    fig, draw = _figure(log, frames, summary, dpi)
    out = []
    try:
        for name, writer in writers:
            path = run_dir / name
            with atomic_path(path) as tmp:
                with writer.saving(fig, str(tmp), dpi):
                    for k in tqdm(rows, unit="frame", desc=name, disable=not progress, leave=False):
                        draw(int(k))
                        writer.grab_frame()
            out.append(path)
    finally:
        plt.close(fig)
    return out


def _figure(log: dict, frames: Frames, summary: dict, dpi: float):
    """The figure and a function that draws log row k into it."""
    roadmap, body = recorded_site(summary).map, EgoBody()
    grid = OcclusionGrid(frames.grid_spec, roadmap)
    fig = plt.figure(figsize=(10, 6.2), dpi=dpi)
    gs = fig.add_gridspec(2, 1, height_ratios=[3, 1])
    ax = fig.add_subplot(gs[0])
    # The part of the road where it happens: from the ego's start to 15 m past the last crosswalk.
    s_lo = max(roadmap.road.s_min, float(np.nanmin(log["s_m"])) - 5.0)
    s_hi = min(roadmap.road.s_max, max(cw.far_s_m for cw in roadmap.crosswalks) + 15.0)
    draw_map(ax, roadmap, s_lo, s_hi)
    tiles = ax.scatter(np.zeros(0), np.zeros(0), marker="s", c="0.6", alpha=0.55, linewidths=0, zorder=2,
                       label="unobservable tiles")
    vehicles = PolyCollection([], facecolors="gold", edgecolors="k", linewidths=0.4, zorder=3)
    persons = PolyCollection([], facecolors="orangered", edgecolors="k", linewidths=0.4, zorder=4)
    ax.add_collection(vehicles)
    ax.add_collection(persons)
    (trail,) = ax.plot([], [], color="deepskyblue", lw=1.0, zorder=5, label="ego path (CG)")
    ego = plt.Polygon(np.zeros((4, 2)), closed=True, facecolor="none", edgecolor="deepskyblue", lw=1.6, zorder=6,
                      label="ego")
    ax.add_patch(ego)
    (horizon,) = ax.plot([], [], "o-", color="magenta", ms=2, lw=1, zorder=7, label="MPC horizon")
    env = [ax.plot([], [], color="magenta", lw=0.6, ls=":", zorder=7)[0] for _ in range(2)]
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    title = f"{summary.get('scenario', '')} (seed {summary.get('seed', '')}), {summary.get('policy', '')} policy"
    ax.set_title(title, fontsize=10)
    text = ax.text(0.01, 0.02, "", transform=ax.transAxes, fontsize=9, color="k",
                   bbox=dict(facecolor="w", alpha=0.8, lw=0))
    ax2 = fig.add_subplot(gs[1])
    t = log["t_s"]
    draw_speeds(ax2, log, "reference")
    cursor = ax2.axvline(0.0, color="0.3", lw=0.8)
    ax2.set_xlabel("t (s)")
    fig.tight_layout()
    fig.canvas.draw()  # the layout is fixed now: a tile's square marker can be sized in points
    side_px = np.diff(ax.transData.transform([(0.0, 0.0), (1.0 / frames.grid_spec.tiles_per_m, 0.0)]), axis=0)[0, 0]
    tiles.set_sizes([(abs(side_px) * 72.0 / dpi) ** 2])
    frame_of_row = {int(k): j for j, k in enumerate(frames.k)}

    def draw(k: int) -> None:
        j = frame_of_row.get(k)
        if j is not None:
            e, n = grid.tile_world_coords(*frames.sensor[j])
            mask = frames.unobservable[j]
            tiles.set_offsets(np.column_stack([e[mask], n[mask]]))
            vehicles.set_verts(list(frames.vehicles[j][1]))
            persons.set_verts(list(frames.persons[j][1]))
        ego.set_xy(_ego_corners(log, k, body))
        trail.set_data(log["E_m"][:k + 1], log["N_m"][:k + 1])
        plan = frames.plan_at(float(t[k]))
        if plan is not None:
            horizon.set_data(*roadmap.frame.to_world(plan["s_m"], plan["e_m"]))
            for line, key in zip(env, ("e_min_m", "e_max_m")):
                line.set_data(*roadmap.frame.to_world(plan["s_m"], plan[key]))
        cursor.set_xdata([t[k], t[k]])
        text.set_text(f"t = {t[k]:4.1f} s   speed {log['Ux_mps'][k]:4.1f} m/s   reference "
                      f"{log['v_ref_mps'][k]:4.1f} m/s   scale {log['scale'][k]:.2f}")

    return fig, draw
