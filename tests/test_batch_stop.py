"""A stopped batch stops everything it started (docs/metrics.md, "Stopping a batch"): real batches in subprocesses,
stopped by SIGTERM, SIGKILL or a Ctrl-C to their process group once their first rows are written; no process of
theirs is left, the stop is one line and 143 or 130, and --resume ends with the uninterrupted batch's bytes."""

import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from occ_cosim.evaluation.batch import read_rows

ROOT = Path(__file__).resolve().parent.parent
BATCH = ["batch", "--scenario", "random", "--episodes", "12", "--policies", "oracle,reach", "--seed", "3",
         "--duration", "5", "--workers", "2", "--quiet"]
WAIT_S = 120.0  # the longest wait for a first row or the batch's exit; never a bound on speed
GONE_S = 10.0  # "a few seconds later": how long its processes may take to end once it has
LINE = re.compile(r"interrupted \((SIGINT|SIGTERM)\): (\d+) of (\d+) rows in (\S+); continue with --resume")


def cli(*args):
    return [sys.executable, "-m", "occ_cosim.cli", *map(str, args)]


def session_processes(sid: int) -> list[str]:
    """The live processes of session ``sid`` (the batch was started as its leader): '<pid> <command>' each. Zombies
    are ended processes waiting for init to reap them and do not count."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # ended meanwhile
            continue
        state, _ppid, _pgrp, session = stat.rsplit(")", 1)[1].split()[:4]
        if int(session) == sid and state != "Z":
            found.append(f"{d.name} {cmd[:100]}")
    return found


def wait_until(condition, what: str, wait_s: float = WAIT_S):
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.1)
    pytest.fail(f"waited {wait_s:g} s for {what}")


def stop_midway(cmd: list[str], rows_path: Path, signum: int, to_group: bool = False):
    """Starts ``cmd`` in a session of its own, sends ``signum`` (to the process, or to its process group as a Ctrl-C
    in a terminal does) once ``rows_path`` holds a row, and returns the exit status, standard error and the rows
    written. Fails if any process of the session is alive ``GONE_S`` after the command's exit."""
    err = tempfile.TemporaryFile("w+")  # a file, not a pipe: orphans holding a pipe would block the read
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
    try:
        wait_until(lambda: rows_path.exists() and read_rows(rows_path), f"a first row in {rows_path}")
        assert len(session_processes(proc.pid)) >= 4  # the batch, the forkserver and its two workers at least
        (os.killpg if to_group else os.kill)(proc.pid, signum)
        proc.wait(timeout=WAIT_S)
        wait_until(lambda: not session_processes(proc.pid), "the batch's processes to end", GONE_S)
    finally:
        if session_processes(proc.pid):  # a failed test leaves nothing running either
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err.seek(0)
    return proc.returncode, err.read(), read_rows(rows_path)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "batch"
    proc = subprocess.run(cli(*BATCH, "--out", out), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return (out / "episodes.csv").read_bytes()


@pytest.mark.parametrize("signum, to_group, status", [(signal.SIGTERM, False, 143), (signal.SIGKILL, False, -9),
                                                      (signal.SIGINT, True, 130)],
                         ids=["sigterm", "sigkill", "ctrl-c"])
def test_a_stopped_batch_leaves_no_process_and_resumes_to_the_same_bytes(uninterrupted, tmp_path, signum, to_group,
                                                                         status):
    out = tmp_path / "batch"
    code, stderr, rows = stop_midway(cli(*BATCH, "--out", out), out / "episodes.csv", signum, to_group)
    assert code == status, stderr
    assert 1 <= len(rows) < 24
    if signum != signal.SIGKILL:  # SIGKILL leaves nothing to say; the others say exactly what is on disk
        assert "Traceback" not in stderr and "Solver interrupted" not in stderr
        assert len(stderr.splitlines()) == 1, stderr
        m = LINE.fullmatch(stderr.strip().removeprefix("occ-cosim batch: "))
        assert m, stderr
        assert (m[1], int(m[2]), int(m[3]), m[4]) == (signum.name, len(rows), 24, str(out / "episodes.csv"))
    resumed = subprocess.run(cli(*BATCH, "--out", out, "--resume"), capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "episodes.csv").read_bytes() == uninterrupted


def test_a_stopped_learn_leaves_no_process(tmp_path):
    out = tmp_path / "model.npz"
    code, stderr, rows = stop_midway(cli("learn", "--episodes", 8, "--duration", 5, "--workers", 2, "--quiet",
                                         "--out", out), tmp_path / "model.npz.samples" / "samples.csv",
                                     signal.SIGTERM)
    assert code == 143 and stderr.startswith("occ-cosim learn: interrupted (SIGTERM): ") and "Traceback" not in stderr
    m = LINE.search(stderr)
    assert m and (int(m[2]), int(m[3])) == (len(rows), 8) and not out.exists()


def test_a_ctrl_c_to_the_evaluation_stops_it_with_one_line(tmp_path):
    out = tmp_path / "evaluation"
    cmd = [sys.executable, str(ROOT / "scripts" / "evaluate.py"), "--episodes", 4, "--seed", 5, "--families",
           "random", "--duration", 5, "--workers", 2, "--quiet", "--out", out]
    code, stderr, rows = stop_midway(list(map(str, cmd)), out / "random" / "episodes.csv", signal.SIGINT,
                                     to_group=True)
    assert code == 130 and "Traceback" not in stderr and "Solver interrupted" not in stderr
    last = stderr.splitlines()[-1]  # after the family's heading
    assert last.startswith("evaluate.py: random: interrupted (SIGINT): "), stderr
    assert LINE.search(last)[2] == str(len(rows)) and not (out / "results.md").exists()
