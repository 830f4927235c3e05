"""``occ-cosim replay``: a run's FCD played back in real SUMO, headless (checked against the run's own log) and in
sumo-gui under a virtual display (its screenshots checked by colour and position)."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest

from occ_cosim.world import network
from occ_cosim.cli import main
from occ_cosim.sim.episode import LoopConfig
from occ_cosim.core.params import EgoBody
from occ_cosim.viz.replay import read_fcd, replay
from occ_cosim.evaluation.runner import run_to_dir
from occ_cosim.world.scenario import make_scenario
from occ_cosim.world.sumo_world import SETUP_STEPS


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "hidden_reach"
    run_to_dir(out, make_scenario("hidden"), "reach", LoopConfig(duration_s=6.0))
    return out


def test_replay_plays_every_fcd_step_and_puts_the_ego_where_the_log_has_it(run_dir):
    record = replay(run_dir, headless=True)
    fcd_times = [float(ts.get("time")) for ts in ET.parse(run_dir / "fcd.xml").getroot().iter("timestep")]
    assert list(record.positions) == pytest.approx(fcd_times[1:])  # every timestep after SUMO's first, in order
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
    fcd = read_fcd(run_dir)
    for t_sumo, objs in record.positions.items():  # every vehicle and person where the FCD has it, and only those
        want = {o["id"]: (o["x"], o["y"]) for o in fcd[t_sumo]}
        assert set(objs) == set(want)
        assert all(np.hypot(*np.subtract(objs[i], xy)) < 0.01 for i, xy in want.items())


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


# --- sumo-gui under a virtual display ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def xvfb_display():
    """A display of our own: Xvfb on the first free number (-displayfd), stopped after the module."""
    import os
    import shutil
    import subprocess

    from occ_cosim.world import network

    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (.ci/run installs Debian's xvfb where it can)")
    gui = network.sumo_binary("sumo-gui")
    read_fd, write_fd = os.pipe()
    xvfb = subprocess.Popen(["Xvfb", "-displayfd", str(write_fd), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                            pass_fds=(write_fd,), stderr=subprocess.DEVNULL)
    os.close(write_fd)
    try:
        with os.fdopen(read_fd) as fh:
            number = fh.readline().strip()  # written once the server accepts clients
        if not number:
            pytest.skip("Xvfb did not start")
        display = f":{number}"
        probe = subprocess.run([gui, "--version"], env={**os.environ, "DISPLAY": display}, capture_output=True,
                               text=True, timeout=60)
        if probe.returncode != 0:
            pytest.skip(f"sumo-gui cannot run here: {(probe.stderr.strip().splitlines() or ['?'])[-1]}")
        yield display
    finally:
        xvfb.terminate()
        xvfb.wait(timeout=10)


def _pixels_world(png, boundary):
    """The picture's pixels (H, W, 3) and each pixel centre's world (x, y): the screenshot is the view's boundary."""
    from PIL import Image

    with Image.open(png) as im:
        pixels = np.asarray(im.convert("RGB")).astype(int)
    xmin, ymin, xmax, ymax = boundary
    h, w = pixels.shape[:2]
    x = xmin + (np.arange(w) + 0.5) / w * (xmax - xmin)
    y = ymax - (np.arange(h) + 0.5) / h * (ymax - ymin)
    return pixels, *np.meshgrid(x, y)


def _vtype_colour(type_id):
    root = ET.parse(network.VTYPES_FILE).getroot()
    return np.array([int(v) for v in root.find(f"vType[@id='{type_id}']").get("color").split(",")])


def test_replay_in_sumo_gui_screenshots_the_scene_at_the_instant_asked(run_dir, roadmap, xvfb_display, monkeypatch,
                                                                       capsys):
    monkeypatch.setenv("DISPLAY", xvfb_display)
    for old in run_dir.glob("screenshot_*.png"):
        old.unlink()
    assert main(["replay", str(run_dir), "--speed", "1000", "--screenshot-at", "1,3,5", "--quit-on-end",
                 "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    names = ["screenshot_1.00s.png", "screenshot_3.00s.png", "screenshot_5.00s.png"]
    assert out["screenshots"] == [str(run_dir / n) for n in names]
    assert sorted(p.name for p in run_dir.iterdir() if "screenshot" in p.name) == names  # no temporary left
    fcd = read_fcd(run_dir)
    cw_x, cw_y = roadmap.crosswalk.polygon_en.mean(axis=0)
    front_to_blue_m = []
    for t_s, png in zip((1.0, 3.0, 5.0), names):
        pixels, x, y = _pixels_world(run_dir / png, out["view_boundary_m"])
        ego = np.abs(pixels - _vtype_colour("ego")).max(axis=2) <= 10
        parked = np.abs(pixels - _vtype_colour("parked")).max(axis=2) <= 10
        if t_s == 5.0:  # the ego stopped at the crosswalk beside the parked vehicle: both drawn at size, near it
            near = np.hypot(x - cw_x, y - cw_y) < 10.0
            assert (ego & near).sum() > 1000 and (parked & near).sum() > 1000, ((ego & near).sum(),
                                                                                (parked & near).sum())
            continue
        # The picture is of the instant asked, not of the step before or after: the front bumper (SUMO time t_s +
        # 0.2 s) is as far ahead of the blue pixels' centroid at 1 s (1.9 m/s) as at 3 s (5.6 m/s); one step off,
        # the two would differ by 0.37 m.
        o = next(o for o in fcd[round(t_s + SETUP_STEPS * 0.1, 6)] if o["id"] == "ego")
        heading = np.array([np.sin(np.radians(o["angle"])), np.cos(np.radians(o["angle"]))])
        front_to_blue_m.append(float((np.array([o["x"], o["y"]]) - [x[ego].mean(), y[ego].mean()]) @ heading))
    assert abs(front_to_blue_m[0] - front_to_blue_m[1]) < 0.1, front_to_blue_m


def test_replay_refuses_screenshots_outside_the_run_and_bad_speeds(run_dir, monkeypatch, capsys):
    monkeypatch.setenv("DISPLAY", ":0")  # refused before sumo-gui starts: no display is opened
    before = sorted(run_dir.iterdir())
    for argv, message in (
            (["--screenshot-at", "5,7"], "screenshot_at (--screenshot-at) must be times in [0, 5.9] s"),
            (["--screenshot-at", "5,x"], "--screenshot-at must be times in seconds separated by commas"),
            (["--speed", "0"], "speed_factor (--speed) must be in [0.1, 1000]"),
            (["--speed", "nan"], "speed_factor (--speed) must be in [0.1, 1000]")):
        assert main(["replay", str(run_dir), *argv, "--quit-on-end"]) == 2, argv
        assert message in capsys.readouterr().err
    assert main(["replay", str(run_dir), "--headless", "--speed", "4"]) == 2
    assert "for sumo-gui, not --headless" in capsys.readouterr().err
    assert sorted(run_dir.iterdir()) == before  # nothing written
