"""A user's own policy, in a module outside the project, named on the command line as ``package.module:Class`` (with
settings), runs in a single run, in a batch's worker processes and in Ray tasks; an installed package's entry point
names one too. Real libsumo, OSQP and Ray; the module is written by the test into a directory of its own."""

import csv
import functools
import json
import os
import subprocess
import sys
import textwrap

import pytest

from policies import registry

MODULE = textwrap.dedent('''
    """A user's policy: a fixed fraction of the desired speed."""
    from policies.base import SpeedPolicy


    class Fraction(SpeedPolicy):
        name = "fraction"
        settings = {"fraction": float}

        def __init__(self, fraction: float = 0.5) -> None:
            if not 0.0 <= fraction <= 1.0:
                raise ValueError(f"fraction must be in [0, 1] (got {fraction!r})")
            self.fraction = fraction

        def scale(self, obs) -> float:
            return self.fraction
''')
SPEC = "user_pkg.fraction:Fraction:fraction=0.4"


@pytest.fixture()
def user_env(tmp_path):
    pkg = tmp_path / "src" / "user_pkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "fraction.py").write_text(MODULE)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(tmp_path / "src"),
                                                                     os.environ.get("PYTHONPATH")])))
    return env


def cli(*args, env, cwd):
    return subprocess.run([sys.executable, "-m", "occ_cosim.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd)


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_a_policy_in_a_users_module_runs_in_a_run_and_in_batch_workers_and_ray_tasks(user_env, tmp_path):
    run = cli("run", "--scenario", "empty", "--policy", SPEC, "--duration", 4, "--out", tmp_path / "run",
              env=user_env, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["policy"] == SPEC
    with open(tmp_path / "run" / "log.csv") as fh:
        scales = {row["scale"] for row in csv.DictReader(fh)}
    assert scales == {"0.4"}  # the user's class ran, with the setting from the command line

    batch = ["batch", "--scenario", "random", "--episodes", 3, "--policies", f"oracle,{SPEC}", "--seed", 5,
             "--duration", 4, "--quiet"]
    local = cli(*batch, "--workers", 2, "--out", tmp_path / "local", env=user_env, cwd=tmp_path)
    assert local.returncode == 0, local.stderr
    rows = _rows(tmp_path / "local" / "episodes.csv")
    assert sorted(r["policy"] for r in rows) == sorted(["oracle", SPEC] * 3)
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    ours = [r for r in rows if r["policy"] == SPEC]
    oracle = {r["episode"]: r for r in rows if r["policy"] == "oracle"}
    # 40 % of the desired speed: it covers less road than the oracle in the same 4 s
    assert all(float(r["final_s_m"]) < float(oracle[r["episode"]]["final_s_m"]) for r in ours)

    pytest.importorskip("ray")
    on_ray = cli(*batch, "--workers", 2, "--executor", "ray", "--out", tmp_path / "ray", env=user_env, cwd=tmp_path)
    assert on_ray.returncode == 0, on_ray.stderr
    assert (tmp_path / "ray" / "episodes.csv").read_bytes() == (tmp_path / "local" / "episodes.csv").read_bytes()


def test_a_policy_that_cannot_be_resolved_is_one_line_naming_it(user_env, tmp_path):
    for spec, says in [("user_pkg.missing:Fraction", "cannot import module 'user_pkg.missing'"),
                       ("policies.base:SpeedPolicy", "is not a policy"),
                       ("user_pkg.fraction:Nope", "has no 'Nope'"),
                       ("user_pkg.fraction:Fraction:fraction=2", "fraction must be in [0, 1]"),
                       ("user_pkg.fraction:Fraction:speed=2", "unknown setting 'speed' (allowed: count, fraction)")]:
        proc = cli("batch", "--scenario", "random", "--episodes", 1, "--policies", spec, "--out", tmp_path / "x",
                   env=user_env, cwd=tmp_path)
        assert proc.returncode == 2 and says in proc.stderr, (spec, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "x").exists()


def test_an_installed_packages_entry_point_names_a_policy(user_env, tmp_path, monkeypatch):
    """An entry point in the group occ_cosim.policies, as an installed package declares it in its metadata."""
    dist = tmp_path / "src" / "user_pkg-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: user-pkg\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[occ_cosim.policies]\nfraction = user_pkg.fraction:Fraction\n")
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    # Entry points are read once per process; this process has just "installed" the package: a fresh reading, for
    # this test only (monkeypatch puts the process's own back).
    monkeypatch.setattr(registry, "_entry_points", functools.lru_cache(maxsize=1)(registry._entry_points.__wrapped__))
    assert "fraction" in registry.policy_names()
    name, settings, _ = registry.parse_policy_spec("fraction:fraction=0.25")
    policy = registry.make_policy(name, **settings)
    assert type(policy).__name__ == "Fraction" and policy.fraction == 0.25
    run = cli("run", "--scenario", "empty", "--policy", "fraction:fraction=0.25", "--duration", 1,
              "--out", tmp_path / "ep", env=user_env, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert json.loads((tmp_path / "ep" / "summary.json").read_text())["policy"] == "fraction:fraction=0.25"
