"""Tests for teleop_drake.maths.camera_framing: the framed points are in view, tightly."""

from __future__ import annotations

import numpy as np
import pytest

from teleop_drake.maths.camera_framing import (
    MESHCAT_VERTICAL_FIELD_OF_VIEW_RAD,
    camera_basis,
    framing_camera_pose,
)


def view_angles(points_W, p_WC, p_WT):
    """tan of each point's angle off the view axis, horizontally and vertically, and its depth."""
    forward, right, up = camera_basis(p_WC - p_WT)
    relative = points_W - p_WC
    depth = relative @ forward
    return (relative @ right) / depth, (relative @ up) / depth, depth


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("aspect", [0.6, 4.0 / 3.0, 16.0 / 9.0])
def test_every_point_is_in_view_and_one_is_at_the_margin(seed, aspect):
    """Random point clouds and view directions: every point is in front of the camera and
    inside both fields of view (shrunk by the margin); the fit is tight, one point is at
    the margin's edge in one of them."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-1.0, 1.0, (20, 3)) * [0.6, 0.4, 0.9] + [0.3, 0.0, 0.6]
    direction = rng.normal(size=3)
    direction[2] = abs(direction[2]) + 0.2
    margin = 1.3
    p_WC, p_WT = framing_camera_pose(points, view_direction_W=direction, aspect_ratio=aspect, margin=margin)
    np.testing.assert_allclose(
        (p_WC - p_WT) / np.linalg.norm(p_WC - p_WT), direction / np.linalg.norm(direction)
    )
    tan_h, tan_v, depth = view_angles(points, p_WC, p_WT)
    tan_vertical = np.tan(0.5 * MESHCAT_VERTICAL_FIELD_OF_VIEW_RAD)
    tan_horizontal = tan_vertical * aspect
    assert np.all(depth > 0)
    used = np.maximum(np.abs(tan_h) / tan_horizontal, np.abs(tan_v) / tan_vertical) * margin
    assert used.max() == pytest.approx(1.0, abs=1e-9)


def test_the_target_centres_the_extent_across_the_view():
    """Points symmetric about a point across the view have that point as the target."""
    centre = np.array([0.2, -0.1, 0.7])
    forward, right, up = camera_basis(np.array([0.5, -1.0, 0.65]))
    points = centre + np.array([s * 0.4 * right + t * 0.3 * up for s in (-1, 1) for t in (-1, 1)])
    _, p_WT = framing_camera_pose(points, view_direction_W=np.array([0.5, -1.0, 0.65]))
    np.testing.assert_allclose(p_WT, centre, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"points_W": np.zeros((0, 3))}, "points_W"),
        ({"points_W": np.array([[0.0, np.nan, 0.0]])}, "points_W"),
        ({"view_direction_W": np.zeros(3)}, "view_direction_W"),
        ({"view_direction_W": np.array([0.0, 0.0, 1.0])}, "view_direction_W"),
        ({"vertical_field_of_view_rad": 0.0}, "vertical_field_of_view_rad"),
        ({"aspect_ratio": -1.0}, "aspect_ratio"),
        ({"margin": 0.5}, "margin"),
    ],
)
def test_bad_input_names_the_field(kwargs, field):
    """Each bad argument is refused with its name in the message."""
    arguments = {"points_W": np.eye(3)} | kwargs
    with pytest.raises(ValueError, match=field):
        framing_camera_pose(**arguments)
