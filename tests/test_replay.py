"""``occ-cosim replay``: a run's FCD played back in real SUMO (headless), checked against the run's own log."""

import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest

from occ_cosim.cli import main
from occ_cosim.cosim import LoopConfig
from occ_cosim.params import EgoBody
from occ_cosim.replay import replay
from occ_cosim.runner import run_to_dir
from occ_cosim.scenario import make_scenario
from occ_cosim.sumo_world import SETUP_STEPS


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "hidden_reach"
    run_to_dir(out, make_scenario("hidden"), "reach", LoopConfig(duration_s=6.0))
    return out


def test_replay_plays_every_fcd_step_and_puts_the_ego_where_the_log_has_it(run_dir):
    record = replay(run_dir, headless=True)
    fcd_times = [float(ts.get("time")) for ts in ET.parse(run_dir / "fcd.xml").getroot().iter("timestep")]
    assert list(record.positions) == pytest.approx(fcd_times)  # every timestep, in order
    log = pd.read_csv(run_dir / "log.csv")
    t, psi = log["t_s"].to_numpy(), log["psi_rad"].to_numpy()
    front = EgoBody().cg_to_front_m
    front_e = log["E_m"].to_numpy() - front * np.sin(psi)  # the front bumper: SUMO's vehicle position
    front_n = log["N_m"].to_numpy() + front * np.cos(psi)
    checked = 0
    for t_sumo, objs in record.positions.items():
        k = int(round((t_sumo - SETUP_STEPS * record.step_s) / 0.01))
        if not 0 <= k < len(t):
            continue
        assert t[k] == pytest.approx(t_sumo - SETUP_STEPS * record.step_s)
        e, n = objs["ego"]
        assert np.hypot(e - front_e[k], n - front_n[k]) < 0.01  # FCD's precision: 0.01 m
        checked += 1
    assert checked >= len(t) // 10 - 1  # every SUMO step of the run
    persons = {pid for objs in record.positions.values() for pid in objs} - {"ego", "parked"}
    assert persons  # the hidden pedestrian is replayed too


def test_replay_refuses_what_is_not_a_run_directory(tmp_path, capsys):
    assert main(["replay", str(tmp_path), "--headless"]) == 2
    assert "RUN_DIR" in capsys.readouterr().err


def test_a_run_with_animate_writes_a_gif_with_one_frame_per_sumo_step(tmp_path):
    from PIL import Image

    out = tmp_path / "anim"
    run_to_dir(out, make_scenario("hidden"), "reach", LoopConfig(duration_s=3.0), animate=True)
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == 30  # 3 s of 0.1 s SUMO steps
        gif.seek(29)
        assert len(np.unique(np.asarray(gif.convert("RGB")).reshape(-1, 3), axis=0)) > 10  # drawn, not blank


def test_animate_redraws_an_existing_run_every_n_steps(run_dir, capsys):
    from PIL import Image

    assert main(["animate", str(run_dir), "--every", "4", "--no-mp4"]) == 0
    with Image.open(run_dir / "animation.gif") as gif:
        assert gif.n_frames == 15  # 60 SUMO steps, one in 4
    assert main(["animate", str(run_dir), "--every", "0"]) == 2
    assert "every (--every) must be an integer in [1, 1000]" in capsys.readouterr().err
