"""Tests for the Meshcat teleoperation drawing (teleop_drake.blocks.teleop_visualizer): the
cue arrows show the cue force's direction and size."""

from __future__ import annotations

import numpy as np
import pytest
from meshcat_scene import packed_transform, scene_property
from pydrake.geometry import Meshcat

from teleop_drake.blocks.teleop_visualizer import ARROW_M_PER_N, TeleopVisualizer, rotation_z_to
from teleop_drake.common.meshcat_lifetime import new_meshcat


@pytest.fixture(scope="module")
def meshcat() -> Meshcat:
    return new_meshcat()


def drawn(meshcat, force_right, force_left=(0.0, 0.0, 0.0), prefix="teleop_test"):
    system = TeleopVisualizer(meshcat, prefix=prefix)
    context = system.CreateDefaultContext()
    system.desired_positions_input.FixValue(context, [0.0, 0.0, 0.9, 0.4, -0.2, 1.0, 0.4, 0.2, 1.0])
    handles = np.array([0.45, -0.2, 1.0, 0.45, 0.2, 1.0])
    system.handle_positions_input.FixValue(context, handles)
    system.handle_quaternions_input.FixValue(context, [1.0, 0, 0, 0, 1.0, 0, 0, 0])
    force = np.zeros(12)
    force[3:6], force[9:12] = force_right, force_left
    system.feedback_force_input.FixValue(context, force)
    system.ForcedPublish(context)
    return system, handles


@pytest.mark.parametrize("force", [(-14.0, 0.0, 0.0), (3.0, -4.0, 12.0), (0.0, 0.0, -2.0)])
def test_the_arrow_starts_at_the_handle_along_the_force_and_scales_with_it(meshcat, force):
    """The arrow starts at the handle, its z axis is along f, its shaft is ARROW_M_PER_N |f| long
    and its head sits at the shaft's end."""
    drawn(meshcat, force)
    f = np.array(force)
    X = packed_transform(meshcat, "/teleop_test/cue/right")
    np.testing.assert_allclose(X[:3, 3], [0.45, -0.2, 1.0], atol=1e-12)
    np.testing.assert_allclose(X[:3, 2], f / np.linalg.norm(f), atol=1e-12)
    scale = scene_property(meshcat, "/teleop_test/cue/right/length", "scale")
    np.testing.assert_allclose(scale, [1.0, 1.0, ARROW_M_PER_N * np.linalg.norm(f)], rtol=1e-12)
    tip = packed_transform(meshcat, "/teleop_test/cue/right/tip")
    np.testing.assert_allclose(tip[:3, 3], [0.0, 0.0, ARROW_M_PER_N * np.linalg.norm(f)], rtol=1e-12)
    assert scene_property(meshcat, "/teleop_test/cue/right/tip", "visible") is True


def test_no_force_draws_no_head(meshcat):
    """With no cue force the arrow has no length to speak of and its head is hidden."""
    drawn(meshcat, (0.0, 0.0, 0.0), prefix="teleop_test_zero")
    scale = scene_property(meshcat, "/teleop_test_zero/cue/right/length", "scale")
    assert scale[2] < 1e-3
    assert scene_property(meshcat, "/teleop_test_zero/cue/right/tip", "visible") is False


@pytest.mark.parametrize("direction", [(1, 0, 0), (0, 0, -1), (0, 0, 1), (0.3, -0.4, 0.1)])
def test_rotation_z_to_takes_z_onto_the_direction(direction):
    """rotation_z_to(d) maps the z axis onto d / |d| (antiparallel case included)."""
    d = np.array(direction, dtype=float)
    R = rotation_z_to(d).matrix()
    np.testing.assert_allclose(R @ [0, 0, 1], d / np.linalg.norm(d), atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
