"""The Gymnasium environment on the steppable episode, in real libsumo: it conforms (Gymnasium's own checker), and an
agent that acts as the baseline does gets the baseline's episode, metric for metric."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import occ_cosim  # noqa: F401  (registers occ_cosim/Crosswalk-v0)
from occ_cosim.evaluation.runner import simulate
from occ_cosim.world.scenario import make_scenario
from policies.baseline import BaselinePolicy
from policies.base import PolicyInput

TIMING = {"wall_s", "mpc_solve_ms_median", "mpc_solve_ms_p99", "policy"}


def test_the_environment_passes_gymnasiums_checker():
    env = gym.make("occ_cosim/Crosswalk-v0", scenario="occluded", seed=3, duration_s=3.0, observe_grid=True)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()
    env = gym.make("occ_cosim/Crosswalk-v0", scenario="hidden", duration_s=2.0, stop_line_action=True)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def _drive_as_the_baseline(scenario: str, seed: int):
    env = gym.make("occ_cosim/Crosswalk-v0", scenario=scenario)
    baseline = BaselinePolicy()
    obs, _ = env.reset(seed=seed)
    rewards, steps = [], 0
    while True:
        pin = PolicyInput(float(obs["speed_mps"][0]), float(obs["s_m"][0]), int(obs["counts"][0]),
                          bool(obs["ped_detected"]))
        obs, reward, terminated, truncated, info = env.step(np.array([baseline.scale(pin)], np.float64))
        rewards.append(reward)
        steps += 1
        if terminated or truncated:
            log = env.unwrapped.episode_result().log
            env.close()
            return info["metrics"], rewards, terminated, truncated, steps, log


def _same(a: dict, b: dict) -> list[str]:
    def eq(x, y):
        return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))
    return [k for k in a if k not in TIMING and not eq(a[k], b.get(k))]


def test_an_agent_acting_as_the_baseline_gets_the_baselines_episode():
    # The exposed scene: the baseline stops at the crosswalk for the pedestrian it sees and stays: truncated at 15 s.
    metrics, rewards, terminated, truncated, steps, log = _drive_as_the_baseline("exposed", 0)
    res, expected = simulate(make_scenario("exposed"), "baseline")
    assert truncated and not terminated and steps == 30  # 15 s of 0.5 s decisions
    assert not _same(expected, metrics), _same(expected, metrics)
    for col in res.log:  # the same episode, control step by control step
        assert np.array_equal(res.log[col], log[col], equal_nan=True), col
    assert sum(rewards) == 0.0  # never on the crosswalk, never fast while a pedestrian is unseen
    # The empty scene: it reaches the goal, where the episode ends (terminated), with the reward for it.
    metrics, rewards, terminated, truncated, _, log = _drive_as_the_baseline("empty", 0)
    res, expected = simulate(make_scenario("empty"), "baseline")
    # Both end at the goal: the environment at the first decision (0.5 s) there, the loop at the first SUMO step
    # with nobody on the crosswalk; the same rows up to the loop's end.
    n_env, n = len(log["t_s"]), len(res.log["t_s"])  # nobody about: the loop ends first (a SUMO step is 0.1 s)
    assert n <= n_env < n + 50 and np.array_equal(res.log["Ux_mps"], log["Ux_mps"][:n])
    assert terminated and not truncated and rewards[-1] == 100.0
    assert metrics["reached_goal"] and metrics["time_to_goal_s"] == expected["time_to_goal_s"]
    assert metrics["min_parked_clearance_m"] == expected["min_parked_clearance_m"]


def test_the_hidden_pedestrian_costs_an_agent_that_does_not_yield():
    """Full speed whatever it sees: round the parked vehicle and across the crosswalk the study's hidden pedestrian
    stands on (the last line of defence steers nobody round a person; here the car passes beside it): the study's
    penalty for not yielding is charged while it is on the crosswalk, the penalty for speed while the pedestrian is
    unseen on the way, and the goal's reward at the end, where the episode ends."""
    env = gym.make("occ_cosim/Crosswalk-v0", scenario="hidden")
    env.reset(seed=0)
    rewards, info, terminated, truncated = [], {}, False, False
    while not (terminated or truncated):
        _, reward, terminated, truncated, info = env.step(np.array([1.0], np.float64))
        rewards.append(reward)
    m = info["metrics"]
    assert m["failed_to_yield"] and not m["collision"] and terminated and m["reached_goal"]
    assert sum(r <= -50.0 for r in rewards) >= 2 and -5.0 in rewards and rewards[-1] > 0.0
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.array([1.0], np.float64))
    env.close()


def test_the_environment_is_registered_whichever_is_imported_first():
    """Importing occ_cosim does not import gymnasium (a run or a batch worker never pays for it); the environment is
    registered as soon as gymnasium is imported, before or after occ_cosim, by a plain or a submodule import, and
    after a lookup that does not import it."""
    import subprocess
    import sys

    check = ("import sys; {first}; assert 'gymnasium' not in sys.modules or {gym_first}; {second}; "
             "import gymnasium; assert 'occ_cosim/Crosswalk-v0' in gymnasium.registry; print('ok')")
    probe = "import importlib.util; assert importlib.util.find_spec('gymnasium')"  # looks, imports nothing
    for first, second, gym_first in (("import occ_cosim", "import gymnasium", False),
                                     ("import occ_cosim.cli", "import gymnasium.spaces", False),
                                     ("import occ_cosim", probe, False),
                                     ("import gymnasium", "import occ_cosim", True)):
        code = check.format(first=first, second=second, gym_first=gym_first)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0 and out.stdout.strip() == "ok", (first, second, out.stderr[-500:])
