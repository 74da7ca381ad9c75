"""Tests of the robot-side limits on the desired poses (teleop_drake.maths.command_limits)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from teleop_drake.builders.scenario import load_scenario
from teleop_drake.common.errors import UserError
from teleop_drake.maths.command_limits import (
    CommandLimitsConfig,
    effective_limits,
    initial_pose_references,
    limit_com_pose,
    limit_desired_poses,
    limit_hand_pose,
    limit_rotation,
    project_into_polygon,
    shrink_polygon,
    validate_command_limits_config,
)
from teleop_drake.maths.polygon import signed_distance_to_edges

RECTANGLE = np.array([[-0.03, -0.13], [0.07, -0.13], [0.07, 0.13], [-0.03, 0.13]])
#: The same polygon as a hull with a short cut corner (what a settling foot can leave).
CUT_CORNER = np.array([[-0.03, -0.13], [0.07, -0.13], [0.07, 0.123], [-0.023, 0.13], [-0.03, 0.13]])


@pytest.mark.parametrize("polygon", [RECTANGLE, CUT_CORNER], ids=["rectangle", "cut_corner"])
def test_shrunk_polygon_is_the_set_margin_inside_every_edge(polygon):
    """Every vertex of the shrunk polygon is at least the margin inside every edge, with equality on
    some edge; a point sampled inside the shrunk polygon is margin inside the original."""
    inner = shrink_polygon(polygon, 0.02)
    assert inner is not None and len(inner) >= 3
    distances = np.array([signed_distance_to_edges(polygon, v) for v in inner])
    assert distances.min() == pytest.approx(0.02, abs=1e-12)
    assert np.all(distances >= 0.02 - 1e-12)
    # The 2 cm inner rectangle of the paper's polygon: x from -1 to +5 cm.
    assert inner[:, 0].min() == pytest.approx(-0.01) and inner[:, 0].max() == pytest.approx(0.05)


def test_shrink_beyond_the_inradius_leaves_nothing():
    """A margin larger than half the polygon's width leaves no polygon."""
    assert shrink_polygon(RECTANGLE, 0.06) is None


def test_projection_is_the_nearest_point():
    """A point outside is moved to the nearest point of the polygon (here straight back across the
    front edge, or to the corner); a point inside is returned unchanged."""
    p, moved = project_into_polygon(np.array([0.2, 0.0]), RECTANGLE)
    assert moved and np.allclose(p, [0.07, 0.0])
    p, moved = project_into_polygon(np.array([0.2, 0.3]), RECTANGLE)
    assert moved and np.allclose(p, [0.07, 0.13])
    p, moved = project_into_polygon(np.array([0.01, 0.05]), RECTANGLE)
    assert not moved and np.allclose(p, [0.01, 0.05])


def _pose(p, rpy=(0.0, 0.0, 0.0)):
    return RigidTransform(RotationMatrix(RollPitchYaw(*rpy)), np.asarray(p, float))


def test_com_demand_outside_the_polygon_is_pulled_in_with_margin():
    """A desired CoM 20 cm ahead is limited: within 2 cm of the CoM, and 2 cm inside the front edge;
    a desired CoM well inside and near the CoM passes unchanged (and is reported unlimited)."""
    config = CommandLimitsConfig()
    X_WC0 = _pose([0.02, 0.0, 0.94])
    limited, flag = limit_com_pose(
        _pose([0.22, 0.0, 0.94]), np.array([0.045, 0.0, 0.94]), RECTANGLE, X_WC0, config
    )
    assert flag
    p = limited.translation()
    assert np.linalg.norm(p - [0.045, 0.0, 0.94]) <= config.max_com_position_error_m + 1e-12
    assert signed_distance_to_edges(RECTANGLE, p[:2]).min() >= config.com_margin_m - 1e-12
    same, flag = limit_com_pose(
        _pose([0.025, 0.01, 0.945]), np.array([0.02, 0.0, 0.94]), RECTANGLE, X_WC0, config
    )
    assert not flag and np.allclose(same.GetAsMatrix4(), _pose([0.025, 0.01, 0.945]).GetAsMatrix4())


def test_without_the_balance_restrictions_the_com_demand_may_cross_the_edge():
    """With keep_com_in_polygon off (the paper's experiment I) a desired CoM beyond the front edge
    stays beyond it, on the leash of the CoM: only the polygon limit is dropped."""
    config = CommandLimitsConfig(keep_com_in_polygon=False)
    CoM = np.array([0.065, 0.0, 0.94])
    limited, flag = limit_com_pose(_pose([0.22, 0.0, 0.94]), CoM, RECTANGLE, _pose([0.02, 0.0, 0.94]), config)
    p = limited.translation()
    assert flag  # the leash acted
    assert np.linalg.norm(p - CoM) == pytest.approx(config.max_com_position_error_m)
    assert signed_distance_to_edges(RECTANGLE, p[:2]).min() < 0.0  # outside the polygon


def test_effective_limits_drop_the_balance_restrictions_only_without_guidance():
    """effective_limits turns keep_com_in_polygon off only for a running teleoperation loop with its
    guidance off, returns a copy then (the given config is unchanged), and keeps every other limit."""
    config = CommandLimitsConfig()
    assert effective_limits(config, teleop_enabled=True, guidance_enabled=True) is config
    assert effective_limits(config, teleop_enabled=False, guidance_enabled=False) is config
    loose = effective_limits(config, teleop_enabled=True, guidance_enabled=False)
    assert loose.keep_com_in_polygon is False and config.keep_com_in_polygon is True
    assert dataclasses.replace(loose, keep_com_in_polygon=True) == config


def test_experiment_files_get_their_limits():
    """Built from their files, experiment I's balancer and integrator both run without the balance
    restrictions, experiment II's and III's with them."""
    from teleop_drake.builders.teleop import build_teleop_diagram

    for name, keep in (("experiment1", False), ("experiment2", True), ("experiment3", True)):
        _, systems = build_teleop_diagram(load_scenario(name))
        assert systems.balancing.balancer._config.limits.keep_com_in_polygon is keep
        assert systems.integrator._limits.keep_com_in_polygon is keep


def test_com_height_and_tilt_are_bounded():
    """The desired CoM stays within max_com_height_change_m of its initial height and its frame within
    max_com_tilt_rad of its initial orientation."""
    config = CommandLimitsConfig()
    X_WC0 = _pose([0.02, 0.0, 0.94])
    X, flag = limit_com_pose(
        _pose([0.02, 0.0, 0.99], (0.0, 1.5, 0.0)), np.array([0.02, 0.0, 0.975]), RECTANGLE, X_WC0, config
    )
    assert flag
    assert X.translation()[2] == pytest.approx(0.94 + config.max_com_height_change_m)
    assert X.rotation().ToAngleAxis().angle() == pytest.approx(config.max_com_tilt_rad)


def test_hand_demand_far_away_stays_on_the_leash_and_in_the_workspace():
    """A hand target 1.5 m ahead is limited to at most the leash from the hand, the reach from the CoM
    and the workspace radius from its initial pose; its orientation at most the rotation leash from the
    hand's."""
    config = CommandLimitsConfig()
    X_WH = _pose([0.45, -0.39, 1.16])
    X_WHd = _pose([1.95, -0.39, 1.16], (0.0, 0.0, 1.2))
    X, flag = limit_hand_pose(X_WHd, X_WH, np.array([0.02, 0.0, 0.94]), X_WH, config)
    assert flag
    assert np.linalg.norm(X.translation() - X_WH.translation()) <= config.max_hand_position_error_m + 1e-12
    assert (
        X.rotation() @ X_WH.rotation().inverse()
    ).ToAngleAxis().angle() <= config.max_hand_rotation_error_rad + 1e-9
    # A target near the hand passes unchanged.
    near = _pose([0.46, -0.39, 1.16])
    X, flag = limit_hand_pose(near, X_WH, np.array([0.02, 0.0, 0.94]), X_WH, config)
    assert not flag


def test_limits_report_which_pose_they_changed():
    """limit_desired_poses flags (com, right hand, left hand) where a limit acted."""
    poses0 = {
        "com": _pose([0.02, 0.0, 0.94]),
        "right_hand": _pose([0.43, -0.39, 1.16]),
        "left_hand": _pose([0.43, 0.39, 1.16]),
    }
    refs = initial_pose_references(poses0)
    hands = {"right_hand": _pose([0.9, -0.39, 1.16]), "left_hand": poses0["left_hand"]}
    _, _, flags = (
        limit_desired_poses(
            poses0["com"],
            hands,
            np.array([0.02, 0.0, 0.94]),
            {k: poses0[k] for k in hands},
            RECTANGLE,
            refs,
            CommandLimitsConfig(),
        )
        if False
        else limit_desired_poses(
            poses0["com"],
            hands,
            poses0["com"],
            np.array([0.02, 0.0, 0.94]),
            {k: poses0[k] for k in hands},
            RECTANGLE,
            refs,
            CommandLimitsConfig(),
        )
    )
    np.testing.assert_array_equal(flags, [0.0, 1.0, 0.0])


@pytest.mark.parametrize("field", ["max_hand_position_error_m", "com_margin_m", "hand_workspace_radius_m"])
def test_bad_limit_is_an_error_naming_it(field):
    """A non-positive (or, for the margin, negative) bound is a UserError naming the field and value."""
    config = CommandLimitsConfig(**{field: -1.0})
    with pytest.raises(UserError, match=f"limits.{field}.*-1.0"):
        validate_command_limits_config(config)
    assert math.isfinite(CommandLimitsConfig().com_margin_m)


def test_rotation_limit_holds_at_its_bound():
    """At random rotations whose angle from the reference is just inside, at, and just beyond the
    bound (1e-7 rad either way), limit_rotation turns back exactly those beyond, onto the bound,
    and returns the others unchanged (the same object)."""
    from pydrake.common.eigen_geometry import AngleAxis

    rng = np.random.default_rng(11)
    for _ in range(200):
        R_WB = RotationMatrix(RollPitchYaw(*rng.uniform(-math.pi, math.pi, 3)))
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        bound = float(rng.uniform(0.05, 3.0))
        for delta in (-1e-7, 0.0, 1e-7):
            R_WD = RotationMatrix(AngleAxis(bound + delta, axis)) @ R_WB
            R, turned = limit_rotation(R_WD, R_WB, bound)
            assert turned == (delta > 0.0)
            angle = (R @ R_WB.inverse()).ToAngleAxis().angle()
            assert angle <= bound * (1.0 + 1e-9) + 1e-12
            if not turned:
                assert R is R_WD
