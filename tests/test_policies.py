"""Policies: the crosswalk POMDP, QMDP, the belief filter and the speed policies (no SUMO)."""

import subprocess
import sys
import zipfile

import numpy as np
import pytest
import scipy.sparse as sp

from policies.belief import DiscreteBeliefFilter
from policies.pomdp import CrosswalkPomdp, CrosswalkPomdpParams
from policies.qmdp import NotConvergedError, load_alpha, save_npz, solve_qmdp
from policies.baseline import BaselinePolicy
from policies.oracle import OraclePolicy
from policies.base import PolicyInput
from policies.study_qmdp import QmdpPolicy, load_or_solve
from policies.registry import make_policy


@pytest.fixture(scope="module")
def model():
    return CrosswalkPomdp()


@pytest.fixture(scope="module")
def solution(model):
    return solve_qmdp(model.T, model.R, model.params.gamma, model.terminal, tol=1e-6)


def tiger(gamma=0.95):
    """Tiger POMDP: states (tiger-left, tiger-right); actions listen, open-left, open-right."""
    listen = np.eye(2)
    reset = np.full((2, 2), 0.5)
    T = sp.csr_matrix(np.vstack([listen, reset, reset]))
    R = np.array([[-1.0, -100.0, 10.0], [-1.0, 10.0, -100.0]])
    return T, R, gamma


def test_qmdp_reproduces_the_known_tiger_values():
    T, R, gamma = tiger()
    sol = solve_qmdp(T, R, gamma, tol=1e-9)
    escape = 10.0 / (1.0 - gamma)
    assert sol.value_of(np.array([1.0, 0.0])) == pytest.approx(escape, abs=1e-3)
    assert sol.value_of(np.array([0.0, 1.0])) == pytest.approx(escape, abs=1e-3)
    assert sol.value_of(np.array([0.5, 0.5])) == pytest.approx(-1.0 + gamma * escape, abs=1e-3)
    assert sol.action(np.array([0.5, 0.5])) == 0  # listen
    assert sol.action(np.array([1.0, 0.0])) == 2  # tiger left: open right
    assert sol.alpha.shape == (3, 2)


def test_the_solver_fails_loudly_instead_of_returning_an_unconverged_policy():
    T, R, gamma = tiger(0.99)
    with pytest.raises(NotConvergedError, match="did not reach the Bellman residual"):
        solve_qmdp(T, R, gamma, tol=1e-9, max_iterations=10)


def test_the_crosswalk_model_has_the_spec_sizes_and_stochastic_rows(model):
    assert (model.n_states, model.n_actions, model.n_obs) == (2662, 11, 20)
    assert model.T.shape == (11 * 2662, 2662)
    assert np.allclose(np.asarray(model.T.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert np.allclose(model.O.sum(axis=1), 1.0, atol=1e-12)
    assert (model.T.data >= 0).all() and (model.O >= 0).all()
    assert model.T.nnz < 11 * 2662 * 8 + 1  # sparse: at most 2 x 2 x 2 neighbours per row


def test_transitions_never_reverse_and_follow_the_speed_control(model):
    T = model.T.tocoo()
    a, s = np.divmod(T.row, model.n_states)
    d_from, d_to = model.states[s, 1], model.states[T.col, 1]
    assert (d_to >= d_from - 1e-12).all()
    # Expected next speed equals the first-order response of P control, up to the grid interpolation (exact).
    p = model.params
    v = model.states[:, 0]
    for act in (0, 5, 10):
        block = model.T[act * model.n_states:(act + 1) * model.n_states]
        v_t = model.actions[act] * p.v_max_mps
        expected = v_t + (v - v_t) * np.exp(-p.speed_gain_per_s * p.decision_period_s)
        live = ~model.terminal
        assert np.allclose((block @ v)[live], expected[live], atol=1e-9)


def test_the_observation_model_is_the_studys(model):
    no_cross = model.O[model.states[:, 2] == 0]
    cross = model.O[model.states[:, 2] == 1]
    assert np.allclose(no_cross, 1 / 20)
    assert np.allclose(cross[:, 10:] / cross[:, :10], 1.3)


def test_exported_alphas_satisfy_the_bellman_equation_to_the_stated_residual(model, solution, tmp_path):
    path = tmp_path / "qmdp.npz"
    save_npz(path, model, solution, tol=1e-6)
    with zipfile.ZipFile(path) as zf:  # no pickled objects: every member is a plain array
        assert all(name.endswith(".npy") for name in zf.namelist())
    with np.load(path, allow_pickle=False) as z:
        T = sp.csr_matrix((z["T_data"], z["T_indices"], z["T_indptr"]), shape=tuple(z["T_shape"]))
        alpha, R, gamma = z["alpha"], z["R"], float(z["gamma"])
        assert alpha.shape == (11, 2662) and R.shape == (2662, 11) and z["O"].shape == (2662, 20)
        assert z["states"].shape == (2662, 3) and np.allclose(z["actions"], np.linspace(0, 1, 11))
        V = alpha.max(axis=0)
        backup = R.T + gamma * (T @ V).reshape(11, 2662)
        backup[:, z["terminal"]] = 0.0
        # alphas are one backup of V_k with |V_k - V_k-1| < tol: |alpha - backup(max alpha)| <= gamma * tol
        assert np.max(np.abs(alpha - backup)) <= gamma * float(z["tol"])


def test_a_stale_or_missing_export_is_re_solved(tmp_path):
    path = tmp_path / "qmdp.npz"
    params = CrosswalkPomdpParams()
    load_or_solve(params, path)
    assert load_alpha(path, params.digest()) is not None
    other = CrosswalkPomdpParams(p_cross=0.05)
    assert load_alpha(path, other.digest()) is None  # stale for other parameters
    model, alpha = load_or_solve(other, path)
    assert load_alpha(path, other.digest()) is not None
    expected = solve_qmdp(model.T, model.R, model.params.gamma, model.terminal).alpha
    assert np.allclose(alpha, expected)


def brute_force_update(T, O, b, a, o):
    n = O.shape[0]
    Ta = T[a * n:(a + 1) * n].toarray()
    bp = np.array([O[sp_, o] * sum(Ta[s, sp_] * b[s] for s in range(n)) for sp_ in range(n)])
    return bp / bp.sum()


def test_the_belief_update_equals_a_dense_brute_force_algorithm_1():
    # A reduced crosswalk model keeps the brute force affordable while exercising the same code.
    small = CrosswalkPomdp(CrosswalkPomdpParams(v_max_mps=3.0, d_max_m=4.0, d_step_m=0.5))
    filt = DiscreteBeliefFilter(small.T, small.O)
    rng = np.random.default_rng(0)
    for _ in range(10):
        b = rng.random(small.n_states)
        b /= b.sum()
        a, o = int(rng.integers(small.n_actions)), int(rng.integers(small.n_obs))
        assert np.allclose(filt.update(b, a, o), brute_force_update(small.T, small.O, b, a, o), atol=1e-12)


def test_the_belief_update_on_the_full_model_equals_the_dense_formula(model):
    """One update of the full model, worked by hand from policies/pomdp.py's documented equations (not from T).

    Defaults: dt = 0.5 s, k = 1 /s, v_des = 10 m/s, speed grid step 1 m/s, distance grid step 0.5 m (n_d = 121),
    p_cross = 0.005, p_cross_end = 0; state index s = (iv * 121 + id) * 2 + c.
    Action a = 3: scale 0.3, v_t = 3 m/s. exp(-k dt) = exp(-0.5) = 0.6065306597126334, 1 - it = 0.3934693402873666.
    Belief: 0.7 on A = (v 5, d 10, c 0), 0.3 on B = (v 0, d 10, c 1).
    A: v' = 3 + 2 x 0.60653066 = 4.2130613194   -> v 4 with 0.7869386806, v 5 with 0.2130613194
       d' = 10 + 3 x 0.5 + 2 x 0.39346934 / 1 = 12.2869386806, 24.5738773611 steps
                                               -> d 12.0 (id 24) with 0.4261226389, d 12.5 (id 25) with 0.5738773611
       c: stays 0 with 0.995, starts crossing with 0.005.
    B: v' = 3 - 3 x 0.60653066 = 1.1804080209   -> v 1 with 0.8195919791, v 2 with 0.1804080209
       d' = 10 + 1.5 - 3 x 0.39346934 = 10.3195919791, 20.6391839583 steps
                                               -> d 10.0 (id 20) with 0.3608160417, d 10.5 (id 21) with 0.6391839583
       c: stays 1.
    Observation likelihoods (the study's): 1/20 for every o when c' = 0; for c' = 1, 1.3/23 for a "detected" o
    (o >= 10), 1/23 for the others. The posterior's P(C = 1) is then
    (0.7 x 0.005 + 0.3) x L1 / ((0.7 x 0.005 + 0.3) x L1 + 0.7 x 0.995 / 20): 0.3300223751 for o = 13 (bin 3,
    detected), 0.2747911904 for o = 3 (bin 3, not detected).
    """
    filt = DiscreteBeliefFilter(model.T, model.O)
    n_d = 121

    def index(iv, id_, c):
        return (iv * n_d + id_) * 2 + c

    b = np.zeros(model.n_states)
    b[index(5, 20, 0)] = 0.7  # d = 10 m is id 20
    b[index(0, 20, 1)] = 0.3
    a_v = ((4, 0.7869386805746660), (5, 0.2130613194253340))
    a_d = ((24, 0.4261226388505330), (25, 0.5738773611494670))
    b_v = ((1, 0.8195919791379003), (2, 0.1804080208620997))
    b_d = ((20, 0.3608160417242000), (21, 0.6391839582758000))
    for o, l_cross, p_cross_expected in ((13, 1.3 / 23, 0.3300223751071705), (3, 1.0 / 23, 0.2747911903845718)):
        expected = np.zeros(model.n_states)
        for iv, wv in a_v:
            for id_, wd in a_d:
                expected[index(iv, id_, 0)] += 0.7 * wv * wd * 0.995 * (1.0 / 20)
                expected[index(iv, id_, 1)] += 0.7 * wv * wd * 0.005 * l_cross
        for iv, wv in b_v:
            for id_, wd in b_d:
                expected[index(iv, id_, 1)] += 0.3 * wv * wd * 1.0 * l_cross
        expected /= expected.sum()
        got = filt.update(b, 3, o)
        assert np.count_nonzero(got) == 12  # 2 x 2 x 2 successors of A and 2 x 2 of B, nowhere else
        assert np.allclose(got, expected, rtol=0.0, atol=1e-12)
        assert got[1::2].sum() == pytest.approx(p_cross_expected, abs=1e-12)  # odd indices: C = 1


def test_a_zero_probability_observation_keeps_the_prediction_and_is_counted():
    T = sp.csr_matrix(np.eye(2))
    O = np.array([[1.0, 0.0], [1.0, 0.0]])  # observation 1 is impossible
    filt = DiscreteBeliefFilter(T, O)
    b = np.array([0.3, 0.7])
    assert np.allclose(filt.update(b, 0, 1), b)
    assert filt.zero_probability_updates == 1
    assert np.isfinite(filt.update(b, 0, 0)).all()


def _belief(model, p_cross, speed_mps=5.0, d_m=0.0):
    b = np.zeros(model.n_states)
    iv, id_ = int(speed_mps), int(round(d_m / model.params.d_step_m))
    b[model.state_index(iv, id_, 0)] = 1.0 - p_cross
    b[model.state_index(iv, id_, 1)] = p_cross
    return b


def test_qmdp_picks_full_speed_with_no_crossing_belief_far_from_the_crosswalk(model, solution):
    for v in (0.0, 5.0, 10.0):
        assert model.actions[solution.action(_belief(model, 0.0, v, 0.0))] == 1.0


def test_qmdp_slows_down_as_the_belief_in_a_crossing_rises(model, solution):
    scales = [model.actions[solution.action(_belief(model, p))] for p in np.linspace(0.0, 1.0, 21)]
    assert all(b <= a + 1e-12 for a, b in zip(scales, scales[1:]))
    assert scales[0] == 1.0 and scales[-1] == 0.0


def test_the_qmdp_policy_runs_the_filter_and_returns_scales_on_the_action_grid(tmp_path):
    policy = QmdpPolicy(path=tmp_path / "q.npz")
    obs = PolicyInput(speed_mps=0.0, s_m=0.0, n_unobservable=500, ped_detected=False)
    first = [policy.scale(obs) for _ in range(5)]
    p_before = policy.crossing_probability
    commands = [policy.command(PolicyInput(0.0, 0.0, 500, True)) for _ in range(5)]
    seen = [c.scale for c in commands]
    assert commands[-1].p_crossing == policy.crossing_probability > p_before  # detections raise the belief
    assert all(x in np.round(np.linspace(0, 1, 11), 10) for x in first + seen)
    policy.reset()
    assert policy.crossing_probability == pytest.approx(0.5)


def test_the_baseline_scale_falls_in_10_steps_as_the_count_rises():
    policy = BaselinePolicy(count_max=1800.0)
    scales = [policy.scale(PolicyInput(5.0, 0.0, n, False)) for n in range(0, 2400, 10)]
    levels = sorted(set(scales), reverse=True)
    assert len(levels) == 10 and levels[0] == 1.0 and levels[-1] == 0.0
    assert all(b <= a for a, b in zip(scales, scales[1:]))
    assert policy.scale(PolicyInput(5.0, 0.0, 179, False)) == 1.0
    assert policy.scale(PolicyInput(5.0, 0.0, 1620, False)) == 0.0


def test_policies_share_one_interface():
    assert OraclePolicy().scale(PolicyInput(3.0, 10.0, 5000, False)) == 1.0
    assert OraclePolicy.knows_ground_truth and not BaselinePolicy.knows_ground_truth
    with pytest.raises(ValueError, match="policy must be one of oracle, baseline, qmdp"):
        make_policy("reckless")


def test_solve_cli_writes_the_export_and_reports_time_and_residual(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "solve", "--gamma", "0.9", "--out",
                           str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "residual" in proc.stdout and "solve" in proc.stdout
    with np.load(tmp_path / "qmdp.npz", allow_pickle=False) as z:
        assert float(z["gamma"]) == 0.9


def test_solve_cli_rejects_out_of_range_parameters(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "solve", "--gamma", "1.5", "--out",
                           str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 2 and "gamma must be in [0, 0.999999]" in proc.stderr
    assert not (tmp_path / "qmdp.npz").exists()


def test_bench_qmdp_writes_its_report(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "occ_cosim.cli", "bench", "--only", "qmdp", "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    import json

    full = json.loads(out.read_text())
    report = full["qmdp"]
    assert report["qmdp_solve_s"] > 0 and report["belief_update_ms"]["median"] > 0
    assert report["policy_action_ms"]["n"] == 2000
    machine = full["machine"]  # the machine's speed before and after, to compare reports from different times
    assert machine["speed_reference_ms_before"] > 0 and machine["speed_reference_ms_after"] > 0


def test_the_startup_bench_sums_a_processs_imports_by_package():
    from occ_cosim.evaluation.bench import _imports_by_package_ms

    log = ("import time: self [us] | cumulative | imported package\n"
           "import time:      1200 |       1200 |   numpy._core\n"
           "import time:       300 |       1500 | numpy\n"
           "import time:      2500 |       2500 |     matplotlib.pyplot\n"
           "import time:        40 |         40 | occ_cosim\n"
           "unrelated line\n")
    assert _imports_by_package_ms(log) == {"matplotlib": 2.5, "numpy": 1.5, "occ_cosim": 0.0}


def test_the_startup_bench_says_how_much_of_the_project_has_its_bytecode_cached(tmp_path):
    import py_compile

    from occ_cosim.evaluation.bench import project_bytecode_cached

    (tmp_path / "pkg").mkdir()
    for name in ("a.py", "b.py"):
        (tmp_path / "pkg" / name).write_text("x = 1\n")
    assert project_bytecode_cached([tmp_path / "pkg"]) == 0.0
    py_compile.compile(str(tmp_path / "pkg" / "a.py"))  # writes the cache whatever PYTHONDONTWRITEBYTECODE says
    assert project_bytecode_cached([tmp_path / "pkg"]) == 0.5
    (tmp_path / "pkg" / "a.py").write_text("x = 12\n")  # edited since: its cache is stale, compiled again
    assert project_bytecode_cached([tmp_path / "pkg"]) == 0.0
    assert 0.0 <= project_bytecode_cached() <= 1.0
