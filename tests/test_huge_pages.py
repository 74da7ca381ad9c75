"""glibc's malloc on transparent huge pages for the command line (teleop_drake.apps.huge_pages)."""

import os
import subprocess
import sys
import textwrap

import pytest

from teleop_drake.apps import huge_pages
from teleop_drake.apps.huge_pages import (
    HUGE_PAGES_TUNABLE,
    RESTARTED_VARIABLE,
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
    assert out == {
        "PATH": "/bin",
        "GLIBC_TUNABLES": f"glibc.malloc.tcache_count=8:{HUGE_PAGES_TUNABLE}",
        RESTARTED_VARIABLE: "1",
    }
    assert environ["GLIBC_TUNABLES"] == "glibc.malloc.tcache_count=8"
    assert huge_pages_environment({}, GLIBC, "always") == {
        "GLIBC_TUNABLES": HUGE_PAGES_TUNABLE,
        RESTARTED_VARIABLE: "1",
    }
    # The restarted process does not restart again, even where its tunables were dropped.
    assert huge_pages_environment({RESTARTED_VARIABLE: "1"}, GLIBC, "madvise") is None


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
    # 64 MB from glibc's malloc itself (numpy would advise huge pages on its own), touched.
    libc = ctypes.CDLL(None)
    libc.malloc.restype = ctypes.c_void_p
    size = 64 << 20
    block = libc.malloc(size)
    ctypes.memset(block, 1, size)
    # The mapping that holds it: advised for huge pages ("hg" in its VmFlags) or not.
    advised, inside = None, False
    with open("/proc/self/smaps") as f:
        for line in f:
            head = line.split()[0]
            if "-" in head and ":" not in head:
                start, end = (int(x, 16) for x in head.split("-"))
                inside = start <= block < end
            elif inside and line.startswith("VmFlags:"):
                advised = " hg" in line
    last = ctypes.c_ubyte.from_address(block + size - 1).value
    print(os.environ.get("GLIBC_TUNABLES", "-"), advised, last, os.getpid())
    """
)


@pytest.mark.skipif(
    glibc_version() is None
    or glibc_version() < huge_pages.MIN_GLIBC
    or transparent_huge_pages_mode() not in ("madvise", "always")
    or not os.path.exists("/proc/self/smaps"),
    reason="needs glibc >= 2.35 and the kernel's transparent huge pages",
)
@pytest.mark.parametrize("switch", ["", "0"])
def test_the_restarted_process_mallocs_on_huge_pages(tmp_path, switch):
    """A process that calls restart_with_huge_pages runs again once, with the tunable, and the
    mapping of 64 MB it then takes from malloc is advised for huge pages (VmFlags "hg": glibc's
    madvise, which the kernel backs with 2 MB pages as it can); with TELEOP_DRAKE_HUGE_PAGES=0 it
    does not restart, and the mapping is not advised."""
    script = tmp_path / "probe.py"
    script.write_text(_PROBE)
    environ = {k: v for k, v in os.environ.items() if k not in ("GLIBC_TUNABLES", RESTARTED_VARIABLE)}
    environ[SWITCH_VARIABLE] = switch
    result = subprocess.run(
        [sys.executable, str(script)], env=environ, capture_output=True, text=True, timeout=120, check=True
    )
    lines = result.stdout.split("\n")
    tunables, advised, last, _ = lines[0].split()
    assert len([line for line in lines if line]) == 1  # ran to the end once
    assert last == "1"
    if switch == "0":
        assert (tunables, advised) == ("-", "False")
    else:
        assert (tunables, advised) == (HUGE_PAGES_TUNABLE, "True")


def test_a_program_from_standard_input_is_not_restarted():
    """A program read from standard input (nothing to start again) runs on, without a restart."""
    environ = {k: v for k, v in os.environ.items() if k not in ("GLIBC_TUNABLES", RESTARTED_VARIABLE)}
    environ.pop(SWITCH_VARIABLE, None)
    program = "from teleop_drake.apps.huge_pages import restart_with_huge_pages\nrestart_with_huge_pages()\nprint('ran')\n"
    result = subprocess.run(
        [sys.executable, "-"],
        input=program,
        env=environ,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert result.stdout.strip() == "ran"
