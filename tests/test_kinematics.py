"""Tests of the shared kinematics (teleop_drake.robot.kinematics).

The independent references are Drake's own multibody computations: the CoM
velocity, the bodies' spatial velocities, the gravity generalized forces and
the spatial-velocity Jacobians, evaluated on a plant context at random states.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from teleop_drake.blocks.robot_kinematics import RobotKinematics
from teleop_drake.robot.kinematics import (
    END_EFFECTOR_FRAMES,
    compute_robot_kinematics,
    jacobian_in_paper_coordinates,
    paper_coordinates,
)
from teleop_drake.robot.model import JOINT_NAMES, add_toro, load_keyframe, set_keyframe

N_RANDOM_STATES = 5
#: Sole and hand frames, in the documented order of the end_effector_positions_W port.
PORT_FRAME_ORDER = ("r_sole", "l_sole", "r_hand_point", "l_hand_point")


def _skew(r: np.ndarray) -> np.ndarray:
    """[r]x with [r]x a = r x a, written out here rather than imported."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


@pytest.fixture(scope="module")
def plant():
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    return plant


def _random_state(plant: MultibodyPlant, context, rng: np.random.Generator) -> None:
    """Joint angles uniform within their limits, a random pelvis pose and a random velocity."""
    for name in JOINT_NAMES:
        joint = plant.GetJointByName(name)
        lower = max(joint.position_lower_limits()[0], -np.pi)
        upper = min(joint.position_upper_limits()[0], np.pi)
        joint.set_angle(context, rng.uniform(lower, upper))
    wxyz = rng.normal(size=4)
    X_WP = RigidTransform(RotationMatrix(Quaternion(wxyz / np.linalg.norm(wxyz))), rng.uniform(-1.0, 1.0, 3))
    plant.SetFreeBodyPose(context, plant.GetBodyByName("pelvis"), X_WP)
    plant.SetVelocities(context, rng.normal(size=plant.num_velocities()))


@pytest.fixture(scope="module")
def random_states(plant):
    """(plant context, KinematicsResults) at a few random states."""
    rng = np.random.default_rng(20160501)
    states = []
    for _ in range(N_RANDOM_STATES):
        context = plant.CreateDefaultContext()
        _random_state(plant, context, rng)
        states.append((context, compute_robot_kinematics(plant, context)))
    return states


def test_change_of_coordinates_inverts(random_states):
    """nu = S v and v = S^-1 nu invert each other (S S^-1 = I, and on the actual states)."""
    for _, kin in random_states:
        S, S_inv = kin.S, kin.S_inv
        np.testing.assert_allclose(S @ S_inv, np.eye(31), atol=1e-12)
        np.testing.assert_allclose(S_inv @ S, np.eye(31), atol=1e-12)
        np.testing.assert_allclose(S @ kin.v, kin.nu, atol=1e-12)
        np.testing.assert_allclose(S_inv @ kin.nu, kin.v, atol=1e-12)
        # Only the linear block differs between the two velocity coordinates.
        np.testing.assert_array_equal(kin.nu[:3], kin.v[:3])
        np.testing.assert_array_equal(kin.nu[6:], kin.v[6:])


def test_nu_linear_block_is_com_velocity(plant, random_states):
    """nu[3:6] is the CoM's translational velocity in the world, as Drake computes it."""
    for context, kin in random_states:
        v_WCm = plant.CalcCenterOfMassTranslationalVelocityInWorld(context)
        assert np.linalg.norm(v_WCm) > 0.1  # a moving CoM, so the check has content
        np.testing.assert_allclose(kin.nu[3:6], v_WCm, atol=1e-12)
        np.testing.assert_allclose(kin.v_WCm, v_WCm, atol=1e-12)
        np.testing.assert_allclose(kin.p_WCm, plant.CalcCenterOfMassPositionInWorld(context), atol=1e-12)


def test_com_jacobian_in_nu_is_selector(random_states):
    """In nu coordinates the CoM Jacobian is [0 I 0]: v_WCm = nu[3:6] for every motion."""
    expected = np.zeros((3, 31))
    expected[:, 3:6] = np.eye(3)
    for _, kin in random_states:
        np.testing.assert_allclose(kin.J_Cm_v @ kin.S_inv, expected, atol=1e-12)


def test_end_effector_velocity_in_both_coordinates(plant, random_states):
    """J_nu nu = J_v v = V_WE, the frame origin's spatial velocity from the body's (shifted) velocity."""
    world = plant.world_frame()
    for context, kin in random_states:
        for name, frame_name in END_EFFECTOR_FRAMES.items():
            ee = kin.end_effectors[name]
            frame = plant.GetFrameByName(frame_name)
            body = frame.body()
            X_WB = plant.EvalBodyPoseInWorld(context, body)
            X_WE = plant.CalcRelativeTransform(context, world, frame)
            V_WE = plant.EvalBodySpatialVelocityInWorld(context, body).Shift(
                X_WE.translation() - X_WB.translation()
            )
            expected = V_WE.get_coeffs()
            scale = max(1.0, np.abs(expected).max())
            np.testing.assert_allclose(ee.J_v @ kin.v, expected, atol=1e-11 * scale)
            np.testing.assert_allclose(ee.J_nu @ kin.nu, expected, atol=1e-11 * scale)
            np.testing.assert_allclose(ee.V_WE, expected, atol=1e-11 * scale)
            np.testing.assert_allclose(ee.X_WE.GetAsMatrix4(), X_WE.GetAsMatrix4(), atol=1e-14)
            J_ref = plant.CalcJacobianSpatialVelocity(
                context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world
            )
            np.testing.assert_allclose(ee.J_v, J_ref, atol=1e-14)


def test_first_six_columns_are_the_adjoint(random_states):
    """J_nu[:, :6] = [[I, 0], [-[p_WE - p_WCm]x, I]]: a rigid motion of the CoM frame moves E rigidly."""
    for _, kin in random_states:
        for ee in kin.end_effectors.values():
            r = ee.X_WE.translation() - kin.p_WCm
            Ad = np.block([[np.eye(3), np.zeros((3, 3))], [-_skew(r), np.eye(3)]])
            np.testing.assert_allclose(ee.J_nu[:, :6], Ad, atol=1e-12)
            np.testing.assert_allclose(ee.Ad, Ad, atol=1e-12)
            np.testing.assert_array_equal(ee.Jbar, ee.J_nu[:, 6:])


def test_jacobian_in_paper_coordinates_equals_product(random_states):
    """The S^-1-free formula equals J_v S^-1, for the end effectors' and for arbitrary 6 x 31 Jacobians."""
    rng = np.random.default_rng(7)
    for _, kin in random_states:
        S_inv = paper_coordinates(kin.J_Cm_v)[1]
        for J_v in [ee.J_v for ee in kin.end_effectors.values()] + [rng.normal(size=(6, 31))]:
            np.testing.assert_allclose(
                jacobian_in_paper_coordinates(J_v, kin.J_Cm_v), J_v @ S_inv, atol=1e-12
            )


def test_gravity_acts_on_com_rows_only(plant, random_states):
    """S^-T tau_g = (0, 0, 0, 0, 0, -m g, 0...): gravity is a pure force at the CoM, none on the joints
    (the claim behind paper eq. 7)."""
    for context, kin in random_states:
        tau_g = plant.CalcGravityGeneralizedForces(context)
        weight = plant.CalcTotalMass(context) * 9.81
        assert np.abs(tau_g[6:]).max() > 1.0  # in Drake's coordinates the joints do feel gravity
        tau_g_nu = kin.S_inv.T @ tau_g
        assert np.abs(tau_g_nu[6:]).max() < 1e-9 * np.abs(tau_g).max()
        np.testing.assert_allclose(tau_g_nu[:6], [0, 0, 0, 0, 0, -weight], atol=1e-9 * weight)


def test_kinematics_at_keyframe_feet_flat(plant):
    """At the standing keyframe the soles are flat on the ground at y = -/+0.10 m, the CoM midway between
    them over the default polygon's centroid (x = +2 cm)."""
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, load_keyframe())
    kin = compute_robot_kinematics(plant, context)
    for name, y in (("right_foot", -0.10), ("left_foot", 0.10)):
        X_WS = kin.end_effectors[name].X_WE
        np.testing.assert_allclose(X_WS.translation(), [0.0, y, 0.0], atol=1e-5)
        np.testing.assert_allclose(X_WS.rotation().matrix()[:, 2], [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(kin.p_WCm[:2], [0.02, 0.0], atol=1e-5)
    assert kin.mass_kg == pytest.approx(plant.CalcTotalMass(context))
    np.testing.assert_array_equal(kin.nu, 0.0)


def _assert_same_kinematics(a, b):
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.v, b.v)
    np.testing.assert_allclose(a.nu, b.nu, atol=1e-12)
    np.testing.assert_allclose(a.p_WCm, b.p_WCm, atol=1e-12)
    np.testing.assert_allclose(a.J_Cm_v, b.J_Cm_v, atol=1e-12)
    np.testing.assert_allclose(a.X_WC.GetAsMatrix4(), b.X_WC.GetAsMatrix4(), atol=1e-12)
    np.testing.assert_allclose(a.V_WC, b.V_WC, atol=1e-12)
    assert a.mass_kg == pytest.approx(b.mass_kg, rel=1e-12)
    assert set(a.end_effectors) == set(b.end_effectors)
    for name, ee in a.end_effectors.items():
        other = b.end_effectors[name]
        np.testing.assert_allclose(ee.X_WE.GetAsMatrix4(), other.X_WE.GetAsMatrix4(), atol=1e-12)
        np.testing.assert_allclose(ee.V_WE, other.V_WE, atol=1e-12)
        np.testing.assert_allclose(ee.J_v, other.J_v, atol=1e-12)
        np.testing.assert_allclose(ee.J_nu, other.J_nu, atol=1e-12)


def test_system_outputs_match_plant(plant, random_states):
    """With robot_state fixed, the system's outputs are the kinematics of that state: the CoM and
    the sole and hand positions in the documented order (r_sole, l_sole, r_hand_point, l_hand_point)."""
    system = RobotKinematics(plant)
    context = system.CreateDefaultContext()
    world = plant.world_frame()
    for plant_context, kin in random_states[:2]:
        system.robot_state_input.FixValue(context, plant.GetPositionsAndVelocities(plant_context))
        _assert_same_kinematics(system.robot_kinematics_output.Eval(context), kin)
        np.testing.assert_allclose(
            system.com_position_output.Eval(context),
            plant.CalcCenterOfMassPositionInWorld(plant_context),
            atol=1e-12,
        )
        expected = np.concatenate(
            [
                plant.CalcRelativeTransform(plant_context, world, plant.GetFrameByName(f)).translation()
                for f in PORT_FRAME_ORDER
            ]
        )
        np.testing.assert_allclose(system.end_effector_positions_output.Eval(context), expected, atol=1e-12)


def test_pose_stack_is_the_poses_in_their_order(plant, random_states):
    """KinematicsResults.pose_stack (5, 4, 4), made with the kinematics, is X_WC then the right and
    left soles' and hands' poses, each Drake's own matrix of that frame (the order the balancer, the
    integrator, the polygon and the positions output read it in)."""
    world = plant.world_frame()
    for plant_context, kin in random_states:
        P = kin.pose_stack
        assert P.shape == (5, 4, 4)
        np.testing.assert_array_equal(P[0], kin.X_WC.GetAsMatrix4())
        for k, frame in enumerate(PORT_FRAME_ORDER):
            expected = plant.CalcRelativeTransform(plant_context, world, plant.GetFrameByName(frame))
            np.testing.assert_allclose(P[k + 1], expected.GetAsMatrix4(), rtol=0, atol=1e-15)


def test_system_caches_until_input_changes(plant, random_states):
    """Evaluating twice returns the same cached object; a new robot_state gives a new, recomputed one,
    and leaves the earlier object untouched (no aliasing of the scratch context)."""
    system = RobotKinematics(plant)
    context = system.CreateDefaultContext()
    (ctx_a, kin_a), (ctx_b, kin_b) = random_states[0], random_states[1]
    system.robot_state_input.FixValue(context, plant.GetPositionsAndVelocities(ctx_a))
    first = system.robot_kinematics_output.Eval(context)
    second = system.robot_kinematics_output.Eval(context)
    assert first is second
    q_first = first.q.copy()
    J_first = first.end_effectors["right_hand"].J_v.copy()
    system.robot_state_input.FixValue(context, plant.GetPositionsAndVelocities(ctx_b))
    third = system.robot_kinematics_output.Eval(context)
    assert third is not first
    _assert_same_kinematics(third, kin_b)
    np.testing.assert_allclose(system.com_position_output.Eval(context), kin_b.p_WCm, atol=1e-12)
    # The first result is still the first state's.
    np.testing.assert_array_equal(first.q, q_first)
    np.testing.assert_array_equal(first.end_effectors["right_hand"].J_v, J_first)
    _assert_same_kinematics(first, kin_a)


def test_mass_matrix_in_paper_coordinates_gives_the_kinetic_energy():
    """nu^T M_nu nu / 2, with M_nu = S^-T M S^-1 in the paper's coordinates, equals Drake's kinetic
    energy of the same motion, for random joint positions and velocities."""
    from pydrake.multibody.plant import MultibodyPlant

    from teleop_drake.robot.kinematics import compute_robot_kinematics
    from teleop_drake.robot.model import add_toro, load_keyframe, set_keyframe

    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, load_keyframe())
    rng = np.random.default_rng(11)
    for _ in range(3):
        plant.SetPositions(
            context, plant.GetPositions(context) + np.concatenate([np.zeros(7), 0.1 * rng.normal(size=25)])
        )
        plant.SetVelocities(context, rng.normal(size=31))
        kin = compute_robot_kinematics(plant, context)
        energy = 0.5 * kin.nu @ kin.mass_matrix_nu @ kin.nu
        assert energy == pytest.approx(plant.CalcKineticEnergy(context), rel=1e-9)
