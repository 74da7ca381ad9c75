"""``run``: what a run writes, and that its recording replays offline (teleop_drake.simulation.run)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from matplotlib.image import imread

from teleop_drake.apps.browser import find_chromium, screenshot_html
from teleop_drake.builders.scenario import load_scenario
from teleop_drake.simulation.run import RunOptions, run_scenario


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    result = run_scenario(
        load_scenario("stand"), RunOptions(duration_s=0.5, output_dir=str(out), realtime_rate=0.0), echo=False
    )
    return out, result


def test_run_writes_log_recording_summary(short_run):
    """A run writes a log whose arrays cover the run, a summary, a text log and a recording."""
    out, result = short_run
    for name in ("log.npz", "summary.json", "run.log", "recording.html"):
        assert (out / name).is_file(), name
    log = np.load(out / "log.npz")
    assert log["time_s"][-1] == pytest.approx(0.5, abs=0.011)
    assert log["q"].shape == (len(log["time_s"]), 32)
    assert log["v"].shape == (len(log["time_s"]), 31)
    assert log["joint_torques_Nm"].shape[1] == 25
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ending"] == "finished" and summary["fell"] is False
    assert summary["normal_force_sum_error_rel"] < 0.02
    html = (out / "recording.html").read_text()
    assert "<html" in html.lower() and len(html) > 100_000


def test_the_camera_frames_the_feet_the_polygon_and_the_hands(short_run):
    """The run's Meshcat camera (as its saved page sets it) has the feet, the support polygon's
    vertices, the CoM and both hands in front of it and inside Meshcat's 75 deg view (at a
    4:3 window), and the world triad that hid the polygon is switched off."""
    from meshcat_scene import scene_messages, scene_property

    from teleop_drake.maths.camera_framing import MESHCAT_VERTICAL_FIELD_OF_VIEW_RAD, camera_basis

    out, result = short_run
    messages = scene_messages(result.meshcat)
    # Meshcat's messages are in three.js's y-up frame: (x, z, -y) of Drake's world.
    x, z, minus_y = scene_property(result.meshcat, "/Cameras/default/rotated/<object>", "position")
    p_WC = np.array([x, -minus_y, z])
    x, z, minus_y = [m for m in messages if m["type"] == "set_target"][-1]["value"]
    p_WT = np.array([x, -minus_y, z])
    log = np.load(out / "log.npz")
    polygon = log["support_polygon_vertices_W_m"][0].reshape(-1, 2)
    polygon = polygon[np.all(np.isfinite(polygon), axis=1)]
    points = np.vstack(
        [
            np.column_stack([polygon, np.zeros(len(polygon))]),
            log["end_effector_positions_W_m"][0].reshape(4, 3),
            log["com_position_W_m"][0],
        ]
    )
    forward, right, up = camera_basis(p_WC - p_WT)
    relative = points - p_WC
    depth = relative @ forward
    assert np.all(depth > 0.3)
    tan_vertical = np.tan(0.5 * MESHCAT_VERTICAL_FIELD_OF_VIEW_RAD)
    assert np.all(np.abs(relative @ up) / depth < tan_vertical)
    assert np.all(np.abs(relative @ right) / depth < tan_vertical * 4.0 / 3.0)
    assert scene_property(result.meshcat, "/Axes", "visible") is False


def test_recording_renders_offline_in_headless_chromium(short_run, tmp_path):
    """The saved recording, opened from disk with no network, draws a non-blank picture."""
    if find_chromium() is None:
        if os.environ.get("TELEOP_DRAKE_REQUIRE_BROWSER"):
            pytest.fail("Chromium is required here (TELEOP_DRAKE_REQUIRE_BROWSER) but not installed")
        pytest.skip("Chromium not installed (Debian: apt-get install chromium)")
    out, _ = short_run
    png = screenshot_html(out / "recording.html", tmp_path / "shot.png", width=640, height=480)
    image = imread(png)[..., :3]
    assert image.shape[:2] == (480, 640)
    # Not blank: many distinct colours, and real contrast somewhere in the picture.
    colours = np.unique((image * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 50
    assert image.std() > 0.05


def test_run_stops_cleanly_on_a_fall_and_still_writes(tmp_path):
    """A run whose robot falls stops early, says so, and still writes its log and summary."""
    scenario = load_scenario("fall")
    scenario.stop_on_fall = True
    result = run_scenario(
        scenario,
        RunOptions(duration_s=5.0, output_dir=str(tmp_path), realtime_rate=0.0, meshcat=False),
        echo=False,
    )
    assert result.summary["fell"] is True
    assert result.summary["simulated_s"] < 5.0
    assert (tmp_path / "log.npz").is_file() and (tmp_path / "summary.json").is_file()
    assert "fell" in (tmp_path / "run.log").read_text()


def test_balance_events_tell_each_ending_with_its_time():
    """BalanceEvents reports the CoM leaving the polygon, a foot unloaded for more than 50 ms
    (not a shorter flicker), and the pelvis dropping 0.3 m, each once, at the first time."""
    from teleop_drake.simulation.run import BalanceEvents

    square = np.array([[-0.03, -0.15], [0.07, -0.15], [0.07, 0.15], [-0.03, 0.15]])
    events = BalanceEvents(initial_pelvis_height_m=0.9)
    seen = {}
    for k in range(400):
        t = 0.001 * k
        left = 0.0 if 0.1 <= t < 0.14 or t >= 0.2 else 300.0  # a 40 ms flicker, then off
        com_x = 0.02 if t < 0.3 else 0.08
        pelvis = 0.9 if t < 0.35 else 0.55
        for name, message in events.observe(
            t,
            pelvis_height_m=pelvis,
            foot_normal_forces_N=np.array([400.0, left]),
            com_xy_m=np.array([com_x, 0.0]),
            polygon_W=square,
        ):
            assert name not in seen and message
            seen[name] = t
    assert seen["contact_lost"] == pytest.approx(0.251, abs=1.5e-3)
    assert seen["lost_balance"] == pytest.approx(0.3, abs=1e-9)
    assert seen["fell"] == pytest.approx(0.35, abs=1e-9)
    assert events.first_time_s == seen


def test_progress_is_a_live_bar_on_a_terminal_and_plain_lines_in_a_file():
    """Progress written to a file (not a terminal) is plain lines, at most one per line period, with
    no carriage return; on a terminal it is one bar redrawn in place with carriage returns."""
    import io

    from teleop_drake.simulation.run import _Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    to_file = io.StringIO()
    progress = _Progress(10.0, enabled=True, after_s=0.0, stream=to_file, line_period_s=60.0)
    for k in range(1000):
        progress(k * 0.01)
    progress.close()
    assert "\r" not in to_file.getvalue()
    assert len(to_file.getvalue().splitlines()) == 1  # 1000 updates within one line period

    terminal = Terminal()
    bar = _Progress(10.0, enabled=True, after_s=0.0, stream=terminal)
    bar(1.0)
    bar.close()
    assert terminal.getvalue().startswith("\r[") and terminal.getvalue().endswith("\n")
