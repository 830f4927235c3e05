"""The position-aware crossing POMDP, its observation model learned in SUMO, and the two offline solvers (QMDP and
the fast informed bound): known answers on tiny POMDPs, the factored FIB against the general one, the model's
dynamics and rewards, the learned file's checks, ``occ-cosim learn`` in real SUMO (resumed and in parallel the same
bit for bit), and the policy in the study's scenes."""

import json

import numpy as np
import pytest
import scipy.sparse as sp

from policies.crossing_pomdp import (N_C, N_SEEN, STOP, CrossingPomdp, CrossingPomdpParams, ObservationModel,
                                     StaleModelError)
from policies.fib import solve_fib, solve_fib_observed
from policies.qmdp import solve_qmdp

GAMMA = 0.9


def _two_state(informative: bool):
    """Two states re-drawn uniformly at every step whatever the action; action a pays 1 in state a. Observations
    say nothing (one observation) or reveal the next state."""
    T = sp.csr_matrix(np.full((4, 2), 0.5))         # rows a * 2 + s
    R = np.eye(2)                                   # R[s, a]
    O = np.eye(2) if informative else np.ones((2, 1))
    return T, R, O


def test_fib_is_exact_where_observations_say_nothing_and_qmdp_is_not():
    T, R, O = _two_state(informative=False)
    fib = solve_fib(T, R, O, GAMMA, tol=1e-12)
    qmdp = solve_qmdp(T, R, GAMMA, tol=1e-12)
    b = np.array([0.5, 0.5])
    # The optimum from the uniform belief: 0.5 now, and 0.5 a step for ever after (the state is never known).
    exact = 0.5 + GAMMA * 0.5 / (1.0 - GAMMA)
    assert fib.value_of(b) == pytest.approx(exact, abs=1e-9)
    # QMDP believes the state will be known from the next step on: 1 a step.
    assert qmdp.value_of(b) == pytest.approx(0.5 + GAMMA / (1.0 - GAMMA), abs=1e-9)


def test_fib_equals_qmdp_where_observations_reveal_the_state():
    T, R, O = _two_state(informative=True)
    fib = solve_fib(T, R, O, GAMMA, tol=1e-12)
    qmdp = solve_qmdp(T, R, GAMMA, tol=1e-12)
    np.testing.assert_allclose(fib.alpha, qmdp.alpha, atol=1e-9)


def _small_model(seed=0):
    rng = np.random.default_rng(seed)
    p = rng.random((3, N_C, N_SEEN * 2))
    p /= p.sum(axis=2, keepdims=True)
    p_c = rng.random((N_C, N_C))
    p_c /= p_c.sum(axis=1, keepdims=True)
    obs = ObservationModel(p, np.array([-6.0, -3.0, 0.0, 8.0]), "road", 100.0, 2, p_c, 0.5)
    return CrossingPomdp(obs, CrossingPomdpParams(v_max_mps=3, x_min_m=-6.0, crosswalk_length_m=1.0,
                                                  body_length_m=1.0))


def test_the_factored_fib_is_the_general_fib_with_speed_and_station_observed_and_bounds_qmdp():
    m = _small_model()
    fast = solve_fib_observed(m.K, m.P_c, m.O, m.R, m.params.gamma, m.terminal_k, tol=1e-10)
    # The same bound spelled out: the observation is (kinematic cell k', count-and-detection o).
    O_full = np.zeros((m.n_states, m.n_k * m.n_obs))
    for s in range(m.n_states):
        k = s // N_C
        O_full[s, k * m.n_obs:(k + 1) * m.n_obs] = m.O[s]
    general = solve_fib(m.T, m.R, O_full, m.params.gamma, m.terminal, tol=1e-10)
    np.testing.assert_allclose(fast.alpha, general.alpha, atol=1e-7)
    qmdp = solve_qmdp(m.T, m.R, m.params.gamma, m.terminal, tol=1e-10)
    assert np.all(fast.alpha <= qmdp.alpha + 1e-7)      # the tighter upper bound
    assert np.max(qmdp.alpha - fast.alpha) > 1.0         # and tighter here: the observations are informative


def test_the_crossing_model_moves_like_the_speed_controller_and_charges_entering_with_a_pedestrian():
    m = CrossingPomdp(ObservationModel.uniform())
    p = m.params
    assert p.x_goal_m == 8.0 and m.n_actions == 12
    # 1 m stations from -40 m, 0.25 m over the last 6 m before the near edge, 1 m over the crosswalk to the goal.
    assert m.n_x == 34 + 24 + 9 and m.n_states == 11 * m.n_x * N_C
    assert np.allclose(np.diff(m.positions)[34:58], 0.25) and m.positions[0] == -40.0 and m.positions[-1] == 8.0
    np.testing.assert_allclose(np.asarray(m.T.sum(axis=1)).ravel(), 1.0)
    np.testing.assert_allclose(np.asarray(m.K.sum(axis=1)).ravel(), 1.0)
    # From rest at full scale: the acceleration cap (2 m/s^2) gives 1 m/s and 0.25 m after 0.5 s.
    v, run = m._step(np.array([0.0]), np.array([-20.0]), 1.0)
    assert v[0] == pytest.approx(1.0) and run[0] == pytest.approx(0.25)
    # At 10 m/s with scale 0: the braking limit (7 m/s^2) for the first 0.43 s, then the P law.
    v, _ = m._step(np.array([10.0]), np.array([-20.0]), 0.0)
    assert 6.0 < v[0] < 7.0
    # The stop line: from 5 m/s 6 m before the near edge it brakes onto the stop curve (2.5 m/s^2, 1 m short);
    # at rest 1 m before the edge it stays; past the edge it drives on.
    v, run = m._step(np.array([5.0, 0.0, 5.0]), np.array([-6.0, -1.0, 1.0]), STOP)
    assert v[0] < 5.0 and run[0] < 5.0 and v[1] == 0.0 and run[1] == 0.0 and v[2] == pytest.approx(6.0)
    # At rest just short of the line, and up to 0.5 m past it, the stop holds it, as the loop's stop does.
    v, run = m._step(np.array([0.0, 0.0]), np.array([-0.5, 0.4]), STOP)
    assert np.all(v == 0.0) and np.all(run == 0.0)
    # Over a few periods the stop holds the front bumper short of the edge.
    v, x = np.array([8.0]), np.array([-15.0])
    for _ in range(20):
        v, run = m._step(v, x, STOP)
        x = x + run
    assert v[0] < 0.05 and -1.5 < x[0] < -0.5
    R = m.R.reshape(m.n_v, m.n_x, N_C, m.n_actions)
    ix = {x: i for i, x in enumerate(m.positions)}
    # At 10 m/s 2 m before the near edge, going on enters it: charged by the chance that somebody is on it then
    # (C = 2 after the step) ...
    for c in range(N_C):
        assert R[10, ix[-2.0], c, 10] == pytest.approx(p.reward_not_yielding * m.P_c[c, 2])
    # ... far from it, or standing, nothing.
    assert R[10, ix[-30.0], 1, 10] == 0.0 and R[0, ix[-2.0], 1, 0] == 0.0
    # Past the near edge (on the crosswalk), no charge; reaching the goal pays reward_goal.
    assert R[5, ix[1.0], 1, 10] == 0.0 and R[10, ix[6.0], 1, 10] == pytest.approx(p.reward_goal)
    assert np.all(R[:, -1] == 0.0)                    # terminal


def test_the_learned_observation_model_file_round_trips_and_an_altered_or_foreign_one_is_refused(tmp_path):
    m = ObservationModel.uniform()
    path = tmp_path / "obs.npz"
    m.save(path)
    back = ObservationModel.load(path)
    assert back.digest() == m.digest() and np.array_equal(back.p_obs, m.p_obs)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["p_c"] = np.eye(N_C)  # altered without a new digest
    np.savez(tmp_path / "altered.npz", **arrays)
    with pytest.raises(StaleModelError, match="do not match its digest"):
        ObservationModel.load(tmp_path / "altered.npz")
    arrays["format"] = np.int64(99)
    np.savez(tmp_path / "old.npz", **arrays)
    with pytest.raises(StaleModelError, match="another format"):
        ObservationModel.load(tmp_path / "old.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a model")
    with pytest.raises(StaleModelError, match="not a learned observation model"):
        ObservationModel.load(tmp_path / "junk.npz")


def test_learn_in_sumo_resumes_without_losing_or_repeating_and_is_the_same_with_two_workers(tmp_path):
    from occ_cosim.evaluation.batch import read_rows
    from occ_cosim.evaluation.learn import LearnSpec, learn, samples_dir

    spec = LearnSpec(episodes=3, seed=4100)
    one = learn(spec, tmp_path / "one.npz", workers=1, progress=False)
    assert one["episodes_run"] == 3 and one["failed"] == 0
    model = ObservationModel.load(tmp_path / "one.npz")
    prov = json.loads(model.provenance)
    assert prov["episodes"] == 3 and prov["seed"] == 4100 and prov["policy"] == "reach"
    assert set(prov["mutual_information_bits"]) == {"whole", "road", "ego_lane"}
    assert model.count == max(prov["mutual_information_bits"], key=prov["mutual_information_bits"].get)
    assert prov["samples"]["C=0"] > 0 and prov["samples"]["C=2"] > 0
    # Two workers: the same file bit for bit.
    learn(spec, tmp_path / "two.npz", workers=2, progress=False)
    assert (tmp_path / "two.npz").read_bytes() == (tmp_path / "one.npz").read_bytes()
    # Killed after the first episode: the samples file holds one row and a torn line; resume runs the other two.
    samples = samples_dir(tmp_path / "two.npz") / "samples.csv"
    lines = samples.read_text().splitlines(keepends=True)
    samples.write_text(lines[0] + lines[1] + lines[2][:40])
    (tmp_path / "two.npz").unlink()
    again = learn(spec, tmp_path / "two.npz", workers=2, progress=False, resume=True)
    assert again["episodes_run"] == 2
    assert len(read_rows(samples)) == 3
    assert (tmp_path / "two.npz").read_bytes() == (tmp_path / "one.npz").read_bytes()
    # An episode that failed (its worker killed, say) is run again on resume, not lost.
    lines = samples.read_text().splitlines(keepends=True)
    failed = lines[3].split(",")
    failed[4:] = ["failed", "killed", "\n"]
    samples.write_text("".join(lines[:3]) + ",".join(failed))
    again = learn(spec, tmp_path / "two.npz", workers=1, progress=False, resume=True)
    assert again["episodes_run"] == 1 and again["failed"] == 0
    assert (tmp_path / "two.npz").read_bytes() == (tmp_path / "one.npz").read_bytes()


def test_learn_refuses_another_runs_samples_a_second_run_without_resume_and_a_ground_truth_policy(tmp_path):
    from occ_cosim.evaluation.learn import LearnError, LearnSpec, learn, samples_dir

    learn(LearnSpec(episodes=1, seed=4200), tmp_path / "m.npz", workers=1, progress=False)
    with pytest.raises(LearnError, match="--resume"):
        learn(LearnSpec(episodes=1, seed=4200), tmp_path / "m.npz", workers=1, progress=False)
    with pytest.raises(LearnError, match="differs in seed"):
        learn(LearnSpec(episodes=1, seed=4201), tmp_path / "m.npz", workers=1, progress=False, resume=True)
    (samples_dir(tmp_path / "m.npz") / "learn.json").unlink()  # samples without their manifest: never reused
    with pytest.raises(LearnError, match="no learn.json"):
        learn(LearnSpec(episodes=1, seed=4200), tmp_path / "m.npz", workers=1, progress=False, resume=True)
    with pytest.raises(LearnError, match="only what the car sees"):
        LearnSpec(episodes=1, policy="oracle")
    # A model file not named .npz is refused before any episode runs (numpy used to append .npz to the temporary
    # file's name, so the run failed after its last episode), and nothing is written.
    with pytest.raises(LearnError, match=r"out must be a \.npz file"):
        learn(LearnSpec(episodes=1, seed=4200), tmp_path / "model", workers=1, progress=False)
    assert not (tmp_path / "model").exists() and not samples_dir(tmp_path / "model").exists()


def test_an_observation_model_is_written_where_it_is_asked_whatever_its_name(tmp_path):
    from policies.learned import load_observation

    m = load_observation()
    m.save(tmp_path / "model.bin")  # np.savez would have written model.bin.npz
    assert (tmp_path / "model.bin").is_file() and not (tmp_path / "model.bin.npz").exists()
    assert load_observation(tmp_path / "model.bin").digest() == m.digest()


def test_the_shipped_model_is_learned_and_differs_from_uniform_where_it_should():
    from policies.learned import load_observation

    m = load_observation()
    prov = json.loads(m.provenance)
    assert prov["episodes"] >= 500 and prov["scenario"] == "occluded"
    nb = m.n_count_bins
    p_seen = m.p_obs.reshape(len(m.x_edges_m) - 1, N_C, N_SEEN, nb).sum(axis=3)   # P(seen | distance bin, C)
    near = m.x_bin(-3.0)
    # Close to the crosswalk the car mostly sees what is there: somebody on it when C = 2, nobody when C = 0.
    assert p_seen[near, 2, 2] > 0.6 and p_seen[near, 0, 0] > 0.9
    # Far from it, a pedestrian on the crosswalk is seen less often than close to it (the parked vehicle hides it).
    assert p_seen[m.x_bin(-35.0), 2, 2] < p_seen[near, 2, 2]
    assert np.all(np.diag(m.p_c) > 0.5)                 # C persists from one decision to the next


def test_the_shipped_sites_carry_a_model_learned_on_each_over_its_own_count_range():
    from occ_cosim.evaluation.learn import COUNT_MAX, count_ranges
    from occ_cosim.world.site import load_site
    from policies.learned import load_observation

    assert count_ranges("fremont") == COUNT_MAX                       # Fremont Road's samples read as before
    for name in ("parking", "arterial"):
        site = load_site(name)
        settings = site.policy_settings["pomdp"]
        m = load_observation(settings["model"])
        prov = json.loads(m.provenance)
        assert prov["site"] == name and prov["episodes"] >= 500 and prov["policy"] == "reach"
        assert m.count_max == pytest.approx(count_ranges(name)[m.count])
        assert settings["v_max_mps"] == round(site.map.speed_limit_mps)  # the model's top speed: the road's limit
    # The parking street's rows hide far more of the grid: its counts' range is wider, as the baseline's is.
    assert count_ranges("parking")["whole"] > 2.5 * COUNT_MAX["whole"]


@pytest.mark.parametrize("solver", ["qmdp", "fib"])
def test_the_pomdp_policy_runs_in_sumo_and_believes_in_the_pedestrian_it_sees(solver):
    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.world.scenario import make_scenario

    spec = "pomdp" if solver == "qmdp" else "pomdp:solver=fib"
    res, m = simulate(make_scenario("exposed"), spec, LoopConfig(duration_s=5.0))
    assert not m["collision"] and not m["failed_to_yield"]
    p = np.asarray(res.log["p_crossing"])
    seen = np.asarray(res.log["ped_detected"]) > 0.5
    assert seen.any() and p[seen].max() > 0.99          # a pedestrian on the crosswalk in sight: C = 1
    res, _ = simulate(make_scenario("hidden"), spec, LoopConfig(duration_s=5.0))
    q = np.asarray(res.log["p_crossing"])
    assert not (np.asarray(res.log["ped_detected"]) > 0.5).any() and q.max() < p[seen].max()


def test_bad_pomdp_settings_are_one_line_errors():
    from policies.registry import parse_policy_spec

    with pytest.raises(ValueError, match="solver must be one of qmdp, fib"):
        parse_policy_spec("pomdp:solver=pbvi")
    with pytest.raises(ValueError, match="model: .*no learned observation model"):
        parse_policy_spec("pomdp:model=/nonexistent/obs.npz")
    with pytest.raises(ValueError, match="gamma must be in"):
        parse_policy_spec("pomdp:gamma=1.5")


def test_the_learned_pomdp_refuses_a_car_its_model_was_not_built_for():
    from occ_cosim.core.params import EgoBody
    from policies.base import CarLimits, PolicyInput
    from policies.learned import PomdpPolicy

    policy = PomdpPolicy()
    own = PolicyInput(0.0, 0.0, 100, False, car=CarLimits(EgoBody(), 10.0, 2.0, 7.0))
    assert policy.command(own).scale == 1.0  # no map: nothing ahead to decide on
    longer = PolicyInput(0.0, 0.0, 100, False, car=CarLimits(EgoBody(length_m=5.5, cg_to_front_m=2.6), 10.0, 2.0, 7.0))
    with pytest.raises(ValueError, match="model is for a car 4.6 m long; this car is 5.5 m"):
        policy.command(longer)
