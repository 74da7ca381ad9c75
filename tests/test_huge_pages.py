"""glibc's malloc on transparent huge pages for the command line (teleop_drake.apps.huge_pages)."""

import os
import subprocess
import sys
import textwrap

import pytest

from teleop_drake.apps import huge_pages
from teleop_drake.apps.huge_pages import (
    HUGE_PAGES_TUNABLE,
    SWITCH_VARIABLE,
    glibc_version,
    huge_pages_environment,
    transparent_huge_pages_mode,
)

GLIBC = (2, 36)


def test_the_restart_adds_the_tunable_and_keeps_the_rest():
    """The restart's environment is the old one with glibc.malloc.hugetlb=1 added to
    GLIBC_TUNABLES (after any tunables already there, ':'-separated); the input is not changed."""
    environ = {"PATH": "/bin", "GLIBC_TUNABLES": "glibc.malloc.tcache_count=8"}
    out = huge_pages_environment(environ, GLIBC, "madvise")
    assert out == {"PATH": "/bin", "GLIBC_TUNABLES": f"glibc.malloc.tcache_count=8:{HUGE_PAGES_TUNABLE}"}
    assert environ["GLIBC_TUNABLES"] == "glibc.malloc.tcache_count=8"
    assert huge_pages_environment({}, GLIBC, "always") == {"GLIBC_TUNABLES": HUGE_PAGES_TUNABLE}


@pytest.mark.parametrize(
    "environ, glibc, mode",
    [
        ({SWITCH_VARIABLE: "0"}, GLIBC, "madvise"),  # turned off
        ({"GLIBC_TUNABLES": "glibc.malloc.hugetlb=0"}, GLIBC, "madvise"),  # the user's choice
        ({"GLIBC_TUNABLES": HUGE_PAGES_TUNABLE}, GLIBC, "madvise"),  # already restarted
        ({}, None, "madvise"),  # not glibc
        ({}, (2, 34), "madvise"),  # no glibc.malloc.hugetlb yet
        ({}, GLIBC, "never"),  # the kernel's huge pages off
        ({}, GLIBC, None),  # no transparent huge pages at all
    ],
)
def test_no_restart_where_it_would_not_help_or_is_not_wanted(environ, glibc, mode):
    """No restart (None) where it is turned off, the tunable is already named (which also ends
    the restart after one), the C library cannot take it, or the kernel gives no huge pages."""
    assert huge_pages_environment(environ, glibc, mode) is None


def test_versions_and_modes_are_read_as_printed(tmp_path, monkeypatch):
    """glibc_version parses confstr's "glibc 2.36" (None for another C library); the huge page
    mode is the bracketed word of the kernel's file (None without the file)."""
    monkeypatch.setattr(huge_pages.os, "confstr", lambda name: "glibc 2.36")
    assert glibc_version() == (2, 36)
    monkeypatch.setattr(huge_pages.os, "confstr", lambda name: None)
    assert glibc_version() is None
    path = tmp_path / "enabled"
    path.write_text("always [madvise] never\n")
    assert transparent_huge_pages_mode(str(path)) == "madvise"
    assert transparent_huge_pages_mode(str(tmp_path / "missing")) is None


def test_the_console_script_restarts_before_main(monkeypatch):
    """teleop-drake's entry point (cli.entry, the console script of pyproject.toml) calls the
    restart first, then main; main itself does not restart."""
    from teleop_drake.apps import cli

    calls = []
    monkeypatch.setattr(huge_pages, "restart_with_huge_pages", lambda: calls.append("restart"))
    monkeypatch.setattr(cli, "main", lambda: calls.append("main") or 0)
    assert cli.entry() == 0
    assert calls == ["restart", "main"]
    with open(os.path.join(os.path.dirname(__file__), "..", "pyproject.toml")) as f:
        assert 'teleop-drake = "teleop_drake.apps.cli:entry"' in f.read()


_PROBE = textwrap.dedent(
    """
    import ctypes, os, sys
    from teleop_drake.apps.huge_pages import restart_with_huge_pages
    restart_with_huge_pages()
    # 64 MB from glibc's malloc itself, touched (numpy would advise huge pages on its own).
    libc = ctypes.CDLL(None)
    libc.malloc.restype = ctypes.c_void_p
    size = 64 << 20
    block = libc.malloc(size)
    ctypes.memset(block, 1, size)
    with open("/proc/self/smaps_rollup") as f:
        huge_kb = next(int(line.split()[1]) for line in f if line.startswith("AnonHugePages:"))
    print(os.environ.get("GLIBC_TUNABLES", ""), huge_kb, ctypes.c_char.from_address(block + size - 1).value)
    """
)


@pytest.mark.skipif(
    glibc_version() is None
    or glibc_version() < huge_pages.MIN_GLIBC
    or transparent_huge_pages_mode() not in ("madvise", "always")
    or not os.path.exists("/proc/self/smaps_rollup"),
    reason="needs glibc >= 2.35 and the kernel's transparent huge pages",
)
@pytest.mark.parametrize("switch", ["", "0"])
def test_the_restarted_process_mallocs_on_huge_pages(tmp_path, switch):
    """A process that calls restart_with_huge_pages runs again with the tunable, once, and 64 MB
    it then takes from malloc and touches lie on huge pages (at least half of it in the kernel's
    AnonHugePages); with TELEOP_DRAKE_HUGE_PAGES=0 it does not restart, and they do not. (With the kernel in
    "always" mode every large block is on huge pages, so the second case checks only the
    variable there.)"""
    script = tmp_path / "probe.py"
    script.write_text(_PROBE)
    environ = {k: v for k, v in os.environ.items() if k != "GLIBC_TUNABLES"}
    environ[SWITCH_VARIABLE] = switch
    out = subprocess.run(
        [sys.executable, str(script)], env=environ, capture_output=True, text=True, timeout=120, check=True
    ).stdout.split()
    tunables, huge_kb = out[0] if len(out) == 3 else "", int(out[-2])
    if switch == "0":
        assert tunables == ""
        if transparent_huge_pages_mode() == "madvise":
            assert huge_kb < 32 << 10
    else:
        assert tunables == HUGE_PAGES_TUNABLE
        assert huge_kb >= 32 << 10
