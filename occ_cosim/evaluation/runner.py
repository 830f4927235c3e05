"""Single runs: one episode in SUMO (``occ-cosim run``) or the controllers alone (``occ-cosim drive``), written as a
run directory that is complete or absent: everything is written into a hidden sibling directory first and renamed
into place at the end."""

from __future__ import annotations

import json
import os
import shutil
import uuid
from dataclasses import replace
from pathlib import Path

import numpy as np

from occ_cosim.core.atomic import check_can_make
from occ_cosim.sim.episode import Episode, EpisodeResult, FixedScalePolicy, LoopConfig
from occ_cosim.vehicle.mpc import MpcParams
from occ_cosim.sim.metrics import episode_metrics
from occ_cosim.world.scenario import SCENARIO_NAMES, Scenario, default_duration_s, make_scenario
from occ_cosim.world.site import Site, default_site
from policies.registry import make_policy, over_defaults, parse_policy_spec


class RunDirError(ValueError):
    pass


def simulate(scenario: Scenario, policy_name: str, config: LoopConfig | None = None,
             fcd_dir: Path | None = None, wrap=None, site: Site | None = None) -> tuple[EpisodeResult, dict]:
    """One closed-loop episode in SUMO on ``site`` (default: the default site; the scenario must have been made on
    its map); returns the result and its metrics, which record the site. ``policy_name`` is a policy spec
    (``name[:key=value...]``); without ``config``, the loop's defaults for the scenario family's duration (15 s;
    occluded 30 s). ``wrap(policy)``, if given, returns the policy the loop runs (``occ-cosim learn`` records
    what its behaviour policy sees)."""
    from occ_cosim.world.sumo_world import SumoWorld, SumoWorldConfig, start_pose

    site = site or default_site()

    name, settings, loop = parse_policy_spec(policy_name)
    config = replace(config or LoopConfig(duration_s=default_duration_s(scenario.name)
                                          if scenario.name in SCENARIO_NAMES else LoopConfig.duration_s), **loop)
    policy = site_policy(site, name, settings)
    if wrap is not None:
        policy = wrap(policy)
    wcfg = SumoWorldConfig(step_s=config.sumo_step_s,
                           fcd_file=fcd_dir / "fcd.xml" if fcd_dir else None,
                           person_fcd_file=fcd_dir / "person_fcd.xml" if fcd_dir else None,
                           collision_file=fcd_dir / "collisions.xml" if fcd_dir else None)
    roadmap = site.map
    pose = start_pose(roadmap.frame, scenario.ego_start_s_m, 0.0, scenario.ego_start_speed_mps)
    with SumoWorld(scenario, pose, wcfg, roadmap=roadmap) as world:
        res = Episode(scenario, policy, world, config, grid=site.grid, roadmap=roadmap).run()
    res.policy = policy_name
    return res, {**episode_metrics(res), **site.record()}


def site_policy(site: Site, name: str, settings: dict):
    """Policy ``name`` with its spec's ``settings`` over the site's own for it (the site file's ``policy_settings``:
    ``pomdp`` reads the observation model learned there)."""
    return make_policy(name, **over_defaults(name, settings, site.policy_settings.get(name, {})))


def drive(scale: float, stop_at_crosswalk: bool, config: LoopConfig | None = None,
          scenario: Scenario | None = None, site: Site | None = None,
          mpc: MpcParams | None = None) -> tuple[EpisodeResult, dict]:
    """The vehicle and controllers alone on a site's path, round the study's parked vehicle (no SUMO, no
    perception); ``mpc``: the lateral MPC's parameters (default: its defaults)."""
    config = config or LoopConfig()
    site = site or default_site()
    scenario = scenario or make_scenario("empty", roadmap=site.map)
    res = Episode(scenario, FixedScalePolicy(scale), None, config, roadmap=site.map,
                  stop_at_crosswalk=stop_at_crosswalk, mpc=mpc).run()
    res.policy = f"fixed {scale:g}"
    return res, {**episode_metrics(res), **site.record()}


def log_csv(log: dict[str, np.ndarray]) -> str:
    """The log as CSV text: a header of the column names, then one row per control step, each value with 9
    significant digits (``%.9g``) and NaN as an empty field, what pandas' ``to_csv(float_format="%.9g")`` writes
    (without importing pandas, 0.2 s of a run's start)."""
    cols = list(log)
    lines = [",".join(cols)]
    for row in zip(*(np.asarray(log[c], dtype=float).tolist() for c in cols)):
        lines.append(",".join(["" if v != v else "%.9g" % v for v in row]))
    return "\n".join(lines) + "\n"


class RunDir:
    """Context manager: yields a staging directory; on success renames it to ``out``, on error removes it."""

    def __init__(self, out: Path, overwrite: bool = False) -> None:
        self.out = Path(out)
        self.overwrite = overwrite
        check_can_make(self.out, RunDirError)
        if self.out.exists() and not overwrite and (not self.out.is_dir() or any(self.out.iterdir())):
            raise RunDirError(f"out: {self.out} already exists and is not empty (pass --overwrite to replace it)")

    def __enter__(self) -> Path:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.stage = self.out.parent / f".{self.out.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.stage.mkdir()
        return self.stage

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.stage, ignore_errors=True)
            return
        old = None
        if self.out.exists():
            old = self.out.parent / f".{self.out.name}.old-{uuid.uuid4().hex[:8]}"
            self.out.rename(old)
        self.stage.rename(self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def write_run(stage: Path, res: EpisodeResult, summary: dict, title: str, overview_at_s: float | None = None) -> None:
    from occ_cosim.viz.frames import save_frames
    from occ_cosim.viz.plots import save_overview

    (stage / "log.csv").write_text(log_csv(res.log))
    save_frames(stage / "frames.npz", res)
    (stage / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    save_overview(stage / "overview.png", res, title, instant_s=overview_at_s)


def _check_instant(overview_at_s: float | None, config: LoopConfig) -> None:
    if overview_at_s is not None and not (0.0 <= overview_at_s <= config.duration_s):
        raise RunDirError(f"overview_at_s (--overview-at) must be in [0, {config.duration_s:g}] s, the run's duration "
                          f"(got {overview_at_s:g})")


def run_to_dir(out: Path, scenario: Scenario, policy_name: str, config: LoopConfig, overwrite: bool = False,
               overview_at_s: float | None = None, animate: bool = False, progress: bool = False,
               site: Site | None = None) -> dict:
    _check_instant(overview_at_s, config)
    with RunDir(out, overwrite) as stage:
        res, summary = simulate(scenario, policy_name, config, fcd_dir=stage, site=site)
        summary["duration_s"] = config.duration_s
        summary["perception"] = config.perception.spec
        write_run(stage, res, summary, f"{scenario.name} scene, {policy_name} policy (seed {scenario.seed})",
                  overview_at_s)
        if animate:
            from occ_cosim.viz.animate import animate_run

            animate_run(stage, progress=progress)
    return summary


def drive_to_dir(out: Path, scale: float, stop_at_crosswalk: bool, config: LoopConfig,
                 overwrite: bool = False, overview_at_s: float | None = None, site: Site | None = None) -> dict:
    _check_instant(overview_at_s, config)
    with RunDir(out, overwrite) as stage:
        res, summary = drive(scale, stop_at_crosswalk, config, site=site)
        summary["duration_s"] = config.duration_s
        summary["scale"] = scale
        summary["stop_at_crosswalk"] = stop_at_crosswalk
        write_run(stage, res, summary, f"drive: scale {scale:g}"
                  + (", stop at the crosswalk" if stop_at_crosswalk else ""), overview_at_s)
    return summary
