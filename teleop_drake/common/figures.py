"""Figures for files: matplotlib Figures not attached to pyplot, so that drawing them changes no
backend (a notebook's inline plots keep working)."""

from __future__ import annotations


def new_figure(**kwargs):
    """A matplotlib Figure (its keyword arguments) with no pyplot state."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def default_colors() -> list[str]:
    """matplotlib's colour cycle."""
    import matplotlib

    return matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
