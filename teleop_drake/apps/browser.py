"""Renders a page (a saved Meshcat recording) to PNG in headless Chromium, offline.

Used by the tests and by ``scripts/render_readme_picture.py``. Every host name
is mapped to nothing, so the page cannot reach the network.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")


def find_chromium() -> str | None:
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot_html(
    html: Path | str,
    png: Path | str,
    *,
    width: int = 1024,
    height: int = 768,
    wait_ms: int = 8000,
    timeout_s: float = 60.0,
    attempts: int = 3,
) -> Path:
    """Loads ``html`` from disk in headless Chromium with no network and writes a PNG.

    Headless Chromium sometimes never finishes a page it rendered fine a moment before (seen
    with the same files on one try and not the next): an attempt that runs past ``timeout_s``
    is killed with its process group and retried with a fresh profile, up to ``attempts``
    times; the last timeout is raised."""
    for attempt in range(attempts):
        try:
            return _screenshot_once(
                html, png, width=width, height=height, wait_ms=wait_ms, timeout_s=timeout_s
            )
        except subprocess.TimeoutExpired:
            if attempt == attempts - 1:
                raise
    raise AssertionError("unreachable")


def _screenshot_once(
    html: Path | str, png: Path | str, *, width: int, height: int, wait_ms: int, timeout_s: float
) -> Path:
    chromium = find_chromium()
    if chromium is None:
        raise FileNotFoundError("no Chromium found (Debian: apt-get install chromium)")
    html, png = Path(html).resolve(), Path(png).resolve()
    with tempfile.TemporaryDirectory() as profile:
        command = [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-unsafe-swiftshader",
            f"--user-data-dir={profile}",
            "--host-resolver-rules=MAP * ~NOTFOUND",
            f"--virtual-time-budget={wait_ms}",
            f"--screenshot={png}",
            f"--window-size={width},{height}",
            html.as_uri(),
        ]
        # Its own process group, so that a hung Chromium is killed with all its helpers.
        process = subprocess.Popen(
            command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )
        try:
            code = process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            raise
        if code != 0:
            raise subprocess.CalledProcessError(code, command)
    return png
