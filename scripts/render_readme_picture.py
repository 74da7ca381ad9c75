"""Renders the README's picture: experiment III in Meshcat, docs/images/experiment3_view.png.

Runs experiment III up to the moment both hands are near 78 cm and both cue forces near
F_max (17 s, docs/results/experiment3_timeseries.png), then draws its saved Meshcat page in
headless Chromium, offline, twice: with the run's own camera (which frames the feet, the
polygon, the CoM and the hands) and from above the feet (the support polygon coloured by
alpha, the CoM's projection in it). The two are put side by side. Run from the repository
root (about two minutes here):

    .venv/bin/python scripts/render_readme_picture.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from teleop_drake.apps.browser import screenshot_html  # noqa: E402
from teleop_drake.builders.scenario import load_scenario  # noqa: E402
from teleop_drake.robot.model import REPO_ROOT  # noqa: E402
from teleop_drake.simulation.run import RunOptions, run_scenario  # noqa: E402

SNAPSHOT_TIME_S = 17.0


def main() -> None:
    target = REPO_ROOT / "docs" / "images" / "experiment3_view.png"
    with tempfile.TemporaryDirectory() as out:
        out = Path(out)
        result = run_scenario(
            load_scenario("experiment3"),
            RunOptions(duration_s=SNAPSHOT_TIME_S, output_dir=out, realtime_rate=0.0, progress=False),
            echo=False,
        )
        screenshot_html(out / "recording.html", out / "whole.png", width=900, height=700, wait_ms=30000)
        # From above the middle of the feet, a little in front and to the right.
        log = np.load(out / "log.npz")
        p_WCm = log["com_position_W_m"][-1]
        ground_point = np.array([p_WCm[0], p_WCm[1], 0.0])
        result.meshcat.SetCameraPose(
            camera_in_world=ground_point + np.array([0.22, -0.12, 0.42]), target_in_world=ground_point
        )
        (out / "feet.html").write_text(result.meshcat.StaticHtml())
        screenshot_html(out / "feet.html", out / "feet.png", width=700, height=700, wait_ms=30000)
        figure, axes = plt.subplots(1, 2, figsize=(16, 7), gridspec_kw={"width_ratios": [9, 7]})
        for ax, name, title in (
            (axes[0], "whole.png", "experiment III at 17 s: cue forces (orange) on both handles"),
            (axes[1], "feet.png", "the feet: support polygon coloured by alpha, the CoM's projection"),
        ):
            ax.imshow(mpimg.imread(out / name))
            ax.set_title(title, fontsize=12)
            ax.axis("off")
        figure.tight_layout(pad=1.5)
        figure.savefig(target, dpi=100)
    print(f"wrote {target}")


if __name__ == "__main__":
    main()
