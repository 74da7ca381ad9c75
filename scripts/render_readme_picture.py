"""Renders the README's picture of the robot in Meshcat: docs/images/toro_standing.png.

Runs one short standing run (which writes its Meshcat recording), then draws
the saved recording in headless Chromium, offline. Run from the repository root:

    .venv/bin/python scripts/render_readme_picture.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from teleop_drake.apps.browser import screenshot_html
from teleop_drake.robot.model import REPO_ROOT
from teleop_drake.simulation.run import RunOptions, run_scenario
from teleop_drake.builders.scenario import load_scenario


def main() -> None:
    target = REPO_ROOT / "docs" / "images" / "toro_standing.png"
    with tempfile.TemporaryDirectory() as out:
        run_scenario(
            load_scenario("stand"), RunOptions(duration_s=0.5, output_dir=out, realtime_rate=0.0), echo=False
        )
        screenshot_html(Path(out) / "recording.html", target, width=900, height=700)
    print(f"wrote {target}")


if __name__ == "__main__":
    main()
