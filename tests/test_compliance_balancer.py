"""Tests of the compliance balancer (teleop_drake.blocks.compliance_balancer).

The physical check is static equilibrium in Drake's own coordinates: with the
balancer's joint torques and the QP's foot wrenches, gravity is balanced in all
31 equations (tau_g + B u + sum_k J_v,k^T F_k = 0), computed from the plant's
gravity forces, actuation matrix and Jacobians.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from random_states import set_random_posture

from teleop_drake.blocks.compliance_balancer import ComplianceBalancer
from teleop_drake.common.errors import UserError
from teleop_drake.maths.compliance import (
    BalancerConfig,
    compliance_wrench,
    compute_balancer_command,
    make_wrench_qp,
    null_space_direction,
    rotation_error_W,
    validate_balancer_config,
)
from teleop_drake.maths.rotations import pose_to_vector
from teleop_drake.maths.wrench_distribution import CopRectangle, WrenchDistributionQP
from teleop_drake.robot.kinematics import FEET, HANDS, compute_robot_kinematics
from teleop_drake.robot.model import actuated_joint_indices, add_toro, load_keyframe, set_keyframe

G = 9.81
PAPER_COPS = [CopRectangle(-0.03, 0.07, -0.05, 0.05), CopRectangle(-0.03, 0.07, -0.05, 0.05)]


@functools.cache
def _robot_at(yaw_deg: float) -> dict:
    """The plant at the standing keyframe turned by yaw_deg about the world z axis, its kinematics and
    the actuator data (the turn makes the sole frames' wrenches differ from the world's)."""
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, load_keyframe())
    pelvis = plant.GetBodyByName("pelvis")
    X_WP = plant.EvalBodyPoseInWorld(context, pelvis)
    plant.SetFreeBodyPose(
        context, pelvis, RigidTransform(RotationMatrix.MakeZRotation(math.radians(yaw_deg))) @ X_WP
    )
    kin = compute_robot_kinematics(plant, context)
    _, v_idx = actuated_joint_indices(plant)
    limits = np.array([plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()])
    return {"plant": plant, "context": context, "kin": kin, "v_idx": v_idx, "limits": limits}


@pytest.fixture(scope="module")
def robot():
    return _robot_at(0.0)


def _make_qp(config: BalancerConfig) -> WrenchDistributionQP:
    return make_wrench_qp(config, PAPER_COPS)


def _command(robot, q_posture=None, X_WCd=None, config=None):
    kin = robot["kin"]
    config = config or BalancerConfig()
    return compute_balancer_command(
        kin,
        kin.X_WC if X_WCd is None else X_WCd,
        {h: kin.end_effectors[h].X_WE for h in HANDS},
        config,
        _make_qp(config),
        kin.q[7:] if q_posture is None else q_posture,
        robot["limits"],
        robot["v_idx"],
    )


# ----------------------------------------------------------------------------- spring-dampers


def test_rotation_error_zero_for_equal_rotations():
    """The rotation error between a rotation and itself is zero."""
    R = RotationMatrix(RollPitchYaw(0.3, -0.5, 1.2))
    np.testing.assert_allclose(rotation_error_W(R, R), 0.0, atol=1e-12)


@pytest.mark.parametrize("theta", [0.4, -0.4, 2.5])
def test_rotation_error_of_world_yaw(theta):
    """For R_WD = R_z(theta) R_WB the error is theta about the world z axis: (0, 0, theta)."""
    R_WB = RotationMatrix(RollPitchYaw(0.3, -0.5, 1.2))
    R_WD = RotationMatrix.MakeZRotation(theta) @ R_WB
    np.testing.assert_allclose(rotation_error_W(R_WD, R_WB), [0.0, 0.0, theta], atol=1e-12)
    # And about another world axis: a tilt about x.
    R_WD = RotationMatrix.MakeXRotation(theta) @ R_WB
    np.testing.assert_allclose(rotation_error_W(R_WD, R_WB), [theta, 0.0, 0.0], atol=1e-12)


def _gains():
    return {
        "rotational_stiffness": np.array([800.0, 700.0, 400.0]),
        "rotational_damping": np.array([80.0, 70.0, 40.0]),
        "stiffness": np.array([3000.0, 2500.0, 2000.0]),
        "damping": np.array([750.0, 600.0, 500.0]),
    }


def test_compliance_wrench_at_rest_is_zero():
    """At the desired pose with zero velocity the spring-damper applies no wrench."""
    X = RigidTransform(RollPitchYaw(0.1, 0.2, 0.3), [0.1, -0.2, 0.9])
    np.testing.assert_allclose(compliance_wrench(X, X, np.zeros(6), **_gains()), 0.0, atol=1e-12)


def test_compliance_wrench_spring_and_damper():
    """A displacement of B by -dx from D pulls B along +x with f = K dx; a velocity gives -D v."""
    g = _gains()
    X_WD = RigidTransform(RollPitchYaw(0.1, 0.2, 0.3), [0.1, -0.2, 0.9])
    dx = 0.02
    X_WB = RigidTransform(X_WD.rotation(), X_WD.translation() - [dx, 0.0, 0.0])
    np.testing.assert_allclose(
        compliance_wrench(X_WD, X_WB, np.zeros(6), **g), [0, 0, 0, g["stiffness"][0] * dx, 0, 0], atol=1e-10
    )
    V = np.array([0.5, -0.2, 0.1, 0.3, 0.4, -0.6])
    expected = -np.concatenate([g["rotational_damping"] * V[:3], g["damping"] * V[3:]])
    np.testing.assert_allclose(compliance_wrench(X_WD, X_WD, V, **g), expected, atol=1e-10)
    # A small rotation about world y gives a restoring torque K_rot theta about y.
    theta = 0.01
    X_WB = RigidTransform(RotationMatrix.MakeYRotation(-theta) @ X_WD.rotation(), X_WD.translation())
    np.testing.assert_allclose(
        compliance_wrench(X_WD, X_WB, np.zeros(6), **g),
        [0, g["rotational_stiffness"][1] * theta, 0, 0, 0, 0],
        atol=1e-10,
    )


# ----------------------------------------------------------------------------- null space


def test_null_space_direction_one_dimensional():
    """For a random 24 x 25 matrix J the direction n satisfies J n = 0 and |n| = 1, and agrees up to
    sign with the null space of a QR decomposition of J^T and with the SVD's."""
    rng = np.random.default_rng(5)
    for _ in range(5):
        J = rng.normal(size=(24, 25))
        n = null_space_direction(J)
        assert n.shape == (25, 1)
        assert np.linalg.norm(J @ n) < 1e-10 * np.linalg.norm(J)
        assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-12)
        Q, _ = np.linalg.qr(J.T, mode="complete")
        assert abs(float(n[:, 0] @ Q[:, 24])) == pytest.approx(1.0, abs=1e-10)
        n_svd = np.linalg.svd(J)[2][-1]
        assert abs(float(n[:, 0] @ n_svd)) == pytest.approx(1.0, abs=1e-10)


def test_null_space_direction_qr_fallback():
    """When the fast solve is singular (the pivot column does not take part in the null motion: here two
    equal columns 1 and 2, whose null vector is (e_1 - e_2)/sqrt 2) the QR fallback still finds it."""
    rng = np.random.default_rng(9)
    J = rng.normal(size=(24, 25))
    J[:, 2] = J[:, 1]
    n = null_space_direction(J, pivot=0)[:, 0]
    expected = np.zeros(25)
    expected[1], expected[2] = 1.0 / math.sqrt(2.0), -1.0 / math.sqrt(2.0)
    assert abs(float(n @ expected)) == pytest.approx(1.0, abs=1e-9)
    assert np.linalg.norm(J @ n) < 1e-10 * np.linalg.norm(J)


def test_null_space_two_dimensional():
    """For a 23 x 25 matrix it returns 2 orthonormal columns spanning J's null space."""
    rng = np.random.default_rng(8)
    J = rng.normal(size=(23, 25))
    N = null_space_direction(J)
    assert N.shape == (25, 2)
    np.testing.assert_allclose(N.T @ N, np.eye(2), atol=1e-12)
    assert np.linalg.norm(J @ N) < 1e-10 * np.linalg.norm(J)
    # The same subspace as the SVD's: the projectors agree.
    V = np.linalg.svd(J)[2][-2:].T
    np.testing.assert_allclose(N @ N.T, V @ V.T, atol=1e-10)


# ----------------------------------------------------------------------------- the balancer's law


@pytest.mark.parametrize("yaw_deg", [0.0, 30.0])
def test_keyframe_static_equilibrium(yaw_deg):
    """At the keyframe (also turned 30 deg about z), desired = current poses:
    tau_g + B u + sum_k J_v,k^T F_k,W = 0 in all 31 rows (the torques hold the robot up with exactly
    the QP's foot wrenches), the feet carry m g, and F_W is F_S rotated by R_WS."""
    robot = _robot_at(yaw_deg)
    plant, context, kin = robot["plant"], robot["context"], robot["kin"]
    command = _command(robot)
    assert command.qp_status == 0
    assert command.saturated == 0
    np.testing.assert_array_equal(command.joint_torques, command.joint_torques_unclipped)
    tau_g = plant.CalcGravityGeneralizedForces(context)
    B = plant.MakeActuationMatrix()
    total = tau_g + B @ command.joint_torques
    for k, foot in enumerate(FEET):
        total += kin.end_effectors[foot].J_v.T @ command.F_feet_W[6 * k : 6 * k + 6]
    weight = kin.mass_kg * G
    assert np.abs(tau_g).max() > 0.5 * weight  # gravity is large in Drake's coordinates
    assert np.abs(total).max() < 1e-6 * weight
    assert command.F_feet_W[5] + command.F_feet_W[11] == pytest.approx(weight, rel=1e-6)
    for k, foot in enumerate(FEET):
        R_WS = kin.end_effectors[foot].X_WE.rotation().matrix()
        F_S = command.F_feet_S[6 * k : 6 * k + 6]
        expected = np.concatenate([R_WS @ F_S[:3], R_WS @ F_S[3:]])
        np.testing.assert_allclose(command.F_feet_W[6 * k : 6 * k + 6], expected, atol=1e-9 * weight)
    np.testing.assert_allclose(command.F_c, 0.0, atol=1e-9)
    np.testing.assert_allclose(command.W_hands, 0.0, atol=1e-9)


def test_turned_robot_same_torques():
    """Turning the whole robot about the vertical changes neither the joint torques nor the sole-frame
    foot wrenches (gravity is invariant under the turn)."""
    straight, turned = _command(_robot_at(0.0)), _command(_robot_at(30.0))
    np.testing.assert_allclose(turned.joint_torques, straight.joint_torques, atol=1e-6)
    np.testing.assert_allclose(turned.F_feet_S, straight.F_feet_S, atol=1e-6)


@pytest.mark.parametrize("yaw_deg", [0.0, 30.0])
def test_com_offset_net_force_is_the_spring(yaw_deg):
    """With the desired CoM 2 mm ahead (world x; the robot also turned 30 deg), the net generalized force
    of gravity, torques and foot wrenches is the CoM spring's wrench alone:
    tau_g + B u + sum_k J_v,k^T F_k = J_C^T F_c, J_C = [J_w; J_Cm] mapping v to [w_WP; v_WCm]
    (the closed loop M nu_dot = [F_c; 0] at rest)."""
    robot = _robot_at(yaw_deg)
    plant, context, kin = robot["plant"], robot["context"], robot["kin"]
    dx = 0.002  # small enough that the CoP shift (h K dx / m g, ~8 mm) stays inside the rectangles
    X_WCd = RigidTransform(kin.X_WC.rotation(), kin.p_WCm + [dx, 0.0, 0.0])
    command = _command(robot, X_WCd=X_WCd)
    assert command.qp_status == 0 and command.saturated == 0
    np.testing.assert_allclose(
        command.F_c, [0, 0, 0, BalancerConfig().com_stiffness_N_per_m[0] * dx, 0, 0], atol=1e-9
    )
    weight = kin.mass_kg * G
    assert np.abs(command.residual).max() < 1e-4 * weight
    J_C = np.vstack([np.hstack([np.eye(3), np.zeros((3, 28))]), kin.J_Cm_v])
    total = plant.CalcGravityGeneralizedForces(context) + plant.MakeActuationMatrix() @ command.joint_torques
    for k, foot in enumerate(FEET):
        total += kin.end_effectors[foot].J_v.T @ command.F_feet_W[6 * k : 6 * k + 6]
    np.testing.assert_allclose(total, J_C.T @ (command.F_c + command.residual), atol=1e-6 * weight)
    np.testing.assert_allclose(total, J_C.T @ command.F_c, atol=1e-3 * weight)
    # The feet's horizontal forces push the CoM forward, with the CoPs moved back to balance the moment.
    assert command.F_feet_W[3] + command.F_feet_W[9] == pytest.approx(command.F_c[3], rel=1e-3)
    at_rest = _command(robot)
    cop_shift = -command.F_feet_S[1] / command.F_feet_S[5] + at_rest.F_feet_S[1] / at_rest.F_feet_S[5]
    assert cop_shift < -0.005


def test_posture_term_changes_no_end_effector_wrench(robot):
    """A posture error changes the joint torques only by d in the null space of the end-effector tasks:
    d = N N^T d, and the least-squares end-effector wrench that would produce d, pinv(Jbar^T) d, is 0."""
    plant, kin = robot["plant"], robot["kin"]
    rng = np.random.default_rng(12)
    q_posture = kin.q[7:] + rng.uniform(-0.1, 0.1, 25)
    without = _command(robot)
    with_error = _command(robot, q_posture=q_posture)
    # Back to the plant's joint velocity order, the order of Jbar's columns.
    d = (
        plant.MakeActuationMatrix() @ (with_error.joint_torques_unclipped - without.joint_torques_unclipped)
    )[6:]
    assert np.linalg.norm(d) > 1e-2  # the posture term did act
    Jbar_stack = np.vstack([kin.end_effectors[name].Jbar for name in FEET + HANDS])
    N = null_space_direction(Jbar_stack)
    np.testing.assert_allclose(N @ (N.T @ d), d, atol=1e-9 * np.linalg.norm(d))
    pinv_T = np.linalg.pinv(Jbar_stack.T)
    assert np.linalg.norm(pinv_T @ d) < 1e-9 * np.linalg.norm(pinv_T, 2) * np.linalg.norm(d)
    # The QP's foot wrenches are untouched.
    np.testing.assert_allclose(with_error.F_feet_S, without.F_feet_S, atol=1e-9)


# ----------------------------------------------------------------------------- the system


def _initial_poses(kin, com_offset_m=(0.0, 0.0, 0.0)):
    return {
        "desired_com_pose": RigidTransform(kin.X_WC.rotation(), kin.p_WCm + np.asarray(com_offset_m)),
        "desired_right_hand_pose": kin.end_effectors["right_hand"].X_WE,
        "desired_left_hand_pose": kin.end_effectors["left_hand"].X_WE,
    }


def _fix_inputs(balancer, context, kin, poses):
    """The kinematics, and the desired poses (RigidTransforms) as the 7-vectors the ports take."""
    balancer.robot_kinematics_input.FixValue(context, AbstractValue.Make(kin))
    for name, X in poses.items():
        balancer.GetInputPort(name).FixValue(context, pose_to_vector(X))


def test_system_torques_within_limits(robot):
    """The system's joint_torques has 25 entries within the effort limits, equal to the pure law's."""
    kin = robot["kin"]
    poses = _initial_poses(kin)
    balancer = ComplianceBalancer(robot["plant"], BalancerConfig(), PAPER_COPS, kin.q[7:], poses)
    context = balancer.CreateDefaultContext()
    _fix_inputs(balancer, context, kin, poses)
    u = balancer.joint_torques_output.Eval(context)
    assert u.shape == (25,)
    assert np.all(np.abs(u) <= robot["limits"])
    np.testing.assert_allclose(u, _command(robot).joint_torques, atol=1e-6)
    np.testing.assert_array_equal(balancer.desired_pose_invalid_output.Eval(context), [0.0, 0.0, 0.0])
    assert balancer.qp_status_output.Eval(context)[0] == 0.0


def test_system_holds_last_valid_pose_on_nan(robot):
    """A NaN desired CoM pose is flagged (desired_pose_invalid = [1, 0, 0]) and the held (initial) pose
    is used: the torques equal those with the initial pose as input, not those with the current pose."""
    kin = robot["kin"]
    initial = _initial_poses(kin, com_offset_m=(0.01, 0.0, 0.0))
    balancer = ComplianceBalancer(robot["plant"], BalancerConfig(), PAPER_COPS, kin.q[7:], initial)

    held_context = balancer.CreateDefaultContext()
    _fix_inputs(balancer, held_context, kin, initial)
    u_held = balancer.joint_torques_output.Eval(held_context)

    current_context = balancer.CreateDefaultContext()
    _fix_inputs(balancer, current_context, kin, _initial_poses(kin))
    u_current = balancer.joint_torques_output.Eval(current_context)
    assert np.abs(u_held - u_current).max() > 0.1  # the held pose matters

    nan_context = balancer.CreateDefaultContext()
    nan_poses = dict(_initial_poses(kin))
    nan_poses["desired_com_pose"] = RigidTransform(kin.X_WC.rotation(), [math.nan, 0.0, 0.9])
    _fix_inputs(balancer, nan_context, kin, nan_poses)
    np.testing.assert_array_equal(balancer.desired_pose_invalid_output.Eval(nan_context), [1.0, 0.0, 0.0])
    # A zero quaternion has no orientation, nor has one whose squared length overflows: held too.
    for quaternion in (np.zeros(4), np.array([1e200, 1e200, 0.0, 0.0])):
        context = balancer.CreateDefaultContext()
        _fix_inputs(balancer, context, kin, _initial_poses(kin))
        balancer.desired_com_pose_input.FixValue(context, np.r_[kin.p_WCm, quaternion])
        np.testing.assert_array_equal(balancer.desired_pose_invalid_output.Eval(context), [1.0, 0.0, 0.0])
        np.testing.assert_allclose(balancer.joint_torques_output.Eval(context), u_held, atol=1e-6)
    u_nan = balancer.joint_torques_output.Eval(nan_context)
    assert np.all(np.isfinite(u_nan))
    np.testing.assert_allclose(u_nan, u_held, atol=1e-6)
    np.testing.assert_allclose(
        balancer.desired_positions_output.Eval(nan_context)[:3],
        initial["desired_com_pose"].translation(),
        atol=1e-12,
    )


def test_validate_rejects_non_positive_gain():
    """A non-positive entry of a diagonal gain raises UserError naming the field."""
    config = BalancerConfig(hand_stiffness_N_per_m=[100.0, -1.0, 100.0])
    with pytest.raises(UserError, match="hand_stiffness_N_per_m"):
        validate_balancer_config(config)
    with pytest.raises(UserError, match="posture_damping_N_m_s_per_rad"):
        validate_balancer_config(BalancerConfig(posture_damping_N_m_s_per_rad=0.0))
    validate_balancer_config(BalancerConfig())  # the defaults are valid


def test_validate_rejects_f_min_above_half_weight(robot):
    """f_min above half the weight raises UserError naming f_min_N (two feet could not both carry it),
    from the validator and from the system's constructor; just below half the weight is accepted."""
    kin = robot["kin"]
    weight = kin.mass_kg * G
    with pytest.raises(UserError, match="f_min_N"):
        validate_balancer_config(BalancerConfig(f_min_N=weight / 2 + 1.0), weight_N=weight)
    validate_balancer_config(BalancerConfig(f_min_N=weight / 2 - 1.0), weight_N=weight)
    with pytest.raises(UserError, match="f_min_N"):
        ComplianceBalancer(
            robot["plant"],
            BalancerConfig(f_min_N=weight / 2 + 1.0),
            PAPER_COPS,
            kin.q[7:],
            _initial_poses(kin),
        )


def test_hand_share_limit_falls_to_zero_at_the_edge():
    """The hands' share is 1 with the CoM at least the margin inside every edge, falls linearly to 0
    at the edge, and is 0 outside."""
    from teleop_drake.maths.compliance import hand_share_limit

    polygon = np.array([[-0.03, -0.13], [0.07, -0.13], [0.07, 0.13], [-0.03, 0.13]])
    assert hand_share_limit(np.array([0.02, 0.0]), polygon, 0.02) == 1.0
    assert hand_share_limit(np.array([0.06, 0.0]), polygon, 0.02) == pytest.approx(0.5)
    assert hand_share_limit(np.array([0.08, 0.0]), polygon, 0.02) == 0.0


# ----------------------------------------------------------------------------- the fast path


def _random_robot(rng: np.random.Generator) -> dict:
    """The plant at a random posture near the keyframe (every joint within 0.3 rad of it, the
    pelvis turned and shifted a little) with random velocities, and its kinematics."""
    robot = _robot_at(0.0)
    plant = robot["plant"]
    context = plant.CreateDefaultContext()
    set_random_posture(plant, context, rng)
    return {**robot, "kin": compute_robot_kinematics(plant, context)}


#: BalancerCommand's array fields, which the fast paths must give as their references do.
_COMMAND_ARRAYS = (
    "joint_torques_unclipped",
    "joint_torques",
    "F_c",
    "W_hands",
    "F_feet_S",
    "F_feet_W",
    "residual",
)


def _random_desired(rng: np.random.Generator, kin) -> tuple[dict, np.ndarray]:
    """Desired poses off the current ones (turned by up to 0.3 rad, moved by up to 5 cm) and a
    posture within 0.2 rad of the current one."""
    desired = {}
    for name, X in (("com", kin.X_WC), *((h, kin.end_effectors[h].X_WE) for h in HANDS)):
        turn = RotationMatrix(RollPitchYaw(*rng.uniform(-0.3, 0.3, 3)))
        desired[name] = RigidTransform(turn @ X.rotation(), X.translation() + rng.uniform(-0.05, 0.05, 3))
    return desired, kin.q[7:] + rng.uniform(-0.2, 0.2, 25)


def _fast_and_reference(robot, desired, q_posture, arm_joints, share, limits=None):
    """(BalancerLaw.command, reference_balancer_command) on the same state, limits and share."""
    from teleop_drake.maths.compliance import BalancerLaw, reference_balancer_command

    config = BalancerConfig()
    kin = robot["kin"]
    limits = robot["limits"] if limits is None else limits
    poses = (desired["com"], desired["right_hand"], desired["left_hand"])
    fast = BalancerLaw(config, limits, robot["v_idx"], arm_joints).command(
        kin, np.stack([X.GetAsMatrix4() for X in poses]), _make_qp(config), q_posture, share
    )
    reference = reference_balancer_command(
        kin,
        desired["com"],
        {h: desired[h] for h in HANDS},
        config,
        _make_qp(config),
        q_posture,
        limits,
        robot["v_idx"],
        arm_joints,
        share,
    )
    return fast, reference


def _assert_commands_equal(fast, reference):
    """Every array field to 1e-9 of its size, the count at a limit and the share."""
    for field in _COMMAND_ARRAYS:
        a, b = getattr(fast, field), getattr(reference, field)
        scale = max(1.0, float(np.abs(b).max()))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale, err_msg=field)
    assert fast.saturated == reference.saturated
    assert fast.hand_wrench_scale == pytest.approx(reference.hand_wrench_scale, abs=1e-12)


def test_fast_path_equals_the_reference_composition():
    """On 20 random states (postures, velocities, desired poses off the current ones, hands' share
    caps), the executed law (BalancerLaw.command, on floats and stacks) gives the same torques,
    foot wrenches, hand wrenches and residual as reference_balancer_command, the composition of
    compliance_wrench, foot_wrench_map, the QP and null_space_direction: to 1e-9 of their size."""
    rng = np.random.default_rng(12)
    arm_joints = rng.random(25) < 0.5
    for _ in range(20):
        robot = _random_robot(rng)
        desired, q_posture = _random_desired(rng, robot["kin"])
        share = float(rng.choice([1.0, 0.5, 0.0]))
        _assert_commands_equal(*_fast_and_reference(robot, desired, q_posture, arm_joints, share))


def test_fast_path_clips_torques_as_the_reference():
    """With torque limits of 1-40 N m (TORO's are 40-176), so that on each of 12 random states some
    joints reach their limit and others do not, the compiled torques' clipping gives the
    reference's clipped torques and count at a limit: every clipped torque is at its limit with
    the unclipped one's sign, and the rest equal the unclipped ones."""
    rng = np.random.default_rng(31)
    arm_joints = rng.random(25) < 0.5
    for _ in range(12):
        robot = _random_robot(rng)
        desired, q_posture = _random_desired(rng, robot["kin"])
        limits = rng.uniform(1.0, 40.0, 25)
        fast, reference = _fast_and_reference(robot, desired, q_posture, arm_joints, 1.0, limits)
        _assert_commands_equal(fast, reference)
        u, clipped = fast.joint_torques_unclipped, fast.joint_torques
        at_limit = np.abs(u) >= limits
        assert 0 < fast.saturated == at_limit.sum() < 25
        np.testing.assert_array_equal(clipped[at_limit], np.sign(u[at_limit]) * limits[at_limit])
        np.testing.assert_array_equal(clipped[~at_limit], u[~at_limit])


def test_fast_path_takes_the_reference_qr_where_the_null_direction_solve_is_singular(monkeypatch):
    """Where two joint columns of the stacked Jacobian are equal (the 24 x 24 solve for the
    posture's null direction singular), BalancerLaw.command hands the posture to
    null_space_direction's QR (the branch is taken on every state) and gives the reference's
    command; the posture's torque then lies in the null space found, e_i - e_j, equal and
    opposite on the two joints."""
    from teleop_drake.maths.compliance import BalancerLaw

    taken = []
    original = BalancerLaw._torques_by_qr

    def spy(self, *args):
        taken.append(True)
        return original(self, *args)

    monkeypatch.setattr(BalancerLaw, "_torques_by_qr", spy)
    rng = np.random.default_rng(32)
    for k in range(6):
        robot = _random_robot(rng)
        kin = robot["kin"]
        J_nu = kin.stack.J_nu  # the end effectors' J_nu are views of it
        i, j = 7 + k, 20 - k  # two joints other than the pivot (the waist yaw, column 6)
        J_nu[:, j] = J_nu[:, i]
        assert np.shares_memory(kin.end_effectors["right_foot"].J_nu, J_nu)
        desired, q_posture = _random_desired(rng, kin)
        fast, reference = _fast_and_reference(robot, desired, q_posture, None, 1.0)
        _assert_commands_equal(fast, reference)
        assert len(taken) == k + 1
        # Zero wrenches and no damping: the torques are the posture's projection, on e_i - e_j.
        config = BalancerConfig()
        law = BalancerLaw(config, robot["limits"], robot["v_idx"])
        tau, _, _ = original(law, np.zeros(12), np.zeros(12), J_nu, q_posture, kin.q[7:], np.zeros(25))
        tau_v = np.zeros(25)
        tau_v[law.joint_index] = tau
        e = np.zeros(25)
        e[i - 6], e[j - 6] = 1.0, -1.0
        assert np.abs(tau_v - (tau_v @ e / 2) * e).max() <= 1e-9 * max(1.0, np.abs(tau_v).max())


@pytest.mark.parametrize("polygon", ["none", "stance", "small", "tiny"])
def test_fused_step_equals_its_parts(polygon):
    """BalancerLaw.step's two compiled calls around the QP (balancer_before_qp_kernel,
    balancer_after_qp_kernel) give what its parts give one by one: DesiredPoseLimits.apply,
    hand_share_limit (the reference) and BalancerLaw.command, on 12 random states with desired
    poses near and beyond the limits, with no polygon, a stance-sized one, one small enough that
    the CoM is projected and the hands give way, and one too small for the margin (the centroid):
    the limited flags exactly, the torques, wrenches, residual, share and held poses to 1e-9 of
    their size. The fused path is the one taken (its parts are not called). step_from_vectors (the
    block's path, the poses as 7-vectors) equals step on their matrices bit for bit."""
    from teleop_drake.maths.command_limits import DesiredPoseLimits, initial_pose_references
    from teleop_drake.maths.compliance import BalancerLaw, hand_share_limit
    from teleop_drake.maths.kernels import three_pose_matrices_kernel
    from teleop_drake.maths.rotations import pose_to_vector

    rng = np.random.default_rng({"none": 20, "stance": 21, "small": 22, "tiny": 23}[polygon])
    config = BalancerConfig()
    arm_joints = rng.random(25) < 0.5
    acted, shares = np.zeros(3), []
    for k in range(12):
        robot = _random_robot(rng)
        kin = robot["kin"]
        c = kin.p_WCm[:2]
        polygon_W = {
            "none": None,
            "stance": c + np.array([[-0.1, -0.15], [0.15, -0.15], [0.15, 0.15], [-0.1, 0.15]]),
            "small": c + np.array([[-0.01, -0.02], [0.04, -0.03], [0.05, 0.04], [-0.02, 0.05]]),
            "tiny": c + np.array([[0.0, 0.0], [0.01, 0.0], [0.0, 0.01]]),
        }[polygon]
        initial = {"com": kin.X_WC, **{h: kin.end_effectors[h].X_WE for h in HANDS}}
        pose_limits = DesiredPoseLimits(initial_pose_references(initial), config.limits)
        s = 0.1 if k % 3 == 0 else 1.0
        D = np.stack(
            [
                RigidTransform(
                    RotationMatrix(RollPitchYaw(*rng.uniform(-0.4, 0.4, 3) * s)) @ X.rotation(),
                    X.translation() + rng.normal(scale=0.04 * s, size=3),
                ).GetAsMatrix4()
                for X in initial.values()
            ]
        )
        q_posture = kin.q[7:] + rng.uniform(-0.2, 0.2, 25)
        law = BalancerLaw(config, robot["limits"], robot["v_idx"], arm_joints)
        limited_D, limited = pose_limits.apply(D, kin.pose_stack, kin.p_WCm, polygon_W)
        share = 1.0
        if polygon_W is not None and config.limits.keep_com_in_polygon:
            share = hand_share_limit(kin.p_WCm[:2], polygon_W, config.limits.com_margin_m)
        reference = law.command(kin, limited_D, _make_qp(config), q_posture, share)
        fused_law = BalancerLaw(config, robot["limits"], robot["v_idx"], arm_joints)
        fused_law.command = None  # the parts' path would call it
        command, got_limited, held = fused_law.step(
            D, kin, polygon_W, pose_limits, _make_qp(config), q_posture
        )
        np.testing.assert_array_equal(got_limited, limited)
        for field in _COMMAND_ARRAYS:
            a, b = getattr(command, field), getattr(reference, field)
            np.testing.assert_allclose(
                a, b, rtol=0, atol=1e-9 * max(1.0, float(np.abs(b).max())), err_msg=field
            )
        assert command.saturated == reference.saturated
        assert command.qp_status == reference.qp_status == 0
        assert command.hand_wrench_scale == pytest.approx(reference.hand_wrench_scale, abs=1e-12)
        expected = np.concatenate([pose_to_vector(RigidTransform(M)) for M in limited_D])
        np.testing.assert_allclose(held, expected, rtol=0, atol=1e-9)
        # The block's path: the same step from the poses as vectors (the matrices made in the
        # first compiled call) is step's on the matrices three_pose_matrices_kernel makes of them,
        # bit for bit.
        vectors = [pose_to_vector(RigidTransform(M)) for M in D]
        from_vectors = BalancerLaw(config, robot["limits"], robot["v_idx"], arm_joints).step_from_vectors(
            *vectors, kin, polygon_W, pose_limits, _make_qp(config), q_posture
        )
        assert from_vectors is not None
        on_matrices = BalancerLaw(config, robot["limits"], robot["v_idx"], arm_joints).step(
            three_pose_matrices_kernel(*vectors)[0], kin, polygon_W, pose_limits, _make_qp(config), q_posture
        )
        for field in _COMMAND_ARRAYS:
            np.testing.assert_array_equal(getattr(from_vectors[0], field), getattr(on_matrices[0], field))
        np.testing.assert_array_equal(from_vectors[1], on_matrices[1])
        np.testing.assert_array_equal(from_vectors[2], on_matrices[2])
        acted += limited
        shares.append(share)
    # The limits acted on some states, and the hands' not on all; the tiny polygon, with no room
    # for the margin, always moves the CoM, and without a polygon or with the stance's some
    # desired CoMs are within the limits.
    assert np.all(acted > 0) and np.all(acted[1:] < 12)
    if polygon == "tiny":
        assert acted[0] == 12
    elif polygon in ("none", "stance"):
        assert acted[0] < 12
    # The cap on the hands' share fell below 1 near the edges of the two small polygons only.
    assert (min(shares) < 1.0) == (polygon in ("small", "tiny"))


def test_pose_ports_normalise_the_quaternion(robot):
    """The pose ports take (p, quaternion wxyz) with a quaternion of any length but zero: twice the
    unit quaternion gives the same torques (to round-off) as the unit one."""
    kin = robot["kin"]
    poses = _initial_poses(kin, com_offset_m=(0.01, 0.0, 0.0))
    balancer = ComplianceBalancer(robot["plant"], BalancerConfig(), PAPER_COPS, kin.q[7:], poses)
    torques = []
    for scale in (1.0, 2.0):
        context = balancer.CreateDefaultContext()
        _fix_inputs(balancer, context, kin, poses)
        x = pose_to_vector(poses["desired_com_pose"])
        x[3:] *= scale
        balancer.desired_com_pose_input.FixValue(context, x)
        torques.append(balancer.joint_torques_output.Eval(context).copy())
    np.testing.assert_allclose(torques[1], torques[0], rtol=0, atol=1e-9 * np.abs(torques[0]).max())


class _FailingSolver:
    """A solver that never solves (the QP's failure path)."""

    def SolverName(self):
        return "failing"

    def Solve(self, prog, initial_guess=None, solver_options=None, result=None):
        from pydrake.solvers import MathematicalProgramResult

        return MathematicalProgramResult()


def test_fused_step_equals_its_parts_where_the_qp_fails_and_where_a_part_refuses(robot, monkeypatch):
    """Where the QP and its fallback both fail, BalancerLaw.step gives what its parts give (F_def,
    the share's cap, the same status and residual; the torques from them); and where the fused
    kernel cannot take the polygon (no area), the parts' reference raises its ValueError, and
    step_from_vectors, as with a pose that is not finite (a NaN, a zero quaternion), gives None."""
    import teleop_drake.maths.wrench_distribution as wrench_distribution
    from teleop_drake.maths.command_limits import DesiredPoseLimits, initial_pose_references
    from teleop_drake.maths.compliance import BalancerLaw, hand_share_limit

    monkeypatch.setattr(wrench_distribution, "_iterations", lambda result: 0)
    kin = robot["kin"]
    config = BalancerConfig()
    initial = {"com": kin.X_WC, **{h: kin.end_effectors[h].X_WE for h in HANDS}}
    pose_limits = DesiredPoseLimits(initial_pose_references(initial), config.limits)
    D = np.stack([X.GetAsMatrix4() for X in initial.values()])
    polygon_W = kin.p_WCm[:2] + np.array([[-0.1, -0.15], [0.15, -0.15], [0.15, 0.15], [-0.1, 0.15]])

    def failing_qp():
        qp = _make_qp(config)
        qp.solver = qp.fallback = _FailingSolver()
        return qp

    law = BalancerLaw(config, robot["limits"], robot["v_idx"])
    limited_D, limited = pose_limits.apply(D, kin.pose_stack, kin.p_WCm, polygon_W)
    share = hand_share_limit(kin.p_WCm[:2], polygon_W, config.limits.com_margin_m)
    reference = law.command(kin, limited_D, failing_qp(), kin.q[7:], share)
    command, got_limited, _ = law.step(D, kin, polygon_W, pose_limits, failing_qp(), kin.q[7:])
    assert command.qp_status == reference.qp_status != 0
    np.testing.assert_array_equal(got_limited, limited)
    np.testing.assert_array_equal(command.F_feet_S, failing_qp().default_wrenches(kin.mass_kg * 9.81))
    for field in _COMMAND_ARRAYS:
        a, b = getattr(command, field), getattr(reference, field)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, float(np.abs(b).max())), err_msg=field)
    assert command.hand_wrench_scale == reference.hand_wrench_scale == share
    collinear = kin.p_WCm[:2] + np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]])
    with pytest.raises(ValueError):
        law.step(D, kin, collinear, pose_limits, _make_qp(config), kin.q[7:])
    # The block's path from the poses as vectors hands such a polygon, and a pose that is not
    # finite, back to its caller (None): it then holds the last valid poses and takes step.
    vectors = [pose_to_vector(X) for X in initial.values()]
    assert law.step_from_vectors(*vectors, kin, collinear, pose_limits, _make_qp(config), kin.q[7:]) is None
    vectors[1] = vectors[1].copy()
    vectors[1][4] = np.nan
    assert law.step_from_vectors(*vectors, kin, polygon_W, pose_limits, _make_qp(config), kin.q[7:]) is None
    assert (
        law.step_from_vectors(
            *vectors[:1], np.zeros(7), vectors[2], kin, polygon_W, pose_limits, _make_qp(config), kin.q[7:]
        )
        is None
    )
