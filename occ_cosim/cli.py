"""The ``occ-cosim`` command line (README.md, "Command line").

Exit statuses: 0 done; 2 bad input (one line on standard error naming the field and its allowed range; nothing is
written); 1 a failure while running (one line on standard error with the error's type and message; a run directory
or batch file is complete or absent, as always); 130 or 143 a batch or learn stopped by SIGINT (Ctrl-C) or SIGTERM
(one line saying how many rows are written: ``--resume`` continues it; docs/metrics.md, "Stopping a batch").

Each command is two steps. First it checks its input and builds everything the arguments describe (scenario, loop
settings, policy spec, grid, pose); every ValueError raised there is bad input. Then it returns the work itself, a
function that starts SUMO, runs the loop, writes files. An error raised by the work is a run-time failure (status 1),
whatever its class (a ``VehicleError`` from the vehicle model is a ValueError, yet inside a run it is an internal
failure, not bad input), except the input errors the work finds itself before it writes anything
(``_input_errors()``: an existing run directory, a batch directory holding another batch, an unreachable Ray address).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable

from occ_cosim import __version__
from occ_cosim.core.atomic import check_can_make
from occ_cosim.world.scenario import OccludedParams, RandomFlowParams
from occ_cosim.world.site import DEFAULT_SITE
from occ_cosim.evaluation.workers import Interrupted

RANDOM_DEFAULTS = RandomFlowParams()
OCCLUDED_DEFAULTS = OccludedParams()


class UsageError(ValueError):
    """Bad command-line input: printed as one line, exit status 2."""


def _input_errors() -> tuple[type[BaseException], ...]:
    """Errors the work itself raises for bad input, always before it writes anything (status 2, not 1)."""
    from occ_cosim.viz.animate import AnimateError
    from occ_cosim.evaluation.batch import BatchError
    from occ_cosim.evaluation.learn import LearnError
    from occ_cosim.viz.replay import ReplayError
    from occ_cosim.evaluation.report import ReportError
    from occ_cosim.evaluation.runner import RunDirError

    return UsageError, RunDirError, BatchError, LearnError, AnimateError, ReplayError, ReportError


Work = Callable[[], int]


def _family_params(args: argparse.Namespace, scenario: str) -> tuple[RandomFlowParams, OccludedParams]:
    """The random and occluded families' parameters: --ped-rate and --oncoming-rate set the occluded family's flows
    for ``occluded`` and the random family's otherwise; each flag's default is the family's own (random: 0.05
    pedestrians/s per sidewalk; occluded: 0.01; oncoming cars: none)."""
    ped, oncoming, same = args.ped_rate, args.oncoming_rate, getattr(args, "same_way_rate", None) or 0.0
    behind = getattr(args, "behind_rate", None) or 0.0
    lead = getattr(args, "lead_probability", None) or 0.0
    if scenario == "occluded":
        return RANDOM_DEFAULTS, OccludedParams(
            flow_ped_rate_per_s=OCCLUDED_DEFAULTS.flow_ped_rate_per_s if ped is None else ped,
            oncoming_rate_per_s=OCCLUDED_DEFAULTS.oncoming_rate_per_s if oncoming is None else oncoming,
            same_way_rate_per_s=same, behind_rate_per_s=behind, lead_probability=lead)
    return RandomFlowParams(
        ped_rate_per_s=RANDOM_DEFAULTS.ped_rate_per_s if ped is None else ped,
        oncoming_rate_per_s=RANDOM_DEFAULTS.oncoming_rate_per_s if oncoming is None else oncoming,
        same_way_rate_per_s=same, behind_rate_per_s=behind, lead_probability=lead), OCCLUDED_DEFAULTS


def _duration(args: argparse.Namespace, scenario: str | None) -> float:
    """--duration, or the scenario family's default length (15 s; occluded: 30 s; drive: 15 s)."""
    from occ_cosim.world.scenario import default_duration_s

    if args.duration is not None:
        return args.duration
    return default_duration_s(scenario) if scenario is not None else 15.0


def _site(args: argparse.Namespace):
    """The site named by --site (and --route): a one-line error naming what the model cannot take."""
    from occ_cosim.world.site import check_site_arg

    try:
        return check_site_arg(args.site, args.route)
    except ValueError as exc:
        raise UsageError(f"--site: {exc}") from None


def _site_cmd(args: argparse.Namespace) -> Work:
    site = _site(argparse.Namespace(site=args.name, route=args.route))
    if not args.describe:
        raise UsageError("site: nothing to do; pass --describe")

    def work() -> int:
        print(json.dumps(site.describe(), indent=2))
        return 0

    return work


def _scenario_cmd(args: argparse.Namespace) -> Work:
    from occ_cosim.world.scenario import make_scenario

    site = _site(args)
    flow, occluded = _family_params(args, args.name)
    scenario = make_scenario(args.name, seed=args.seed, flow_params=flow, occluded_params=occluded, roadmap=site.map)
    if not args.describe:
        raise UsageError("scenario: nothing to do; pass --describe")

    def work() -> int:
        from occ_cosim.world.sumo_world import SumoWorld, start_pose

        pose = start_pose(site.map.frame, scenario.ego_start_s_m, 0.0, scenario.ego_start_speed_mps)
        with SumoWorld(scenario, pose, roadmap=site.map) as world:
            print(json.dumps(world.describe(), indent=2))
        return 0

    return work


def _check_on_road(roadmap, s_m: float, l_m: float) -> None:
    """The grid's sensor (above the ego's centre of gravity) must be on the modelled road: the map's car lanes."""
    road = roadmap.road
    for flag, v, lo, hi in (("--s", s_m, road.s_min, road.s_max), ("--l", l_m, road.l_min, road.l_max)):
        if not lo <= v <= hi:  # NaN fails too
            raise UsageError(f"{flag} must be in [{lo:g}, {hi:g}] m, on the modelled road (got {v:g})")


def _grid_cmd(args: argparse.Namespace) -> Work:
    from dataclasses import replace

    from occ_cosim.perception.occupancy import OcclusionGrid
    from occ_cosim.world.scenario import RandomFlowParams, make_scenario
    from occ_cosim.world.sumo_world import start_pose

    site = _site(args)
    _check_on_road(site.map, args.s, args.l)
    grid = OcclusionGrid(replace(site.grid, align=args.align), site.map)
    scenario = make_scenario(args.scenario, seed=args.seed, flow_params=RandomFlowParams(), roadmap=site.map)
    pose = start_pose(grid.frame, args.s, args.l)
    for flag in ("npy", "png"):
        if getattr(args, flag):
            check_can_make(getattr(args, flag), UsageError, f"--{flag}")

    def work() -> int:
        import numpy as np

        from occ_cosim.world.sumo_world import SumoWorld

        with SumoWorld(scenario, pose, roadmap=site.map) as world:
            footprints = world.step(pose).footprints
        result = grid.compute(pose.e_m, pose.n_m, pose.psi_rad, footprints)
        if args.npy:
            from occ_cosim.core.atomic import atomic_path

            with atomic_path(args.npy) as tmp, open(tmp, "wb") as fh:
                np.save(fh, result.tiles)
        if args.png:
            from occ_cosim.viz.plots import save_grid_png

            save_grid_png(args.png, result, grid, footprints, pose.psi_rad)
        print(json.dumps(result.observation.as_dict()))
        return 0

    return work


def _solve_cmd(args: argparse.Namespace) -> Work:
    import math
    from dataclasses import fields
    from pathlib import Path

    from policies.pomdp import CrosswalkPomdp, CrosswalkPomdpParams

    params = CrosswalkPomdpParams(**{f.name: getattr(args, f.name) for f in fields(CrosswalkPomdpParams)})
    if not (math.isfinite(args.tol) and 1e-12 <= args.tol <= 1e3):
        raise UsageError(f"--tol must be in [1e-12, 1000] (got {args.tol:g})")
    check_can_make(Path(args.out) / "qmdp.npz", UsageError, "--out")

    def work() -> int:
        from policies.qmdp import save_npz, solve_qmdp

        model = CrosswalkPomdp(params)
        solution = solve_qmdp(model.T, model.R, params.gamma, model.terminal, tol=args.tol)
        out = Path(args.out) / "qmdp.npz"
        save_npz(out, model, solution, args.tol)
        print(f"solved {model.n_states} states x {model.n_actions} actions in {solution.solve_s:.3f} s "
              f"({solution.iterations} iterations), final Bellman residual {solution.residual:.3g} "
              f"(tolerance {args.tol:g}); wrote {out}")
        return 0

    return work


def _loop_config(args: argparse.Namespace, **overrides):
    from occ_cosim.sim.episode import LoopConfig

    kw = {"duration_s": _duration(args, getattr(args, "scenario", None))}
    for name in ("mpc_period", "decision_period", "count"):
        v = getattr(args, name, None)
        if v is not None:
            kw[name + ("_s" if name.endswith("period") else "")] = v
    if getattr(args, "run_on", False):
        kw["end_at_goal"] = False
    kw["perception"] = _perception(args)
    kw.update(overrides)
    return LoopConfig(**kw)


def _perception(args: argparse.Namespace):
    """``--perception``'s faults (one-line error naming the key and its range; LoopConfig checks the latency
    against the SUMO step)."""
    from occ_cosim.perception.faults import PerceptionFaults

    try:
        return PerceptionFaults.parse(getattr(args, "perception", None) or "none")
    except ValueError as exc:
        raise UsageError(f"--{exc}") from None


def _drive_cmd(args: argparse.Namespace) -> Work:
    if not 0.0 <= args.scale <= 1.0:
        raise UsageError(f"--scale must be in [0, 1] (got {args.scale:g})")
    config = _loop_config(args)
    site = _site(args)

    def work() -> int:
        from occ_cosim.evaluation.runner import drive_to_dir

        summary = drive_to_dir(args.out, args.scale, args.stop_at_crosswalk, config, args.overwrite,
                               args.overview_at, site=site)
        print(json.dumps(summary, indent=2))
        return 0

    return work


def _run_cmd(args: argparse.Namespace) -> Work:
    from occ_cosim.world.scenario import make_scenario
    from policies.registry import parse_policy_spec

    config = _loop_config(args)
    try:
        name, settings, loop = parse_policy_spec(args.policy)
        _loop_config(args, **loop)  # the policy's loop settings (count=...) are checked here, not in the run
    except ValueError as exc:
        raise UsageError(f"--policy: {exc}") from None
    from occ_cosim.evaluation.runner import site_policy
    from occ_cosim.sim.episode import decision_period

    site = _site(args)
    try:
        decision_period(site_policy(site, name, settings), config)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    flow, occluded = _family_params(args, args.scenario)
    scenario = make_scenario(args.scenario, seed=args.seed, flow_params=flow, occluded_params=occluded,
                             roadmap=site.map)

    def work() -> int:
        from occ_cosim.evaluation.runner import run_to_dir

        summary = run_to_dir(args.out, scenario, args.policy, config, args.overwrite, args.overview_at,
                             animate=args.animate, progress=not args.quiet, site=site)
        print(json.dumps(summary, indent=2))
        return 0

    return work


def _batch_cmd(args: argparse.Namespace) -> Work:
    from pathlib import Path

    from occ_cosim.evaluation.batch import BatchSpec

    flow, occluded = _family_params(args, args.scenario)
    policies = tuple(p.strip() for p in args.policies.split(",") if p.strip())
    spec = BatchSpec(args.scenario, args.episodes, policies, args.seed, args.duration, flow, occluded,
                     site=_site(args).ref, route=args.route, run_on=args.run_on, perception=_perception(args).spec)

    def work() -> int:
        from occ_cosim.evaluation.batch import run_batch

        result = run_batch(spec, Path(args.out), args.workers, args.executor, args.ray_address, args.resume,
                           progress=not args.quiet)
        print(json.dumps(result))
        return 0

    return work


def _learn_cmd(args: argparse.Namespace) -> Work:
    from pathlib import Path

    from occ_cosim.evaluation.learn import LearnSpec

    _, occluded = _family_params(args, "occluded")
    spec = LearnSpec(args.episodes, args.seed, args.policy, args.duration, occluded, site=_site(args).ref,
                     route=args.route, perception=_perception(args).spec)

    def work() -> int:
        from occ_cosim.evaluation.learn import learn

        result = learn(spec, Path(args.out), args.workers, args.executor, args.ray_address, args.resume,
                       progress=not args.quiet, count=args.count)
        print(json.dumps(result))
        return 0

    return work


def _run_dir(path: str, needs: tuple[str, ...]):
    from pathlib import Path

    run_dir = Path(path)
    if not all((run_dir / name).is_file() for name in needs):
        raise UsageError(f"RUN_DIR: {run_dir} is not a run directory (it needs {' and '.join(needs)}, as "
                         "'occ-cosim run' writes them)")
    return run_dir


def _times_s(text: str | None, flag: str) -> tuple[float, ...]:
    """A comma-separated list of times in seconds (``5,7.5``)."""
    if text is None:
        return ()
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{flag} must be times in seconds separated by commas, e.g. 5,7.5 (got {text!r})") from None


def _run_site(run_dir):
    """The site a run directory records, loaded now: a run whose site cannot be loaded is bad input."""
    from occ_cosim.viz.replay import run_site

    try:
        return run_site(run_dir)
    except ValueError as exc:
        raise UsageError(f"RUN_DIR: {run_dir}: its site cannot be loaded ({_one_line(exc)})") from None


def _replay_cmd(args: argparse.Namespace) -> Work:
    run_dir = _run_dir(args.run_dir, ("fcd.xml", "log.csv", "summary.json"))
    _run_site(run_dir)
    screenshot_at_s = _times_s(args.screenshot_at, "--screenshot-at")
    if args.headless and (args.speed is not None or args.quit_on_end or screenshot_at_s or args.track_ego):
        raise UsageError("--speed, --screenshot-at, --track-ego and --quit-on-end are for sumo-gui, not --headless "
                         "(which plays as fast as it goes)")
    if not args.headless and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                                        or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("replay: no display for sumo-gui (DISPLAY is not set); use --headless to replay in sumo")

    def work() -> int:
        from occ_cosim.viz.replay import replay

        record = replay(run_dir, headless=args.headless, speed_factor=1.0 if args.speed is None else args.speed,
                        screenshot_at_s=screenshot_at_s, track_ego=args.track_ego, quit_on_end=args.quit_on_end,
                        progress=not args.quiet)
        times = list(record.positions)
        print(json.dumps({"run_dir": str(run_dir), "steps": record.n_steps, "step_s": record.step_s,
                          "t_first_s": times[0], "t_last_s": times[-1],
                          "objects": sorted({pid for objs in record.positions.values() for pid in objs}),
                          "screenshots": [str(p) for p in record.screenshots],
                          "view_boundary_m": record.view_boundary}, indent=2))  # a screenshot's extent
        return 0

    return work


def _animate_cmd(args: argparse.Namespace) -> Work:
    run_dir = _run_dir(args.run_dir, ("log.csv", "summary.json", "frames.npz"))
    _run_site(run_dir)

    def work() -> int:
        from occ_cosim.viz.animate import animate_run

        paths = animate_run(run_dir, every=args.every, fps=args.fps, mp4=not args.no_mp4, progress=not args.quiet)
        print(json.dumps({"written": [str(p) for p in paths]}, indent=2))
        return 0

    return work


def _report_cmd(args: argparse.Namespace) -> Work:
    from pathlib import Path

    def work() -> int:
        from occ_cosim.evaluation.report import report

        print(report([Path(d) for d in args.dirs], Path(args.out)), end="")
        return 0

    return work


def _bench_cmd(args: argparse.Namespace) -> Work:
    from occ_cosim.evaluation import bench

    only = args.only.split(",") if args.only else None
    unknown = sorted(set(only or []) - set(bench.SECTIONS))
    if unknown:
        raise UsageError(f"--only must name sections among {', '.join(bench.SECTIONS)} (got {', '.join(unknown)})")
    check_can_make(args.out, UsageError, "--out")
    site = _site(args)

    def work() -> int:
        report = bench.run(args.out, only, progress=not args.quiet, site=site)
        print(json.dumps(report, indent=2))
        return 0

    return work


# -- the parser: argument groups several commands share, then one function per command ---------------------------------
SCENARIO_HELP = "empty, hidden, exposed, random, occluded, oncoming or multiple_threat (two lanes the ego's way)"


def _site_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--site", default=DEFAULT_SITE,
                   help="a shipped site (fremont), a network PATH.net.xml or a PATH.site.json (default fremont)")
    p.add_argument("--route", help="FROM_EDGE,TO_EDGE: the ego's route through a network file (default: the "
                                   "network's first through-route)")


def _flow_args(p: argparse.ArgumentParser, families: str = "random and occluded families'") -> None:
    p.add_argument("--ped-rate", type=float, help=f"the {families} pedestrian flow (see scenario)")
    p.add_argument("--oncoming-rate", type=float, help=f"the {families} oncoming cars (see scenario)")
    p.add_argument("--same-way-rate", type=float,
                   help=f"the {families} cars driving the ego's way in each lane beside its own (default 0)")
    p.add_argument("--behind-rate", type=float,
                   help=f"the {families} cars driving the ego's way in its own lane, entering behind it (default 0)")
    p.add_argument("--lead-probability", type=float,
                   help=f"the {families} chance of a car ahead of the ego in its own lane at the start, which it "
                        "follows (default 0)")


def _loop_args(p: argparse.ArgumentParser, duration_help: str) -> None:
    p.add_argument("--duration", type=float, help=f"simulated seconds ({duration_help})")
    p.add_argument("--mpc-period", type=float, dest="mpc_period", help="lateral MPC period (s, default 0.1)")
    p.add_argument("--overview-at", type=float, dest="overview_at",
                   help="the instant (s) the overview's overhead view shows (default: when the car reaches "
                        "the parked vehicle)")
    p.add_argument("--out", required=True, help="run directory (written complete or not at all)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")


def _run_on_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run-on", action="store_true", dest="run_on",
                   help="run to the duration (default: end at the goal once nobody is on a crosswalk)")


def _perception_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--perception", metavar="latency=S,dropout=P,noise=M",
                   help="perception faults: latency (s, whole SUMO steps of 0.1 s, up to 2), missed detections "
                        "(probability, up to 0.95), position noise (m, standard deviation per axis, up to 2); "
                        "default none. The oracle is not degraded")


def _executor_args(p: argparse.ArgumentParser, resume_help: str) -> None:
    p.add_argument("--workers", type=int, help="processes or Ray tasks at once (default: all local cores)")
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument("--ray-address", help="Ray cluster address (default: start a local Ray for the run)")
    p.add_argument("--resume", action="store_true", help=resume_help)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_site(sub) -> None:
    p = sub.add_parser("site", help="print what a site's network was understood to be (JSON)")
    p.add_argument("name", help="a shipped site (fremont), a network PATH.net.xml or a PATH.site.json")
    p.add_argument("--route", help="FROM_EDGE,TO_EDGE: the ego's route through a network file")
    p.add_argument("--describe", action="store_true", help="print the site as JSON")
    p.set_defaults(func=_site_cmd)


def _add_scenario(sub) -> None:
    p = sub.add_parser("scenario", help="load a scenario into SUMO and print it as SUMO holds it (path frame)")
    p.add_argument("name", help=SCENARIO_HELP)
    p.add_argument("--describe", action="store_true", help="print the scenario read back from SUMO as JSON")
    p.add_argument("--seed", type=int, default=0, help="scenario seed (random family and SUMO's RNG)")
    p.add_argument("--ped-rate", type=float,
                   help=f"random and occluded families: crossing pedestrians per second from each sidewalk (Poisson; "
                        f"default {RANDOM_DEFAULTS.ped_rate_per_s:g} for random, "
                        f"{OCCLUDED_DEFAULTS.flow_ped_rate_per_s:g} for occluded)")
    p.add_argument("--oncoming-rate", type=float,
                   help="random and occluded families: oncoming cars per second (Poisson; default 0: none)")
    p.add_argument("--same-way-rate", type=float,
                   help="random and occluded families: cars per second driving the ego's way in each lane beside "
                        "its own (a road with two lanes its way; default 0: none)")
    p.add_argument("--behind-rate", type=float,
                   help="random and occluded families: cars per second driving the ego's way in its own lane, "
                        "entering behind it and following it (Poisson; default 0: none)")
    p.add_argument("--lead-probability", type=float,
                   help="random and occluded families: the chance of a car ahead of the ego in its own lane at the "
                        "start, which it follows (default 0: none)")
    _site_args(p)
    p.set_defaults(func=_scenario_cmd)


def _add_grid(sub) -> None:
    p = sub.add_parser("grid", help="the occlusion grid seen from an ego placed at (s, l) in a scenario")
    p.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--s", type=float, required=True, help="ego centre of gravity along the path (m)")
    p.add_argument("--l", type=float, required=True, help="ego centre of gravity left of the path (m)")
    p.add_argument("--align", choices=("road", "car"), default="road", help="grid alignment")
    p.add_argument("--npy", help="write the 210 x 48 int8 tile array (0 free, 1 occupied, 2 unobservable)")
    p.add_argument("--png", help="write the grid picture")
    _site_args(p)
    p.set_defaults(func=_grid_cmd)


def _add_solve(sub) -> None:
    from dataclasses import fields

    from policies.cache import QMDP_TOL
    from policies.pomdp import CrosswalkPomdpParams

    p = sub.add_parser("solve", help="solve the crosswalk POMDP with QMDP and write qmdp.npz")
    for f in fields(CrosswalkPomdpParams):
        p.add_argument("--" + f.name.replace("_", "-"), dest=f.name, type=type(f.default), default=f.default,
                       help=f"model parameter (default {f.default})")
    p.add_argument("--tol", type=float, default=QMDP_TOL, help="Bellman residual to reach")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=_solve_cmd)


def _add_drive(sub) -> None:
    p = sub.add_parser("drive", help="the vehicle and controllers alone on the study's path (no SUMO)")
    p.add_argument("--stop-at-crosswalk", action="store_true", help="a known pedestrian: stop before the crosswalk")
    p.add_argument("--scale", type=float, default=1.0, help="speed scale in [0, 1] (default 1)")
    _loop_args(p, "default 15")
    _site_args(p)
    p.set_defaults(func=_drive_cmd)


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="one closed-loop episode in SUMO: log.csv, summary.json, overview.png, FCD")
    p.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    p.add_argument("--policy", required=True,
                   help="oracle, baseline, qmdp, reach, pomdp, an entry point's name, or package.module:Class, "
                        "with optional settings: baseline:count_max=1800, reach:v_creep_mps=1.5")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--count", choices=("whole", "road", "ego_lane"), help="the unobservable count the policy sees")
    _run_on_arg(p)
    _perception_arg(p)
    p.add_argument("--decision-period", type=float, dest="decision_period",
                   help="policy period (s; default the policy's own: 0.5, reach 0.1)")
    _flow_args(p)
    p.add_argument("--animate", action="store_true",
                   help="also write animation.gif (and animation.mp4 where ffmpeg is installed)")
    p.add_argument("--quiet", action="store_true", help="no progress bar (the animation's)")
    _loop_args(p, "default: the scenario family's, 15; occluded 30")
    _site_args(p)
    p.set_defaults(func=_run_cmd)


def _add_batch(sub) -> None:
    p = sub.add_parser("batch", help="episodes x policies over seeded scenarios: episodes.csv, summary.csv/.md")
    p.add_argument("--scenario", default="random", help="scenario family (default random)")
    p.add_argument("--episodes", type=int, required=True)
    p.add_argument("--policies", default="oracle,baseline,qmdp",
                   help="comma-separated policy specs (as --policy of run)")
    p.add_argument("--seed", type=int, default=0, help="episode i uses scenario seed SEED + i")
    p.add_argument("--duration", type=float,
                   help="simulated seconds per episode (default: the scenario family's, 15; occluded 30)")
    _run_on_arg(p)
    _perception_arg(p)
    _flow_args(p)
    p.add_argument("--out", required=True, help="batch directory")
    _executor_args(p, "continue a batch in --out")
    _site_args(p)
    p.set_defaults(func=_batch_cmd)


def _add_learn(sub) -> None:
    p = sub.add_parser("learn", help="learn the crossing POMDP's observation model in SUMO (occluded family)")
    p.add_argument("--episodes", type=int, required=True)
    p.add_argument("--seed", type=int, default=0, help="episode i uses scenario seed SEED + i")
    p.add_argument("--policy", default="reach", help="the behaviour policy that drives the episodes (default reach)")
    p.add_argument("--count", choices=("whole", "road", "ego_lane"),
                   help="the unobservable count to model (default: the one that tells most about a crossing)")
    p.add_argument("--duration", type=float, help="simulated seconds per episode (default 30)")
    _perception_arg(p)
    _flow_args(p, "occluded family's")
    p.add_argument("--out", required=True, help="the model file (.npz); its samples go to OUT.samples/")
    _executor_args(p, "continue the samples in OUT.samples/")
    _site_args(p)
    p.set_defaults(func=_learn_cmd)


def _add_replay(sub) -> None:
    p = sub.add_parser("replay", help="play a run's FCD back in sumo-gui (or headless in sumo)")
    p.add_argument("run_dir", help="a run directory written by 'occ-cosim run'")
    p.add_argument("--headless", action="store_true", help="replay in sumo without a display (for checks)")
    p.add_argument("--speed", type=float, metavar="X",
                   help="sumo-gui's pace: X times real time (default 1: a 15 s run takes 15 s; 0.1 to 1000)")
    p.add_argument("--screenshot-at", metavar="T[,T...]",
                   help="write sumo-gui's picture of these instants (s, the run's clock) as RUN_DIR/screenshot_Ts.png")
    p.add_argument("--track-ego", action="store_true", help="the view follows the ego")
    p.add_argument("--quit-on-end", action="store_true", help="close sumo-gui at the end (default: left open)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_replay_cmd)


def _add_animate(sub) -> None:
    p = sub.add_parser("animate", help="an existing run as an animation: animation.gif (and .mp4 with ffmpeg)")
    p.add_argument("run_dir", help="a run directory written by 'occ-cosim run'")
    p.add_argument("--every", type=int, default=1, help="one frame every N SUMO steps (default 1: every 0.1 s)")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10: real time)")
    p.add_argument("--no-mp4", action="store_true", help="the GIF only, even where ffmpeg is installed")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_animate_cmd)


def _add_report(sub) -> None:
    p = sub.add_parser("report", help="compare batch directories: report.md, report.csv and report.png")
    p.add_argument("dirs", nargs="+", metavar="DIR", help="batch directories written by 'occ-cosim batch'")
    p.add_argument("--out", required=True, help="directory for report.md, report.csv and report.png")
    p.set_defaults(func=_report_cmd)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="measure speed and write a JSON report")
    p.add_argument("--only", help="comma-separated sections (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="report file (JSON)")
    _site_args(p)
    p.set_defaults(func=_bench_cmd)


COMMANDS = (_add_site, _add_scenario, _add_grid, _add_solve, _add_drive, _add_run, _add_batch, _add_learn,
            _add_replay, _add_animate, _add_report, _add_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="occ-cosim", description="SUMO co-simulation of an autonomous car at a crosswalk hidden by a parked "
        "vehicle: scripted runs, random-flow batches, the controllers alone, the occlusion grid, the QMDP solve "
        "and the benchmark.")
    parser.add_argument("--version", action="version", version=f"occ-cosim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    prefix = f"occ-cosim {args.command}"
    try:
        try:
            work = args.func(args)  # checks the input: nothing has started or been written yet
        except ValueError as exc:
            print(f"{prefix}: error: {_one_line(exc)}", file=sys.stderr)
            return 2
        try:
            return work()
        except _input_errors() as exc:  # bad input the work found before writing anything
            print(f"{prefix}: error: {_one_line(exc)}", file=sys.stderr)
            return 2
    except Exception as exc:  # a failure while running: one line, status 1
        print(f"{prefix}: failed: {type(exc).__name__}: {_one_line(exc) or 'no message'}", file=sys.stderr)
        return 1
    except Interrupted as stop:  # SIGINT or SIGTERM stopped a batch or learn: what is written, and 130 or 143
        print(f"{prefix}: {stop}", file=sys.stderr)
        return stop.exit_status


# The commands that run one episode or less: they make little cyclic garbage, so their process needs no collector.
_SHORT_COMMANDS = frozenset({"run", "drive", "scenario", "grid", "site", "solve"})


def entry() -> None:
    """The ``occ-cosim`` program: ``main`` in a process of its own, with Python's cyclic garbage collector set for
    one. A full collection walks every object alive; the imports and numba's cached kernels make some 180 000 that
    live until exit, and they were walked as they were made (0.3 s of a 2 s ``occ-cosim run``, timed with
    ``gc.callbacks``) and once more as the interpreter exited (0.3 s). What is alive when the command starts (this
    module's imports) is frozen, so collections skip it; a command that runs one episode or less runs without
    collections (a 600 s episode peaks at the same memory either way; a first run that compiles the kernels takes
    about 0.13 GB more); at the end one collection frees what the command left (its finalizers run) and the
    survivors are frozen, so the interpreter's own last collection has nothing to walk (docs/design.md, "How
    fast"). ``main`` itself, called from Python, leaves the collector alone."""
    import gc

    gc.freeze()
    if sys.argv[1:2] and sys.argv[1] in _SHORT_COMMANDS:
        gc.disable()
    status = main()
    gc.collect()
    gc.freeze()
    sys.exit(status)


if __name__ == "__main__":
    entry()
