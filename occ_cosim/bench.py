"""``occ-cosim bench``: speed measurements written as a JSON report (goals are checked here, never in tests)."""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np


def _stats_ms(samples_s) -> dict:
    a = np.asarray(samples_s) * 1e3
    return {"median": round(float(np.median(a)), 4), "p99": round(float(np.percentile(a, 99)), 4),
            "n": int(a.size)}


def bench_qmdp() -> dict:
    from policies.belief import DiscreteBeliefFilter
    from policies.pomdp import CrosswalkPomdp
    from policies.qmdp import solve_qmdp

    solve_s, vi_s = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        model = CrosswalkPomdp()
        sol = solve_qmdp(model.T, model.R, model.params.gamma, model.terminal)
        solve_s.append(time.perf_counter() - t0)
        vi_s.append(sol.solve_s)
    filt = DiscreteBeliefFilter(model.T, model.O)
    rng = np.random.default_rng(0)
    b = filt.initial()
    upd, act = [], []
    for k in range(2000):
        a, o = int(rng.integers(model.n_actions)), int(rng.integers(model.n_obs))
        t0 = time.perf_counter()
        b = filt.update(b, a, o)
        t1 = time.perf_counter()
        int(np.argmax(sol.alpha @ b))
        t2 = time.perf_counter()
        upd.append(t1 - t0)
        act.append(t2 - t1)
    return {
        "qmdp_solve_s": round(float(np.median(solve_s)), 4),
        "qmdp_value_iteration_s": round(float(np.median(vi_s)), 4),
        "qmdp_iterations": sol.iterations,
        "belief_update_ms": _stats_ms(upd),
        "policy_action_ms": _stats_ms(act),
        "goals": {"qmdp_solve_s": "< 0.5", "belief_update_ms.median": "< 0.2", "policy_action_ms.median": "< 0.05"},
    }


SECTIONS = {"qmdp": bench_qmdp}


def run(out: Path, only: list[str] | None = None) -> dict:
    names = only or list(SECTIONS)
    report = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                          "processor": platform.processor() or platform.machine()}}
    for name in names:
        t0 = time.perf_counter()
        report[name] = SECTIONS[name]()
        report[name]["section_wall_s"] = round(time.perf_counter() - t0, 3)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(out)
    return report
