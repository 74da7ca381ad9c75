"""The standing keyframe: feet flat on the ground, CoM over the feet; its file's validation."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from teleop_drake.apps.keyframe import compute_standing_keyframe
from teleop_drake.common.errors import UserError
from teleop_drake.maths.polygon import convex_hull_2d, is_inside
from teleop_drake.robot.model import DEFAULT_KEYFRAME, add_toro, load_keyframe, set_keyframe


@pytest.fixture(scope="module")
def plant_at_keyframe():
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, load_keyframe())
    return plant, context


def _sole_corners_W(plant, context):
    corners = []
    for side in ("r", "l"):
        foot = plant.GetBodyByName(f"{side}_foot")
        X_WF = plant.EvalBodyPoseInWorld(context, foot)
        X_FS = plant.GetFrameByName(f"{side}_sole").GetFixedPoseInBodyFrame()
        for sx in (-0.10, 0.10):
            for sy in (-0.05, 0.05):
                corners.append(X_WF @ (X_FS @ np.array([sx, sy, 0.0])))
    return np.array(corners)


def test_sole_corners_on_the_ground(plant_at_keyframe):
    """At the keyframe all eight sole corners are within 1 mm of the ground plane z = 0."""
    plant, context = plant_at_keyframe
    corners = _sole_corners_W(plant, context)
    assert np.abs(corners[:, 2]).max() < 1e-3


def test_com_projection_inside_feet(plant_at_keyframe):
    """The CoM's ground projection is inside the convex hull of the feet, midway between them."""
    plant, context = plant_at_keyframe
    corners = _sole_corners_W(plant, context)
    hull = convex_hull_2d(corners[:, :2])
    p_WCm = plant.CalcCenterOfMassPositionInWorld(context)
    assert is_inside(hull, p_WCm[:2], margin=0.04)
    assert p_WCm[1] == pytest.approx(corners[:, 1].mean(), abs=1e-3)


def test_keyframe_pose_is_knees_bent_arms_forward(plant_at_keyframe):
    """Knees are bent and both hands are in front of the torso, above the pelvis."""
    plant, context = plant_at_keyframe
    kf = load_keyframe()
    assert kf.joint_positions_rad["r_knee"] > 0.3 and kf.joint_positions_rad["l_knee"] > 0.3
    p_WP = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("pelvis")).translation()
    for side in ("r", "l"):
        p_WH = plant.CalcRelativeTransform(
            context, plant.world_frame(), plant.GetFrameByName(f"{side}_hand_point")
        ).translation()
        assert p_WH[0] - p_WP[0] > 0.3
        assert p_WH[2] > p_WP[2]


def test_committed_keyframe_matches_solver():
    """The committed keyframe file is what compute_standing_keyframe() solves for."""
    solved = compute_standing_keyframe()
    committed = load_keyframe(DEFAULT_KEYFRAME)
    np.testing.assert_allclose(solved.pelvis_position_m, committed.pelvis_position_m, atol=1e-6)
    assert solved.joint_positions_rad.keys() == committed.joint_positions_rad.keys()
    for name, value in solved.joint_positions_rad.items():
        assert committed.joint_positions_rad[name] == pytest.approx(value, abs=1e-6)


def test_paper_keyframe_centres_the_com_over_the_paper_polygon():
    """The experiments' keyframe: feet flat at the same places, CoM projection at x = +2 cm (the centre
    of the paper's polygon from -3 to +7 cm), and it is what the solver gives."""
    from teleop_drake.apps.keyframe import PAPER_COM_X_M, PAPER_KEYFRAME

    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, load_keyframe(PAPER_KEYFRAME))
    corners = _sole_corners_W(plant, context)
    assert np.abs(corners[:, 2]).max() < 1e-3
    np.testing.assert_allclose(corners[:, :2].mean(axis=0), [0.0, 0.0], atol=1e-6)
    p_WCm = plant.CalcCenterOfMassPositionInWorld(context)
    np.testing.assert_allclose(p_WCm[:2], [PAPER_COM_X_M, 0.0], atol=1e-4)
    solved = compute_standing_keyframe(com_x_m=PAPER_COM_X_M)
    np.testing.assert_allclose(
        solved.pelvis_position_m, load_keyframe(PAPER_KEYFRAME).pelvis_position_m, atol=1e-6
    )


def test_missing_keyframe_file(tmp_path):
    """A missing keyframe file is a UserError that names the file."""
    with pytest.raises(UserError, match="nope.yaml"):
        load_keyframe(tmp_path / "nope.yaml")


def test_malformed_keyframe_file(tmp_path):
    """A keyframe file that is not a keyframe is a UserError that names the file."""
    path = tmp_path / "bad.yaml"
    path.write_text("pelvis_position_m: [0, 0\njoint_positions_rad: 3\n")
    with pytest.raises(UserError, match="bad.yaml"):
        load_keyframe(path)
    path.write_text("pelvis_position_m: [0, 0]\n")
    with pytest.raises(UserError, match="pelvis_position_m"):
        load_keyframe(path)


def test_unknown_joint_in_keyframe(tmp_path):
    """An unknown joint name in a keyframe is a UserError naming that joint."""
    path = tmp_path / "kf.yaml"
    path.write_text("joint_positions_rad:\n  r_knees: 0.5\n")
    with pytest.raises(UserError, match="r_knees"):
        load_keyframe(path)


def test_joint_outside_limits_in_keyframe(plant_at_keyframe, tmp_path):
    """A keyframe angle outside its joint's limits is a UserError naming the joint and value."""
    plant, context = plant_at_keyframe
    path = tmp_path / "kf.yaml"
    path.write_text("joint_positions_rad:\n  r_knee: -1.0\n")
    with pytest.raises(UserError, match=r"r_knee = -1\.0"):
        set_keyframe(plant, plant.CreateDefaultContext(), load_keyframe(path))


def test_standing_keyframe_puts_the_com_over_the_default_polygon_centroid(plant_at_keyframe):
    """The default keyframe's CoM projects onto the centroid of the default stance's support polygon
    (the same margin to the front and back edges), within 1 mm."""
    from teleop_drake.builders.scenario import StanceConfig
    from teleop_drake.maths.compliance import GRAVITY_M_S2
    from teleop_drake.maths.polygon import FootContact, polygon_centroid, support_polygon

    plant, context = plant_at_keyframe
    stance = StanceConfig()
    feet = [
        FootContact(f.x_m, f.y_m, f.yaw_rad, f.cop_x_min_m, f.cop_x_max_m, f.cop_y_min_m, f.cop_y_max_m)
        for f in (stance.right_foot, stance.left_foot)
    ]
    weight = plant.CalcTotalMass(context) * GRAVITY_M_S2
    centroid = polygon_centroid(support_polygon(feet, 50.0, weight))
    np.testing.assert_allclose(plant.CalcCenterOfMassPositionInWorld(context)[:2], centroid, atol=1e-3)


def test_a_keyframe_file_outside_the_limits_names_the_file_and_line(tmp_path):
    """A keyframe file with a joint beyond its limit, given to a scenario run, is an error naming
    the file, the joint's line, the value and the limits."""
    from teleop_drake.builders.plant import build_standing_diagram

    lines = DEFAULT_KEYFRAME.read_text().splitlines()
    number = next(i for i, line in enumerate(lines) if line.strip().startswith("r_knee:"))
    lines[number] = "  r_knee: 9.0"
    path = tmp_path / "bad_keyframe.yaml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        UserError,
        match=rf"bad_keyframe\.yaml: line {number + 1}: joint_positions_rad\.r_knee = 9\.0 is outside",
    ):
        build_standing_diagram(keyframe=path)
