"""glibc's malloc on transparent huge pages for the command line's process.

The full loop touches more heap each step than the TLB maps in 4 KB pages: Drake's contexts and
caches, the plant's contact solver's scratch, the compiled kernels' and numpy's arrays. glibc 2.35
and newer back malloc's memory with 2 MB pages (``madvise(MADV_HUGEPAGE)``) when the environment
variable ``GLIBC_TUNABLES`` holds ``glibc.malloc.hugetlb=1`` and the kernel's transparent huge pages
are in "madvise" or "always" mode. glibc reads its tunables only when a process starts, so the
``teleop-drake`` command restarts itself once with the tunable added, first thing
(:func:`restart_with_huge_pages`, called by ``teleop_drake.apps.cli.entry`` before any of the
package's modules beyond the command line's own is imported: ``teleop_drake`` imports its public
names on first use). Measured on this project's 2-core machine in ``teleop-drake bench`` runs of
the same code: the full loop 2-3 % faster, the plant alone unchanged (README, Benchmarks).

``TELEOP_DRAKE_HUGE_PAGES=0`` turns it off; a ``GLIBC_TUNABLES`` that already names
``glibc.malloc.hugetlb`` is left as it is. Elsewhere (not Linux, not glibc, an older glibc, the
kernel's huge pages off) nothing changes. Python code that builds the loop itself (a notebook, a
script) gets it by starting its interpreter with the variable set.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Mapping

#: The glibc tunable, and the environment variable that turns the restart off ("0").
HUGE_PAGES_TUNABLE = "glibc.malloc.hugetlb=1"
SWITCH_VARIABLE = "TELEOP_DRAKE_HUGE_PAGES"
#: Set in the restarted process's environment: it never restarts again, even where the C library
#: drops GLIBC_TUNABLES (a process with raised privileges).
RESTARTED_VARIABLE = "TELEOP_DRAKE_RESTARTED_FOR_HUGE_PAGES"
#: The first glibc with glibc.malloc.hugetlb.
MIN_GLIBC = (2, 35)
THP_MODE_FILE = "/sys/kernel/mm/transparent_hugepage/enabled"


def glibc_version() -> tuple[int, int] | None:
    """(major, minor) of the C library this process runs on, or None where it is not glibc."""
    try:
        text = os.confstr("CS_GNU_LIBC_VERSION")
    except (AttributeError, ValueError, OSError):
        return None
    match = re.fullmatch(r"glibc (\d+)\.(\d+).*", text or "")
    return (int(match.group(1)), int(match.group(2))) if match else None


def transparent_huge_pages_mode(path: str = THP_MODE_FILE) -> str | None:
    """The kernel's transparent huge page mode ("always", "madvise" or "never"), or None where
    the file is not there (not Linux, or no such support)."""
    try:
        with open(path) as f:
            match = re.search(r"\[(\w+)\]", f.read())
    except OSError:
        return None
    return match.group(1) if match else None


def huge_pages_environment(
    environ: Mapping[str, str], glibc: tuple[int, int] | None, thp_mode: str | None
) -> dict[str, str] | None:
    """The environment to restart with (``environ`` with HUGE_PAGES_TUNABLE added to
    GLIBC_TUNABLES), or None where no restart is wanted: SWITCH_VARIABLE is "0", GLIBC_TUNABLES
    already names glibc.malloc.hugetlb (set by the user, or by the restart itself), the C library
    is not glibc >= MIN_GLIBC, or the kernel's huge pages are not in "madvise" or "always" mode;
    and in a process that this restart started (RESTARTED_VARIABLE)."""
    if environ.get(SWITCH_VARIABLE, "").strip() == "0" or environ.get(RESTARTED_VARIABLE):
        return None
    tunables = environ.get("GLIBC_TUNABLES", "")
    if "glibc.malloc.hugetlb" in tunables:
        return None
    if glibc is None or glibc < MIN_GLIBC or thp_mode not in ("madvise", "always"):
        return None
    out = dict(environ)
    out["GLIBC_TUNABLES"] = f"{tunables}:{HUGE_PAGES_TUNABLE}" if tunables else HUGE_PAGES_TUNABLE
    out[RESTARTED_VARIABLE] = "1"
    return out


def malloc_pages() -> str:
    """What this process's malloc runs on, for the bench's report: "2 MB huge pages
    (glibc.malloc.hugetlb=1)" where the tunable is set and the kernel's huge pages are on, else
    "4 KB pages" with the reason."""
    tunables = os.environ.get("GLIBC_TUNABLES", "")
    mode = transparent_huge_pages_mode()
    if HUGE_PAGES_TUNABLE in tunables.split(":") and mode in ("madvise", "always"):
        return f"2 MB huge pages ({HUGE_PAGES_TUNABLE})"
    if mode == "always":
        return "2 MB huge pages where the kernel gives them (transparent huge pages always)"
    if os.environ.get(SWITCH_VARIABLE, "").strip() == "0":
        return f"4 KB pages ({SWITCH_VARIABLE}=0)"
    return f"4 KB pages (GLIBC_TUNABLES={tunables!r}, transparent huge pages {mode})"


def restart_with_huge_pages() -> None:
    """Replaces this process by the same command with malloc on huge pages
    (huge_pages_environment), or returns where none is wanted or it cannot: a program read from
    standard input (nothing to start again), an interpreter that cannot be started again
    (``sys.executable`` empty, or the exec fails). Call it first thing in a command line's entry
    point, never in an interactive interpreter or a notebook's kernel (the process is replaced):
    the new process starts from the beginning (``sys.orig_argv``)."""
    environ = huge_pages_environment(os.environ, glibc_version(), transparent_huge_pages_mode())
    if environ is None or not sys.executable or sys.argv[0] in ("", "-"):
        return
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], environ)
    except OSError:
        return
