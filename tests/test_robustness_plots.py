"""Tests for teleop_drake.analysis.robustness_plots: the maps show what held and what did not."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from teleop_drake.analysis.robustness_plots import (
    FAIL_COLOUR,
    PASS_COLOUR,
    pass_fail_map,
    plot_push_envelope,
)


def colour_share(png, colour: str) -> float:
    image = imread(png)[..., :3]
    return float(np.mean(np.all(np.abs(image - np.array(to_rgb(colour))) < 0.02, axis=-1)))


@pytest.mark.parametrize("held", [1, 2, 3])
def test_the_map_is_green_where_it_held_and_red_where_not(tmp_path, held):
    """A 1 x 4 map with ``held`` cells passing: green and red areas in proportion held : 4 - held."""
    ok = np.array([[k < held for k in range(4)]])
    png = pass_fail_map(ok, [1, 2, 3, 4], [0], x_label="x", y_label="y", title="t", path=tmp_path / "m.png")
    green, red = colour_share(png, PASS_COLOUR), colour_share(png, FAIL_COLOUR)
    assert green > 0 and red > 0
    assert green / red == pytest.approx(held / (4 - held), rel=0.1)


def test_all_held_draws_no_red(tmp_path):
    """A map where everything held has no red in it."""
    png = pass_fail_map(
        np.ones((2, 2), bool), [1, 2], [1, 2], x_label="x", y_label="y", title="t", path=tmp_path / "m.png"
    )
    assert colour_share(png, FAIL_COLOUR) == 0.0 and colour_share(png, PASS_COLOUR) > 0.1


def test_push_envelope_plot_is_written(tmp_path):
    """The polar plot of an envelope and its bound is written as a PNG."""
    envelope = {d: 100.0 + d / 3 for d in range(0, 360, 45)}
    png = plot_push_envelope(envelope, {d: 120.0 for d in envelope}, tmp_path / "p.png", "stand")
    assert imread(png).shape[0] > 300
