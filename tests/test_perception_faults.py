"""Perception faults (docs/perception.md, "Imperfect perception"): latency, missed detections and position noise on a
scripted world (plain Python, the loop unchanged), their settings and errors, and, in SUMO, a batch that stays the
same whatever its workers."""

import json
import math

import numpy as np
import pytest

from occ_cosim.perception.faults import PerceptionFaults
from occ_cosim.sim.episode import Episode, LoopConfig
from occ_cosim.sim.tracking import PersonTracker
from occ_cosim.world.footprints import KIND_PERSON, Footprints
from occ_cosim.world.scenario import Scenario
from occ_cosim.world.scripted_world import ScriptedActor, ScriptedWorld
from occ_cosim.world.site import default_map
from policies.base import SpeedPolicy
from policies.oracle import OraclePolicy

MAP = default_map()


class _Seeing(SpeedPolicy):
    """Full speed; records what it is shown at each decision (every 0.1 s)."""

    name = "seeing"

    def __init__(self, ground_truth: bool = False) -> None:
        self.knows_ground_truth = ground_truth
        self.inputs = []

    @property
    def decision_period_s(self):
        return 0.1

    def scale(self, obs):
        self.inputs.append(obs)
        return 1.0


def _run(actors, faults: str, policy=None, seed: int = 7, duration_s: float = 3.0):
    policy = policy or _Seeing()
    cfg = LoopConfig(duration_s=duration_s, perception=PerceptionFaults.parse(faults))
    res = Episode(Scenario("scripted", seed, parked=None), policy, ScriptedWorld(actors), cfg).run()
    return res, policy


# A pedestrian standing on the crosswalk, in plain view 20 m ahead of a car that never gets near it.
STANDER = ScriptedActor("p", True, 21.0, 1.0, 0.5, 0.5)


def test_the_spec_reads_any_subset_and_writes_one_spelling():
    f = PerceptionFaults.parse("noise=0.1, latency=0.3")
    assert (f.latency_s, f.dropout, f.noise_m) == (0.3, 0.0, 0.1)
    assert f.spec == "latency=0.3,noise=0.1" and PerceptionFaults.parse(f.spec) == f
    assert PerceptionFaults.parse("none") == PerceptionFaults.parse("") == PerceptionFaults()
    assert PerceptionFaults().spec == "none" and not PerceptionFaults().active


@pytest.mark.parametrize("text, message", [
    ("latency=3", "perception: latency must be in [0, 2] (got '3')"),
    ("dropout=1", "perception: dropout must be in [0, 0.95] (got '1')"),
    ("noise=-0.1", "perception: noise must be in [0, 2] (got '-0.1')"),
    ("noise=abc", "perception: noise must be in [0, 2] (got 'abc')"),
    ("lag=0.1", "perception: expected latency=S,dropout=P,noise=M (got 'lag=0.1'; keys: latency, dropout, noise)"),
])
def test_a_bad_spec_is_a_one_line_error_naming_the_key_and_its_range(text, message):
    with pytest.raises(ValueError) as info:
        PerceptionFaults.parse(text)
    assert str(info.value) == message


def test_a_latency_that_is_not_a_whole_number_of_sumo_steps_is_refused():
    with pytest.raises(ValueError, match=r"latency must be a whole number of SUMO steps of 0.1 s \(got 0.15\)"):
        LoopConfig(perception=PerceptionFaults(latency_s=0.15))


def test_latency_shows_the_policy_each_perception_step_that_much_later():
    appears = ScriptedActor("p", True, 21.0, 1.0, 0.5, 0.5, appear_s=1.0)
    _, clean = _run([appears], "none")
    _, late = _run([appears], "latency=0.3")
    first = [next(i for i, o in enumerate(p.inputs) if o.persons) for p in (clean, late)]
    assert first[1] == first[0] + 3  # three SUMO steps later
    # What it then sees is the same sighting, three steps old.
    assert late.inputs[first[1]].persons == clean.inputs[first[0]].persons


def test_latency_delays_the_known_pedestrian_and_the_stop_for_it():
    walker = ScriptedActor("w", True, 21.0, 1.0, 0.5, 0.5, appear_s=1.0)  # appears on the crosswalk at 1 s
    res0, _ = _run([walker], "none")
    res3, _ = _run([walker], "latency=0.3")
    k0, k3 = (int(np.flatnonzero(r.log["known_ped"] > 0.5)[0]) for r in (res0, res3))
    assert k3 - k0 == 30  # 0.3 s of 0.01 s control steps


def test_dropout_misses_visible_persons_at_its_rate_reproducibly():
    _, seen = _run([STANDER], "dropout=0.3", duration_s=30.0)
    detected = np.array([bool(o.persons) for o in seen.inputs[2:]])
    assert 0.2 < 1.0 - detected.mean() < 0.4  # 298 draws at p = 0.3: 0.2 to 0.4 is over 3.5 sigma either side
    _, again = _run([STANDER], "dropout=0.3", duration_s=30.0)
    assert [o.persons for o in again.inputs] == [o.persons for o in seen.inputs]
    _, other = _run([STANDER], "dropout=0.3", duration_s=30.0, seed=8)
    assert [bool(o.persons) for o in other.inputs] != [bool(o.persons) for o in seen.inputs]


def test_a_missed_detection_does_not_clear_the_pedestrians_tiles():
    res, seen = _run([STANDER], "dropout=0.5", duration_s=5.0)
    missed = [o for o in seen.inputs[2:] if not o.persons]
    assert missed
    for o in missed:  # the grid still shows something where the pedestrian stands: occupied, never free
        assert o.grid_model.state_at(o.grid, STANDER.s_m, STANDER.l_m) != 0


def test_noise_moves_each_sighting_by_its_deviation_and_the_velocity_averages_it_out():
    _, seen = _run([STANDER], "noise=0.2", duration_s=30.0)
    sightings = [o.persons[0] for o in seen.inputs if o.persons]
    ds = np.array([q.s_m - STANDER.s_m for q in sightings])
    dl = np.array([q.l_m - STANDER.l_m for q in sightings])
    assert abs(ds.std() - 0.2) < 0.03 and abs(dl.std() - 0.2) < 0.03 and abs(ds.mean()) < 0.05
    # The velocity of a standing person from a second's noisy sightings: about 0.2 m/s at most, where two noisy
    # sightings 0.1 s apart would give about 2.8 m/s.
    speeds = np.array([math.hypot(q.v_s_mps, q.v_l_mps) for q in sightings[12:]])
    assert np.median(speeds) < 0.25


def test_the_tracker_bridges_a_missed_sighting_with_the_velocity_over_the_gap():
    tracker = PersonTracker(MAP, 0.1, False, window_steps=10)

    def at(step, s_m):
        return Footprints.from_path(MAP, ["w"], [KIND_PERSON], np.array([s_m]), np.array([0.0]), [0.5], [0.5])

    tracker.persons(at(0, 10.0), np.array([0]), 0)
    seen = tracker.persons(at(3, 10.3), np.array([0]), 3)  # steps 1 and 2 missed
    assert seen["w"].v_s_mps == pytest.approx(1.0)
    perfect = PersonTracker(MAP, 0.1, False)  # one step back only: a new sighting after a gap has no velocity
    perfect.persons(at(0, 10.0), np.array([0]), 0)
    assert perfect.persons(at(3, 10.3), np.array([0]), 3)["w"].v_s_mps == 0.0


def test_the_oracle_is_not_degraded():
    walker = ScriptedActor("w", True, 21.0, -3.0, 0.5, 0.5, v_l_mps=1.0)
    clean, _ = _run([walker], "none", OraclePolicy(), duration_s=8.0)
    faulty, _ = _run([walker], "latency=0.3,dropout=0.3,noise=0.3", OraclePolicy(), duration_s=8.0)
    for c in clean.log:
        np.testing.assert_array_equal(clean.log[c], faulty.log[c])


def test_faults_are_drawn_per_episode_from_its_seed():
    walker = ScriptedActor("w", True, 21.0, -3.0, 0.5, 0.5, v_l_mps=1.0)
    a, _ = _run([walker], "dropout=0.2,noise=0.1", seed=11, duration_s=8.0)
    b, _ = _run([walker], "dropout=0.2,noise=0.1", seed=11, duration_s=8.0)
    for c in a.log:
        np.testing.assert_array_equal(a.log[c], b.log[c])


def test_a_batch_with_faults_is_the_same_whatever_its_workers_and_records_them(tmp_path):
    from occ_cosim.evaluation.batch import BatchSpec, run_batch

    spec = BatchSpec("occluded", episodes=2, policies=("reach", "oracle"), seed=300, duration_s=12.0,
                     perception="dropout=0.2,noise=0.1,latency=0.1")
    for workers in (1, 2):
        run_batch(spec, tmp_path / f"w{workers}", workers=workers, progress=False)
    assert (tmp_path / "w1" / "episodes.csv").read_text() == (tmp_path / "w2" / "episodes.csv").read_text()
    manifest = json.loads((tmp_path / "w1" / "batch.json").read_text())
    assert manifest["perception"] == "latency=0.1,dropout=0.2,noise=0.1"
    assert "Perception faults: latency=0.1,dropout=0.2,noise=0.1." in (tmp_path / "w1" / "summary.md").read_text()
