"""Helpers for the notebooks in ``notebooks/``: short run lengths when they are executed under test.

The test suite (``tests/test_notebooks.py``) executes every notebook with the
environment variable ``TELEOP_DRAKE_NOTEBOOK_QUICK=1``; a notebook asks
:func:`quick_mode` or :func:`duration` how long to simulate, so that the same
notebook runs the full experiment by hand and a fraction of a second under test.
"""

from __future__ import annotations

import os

#: The environment variable that switches the notebooks to quick mode when it is "1".
QUICK_ENV_VAR = "TELEOP_DRAKE_NOTEBOOK_QUICK"


def quick_mode() -> bool:
    """True when the notebook runs under test (``TELEOP_DRAKE_NOTEBOOK_QUICK`` is "1")."""
    return os.environ.get(QUICK_ENV_VAR, "") == "1"


def duration(full_s: float, quick_s: float) -> float:
    """A simulated duration, s: ``quick_s`` in quick mode (under test), else ``full_s``."""
    return float(quick_s if quick_mode() else full_s)
