"""Errors end in one line: a corrupt QMDP cache is re-solved with a warning, a grid pose off the road is bad input
(status 2), a stale Ray address file does not stop a local Ray batch, and a failure inside a run is status 1, not
the bad-input status 2. Real libsumo, OSQP and Ray throughout; no mocks."""

import logging
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from occ_cosim import cli as cli_module
from occ_cosim.evaluation.batch import read_rows
from occ_cosim.world.site import default_map
from policies.pomdp import CrosswalkPomdp, CrosswalkPomdpParams
from policies.qmdp import CorruptExportError, load_alpha, solve_qmdp
from policies.registry import REGISTERED
from policies.base import PolicyInput, SpeedPolicy
from policies.study_qmdp import QmdpPolicy, default_qmdp_path


def cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "occ_cosim.cli", *map(str, args)], capture_output=True, text=True,
                          env=env)


def lines(text: str) -> list[str]:
    return text.strip().splitlines()


# -- 1. a corrupt cached qmdp.npz is re-solved --------------------------------------------------------------------
def _corrupt(path: Path, how: str) -> None:
    data = path.read_bytes()
    if how == "garbage":
        path.write_bytes(b"not a numpy archive at all\n" * 40)
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "damaged":  # intact zip directory, overwritten member data: a CRC error when the alphas are read
        path.write_bytes(data[:2000] + b"\x00" * 4000 + data[6000:])
    else:
        raise AssertionError(how)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty QMDP cache of our own ($OCC_COSIM_CACHE) and the path of the default model's file in it."""
    monkeypatch.setenv("OCC_COSIM_CACHE", str(tmp_path / "cache"))
    return default_qmdp_path(CrosswalkPomdpParams())


@pytest.mark.parametrize("how", ["garbage", "empty", "truncated", "damaged"])
def test_a_corrupt_cached_model_is_re_solved_with_one_warning(cache, how, caplog):
    QmdpPolicy()  # solves into the empty cache
    digest = CrosswalkPomdpParams().digest()
    assert load_alpha(cache, digest) is not None
    _corrupt(cache, how)
    with pytest.raises(CorruptExportError):
        load_alpha(cache, digest)
    with caplog.at_level(logging.WARNING):
        policy = QmdpPolicy()
    warnings = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1
    message = warnings[0].getMessage()
    assert "\n" not in message and str(cache) in message and "re-solving" in message
    # The policy works and the file is valid again, with the solved model's alphas.
    assert policy.scale(PolicyInput(0.0, 0.0, 500, False)) in np.round(np.linspace(0, 1, 11), 10)
    model = CrosswalkPomdp()
    expected = solve_qmdp(model.T, model.R, model.params.gamma, model.terminal).alpha
    assert np.allclose(load_alpha(cache, digest), expected)
    assert sorted(p.name for p in cache.parent.iterdir()) == [cache.name]  # no temporary file left


def test_a_run_with_a_truncated_cache_prints_one_warning_line_and_repairs_it(tmp_path):
    env = {**os.environ, "OCC_COSIM_CACHE": str(tmp_path / "cache")}
    path = tmp_path / "cache" / default_qmdp_path(CrosswalkPomdpParams()).name
    run = ("run", "--scenario", "hidden", "--policy", "qmdp", "--duration", 1)
    proc = cli(*run, "--out", tmp_path / "r1", env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # a missing cache is solved silently
    _corrupt(path, "truncated")
    proc = cli(*run, "--out", tmp_path / "r2", env=env)
    assert proc.returncode == 0, proc.stderr
    assert len(lines(proc.stderr)) == 1 and "re-solving" in proc.stderr and str(path) in proc.stderr
    assert "Traceback" not in proc.stderr and (tmp_path / "r2" / "summary.json").exists()
    assert load_alpha(path, CrosswalkPomdpParams().digest()) is not None
    proc = cli(*run, "--out", tmp_path / "r3", env=env)
    assert proc.returncode == 0 and proc.stderr == ""  # repaired: read back without a warning


# -- 2. the grid's pose must be on the road ------------------------------------------------------------------------
ROAD = default_map().road


@pytest.mark.parametrize("s, l, field", [
    (500.0, 0.0, "--s"), (ROAD.s_min - 0.01, 0.0, "--s"), (ROAD.s_max + 0.01, 0.0, "--s"),
    (0.0, ROAD.l_max + 0.01, "--l"), (0.0, ROAD.l_min - 0.01, "--l"), (0.0, math.nan, "--l"),
])
def test_a_grid_pose_off_the_road_is_bad_input(tmp_path, s, l, field):
    npy, png = tmp_path / "g.npy", tmp_path / "g.png"
    proc = cli("grid", "--scenario", "hidden", "--s", s, "--l", l, "--npy", npy, "--png", png)
    assert proc.returncode == 2
    assert len(lines(proc.stderr)) == 1 and proc.stdout == ""
    lo, hi = (ROAD.s_min, ROAD.s_max) if field == "--s" else (ROAD.l_min, ROAD.l_max)
    assert f"{field} must be in [{lo:g}, {hi:g}] m" in proc.stderr  # names the field and its allowed range
    assert not list(tmp_path.iterdir())


# -- 3. a stale Ray address file ---------------------------------------------------------------------------------
def _ray_address_file() -> Path:
    try:  # where this Ray looks for the address `ray start` leaves behind
        from ray._common.utils import get_ray_address_file

        return Path(get_ray_address_file(None))
    except ImportError:
        return Path("/tmp/ray/ray_current_cluster")


@pytest.fixture
def stale_ray_address_file():
    """The address file of a `ray start` cluster that has died (loopback, port 1: nothing listens); the file as it
    was is put back afterwards."""
    path = _ray_address_file()
    saved = path.read_bytes() if path.exists() else None
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("127.0.0.1:1")
    try:
        yield path
    finally:
        if saved is None:
            path.unlink(missing_ok=True)
        else:
            path.write_bytes(saved)


def test_a_ray_batch_starts_its_own_ray_despite_a_stale_address_file(tmp_path, stale_ray_address_file):
    pytest.importorskip("ray")
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    out = tmp_path / "b"
    proc = cli("batch", "--scenario", "random", "--episodes", 2, "--policies", "oracle", "--duration", 1,
               "--workers", 1, "--executor", "ray", "--quiet", "--out", out, env=env)
    assert proc.returncode == 0, proc.stderr
    rows = read_rows(out / "episodes.csv")
    assert [(r["episode"], r["status"]) for r in rows] == [("0", "ok"), ("1", "ok")]


# -- 4. bad input is status 2, a failure while running status 1 -----------------------------------------------------
class InfiniteScalePolicy(SpeedPolicy):
    """A faulty policy (a scale outside [0, 1]); the loop passes it on and the real vehicle model refuses the
    non-finite acceleration it leads to with a VehicleError, a ValueError raised in the middle of the run."""

    name = "infinite"

    def scale(self, obs: PolicyInput) -> float:
        return math.inf


def test_a_failure_inside_a_run_is_status_1_with_one_line(tmp_path, monkeypatch, capsys):
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.world.scenario import make_scenario

    monkeypatch.setitem(REGISTERED, "infinite", InfiniteScalePolicy)  # the registry is how a new policy is added
    with pytest.raises(ValueError):  # what used to be reported as bad input
        simulate(make_scenario("hidden"), "infinite", LoopConfig(duration_s=1.0))
    out = tmp_path / "run"
    status = cli_module.main(["run", "--scenario", "hidden", "--policy", "infinite", "--duration", "1",
                              "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 1
    assert len(lines(err)) == 1 and err.startswith("occ-cosim run: failed: ")
    assert not list(tmp_path.iterdir())  # no run directory, no staging directory


@pytest.mark.parametrize("argv, message", [
    (["--duration", "0"], "duration_s must be in"),
    (["--policy", "baseline:count=everywhere"], "--policy: LoopConfig.count must be one of"),
    (["--mpc-period", "0.015"], "mpc_period_s must be a positive whole multiple"),
    # The loop's decision period and the POMDP's are one setting: another one is refused, not run.
    (["--policy", "qmdp", "--decision-period", "0.3"], "must equal the qmdp policy's decision_period_s = 0.5 s"),
    (["--policy", "reach", "--decision-period", "0.5"], "must equal the reach policy's decision_period_s = 0.1 s"),
])
def test_bad_run_input_is_still_status_2_and_writes_nothing(tmp_path, capsys, argv, message):
    base = {"--scenario": "hidden", "--policy": "oracle", "--out": str(tmp_path / "run")}
    for flag, value in zip(argv[::2], argv[1::2]):
        base[flag] = value
    status = cli_module.main(["run", *[x for kv in base.items() for x in kv]])
    err = capsys.readouterr().err
    assert status == 2 and len(lines(err)) == 1 and message in err
    assert not list(tmp_path.iterdir())


# -- the program's garbage collector ------------------------------------------------------------------------------
@pytest.mark.parametrize("command, collecting", [("run", False), ("site", False), ("batch", True), ("learn", True)])
def test_program_runs_short_commands_without_the_collector(command, collecting):
    # The program (``entry``) freezes what the imports made, turns the collector off for a command that runs one
    # episode or less, frees what the command left in cycles before it exits (their finalizers run) and exits with
    # main's status; main itself, called from Python, leaves the collector alone.
    probe = ("import gc, sys\n"
             "from occ_cosim import cli\n"
             "class Cycle:\n"
             "    def __del__(self): print('finalized')\n"
             "def probe():\n"
             "    print(gc.isenabled(), gc.get_freeze_count() > 0)\n"
             "    c = Cycle(); c.me = c\n"
             "    return 3\n"
             "cli.main = probe\n"
             f"sys.argv = ['occ-cosim', {command!r}]\n"
             "cli.entry()\n")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    assert proc.stdout.split() == [str(collecting), "True", "finalized"]
    in_python = subprocess.run([sys.executable, "-c", "import gc; from occ_cosim import cli; "
                                "cli.main(['site', 'fremont', '--describe']); print(gc.isenabled(), gc.get_freeze_count())"],
                               capture_output=True, text=True)
    assert in_python.stdout.split()[-2:] == ["True", "0"], in_python.stderr


# -- an output under a file ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("args", [
    ("run", "--scenario", "hidden", "--policy", "reach", "--out", "{bad}"),
    ("batch", "--scenario", "hidden", "--episodes", "1", "--policies", "reach", "--out", "{bad}"),
    ("learn", "--episodes", "1", "--out", "{bad}.npz"),
    ("report", "{batch}", "--out", "{bad}"),
    ("bench", "--only", "qmdp", "--out", "{bad}.json"),
    ("scripts/evaluate.py", "--episodes", "1", "--seed", "1", "--families", "dart_out", "--out", "{bad}"),
    ("scripts/robustness.py", "--episodes", "1", "--seed", "1", "--out", "{bad}"),
    ("scripts/reproduce_study.py", "--out", "{bad}"),
    ("scripts/ncap_matrix.py", "--out", "{bad}"),
    ("scripts/pomdp_figures.py", "--out", "{bad}"),
    ("solve", "--out", "{bad}"),
    ("grid", "--scenario", "hidden", "--s", "0", "--l", "0", "--png", "{bad}.png"),
])
def test_an_output_under_a_file_is_a_one_line_error_before_anything_runs(tmp_path, args):
    (tmp_path / "a_file").write_text("not a folder\n")
    batch = tmp_path / "batch"
    batch.mkdir()
    argv = [a.format(bad=tmp_path / "a_file" / "out", batch=batch) for a in args]
    cmd = [sys.executable, str(Path(__file__).resolve().parent.parent / argv[0])] if argv[0].endswith(".py") else \
        [sys.executable, "-m", "occ_cosim.cli", argv[0]]
    proc = subprocess.run(cmd + argv[1:], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    said = lines(proc.stderr)
    if argv[0].endswith(".py") and said[0].startswith("usage:"):  # argparse's error: its usage, then the line
        said = said[-1:]
    assert len(said) == 1 and f"{tmp_path / 'a_file'} is a file, not a folder" in said[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "batch"] and not list(batch.iterdir())


@pytest.mark.parametrize("command", ["batch", "report", "learn"])
def test_a_folder_output_that_is_a_file_or_a_dangling_link_is_a_one_line_error(tmp_path, command):
    batch = tmp_path / "batch"
    batch.mkdir()
    for name, make in (("a_file", lambda p: p.write_text("x\n")), ("a_link", lambda p: p.symlink_to(tmp_path / "gone"))):
        out = tmp_path / name
        make(out if command != "learn" else tmp_path / f"{name}.npz.samples")
        argv = {"batch": ["--scenario", "hidden", "--episodes", "1", "--policies", "reach", "--out", out],
                "report": [batch, "--out", out], "learn": ["--episodes", "1", "--out", f"{out}.npz"]}[command]
        proc = cli(command, *argv)
        assert proc.returncode == 2, proc.stderr
        assert len(lines(proc.stderr)) == 1 and "exists and is not a folder" in proc.stderr
