"""``occ-cosim replay RUN_DIR``: a run's own FCD played back in SUMO (docs/replay.md).

Every recorded object is a real SUMO vehicle or person again, of the run's own types (``sumo_net/vtypes.add.xml``:
shape and colour) at its recorded length and width (``frames.npz``), moved at every recorded step to its recorded
position and heading with ``moveToXY`` (as the co-simulation moves the ego) and removed after its last one. So
``sumo-gui`` draws the scene as in a live run, and every replayed position is read back from SUMO so that the replay
can be checked against the run's log. Headless (``sumo``) or in ``sumo-gui`` at real-time pace (or ``speed_factor``
times it), the view on the crosswalk and the ego's path, screenshots of chosen instants.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from occ_cosim.world import network
from occ_cosim.core.atomic import atomic_path

VIEW = "View #0"                  # sumo-gui's first view (traci.gui.DEFAULT_VIEW)
GUI_SCHEME = "real world"         # vehicles as car shapes, persons as walkers (the default scheme: triangles, dots)
WINDOW_SIZE = (1200, 800)         # pixels; a screenshot is the view inside it, about 1190 x 585
VIEW_MARGIN_M = 5.0               # round the crosswalk and the ego's path
SPEED_FACTOR_RANGE = (0.1, 1000.0)
SCREENSHOT_WAIT_S = 10.0          # sumo-gui writes the file while it draws the step; wait this long for it at most
VEHICLE_TYPES = ("ego", "parked", "parked_car", "parked_van", "parked_bus", "car")  # vtypes.add.xml's
PERSON_TYPE = "ped"
_PNG_END = b"IEND\xaeB`\x82"      # the last chunk of a complete PNG


class ReplayError(ValueError):
    pass


@dataclass
class ReplayRecord:
    """What SUMO held at each replayed step: SUMO time -> {object id: (x, y)} read back from SUMO; the screenshots
    written; sumo-gui's view at the end (xmin, ymin, xmax, ymax in metres; None headless)."""

    step_s: float
    positions: dict[float, dict[str, tuple[float, float]]] = field(default_factory=dict)
    screenshots: list[Path] = field(default_factory=list)
    view_boundary: tuple[float, float, float, float] | None = None

    @property
    def n_steps(self) -> int:
        return len(self.positions)


def read_fcd(run_dir: Path) -> dict[float, list[dict]]:
    """time -> the objects of ``fcd.xml`` and ``person_fcd.xml`` at that time (id, x, y, angle, type, kind)."""
    import sumolib

    files = [(run_dir / "fcd.xml", "vehicle"), (run_dir / "person_fcd.xml", "person")]
    missing = [str(f) for f, _ in files if not f.is_file()]
    if missing:
        raise ReplayError(f"RUN_DIR: {run_dir} is not a run directory (no {', '.join(missing)})")
    data: dict[float, list[dict]] = {}
    for path, kind in files:
        for ts in sumolib.xml.parse(str(path), "timestep"):
            t = round(float(sumolib.miscutils.parseTime(ts.time)), 6)
            objs = data.setdefault(t, [])
            for obj in ts.getChildList():
                objs.append({"id": obj.id, "x": float(obj.x), "y": float(obj.y),
                             "angle": float(getattr(obj, "angle", 0.0) or 0.0),
                             "type": str(getattr(obj, "type", "") or ""), "kind": kind})
    return dict(sorted(data.items()))


def footprint_sizes(run_dir: Path) -> dict[str, tuple[float, float]]:
    """(length, width) in metres of every vehicle and person ``frames.npz`` holds a footprint of (the ego's is its
    type's; a run without frames.npz: none, every object at its type's size)."""
    from occ_cosim.viz.frames import load_frames

    path = run_dir / "frames.npz"
    if not path.is_file():
        return {}
    frames = load_frames(path)
    sizes: dict[str, tuple[float, float]] = {}
    for ids, corners in frames.vehicles + frames.persons:
        for ident, c in zip(ids, corners):  # corners: front-left, rear-left, rear-right, front-right
            sizes.setdefault(str(ident), (float(np.linalg.norm(c[0] - c[1])), float(np.linalg.norm(c[1] - c[2]))))
    return sizes


def run_site(run_dir: Path):
    """The site a run directory was run on (its summary's ``site``; runs from before sites were Fremont's). An
    unreadable summary is a ReplayError: the replay would not know its network."""
    import json

    from occ_cosim.world.site import recorded_site

    try:
        summary = json.loads((Path(run_dir) / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        raise ReplayError(f"RUN_DIR: {run_dir}/summary.json cannot be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(summary, dict):
        raise ReplayError(f"RUN_DIR: {run_dir}/summary.json is not a run's summary")
    return recorded_site(summary)


def screenshot_name(t_s: float) -> str:
    return f"screenshot_{t_s:.2f}s.png"


def _screenshot_steps(at_s: Sequence[float], played: list[float], offset_s: float) -> dict[float, float]:
    """SUMO time of the step shown -> the run's time ``t_s`` of each requested instant (snapped to the step)."""
    lo, hi = max(0.0, played[0] - offset_s), played[-1] - offset_s
    steps: dict[float, float] = {}
    for t_s in at_s:
        if not (isinstance(t_s, (int, float)) and math.isfinite(t_s) and lo - 1e-9 <= t_s <= hi + 1e-9):
            raise ReplayError(f"screenshot_at (--screenshot-at) must be times in [{lo:g}, {hi:g}] s, the run's "
                              f"duration on its log's clock (got {t_s!r})")
        t_sumo = min(played, key=lambda t: abs(t - offset_s - t_s))  # a played step, never a time between
        steps[t_sumo] = round(t_sumo - offset_s, 6)
    return steps


def _view_boundary(data: dict[float, list[dict]], ego_id: str, roadmap) -> tuple[float, float, float, float]:
    """The crosswalk and the ego's recorded path with a margin round them: (xmin, ymin, xmax, ymax)."""
    ego = [(o["x"], o["y"]) for objs in data.values() for o in objs if o["id"] == ego_id]
    pts = np.vstack([roadmap.crosswalk.polygon_en, np.array(ego).reshape(-1, 2)])
    lo, hi = pts.min(axis=0) - VIEW_MARGIN_M, pts.max(axis=0) + VIEW_MARGIN_M
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _wait_for_png(path: Path) -> None:
    deadline = time.monotonic() + SCREENSHOT_WAIT_S
    while not (path.is_file() and path.read_bytes().endswith(_PNG_END)):
        if time.monotonic() > deadline:
            raise RuntimeError(f"sumo-gui wrote no complete screenshot {path} within {SCREENSHOT_WAIT_S:g} s")
        time.sleep(0.02)


def replay(run_dir: Path, headless: bool = False, speed_factor: float = 1.0, screenshot_at_s: Sequence[float] = (),
           track_ego: bool = False, quit_on_end: bool = True, progress: bool = False) -> ReplayRecord:
    """Play the run's FCD in ``sumo`` (headless, as fast as it goes) or ``sumo-gui`` (``speed_factor`` x real time);
    write sumo-gui's picture of each instant of ``screenshot_at_s`` (the run's clock, log.csv's ``t_s``) into the
    run directory; returns the positions SUMO held at each step. With ``quit_on_end`` false it returns when the
    window is closed."""
    import traci
    from tqdm import tqdm

    from occ_cosim.world.sumo_world import EGO_ID, SETUP_STEPS

    run_dir = Path(run_dir)
    lo, hi = SPEED_FACTOR_RANGE
    if not (isinstance(speed_factor, (int, float)) and lo <= speed_factor <= hi):  # NaN fails too
        raise ReplayError(f"speed_factor (--speed) must be in [{lo:g}, {hi:g}] (got {speed_factor!r})")
    if headless and (screenshot_at_s or track_ego):
        raise ReplayError("screenshot_at (--screenshot-at) and track_ego (--track-ego) need sumo-gui, not headless")
    data = read_fcd(run_dir)
    times = list(data)
    if len(times) < 2:
        raise ReplayError(f"RUN_DIR: {run_dir}/fcd.xml holds fewer than two timesteps")
    step_s = round(times[1] - times[0], 6)
    # SUMO begins at the first recorded time and a moveToXY shows at the end of the next step: the first step shows
    # the second record, and SUMO's clock then reads the FCD's own (the first record, SUMO inserting the actors 0.2 s
    # before the log starts, is not shown).
    played = times[1:]
    shots = _screenshot_steps(screenshot_at_s, played, SETUP_STEPS * step_s)
    sizes = footprint_sizes(run_dir)
    last_seen = {o["id"]: t for t, objs in data.items() for o in objs}
    site = run_site(run_dir)
    cmd = _replay_command(site.net_file, step_s, times[0], played[-1], headless, quit_on_end)
    record = ReplayRecord(step_s)
    route = "replay_route"
    with contextlib.redirect_stdout(sys.stderr):  # traci's "Retrying in 1 seconds": a message, not a result
        traci.start(cmd, label=f"replay-{id(record)}")
    finished = False
    try:
        edge = site.map.ego_route[0]
        traci.route.add(route, [edge])
        shown: dict[str, str] = {}  # id -> kind
        wall0 = time.monotonic()
        for i, t in enumerate(tqdm(played, unit="step", desc="replay", disable=not progress, leave=False)):
            _place(traci, data[t], t, shown, last_seen, sizes, route, edge)
            if not headless:  # real time x speed_factor: step i shown at wall0 + i x step / speed_factor
                time.sleep(max(0.0, wall0 + i * step_s / speed_factor - time.monotonic()))
            if t in shots:
                # sumo-gui takes a screenshot at the end of the next step: asked for now, it shows time t
                with atomic_path(run_dir / screenshot_name(shots[t])) as tmp:
                    traci.gui.screenshot(VIEW, str(tmp))
                    traci.simulationStep()
                    _wait_for_png(tmp)
                record.screenshots.append(run_dir / screenshot_name(shots[t]))
            else:
                traci.simulationStep()
            if i == 0 and not headless:  # the view exists once the first step is drawn
                traci.gui.setSchema(VIEW, GUI_SCHEME)
                traci.gui.setBoundary(VIEW, *_view_boundary(data, EGO_ID, site.map))
                if track_ego:
                    traci.gui.trackVehicle(VIEW, EGO_ID)
            record.positions[t] = {**{v: tuple(traci.vehicle.getPosition(v)) for v in traci.vehicle.getIDList()},
                                   **{p: tuple(traci.person.getPosition(p)) for p in traci.person.getIDList()}}
        if not headless:
            (xmin, ymin), (xmax, ymax) = traci.gui.getBoundary(VIEW)
            record.view_boundary = (xmin, ymin, xmax, ymax)
            if not quit_on_end:
                print("replay: at its end; close the sumo-gui window to return", file=sys.stderr)
        finished = True
    finally:
        traci.close(wait=finished)  # after a failure: do not wait for a window left open
    return record


def _replay_command(net_file: Path, step_s: float, begin_s: float, end_s: float, headless: bool,
                    quit_on_end: bool) -> list[str]:
    """The sumo (headless) or sumo-gui command line of a replay on a run's network."""
    cmd = [network.sumo_binary("sumo" if headless else "sumo-gui"), "-n", str(net_file),
           "-a", str(network.VTYPES_FILE), "--step-length", f"{step_s:g}", "--begin", f"{begin_s:g}",
           "--end", f"{end_s:g}", "--no-step-log", "true", "--no-warnings", "true",
           "--duration-log.disable", "true", "--time-to-teleport", "-1",
           # the recorded run had its collisions already: none acted on again; the striping model moves persons
           # by moveToXY (nonInteracting ignores it)
           "--collision.action", "none", "--collision.check-junctions", "false", "--pedestrian.model", "striping"]
    if not headless:  # our loop keeps the pace: no delay of sumo-gui's own
        cmd += ["--start", "true", "--delay", "0", "--quit-on-end", str(bool(quit_on_end)).lower(),
                "--window-size", ",".join(map(str, WINDOW_SIZE))]
    return cmd


def _place(traci, objs: list[dict], t: float, shown: dict[str, str], last_seen: dict[str, float],
           sizes: dict[str, tuple[float, float]], route: str, edge: str) -> None:
    """One recorded time's objects where the FCD has them: those gone since removed (as fcdReplay), new ones added."""
    for oid in [o for o in shown if last_seen[o] < t - 1e-6]:  # gone after its last time, as fcdReplay
        domain = traci.vehicle if shown.pop(oid) == "vehicle" else traci.person
        if oid in domain.getIDList():
            domain.remove(oid)
    for obj in objs:
        if obj["id"] not in shown:
            _add(traci, obj, sizes, route, edge)
            shown[obj["id"]] = obj["kind"]
        if obj["kind"] == "vehicle":
            traci.vehicle.moveToXY(obj["id"], "", -1, obj["x"], obj["y"], angle=obj["angle"], keepRoute=2)
        else:
            traci.person.moveToXY(obj["id"], "", obj["x"], obj["y"], angle=obj["angle"], keepRoute=2)


def _add(traci, obj: dict, sizes: dict[str, tuple[float, float]], route: str, edge: str) -> None:
    """Insert a recorded object as a vehicle or person of the run's type at its recorded size; moveToXY places it."""
    oid = obj["id"]
    if obj["kind"] == "vehicle":
        base = obj["type"].split("@")[0]  # SUMO names a vehicle's own copy of its type TYPE@ID
        base = base if base in VEHICLE_TYPES else "car"
    else:
        base = PERSON_TYPE
    type_id = base
    if oid in sizes:
        type_id = f"replay_{obj['kind']}_{oid}"
        traci.vehicletype.copy(base, type_id)
        traci.vehicletype.setLength(type_id, sizes[oid][0])
        traci.vehicletype.setWidth(type_id, sizes[oid][1])
    if obj["kind"] == "vehicle":
        traci.vehicle.add(oid, route, typeID=type_id)
        traci.vehicle.setSpeedMode(oid, 0)  # moved by moveToXY only: no car-following, no lane changes
        traci.vehicle.setLaneChangeMode(oid, 0)
    else:
        traci.person.add(oid, edge, 0.0, depart=traci.constants.DEPARTFLAG_NOW, typeID=type_id)
        traci.person.appendWalkingStage(oid, [edge], arrivalPos=-1)  # moveToXY needs a walk to act on
