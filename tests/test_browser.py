"""Headless rendering of a page (teleop_drake.apps.browser): a hung browser is killed and retried."""

from __future__ import annotations

import stat
import time

import pytest

from teleop_drake.apps import browser


def _fake_chromium(tmp_path, hangs: int) -> str:
    """A stand-in browser that hangs on its first ``hangs`` starts, then writes the screenshot."""
    script = tmp_path / "fake-chromium"
    script.write_text(
        "#!/bin/sh\n"
        f'count_file="{tmp_path}/starts"\n'
        'n=$(cat "$count_file" 2>/dev/null || echo 0); n=$((n + 1)); echo $n > "$count_file"\n'
        f'if [ "$n" -le {hangs} ]; then sleep 60; fi\n'
        'for a in "$@"; do case "$a" in --screenshot=*) printf png > "${a#--screenshot=}";; esac; done\n'
    )
    script.chmod(script.stat().st_mode | stat.S_IEXEC)
    return str(script)


def test_a_hung_browser_is_killed_and_retried(tmp_path, monkeypatch):
    """A browser that hangs on its first start is killed after timeout_s (not waited for) and the
    second attempt writes the picture."""
    monkeypatch.setattr(browser, "find_chromium", lambda: _fake_chromium(tmp_path, hangs=1))
    (tmp_path / "page.html").write_text("<html></html>")
    start = time.monotonic()
    png = browser.screenshot_html(tmp_path / "page.html", tmp_path / "shot.png", timeout_s=1.0, attempts=2)
    assert time.monotonic() - start < 20
    assert png.read_text() == "png"
    assert (tmp_path / "starts").read_text().strip() == "2"


def test_a_browser_that_always_hangs_raises_after_the_last_attempt(tmp_path, monkeypatch):
    """When every attempt hangs, the timeout is raised after ``attempts`` tries, not swallowed."""
    monkeypatch.setattr(browser, "find_chromium", lambda: _fake_chromium(tmp_path, hangs=5))
    (tmp_path / "page.html").write_text("<html></html>")
    with pytest.raises(browser.subprocess.TimeoutExpired):
        browser.screenshot_html(tmp_path / "page.html", tmp_path / "shot.png", timeout_s=0.5, attempts=2)
    assert (tmp_path / "starts").read_text().strip() == "2"
