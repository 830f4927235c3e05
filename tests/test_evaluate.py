"""scripts/evaluate.py end to end on a tiny run: both families' batches, the results files and the figures."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str, *args) -> subprocess.CompletedProcess:
    """A script of scripts/ run as a user runs it; it must succeed."""
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / name), *map(str, args), "--quiet"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return proc


def test_the_evaluation_writes_its_tables_goals_and_figures_with_the_traffic_it_was_asked_for(tmp_path):
    out = tmp_path / "ev"
    proc = _script("evaluate.py", "--episodes", 2, "--seed", 5, "--duration", 5, "--oncoming-rate", 0.1, "--out", out)
    md = (out / "results.md").read_text()
    assert proc.stdout.strip() == md.strip()
    assert "## `occluded`: 2 episodes, seeds 5 to 6, 5 s each, 0.1 oncoming cars per second" in md
    assert "| occluded | reach | failed_to_yield = 0" in md and "## Goals" in md
    for family in ("occluded", "random"):
        manifest = json.loads((out / family / "batch.json").read_text())
        assert manifest["flow"]["oncoming_rate_per_s"] == 0.1
        assert (out / family / "summary.png").stat().st_size > 10_000
    assert (out / "results.png").stat().st_size > 10_000
    results = json.loads((out / "results.json").read_text())
    assert set(results["families"]) == {"occluded", "random"} and results["goals"]


def test_the_evaluation_across_sites_writes_results_per_site_and_family_and_leaves_out_what_a_site_cannot_hold(
        tmp_path):
    out = tmp_path / "sites"
    proc = _script("evaluate.py", "--episodes", 1, "--seed", 5, "--duration", 4, "--oncoming-rate", 0,
                   "--sites", "parking,arterial", "--families", "occluded,multiple_threat", "--out", out)
    assert "parking: multiple_threat left out" in proc.stderr
    md = (out / "results.md").read_text()
    for site, family in (("parking", "occluded"), ("arterial", "occluded"), ("arterial", "multiple_threat")):
        assert f"## `{family}` on `{site}`: 1 episodes" in md
        manifest = json.loads((out / site / family / "batch.json").read_text())
        assert (manifest["site"], manifest["scenario"]) == (site, family)
    assert not (out / "parking" / "multiple_threat").exists()
    assert "| arterial/multiple_threat | reach | passed_stopped_vehicle = 0" in md
    assert set(json.loads((out / "results.json").read_text())["families"]) == {
        "parking/occluded", "arterial/occluded", "arterial/multiple_threat"}


def test_the_evaluation_runs_only_the_policies_asked_for_and_refuses_a_run_without_the_oracle(tmp_path):
    out = tmp_path / "only"
    _script("evaluate.py", "--episodes", 2, "--seed", 5, "--duration", 4, "--oncoming-rate", 0, "--families",
            "occluded", "--only", "oracle,reach:v_hidden_mps=0", "--out", out)
    manifest = json.loads((out / "occluded" / "batch.json").read_text())
    assert manifest["policies"] == ["oracle", "reach:v_hidden_mps=0"]
    goals = json.loads((out / "results.json").read_text())["goals"]
    assert {g["policy"] for g in goals} == {"oracle"}  # reach's goals are the default reach's
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), "--episodes", "1", "--seed", "5",
                           "--only", "reach", "--out", str(tmp_path / "no")], capture_output=True, text=True)
    assert proc.returncode == 2 and "--only must name the oracle" in proc.stderr
    assert not (tmp_path / "no").exists()


def test_the_robustness_study_writes_a_table_and_a_heat_map_per_policy_against_the_fault_free_oracle(tmp_path):
    out = tmp_path / "rob"
    _script("robustness.py", "--episodes", 1, "--seed", 5, "--duration", 4, "--policies", "reach", "--out", out)
    md = (out / "robustness.md").read_text()
    settings = ["none", "latency=0.1", "latency=0.3", "dropout=0.1", "dropout=0.3", "noise=0.1", "noise=0.3",
                "latency=0.1,dropout=0.1,noise=0.1"]
    assert [line.split(" | ")[0].lstrip("| ") for line in md.splitlines() if line.startswith("| ") and
            " reach " in line] == settings
    for s in settings:  # the oracle runs once, fault-free; every setting's batch records its faults
        manifest = json.loads((out / s / "batch.json").read_text())
        assert manifest.get("perception", "none") == s
        assert ("oracle" in manifest["policies"]) == (s == "none")
    assert (out / "robustness.png").stat().st_size > 10_000 and (out / "robustness.csv").is_file()
