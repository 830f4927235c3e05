"""Property-based checks of the input (hypothesis): random, occluded and fault parameters and seeds, drawn over and
beyond their ranges. Each either gives a scenario that validates (and, for a few, runs in SUMO) or is a one-line
error at the parameters; never a traceback from deeper down, a failed episode or a half-written run directory."""

import math
from dataclasses import asdict

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from occ_cosim import cli
from occ_cosim.perception.faults import PerceptionFaults
from occ_cosim.world.scenario import OccludedParams, RandomFlowParams, ScenarioError, make_scenario
from occ_cosim.world.site import default_map

MAP = default_map()
FAST = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _pair(lo, hi):
    return st.tuples(st.floats(lo, hi, allow_nan=False), st.floats(lo, hi, allow_nan=False))


def _one_line(exc: Exception) -> str:
    text = str(exc)
    assert text and "\n" not in text, repr(text)
    return text


occluded_kwargs = st.fixed_dictionaries({}, optional={
    "walk_speed_mean_mps": st.floats(0.2, 3.5),
    "walk_speed_sd_mps": st.floats(0.0, 1.5),
    "walk_speed_clip_mps": _pair(0.1, 4.0),
    "n_emerging": st.tuples(st.integers(0, 12), st.integers(0, 12)),
    "occluder_gap_m": _pair(0.0, 14.0),
    "occluder_length_m": _pair(2.0, 13.0),
    "ego_distance_m": _pair(3.0, 60.0),
    "ego_speed_mps": _pair(0.0, 14.0),
    "ego_at_rest_probability": st.floats(-0.2, 1.2),
    "emerge_time_to_ego_s": _pair(-2.0, 12.0),
    "nobody_probability": st.floats(0.0, 1.0),
    "oncoming_rate_per_s": st.floats(0.0, 1.5),
    "stand_pause_s": _pair(0.0, 20.0),
})

random_kwargs = st.fixed_dictionaries({}, optional={
    "ped_rate_per_s": st.floats(-0.1, 2.5),
    "walk_speed_mean_mps": st.floats(0.2, 3.0),
    "walk_speed_sd_mps": st.floats(0.0, 1.2),
    "pause_probability": st.floats(0.0, 1.0),
    "pause_max_s": st.floats(0.5, 20.0),
    "start_distance_max_m": st.floats(2.0, 35.0),
    "occluder_gap_m": _pair(0.0, 8.0),
    "oncoming_rate_per_s": st.floats(0.0, 1.2),
    "oncoming_speed_mps": _pair(0.0, 22.0),
})

seeds = st.integers(-3, 2 ** 31 + 3)


@FAST
@given(kw=occluded_kwargs, seed=seeds)
def test_occluded_parameters_draw_a_valid_scenario_or_are_refused_in_one_line(kw, seed):
    try:
        params = OccludedParams(**kw).check_on(MAP)
    except ScenarioError as exc:
        _one_line(exc)
        return
    try:
        scenario = make_scenario("occluded", seed=seed, occluded_params=params)
    except ScenarioError as exc:  # only the seed may be refused once the parameters are accepted
        assert _one_line(exc).startswith("seed must be an integer in [0, 2147483647]")
        assert not 0 <= seed < 2 ** 31
        return
    scenario.check_on(MAP)
    assert all(e.planned_step_on_s >= 0.0 for e in scenario.emerging)


@FAST
@given(kw=random_kwargs, seed=seeds)
def test_random_flow_parameters_draw_a_valid_scenario_or_are_refused_in_one_line(kw, seed):
    try:
        params = RandomFlowParams(**kw)
    except ScenarioError as exc:
        _one_line(exc)
        return
    try:
        scenario = make_scenario("random", seed=seed, flow_params=params)
    except ScenarioError as exc:
        assert _one_line(exc).startswith("seed must be an integer") and not 0 <= seed < 2 ** 31
        return
    scenario.check_on(MAP)


@FAST
@given(text=st.one_of(
    st.text(max_size=40),
    st.lists(st.tuples(st.sampled_from(["latency", "dropout", "noise", "lag", ""]),
                       st.one_of(st.floats(-1.0, 3.0).map(lambda v: f"{v:g}"), st.text(max_size=4))),
             max_size=4).map(lambda kv: ",".join(f"{k}={v}" for k, v in kv))))
def test_a_fault_setting_parses_or_is_refused_in_one_line(text):
    try:
        faults = PerceptionFaults.parse(text)
    except ValueError as exc:
        assert _one_line(exc).startswith("perception: ")
        return
    assert PerceptionFaults.parse(faults.spec) == faults
    assert all(math.isfinite(v) for v in asdict(faults).values())


@settings(max_examples=6, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(kw=occluded_kwargs, seed=st.integers(0, 2 ** 31 - 1),
       faults=st.tuples(st.sampled_from([0.0, 0.1, 0.3]), st.floats(0.0, 0.5), st.floats(0.0, 0.5)))
def test_a_valid_draw_runs_in_sumo_through_the_command_line_or_nothing_is_written(kw, seed, faults, tmp_path_factory):
    # Through the command line as a user runs it: status 0 and a complete run directory, or status 2 and none.
    out = tmp_path_factory.mktemp("run") / "r"
    try:
        OccludedParams(**kw).check_on(MAP)
        valid = True
    except ScenarioError:
        valid = False
    spec = f"latency={faults[0]:g},dropout={faults[1]:.3f},noise={faults[2]:.3f}"
    # The command line sets the oncoming rate only; the rest goes through the Python interface, as a batch's.
    rate = kw.get("oncoming_rate_per_s", 0.05)
    status = cli.main(["run", "--scenario", "occluded", "--seed", str(seed), "--policy", "reach", "--duration", "4",
                       "--oncoming-rate", f"{rate:g}", "--perception", spec, "--out", str(out), "--quiet"])
    if rate > 1.0:
        assert status == 2 and not out.exists()
        return
    assert status == 0 and (out / "summary.json").is_file() and (out / "log.csv").is_file()
    if valid:  # and the drawn parameters themselves run as a batch episode does
        from occ_cosim.evaluation.batch import BatchSpec, run_episode

        manifest = BatchSpec("occluded", 1, ("reach",), seed=min(seed, 2 ** 31 - 2), duration_s=3.0,
                             occluded=OccludedParams(**kw), perception=spec).manifest()
        row, _ = run_episode(manifest, 0, "reach")
        assert row["status"] == "ok", row["error"]


@pytest.mark.parametrize("flag, value, field", [
    ("--oncoming-rate", "1.5", "oncoming_rate_per_s"), ("--ped-rate", "-1", "ped_rate_per_s"),
    ("--perception", "noise=9", "noise"), ("--duration", "-3", "duration_s")])
def test_bad_command_line_input_is_one_line_and_writes_nothing(flag, value, field, tmp_path, capsys):
    out = tmp_path / "r"
    status = cli.main(["run", "--scenario", "occluded", "--policy", "reach", flag, value, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and not out.exists() and len(err) == 1 and field in err[0]
