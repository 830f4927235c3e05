"""Figures: the occupancy grid as the study draws it, and (later) the run overview."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: figures go to files
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from occ_cosim.core.atomic import atomic_path  # noqa: E402
from occ_cosim.world.footprints import KIND_PERSON, KIND_VEHICLE, Footprints  # noqa: E402
from occ_cosim.core.geometry import heading_unit  # noqa: E402
from occ_cosim.perception.occupancy import FREE, GridResult, OcclusionGrid  # noqa: E402
from occ_cosim.core.params import EgoBody  # noqa: E402

# The study's colours: free drivable black, occupied white, unknown grey; free tiles off the road dark grey.
GRID_CMAP = ListedColormap(["black", "white", "0.55", "0.22"])
_FREE_OFF_ROAD = 3


def draw_grid(ax, result: GridResult, grid: OcclusionGrid, footprints: Footprints, ego_psi_rad: float,
              ego_body: EgoBody | None = None) -> None:
    """The grid in its own frame (x ahead of the sensor, y to its left), with the ego and the footprints."""
    spec = grid.spec
    s, l = grid.tile_path_coords(result.sensor_e_m, result.sensor_n_m, result.heading_rad)
    road = grid.map.road
    on_road = (l >= road.l_min) & (l < road.l_max) & (s >= road.s_min) & (s < road.s_max)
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
                     np.array([-1], dtype=np.int8))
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
    save_fig(fig, path)


def save_fig(fig, path: Path) -> None:
    """Save and close a figure; the file is complete or absent."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp)
    finally:
        plt.close(fig)


def path_poly(frame, s0: float, s1: float, l0: float, l1: float) -> np.ndarray:
    e, n = frame.to_world(np.array([s0, s1, s1, s0]), np.array([l0, l0, l1, l1]))
    return np.column_stack([e, n])


def draw_map(ax, roadmap, s_lo: float, s_hi: float) -> None:
    """The static scene from station ``s_lo`` to ``s_hi``, in the world frame on equal axes, as every overhead
    figure draws it (the overview, the animation): sidewalks, road, centre line, crosswalks."""
    frame, road = roadmap.frame, roadmap.road
    walk_l = (min([road.l_min] + [w.box.l_min for w in roadmap.sidewalks]),
              max([road.l_max] + [w.box.l_max for w in roadmap.sidewalks]))
    ax.fill(*path_poly(frame, s_lo, s_hi, *walk_l).T, color="0.8", zorder=0)  # sidewalks (and the kerb gaps)
    for ln in roadmap.parking_lanes:  # kerbside parking, where the lane runs in the drawn stretch
        lo, hi = max(s_lo, ln.box.s_min), min(s_hi, ln.box.s_max)
        if lo < hi:
            ax.fill(*path_poly(frame, lo, hi, ln.box.l_min, ln.box.l_max).T, color="0.55", zorder=0)
    ax.fill(*path_poly(frame, s_lo, s_hi, road.l_min, road.l_max).T, color="0.35", zorder=0)
    ego_side = max(ln.box.l_max for ln in roadmap.car_lanes("ego"))
    for l_line in sorted({ln.box.l_max for ln in roadmap.lanes if ln.kind == "car"} - {road.l_max}):
        ax.plot(*path_poly(frame, s_lo, s_hi, l_line, l_line)[:2].T, color="w", lw=0.8, zorder=1,
                ls="-" if abs(l_line - ego_side) < 1e-6 and roadmap.lanes_per_direction["ego"] > 1 else "--")
    for cw in roadmap.crosswalks:
        ax.fill(*path_poly(frame, cw.box.s_min, cw.box.s_max, *walk_l).T, facecolor="none", edgecolor="w",
                hatch="///", lw=0.5, zorder=1)
    corners = path_poly(frame, s_lo, s_hi, *walk_l)
    ax.set_xlim(corners[:, 0].min() - 2, corners[:, 0].max() + 2)
    ax.set_ylim(corners[:, 1].min() - 2, corners[:, 1].max() + 2)
    ax.set_aspect("equal")
    ax.set_xlabel("East (m)")
    ax.set_ylabel("North (m)")


def draw_speeds(ax, log: dict, reference_label: str) -> None:
    """Speed, reference and scale over time (the overview's and the animation's lower panel)."""
    ax.plot(log["t_s"], log["Ux_mps"], label="speed Ux")
    ax.plot(log["t_s"], log["v_ref_mps"], ls="--", label=reference_label)
    ax.plot(log["t_s"], 10.0 * log["scale"], lw=0.8, alpha=0.7, label="scale x 10")
    ax.set_ylabel("m/s")
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)


def _draw_counts(ax, log: dict) -> None:
    """The three unobservable counts over time, the detections, and the study's bin range."""
    from policies.baseline import STUDY_COUNT_MAX

    for key, lab in (("n_unobservable", "whole grid"), ("n_unobservable_road", "road"),
                     ("n_unobservable_ego_lane", "ego lane")):
        ax.plot(log["t_s"], log[key], label=lab)
    det = log["ped_detected"] > 0.5
    if det.any():
        ax.plot(log["t_s"][det], np.zeros(det.sum()), "|", color="limegreen", ms=10, label="pedestrian detected")
    ax.axhline(STUDY_COUNT_MAX, color="0.5", ls=":", lw=0.8)  # the study's bin range
    ax.set_ylabel("unobservable tiles")
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    ax.set_xlabel("t (s)")


def _draw_actors(ax, res, t_show: float) -> None:
    """The parked vehicle, and the pedestrians and other vehicles at ``t_show``."""
    if res.parked is not None:
        p = res.parked
        ax.fill(*path_poly(res.roadmap.frame, p.s_min, p.s_max, p.l_min, p.l_max).T, color="gold",
                label="parked vehicle")
    also = res.scenario.also_parked if res.scenario is not None else ()
    for j, pv in enumerate(also):
        b = pv.box
        ax.fill(*path_poly(res.roadmap.frame, b.s_min, b.s_max, b.l_min, b.l_max).T, color="goldenrod",
                label="other parked vehicles" if j == 0 else None)
    if res.person_tracks:
        track = min(res.person_tracks, key=lambda tr: abs(tr["t_s"] - t_show))
        for j, c in enumerate(track["corners"]):
            ax.fill(*c.T, color="orangered", label="pedestrian" if j == 0 else None)
    if res.vehicle_tracks:  # the other vehicles then (the parked one is drawn above)
        track = min(res.vehicle_tracks, key=lambda tr: abs(tr["t_s"] - t_show))
        standing = {"parked"} | {pv.id for pv in also}
        others = [c for vid, c in zip(track["ids"], track["corners"]) if vid not in standing]
        for j, c in enumerate(others):
            ax.fill(*c.T, facecolor="none", edgecolor="darkorange", lw=1.5,
                    label=f"other vehicle at t = {t_show:.1f} s" if j == 0 else None)


def overview_instant(res, instant_s: float | None = None) -> float:
    """The instant the overhead view shows: given, or when the front bumper first reaches 3 m before the parked
    vehicle (the manoeuvre the study's figures show), or the last plan."""
    if instant_s is not None:
        return instant_s
    log = res.log
    if res.parked is not None:
        hit = np.flatnonzero(log["front_s_m"] >= res.parked.s_min - 3.0)
        if hit.size:
            return float(log["t_s"][hit[0]])
    return float(log["t_s"][-1])


def save_overview(path: Path, res, title: str = "", instant_s: float | None = None,
                  ego_body: EgoBody | None = None) -> None:
    """The study-style overview: overhead view (world frame) with the ego's path, its footprint and MPC horizon at
    one instant, the parked vehicle and the pedestrians; speed over time; unobservable tiles over time."""
    from occ_cosim.sim.metrics import ego_corners

    roadmap = res.roadmap
    frame, body, log = roadmap.frame, ego_body or EgoBody(), res.log
    t_show = overview_instant(res, instant_s)
    k_show = int(np.clip(np.searchsorted(log["t_s"], t_show), 0, len(log["t_s"]) - 1))
    has_grid = bool(np.isfinite(log["n_unobservable"]).any())
    fig = plt.figure(figsize=(11, 9 if has_grid else 7), dpi=110)
    gs = fig.add_gridspec(3 if has_grid else 2, 1, height_ratios=[2.2, 1, 1] if has_grid else [2.2, 1])
    ax = fig.add_subplot(gs[0])
    draw_map(ax, roadmap, -5.0, roadmap.goal_s_m + 5.0)
    _draw_actors(ax, res, t_show)
    ax.plot(log["E_m"], log["N_m"], color="deepskyblue", lw=1.2, label="ego path (CG)")
    ego_c = ego_corners({kk: log[kk][k_show:k_show + 1] for kk in ("E_m", "N_m", "psi_rad")}, body)[0]
    ax.fill(*ego_c.T, facecolor="none", edgecolor="deepskyblue", lw=1.5, label=f"ego at t = {t_show:.1f} s")
    if res.plans:
        plan = min(res.plans, key=lambda pl: abs(pl["t_s"] - t_show))
        e, n = frame.to_world(plan["s_m"], plan["e_m"])
        ax.plot(e, n, "o-", color="magenta", ms=2.5, lw=1, label="MPC horizon")
        for key in ("e_min_m", "e_max_m"):
            e, n = frame.to_world(plan["s_m"], plan[key])
            ax.plot(e, n, color="magenta", lw=0.6, ls=":")
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    ax.set_title(title, fontsize=10)
    ax2 = fig.add_subplot(gs[1])
    draw_speeds(ax2, log, "reference scale x v_des")
    ax2.axvline(t_show, color="0.6", lw=0.6)
    if has_grid:
        _draw_counts(fig.add_subplot(gs[2], sharex=ax2), log)
    else:
        ax2.set_xlabel("t (s)")
    fig.tight_layout()
    save_fig(fig, path)
