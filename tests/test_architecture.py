"""The house's rules, checked by the tools that hold them: import-linter on the project's own contracts
(pyproject.toml, [tool.importlinter]: each layer imports only the layers below it, and only the SUMO bridge and the
replay import libsumo and traci), which hold on the code as it is and break when an upward import or a SUMO import is
added to a copy of it; and ruff's pyflakes rules (no unused or undefined names)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINT = [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
        "sys.exit(lint_imports_command())"]


def lint(cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(LINT + ["--no-cache"], cwd=cwd, capture_output=True, text=True,
                          env={"PYTHONPATH": str(cwd), "PATH": "/usr/bin:/bin"})


def test_the_import_contracts_hold():
    pytest.importorskip("importlinter")
    proc = lint(ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "2 kept, 0 broken" in proc.stdout and " BROKEN" not in proc.stdout


@pytest.mark.parametrize("module, line, broken", [
    ("occ_cosim/core/params.py", "from occ_cosim.sim import episode", "layers"),        # the base reaching up
    ("occ_cosim/world/roadmap.py", "import policies.reach", "layers"),                  # the world reaching up
    ("policies/pomdp.py", "from occ_cosim.evaluation import batch", "layers"),          # a policy reaching up
    ("occ_cosim/vehicle/speed.py", "from occ_cosim.perception import occupancy", "layers"),  # siblings apart
    ("policies/reach.py", "import libsumo", "only the SUMO bridge"),                    # a policy talking to SUMO
    ("occ_cosim/world/families.py", "import traci", "only the SUMO bridge"),            # the world's other modules
])
def test_an_upward_or_sumo_import_breaks_a_contract(tmp_path, module, line, broken):
    pytest.importorskip("importlinter")
    for part in ("occ_cosim", "policies", "sumo_net"):
        shutil.copytree(ROOT / part, tmp_path / part, ignore=shutil.ignore_patterns("__pycache__", "*.npz"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / module
    target.write_text(target.read_text() + f"\n{line}  # added by the test\n")
    proc = lint(tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "1 broken" in proc.stdout
    assert any(ln.startswith(broken) and " BROKEN" in ln for ln in proc.stdout.splitlines()), proc.stdout


def test_ruff_finds_no_unused_or_undefined_names():
    pytest.importorskip("ruff")
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "occ_cosim", "policies", "scripts", "tests"],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
