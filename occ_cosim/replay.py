"""``occ-cosim replay RUN_DIR``: a run's own FCD played back in SUMO (docs/replay.md).

After SUMO's ``tools/fcdReplay.py`` (the FCD parsed with ``sumolib.xml``, every object a POI that SUMO moves at each
step of the recorded times and removes after its last one), with what a run needs besides: the vehicles' and the
persons' files together, ``sumo`` without a display (``--headless``) as well as ``sumo-gui``, a colour per kind, a
view on the crosswalk, and every replayed position read back from SUMO so that the replay can be checked against
the run's log.
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass, field
from pathlib import Path

from occ_cosim import network

EGO_COLOR = (0, 191, 255, 255)        # the overview's deepskyblue
PERSON_COLOR = (255, 69, 0, 255)      # orangered
VEHICLE_COLOR = (255, 215, 0, 255)    # gold
POI_LAYER = 340                       # above the network, as fcdReplay draws them


class ReplayError(ValueError):
    pass


@dataclass
class ReplayRecord:
    """What SUMO held at each replayed step: time -> {object id: (x, y)} read back from SUMO's POIs."""

    step_s: float
    positions: dict[float, dict[str, tuple[float, float]]] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return len(self.positions)


def read_fcd(run_dir: Path) -> dict[float, list[dict]]:
    """time -> the objects of ``fcd.xml`` and ``person_fcd.xml`` at that time (id, x, y, angle, kind)."""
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
                             "angle": float(getattr(obj, "angle", 0.0) or 0.0), "kind": kind})
    return dict(sorted(data.items()))


def _color(obj: dict, ego_id: str) -> tuple[int, int, int, int]:
    if obj["kind"] == "person":
        return PERSON_COLOR
    return EGO_COLOR if obj["id"] == ego_id else VEHICLE_COLOR


def run_site(run_dir: Path):
    """The site a run directory was run on (its summary's ``site``; runs from before sites were Fremont's)."""
    import json

    from occ_cosim.site import recorded_site

    try:
        summary = json.loads((Path(run_dir) / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    return recorded_site(summary)


def replay(run_dir: Path, headless: bool = False, delay_ms: float = 100.0, progress: bool = False) -> ReplayRecord:
    """Play the run's FCD in ``sumo`` (headless) or ``sumo-gui``; returns the positions SUMO held at each step."""
    import traci
    from tqdm import tqdm

    from occ_cosim.sumo_world import EGO_ID

    run_dir = Path(run_dir)
    data = read_fcd(run_dir)
    if not data:
        raise ReplayError(f"RUN_DIR: {run_dir}/fcd.xml holds no timestep")
    times = list(data)
    step_s = round(times[1] - times[0], 6) if len(times) > 1 else 0.1
    site = run_site(run_dir)
    binary = network.sumo_binary("sumo" if headless else "sumo-gui")
    cmd = [binary, "-n", str(site.net_file), "--step-length", f"{step_s:g}", "--begin", f"{times[0]:g}",
           "--end", f"{times[-1] + step_s:g}", "--no-step-log", "true", "--no-warnings", "true",
           "--duration-log.disable", "true"]
    if not headless:
        cmd += ["--start", "true", "--delay", f"{delay_ms:g}", "--quit-on-end", "true"]
    last_seen: dict[str, float] = {}
    for t, objs in data.items():
        for obj in objs:
            last_seen[obj["id"]] = t
    record = ReplayRecord(step_s)
    with contextlib.redirect_stdout(sys.stderr):  # traci's "Retrying in 1 seconds": a message, not a result
        traci.start(cmd, label=f"replay-{id(record)}")
    try:
        if not headless:  # the view: the crosswalk and 40 m round it
            poly = site.map.crosswalk.polygon_en
            lo, hi = poly.min(axis=0) - 40.0, poly.max(axis=0) + 40.0
            traci.gui.setBoundary(traci.gui.DEFAULT_VIEW, float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        shown: set[str] = set()
        for t in tqdm(times, unit="step", desc="replay", disable=not progress, leave=False):
            for pid in [p for p in shown if last_seen[p] < t - 1e-6]:  # gone after its last time, as fcdReplay
                traci.poi.remove(pid)
                shown.discard(pid)
            for obj in data[t]:
                if obj["id"] in shown:
                    traci.poi.setPosition(obj["id"], obj["x"], obj["y"])
                else:
                    traci.poi.add(obj["id"], obj["x"], obj["y"], _color(obj, EGO_ID), poiType=obj["kind"],
                                  layer=POI_LAYER)
                    shown.add(obj["id"])
            record.positions[t] = {pid: tuple(traci.poi.getPosition(pid)) for pid in sorted(shown)}
            traci.simulationStep()
    finally:
        traci.close()
    return record
