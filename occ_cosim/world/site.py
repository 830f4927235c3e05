"""Sites: one SUMO network and everything read from it (docs/sites.md).

A ``Site`` owns the network file, the path frame along the ego's route, the map (``RoadMap``: lanes, sidewalks,
crosswalks, the road, the goal, the speed limit), the occlusion grid's extent and the SUMO configuration that opens it
in ``sumo-gui``. It is chosen once, by ``--site NAME|PATH`` on the command line, and handed down: SUMO is started on
its network, the scenarios are placed on its map, the loop and the metrics read its geometry, and a run records it.

- ``NAME``: a shipped site, one ``sumo_net/NAME.site.json`` file each (``site_names()``); ``fremont`` is the default.
- ``PATH.site.json``: a site file of the user's, in the same format (paths in it relative to the file).
- ``PATH.net.xml``: a bare network. Its route is the first through-route of the network file (a chain of car edges
  joined straight ahead, in the file's order) or ``--route FROM_EDGE,TO_EDGE``; the ego lane is the route's
  rightmost car lane. The path frame runs along that lane: ``s = 0`` ``DERIVED_START_M`` after the route's start, and
  the goal ``DERIVED_END_M`` before its end (Fremont Road's numbers: its road runs from s = -40 m to 100 m and its
  goal is s = 60 m, so a copy of it anywhere gets the study's frame back). A route that bends more than
  ``STRAIGHT_TOLERANCE_M`` off its line, or has no sidewalk or no crosswalk, is a one-line ``MapError``.

Only this module names a network file; everything Fremont's is the fremont site's data.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from occ_cosim.core.geometry import PathFrame
from occ_cosim.core.params import GridSpec
from occ_cosim.world.network import SUMO_NET_DIR
from occ_cosim.world.roadmap import MapError, RoadMap, load_map

DEFAULT_SITE = "fremont"
SITE_SUFFIX = ".site.json"
STRAIGHT_TOLERANCE_M = 0.1  # how far the ego lane's shape may wander off its straight line (netconvert writes 0.01)
DERIVED_START_M = 40.0      # a bare network's s = 0 this far along the route
DERIVED_END_M = 40.0        # and its goal this far before the route's end


@dataclass(frozen=True, eq=False)
class Site:
    """One network and what is read from it. ``ref`` is how it was named (a shipped site's name or a file's path):
    what a run or a batch records, and what ``load_site`` takes back."""

    ref: str
    net_file: Path
    frame: PathFrame
    goal_s_m: float
    route: tuple[str, ...]
    sumocfg_file: Path | None = None
    grid: GridSpec = field(default_factory=GridSpec)  # the occlusion grid's extent (the study's unless the file says)
    description: str = ""
    route_spec: str | None = None  # the --route it was loaded with, if any
    # Per policy name, the settings it takes on this site unless its spec says otherwise (the site file's
    # ``policy_settings``; a ``model`` there is a file, resolved against the site file's folder).
    policy_settings: dict = field(default_factory=dict)

    def record(self) -> dict:
        """What a run's summary records of its site, for ``load_site(**record)`` to find it again."""
        return {"site": self.ref, **({"route": self.route_spec} if self.route_spec else {})}

    @functools.cached_property
    def map(self) -> RoadMap:
        return load_map(self.net_file, self.frame, self.goal_s_m, route=self.route)

    @property
    def name(self) -> str:
        return self.ref if self.ref in site_names() else Path(self.ref).name.split(".")[0]

    def describe(self) -> dict:
        """What was understood from the network, as plain data (``occ-cosim site NAME --describe``)."""
        m = self.map
        box = lambda b: {"s_min_m": b.s_min, "s_max_m": b.s_max, "l_min_m": b.l_min, "l_max_m": b.l_max}  # noqa: E731
        return {
            "site": self.ref, "name": self.name, "description": self.description, "net_file": str(self.net_file),
            "sumocfg_file": str(self.sumocfg_file) if self.sumocfg_file else None, "route": list(self.route),
            "frame": {"origin_en_m": [self.frame.origin_e_m, self.frame.origin_n_m],
                      "dir_en": [self.frame.dir_e, self.frame.dir_n], "heading_rad": self.frame.heading_rad},
            "goal_s_m": m.goal_s_m, "speed_limit_mps": m.speed_limit_mps, "road": box(m.road),
            "lanes_per_direction": m.lanes_per_direction,
            "lanes": [{"id": ln.id, "kind": ln.kind, "side": ln.side, "number": ln.number, "width_m": ln.width_m,
                       **box(ln.box)} for ln in m.lanes],
            "crosswalks": [{"id": c.id, **box(c.box)} for c in m.crosswalks],
            "grid": asdict(self.grid),
            "policy_settings": self.policy_settings,
        }


class SiteError(ValueError):
    """A site that cannot be loaded (one line naming what is wrong)."""


def site_names() -> list[str]:
    """The shipped sites: one ``NAME.site.json`` each beside the networks."""
    return sorted(p.name[: -len(SITE_SUFFIX)] for p in SUMO_NET_DIR.glob(f"*{SITE_SUFFIX}"))


def parse_route(route: str | None) -> tuple[str, str] | None:
    """``FROM_EDGE,TO_EDGE`` -> the pair (None stays None)."""
    if route is None:
        return None
    parts = [p.strip() for p in route.split(",")]
    if len(parts) != 2 or not all(parts):
        raise SiteError(f"route must be FROM_EDGE,TO_EDGE (got {route!r})")
    return parts[0], parts[1]


def load_site(ref: str = DEFAULT_SITE, route: str | None = None) -> Site:
    """The site a name or a file means (module docstring); read once per process."""
    return _load_site(str(ref), route)


@functools.lru_cache(maxsize=16)
def _load_site(ref: str, route: str | None) -> Site:
    if ref in site_names():
        return _from_site_file(SUMO_NET_DIR / f"{ref}{SITE_SUFFIX}", ref, route)
    path = Path(ref)
    if ref.endswith(SITE_SUFFIX):
        if not path.is_file():
            raise SiteError(f"site: no site file {ref}")
        return _from_site_file(path, str(path.resolve()), route)
    if ref.endswith(".net.xml"):
        if not path.is_file():
            raise SiteError(f"site: no network file {ref}")
        net = path.resolve()
        frame, goal, edges = derive_frame(net, parse_route(route))
        return Site(str(net), net, frame, goal, edges, description=f"the network {path.name}", route_spec=route)
    raise SiteError(f"site must be one of {', '.join(site_names())}, a PATH.net.xml or a PATH{SITE_SUFFIX} "
                    f"(got {ref!r})")


def default_site() -> Site:
    return load_site(DEFAULT_SITE)


SITE_KEYS = ("description", "net_file", "sumocfg_file", "route", "frame", "goal_s_m", "grid", "policy_settings")


def _from_site_file(path: Path, ref: str, route: str | None) -> Site:
    """A site file (docs/sites.md, "A site file"), every field checked: a one-line SiteError names the file and the
    field."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SiteError(f"site: cannot read {path} ({type(exc).__name__}: {exc})") from None
    name = path.name

    def bad(field_name: str, what: str):
        return SiteError(f"site {name}: {field_name} must be {what} (got {data.get(field_name)!r})")

    if not isinstance(data, dict):
        raise SiteError(f"site {name}: the file must hold one JSON object with the keys {', '.join(SITE_KEYS)}")
    if unknown := sorted(set(data) - set(SITE_KEYS)):
        raise SiteError(f"site {name}: unknown key {unknown[0]!r} (allowed: {', '.join(SITE_KEYS)})")
    if not isinstance(data.get("net_file"), str):
        raise bad("net_file", "the network file's path, relative to the site file")
    net = (path.parent / data["net_file"]).resolve()
    if not net.is_file():
        raise SiteError(f"site {name}: no network file {net}")
    pair = parse_route(route)
    if pair is None and "route" in data:
        if not (isinstance(data["route"], list) and len(data["route"]) == 2
                and all(isinstance(e, str) and e for e in data["route"])):
            raise bad("route", "[FROM_EDGE, TO_EDGE]")
        pair = tuple(data["route"])
    derived, goal, edges = derive_frame(net, pair)
    frame = derived
    if "frame" in data:  # the site's own frame (Fremont's: the study's numbers), checked against the route's lane
        f = data["frame"]
        pairs = [f.get(k) if isinstance(f, dict) else None for k in ("origin_en_m", "dir_en")]
        if not all(isinstance(v, list) and len(v) == 2 and all(_finite(x) for x in v) for v in pairs):
            raise bad("frame", '{"origin_en_m": [E, N], "dir_en": [dE, dN]} (metres; a direction)')
        frame = PathFrame(*map(float, pairs[0]), *map(float, pairs[1]))
        if abs(frame.dir_e * derived.dir_e + frame.dir_n * derived.dir_n - 1.0) > 1e-4:
            raise SiteError(f"site {name}: frame.dir_en does not run along the route {edges[0]}..{edges[-1]}")
    if "goal_s_m" in data and not _finite(data["goal_s_m"]):
        raise bad("goal_s_m", "a station in metres")
    grid = data.get("grid", {})
    allowed = [f.name for f in fields(GridSpec)]
    if not isinstance(grid, dict) or set(grid) - set(allowed):
        raise bad("grid", f"an object of GridSpec fields ({', '.join(allowed)})")
    try:
        grid = GridSpec(**grid)
    except (TypeError, ValueError) as exc:
        raise SiteError(f"site {name}: grid: {exc}") from None
    cfg = data.get("sumocfg_file")
    if cfg is not None and not isinstance(cfg, str):
        raise bad("sumocfg_file", "the SUMO configuration's path, relative to the site file")
    return Site(ref, net, frame, float(data.get("goal_s_m", goal)), edges,
                (path.parent / cfg).resolve() if cfg else None, grid, str(data.get("description", "")), route,
                _policy_settings(data.get("policy_settings", {}), path, bad))


def _policy_settings(data, path: Path, bad) -> dict:
    """A site file's ``policy_settings``: {policy name: {setting: value}}, the values plain JSON scalars; a
    ``model`` names a file relative to the site file, which must exist."""
    what = '{"POLICY": {"SETTING": VALUE, ...}} (plain values; a model is a file relative to the site file)'
    if not (isinstance(data, dict) and all(isinstance(v, dict) for v in data.values())
            and all(isinstance(x, (str, int, float, bool)) for v in data.values() for x in v.values())):
        raise bad("policy_settings", what)
    out = {}
    for policy, settings in data.items():
        out[policy] = dict(settings)
        if "model" in settings:
            model = (path.parent / str(settings["model"])).resolve()
            if not model.is_file():
                raise SiteError(f"site {path.name}: policy_settings.{policy}.model: no file {model}")
            out[policy]["model"] = str(model)
    return out


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def derive_frame(net_file: Path, route: tuple[str, str] | None) -> tuple[PathFrame, float, tuple[str, ...]]:
    """The path frame along a network's route (module docstring), the derived goal station and the route's edges."""
    import sumolib

    net = sumolib.net.readNet(str(net_file))
    edges = _route_edges(net, route, net_file)
    shapes = [np.asarray(_ego_lane(e, net_file).getShape(), dtype=float) for e in edges]
    start, end = shapes[0][0], shapes[-1][-1]
    length = float(np.hypot(*(end - start)))
    if length < DERIVED_START_M + DERIVED_END_M + 1.0:
        raise MapError(f"{net_file.name}: the route {edges[0]}..{edges[-1]} is {length:.1f} m long; it needs more "
                       f"than {DERIVED_START_M + DERIVED_END_M:g} m (the start {DERIVED_START_M:g} m after its "
                       f"beginning, the goal {DERIVED_END_M:g} m before its end)")
    d = (end - start) / length
    pts = np.concatenate(shapes)
    off = np.abs((pts[:, 0] - start[0]) * -d[1] + (pts[:, 1] - start[1]) * d[0])
    if off.max() > STRAIGHT_TOLERANCE_M:
        worst = edges[int(np.searchsorted(np.cumsum([len(s) for s in shapes]), int(off.argmax()), side="right"))]
        raise MapError(f"{net_file.name}: the route is not straight: its ego lane is {off.max():.2f} m off the line "
                       f"from its start to its end at edge {worst} (tolerance {STRAIGHT_TOLERANCE_M:g} m; curved "
                       f"routes are not supported)")
    origin = start + DERIVED_START_M * d
    frame = PathFrame(float(origin[0]), float(origin[1]), float(d[0]), float(d[1]))
    return frame, round(length - DERIVED_START_M - DERIVED_END_M, 2), tuple(e.getID() for e in edges)


def _ego_lane(edge, net_file: Path):
    lanes = [ln for ln in edge.getLanes() if ln.allows("passenger")]
    if not lanes:
        raise MapError(f"{net_file.name}: edge {edge.getID()} has no car lane")
    return lanes[0]  # SUMO numbers lanes from the right: the rightmost car lane


def _straight_successor(edge):
    for succ, conns in edge.getOutgoing().items():
        if succ.getFunction() == "" and succ.allows("passenger") and any(c.getDirection() == "s" for c in conns):
            return succ
    return None


def _route_edges(net, route, net_file: Path) -> list:
    if route is not None:
        ends = []
        for eid in route:
            if not net.hasEdge(eid):
                raise MapError(f"{net_file.name}: route: no edge {eid!r}")
            ends.append(net.getEdge(eid))
        path, _ = net.getShortestPath(ends[0], ends[1], vClass="passenger")
        if not path:
            raise MapError(f"{net_file.name}: route: no way for cars from {route[0]} to {route[1]}")
        return list(path)
    cars = [e for e in net.getEdges() if e.getFunction() == "" and e.allows("passenger")]
    followed = {s.getID() for s in filter(None, map(_straight_successor, cars))}
    starts = [e for e in cars if e.getID() not in followed]
    if not starts:
        raise MapError(f"{net_file.name}: no car edge to start a route on (give --route FROM_EDGE,TO_EDGE)")
    edges = [starts[0]]
    while (nxt := _straight_successor(edges[-1])) is not None and nxt not in edges:
        edges.append(nxt)
    return edges


def check_site_arg(ref: str, route: str | None = None) -> Site:
    """``load_site`` with its map read at once: a network the model cannot take is a SiteError, before any work."""
    try:
        site = load_site(ref, route)
        site.map  # noqa: B018
    except MapError as exc:
        raise SiteError(str(exc)) from None
    return site


def default_map() -> RoadMap:
    """The default site's map: what library calls given no map use (the command line always names its site)."""
    return default_site().map


def recorded_site(summary: dict) -> Site:
    """The site a run's summary records (``Site.record``); a run from before sites ran on Fremont Road."""
    return load_site(summary.get("site", DEFAULT_SITE), summary.get("route"))


def site_ref(ref: str, route: str | None, error: type[ValueError]) -> str:
    """A batch's or learn run's site as it is recorded: the loaded site's ref (a file's absolute path, so that every
    worker finds the same network), or a one-line ``error`` naming what is wrong."""
    try:
        return check_site_arg(ref, route).ref
    except SiteError as exc:
        raise error(f"site: {exc}") from None


def without_default_site(manifest: dict) -> dict:
    """A manifest without the site fields where they are the default (Fremont's runs read as before sites)."""
    return {k: v for k, v in manifest.items()
            if not ((k == "site" and v == DEFAULT_SITE) or (k == "route" and v is None))}
