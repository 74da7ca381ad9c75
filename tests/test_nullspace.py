"""The null-space CoM integrator (teleop_drake.nullspace): eq. (19) and the pose integration."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

from teleop_drake.errors import UserError
from teleop_drake.kinematics import compute_robot_kinematics
from teleop_drake.model import add_toro, load_keyframe, set_keyframe
from teleop_drake.nullspace import (
    NullSpaceConfig,
    NullSpaceIntegrator,
    com_velocity_command,
    integrate_pose,
    null_space_motion,
    stacked_task_jacobian,
    validate_nullspace_config,
)


@pytest.fixture(scope="module")
def kin():
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, load_keyframe())
    return compute_robot_kinematics(plant, context)


def test_null_space_term_moves_neither_hands_nor_feet(kin):
    """|J N nu_des| is below 1e-9 of |J| |nu_des| for random nu_des: the hands and feet stay still."""
    rng = np.random.default_rng(1)
    J = stacked_task_jacobian(kin)
    for _ in range(20):
        nu_des = rng.normal(size=31)
        motion = null_space_motion(kin, nu_des)
        assert np.linalg.norm(J @ motion) <= 1e-9 * np.linalg.norm(J, 2) * np.linalg.norm(nu_des)
        assert np.linalg.norm(motion) > 1e-3 * np.linalg.norm(nu_des)  # not trivially zero


def test_null_space_is_seven_dimensional(kin):
    """J has rank 24, so the null space of hands and feet has 31 - 24 = 7 dimensions (paper Sec. IV)."""
    assert np.linalg.matrix_rank(stacked_task_jacobian(kin)) == 24


def test_first_term_realises_the_hand_command_with_feet_fixed(kin):
    """nu = J^+ (v_h; 0) moves the hands at exactly v_h and the feet not at all."""
    rng = np.random.default_rng(2)
    v_h = rng.normal(size=12) * 0.1
    J = stacked_task_jacobian(kin)
    nu = J.T @ np.linalg.solve(J @ J.T, np.concatenate([v_h, np.zeros(12)]))
    np.testing.assert_allclose(J @ nu, np.concatenate([v_h, np.zeros(12)]), atol=1e-10)
    v_c, first, null = com_velocity_command(kin, v_h, np.zeros(31), NullSpaceConfig())
    np.testing.assert_allclose(first, nu[:6], atol=1e-12)
    np.testing.assert_allclose(null, 0.0)


def test_switch_off_keeps_only_the_first_term(kin):
    """With the null-space balancer off, v_c is the first term alone whatever nu_des is."""
    rng = np.random.default_rng(3)
    v_h, nu_des = rng.normal(size=12) * 0.01, rng.normal(size=31)  # below the CoM speed cap
    on, first_on, null_on = com_velocity_command(kin, v_h, nu_des, NullSpaceConfig(enabled=True, gain=0.01))
    off, first_off, null_off = com_velocity_command(kin, v_h, nu_des, NullSpaceConfig(enabled=False))
    np.testing.assert_allclose(off, first_off)
    np.testing.assert_allclose(first_on, first_off)
    assert np.linalg.norm(null_on) > 0 and np.allclose(null_off, 0.0)


def test_null_space_speed_is_saturated(kin):
    """The null-space term's CoM speed never exceeds max_com_speed_m_s."""
    config = NullSpaceConfig(gain=10.0, max_com_speed_m_s=0.03)
    rng = np.random.default_rng(4)
    for _ in range(10):
        _, _, null = com_velocity_command(kin, np.zeros(12), rng.normal(size=31) * 100, config)
        assert np.linalg.norm(null[3:]) <= 0.03 + 1e-12


def test_integrate_pose_matches_exponential():
    """One step rotates by exactly |w| dt about w (world frame) and translates by v dt."""
    R0 = RollPitchYaw(0.2, -0.1, 0.4).ToRotationMatrix()
    q0 = R0.ToQuaternion().wxyz()
    w = np.array([0.0, 0.0, 2.0])
    p, q = integrate_pose(np.zeros(3), q0, np.concatenate([w, [1.0, 0.0, 0.0]]), 0.1)
    np.testing.assert_allclose(p, [0.1, 0.0, 0.0])
    R1 = RigidTransform(RollPitchYaw(0, 0, 0.2).ToRotationMatrix(), np.zeros(3)).rotation() @ R0
    np.testing.assert_allclose(
        R1.ToQuaternion().wxyz() * np.sign(R1.ToQuaternion().w() * q[0]), q, atol=1e-12
    )


def test_integrator_system_integrates_hand_commands(kin):
    """A constant hand command for N steps moves that desired hand by the integral of the command
    as the acceleration limit ramps it up (v_k = min(v, k a dt)); the feet-fixed CoM follows eq. (19)
    for that same limited command."""
    poses = {
        "com": kin.X_WC,
        "right_hand": kin.end_effectors["right_hand"].X_WE,
        "left_hand": kin.end_effectors["left_hand"].X_WE,
    }
    system = NullSpaceIntegrator(NullSpaceConfig(enabled=False), poses)
    context = system.CreateDefaultContext()
    system.robot_kinematics_input.FixValue(context, AbstractValue.Make(kin))
    v_h = np.zeros(12)
    v_h[3] = 0.05  # right hand 5 cm/s along x
    system.hand_velocity_command_input.FixValue(context, v_h)
    system.desired_state_velocity_input.FixValue(context, np.zeros(31))
    v_c = system.com_velocity_command_output.Eval(context)
    for _ in range(100):
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        context.get_mutable_discrete_state().SetFrom(update)  # re-fetched: notifies dependents
    right = system.pose_outputs["right_hand"].Eval(context).translation()
    dt, a = 0.001, NullSpaceConfig().max_hand_acceleration_m_s2
    expected = sum(min(0.05, k * a * dt) for k in range(1, 101)) * dt
    np.testing.assert_allclose(right - poses["right_hand"].translation(), [expected, 0.0, 0.0], atol=1e-12)
    com = system.pose_outputs["com"].Eval(context).translation()
    # The first term is linear in the (limited) hand command: the CoM moves by the same integral.
    v_c_full = com_velocity_command(kin, v_h, np.zeros(31), NullSpaceConfig(enabled=False))[0]
    np.testing.assert_allclose(com - poses["com"].translation(), v_c_full[3:] * expected / 0.05, atol=1e-12)
    assert np.allclose(v_c, v_c_full * (a * dt) / 0.05)  # the first step's command: one step of ramp
    assert v_c[3] > 0  # reaching forward pulls the CoM forward with the feet fixed


def test_non_finite_commands_hold_the_poses(kin):
    """A NaN hand command leaves every desired pose where it was (dead-man)."""
    poses = {
        "com": kin.X_WC,
        "right_hand": kin.end_effectors["right_hand"].X_WE,
        "left_hand": kin.end_effectors["left_hand"].X_WE,
    }
    system = NullSpaceIntegrator(NullSpaceConfig(), poses)
    context = system.CreateDefaultContext()
    system.robot_kinematics_input.FixValue(context, AbstractValue.Make(kin))
    system.hand_velocity_command_input.FixValue(context, np.full(12, np.nan))
    system.desired_state_velocity_input.FixValue(context, np.zeros(31))
    before = context.get_discrete_state_vector().CopyToVector()
    context.get_mutable_discrete_state().SetFrom(system.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_allclose(context.get_discrete_state_vector().CopyToVector(), before)


def test_config_validation():
    """A negative gain is a UserError naming the field."""
    with pytest.raises(UserError, match="gain"):
        validate_nullspace_config(NullSpaceConfig(gain=-1.0))


def test_hand_velocity_limits_bound_speed_and_acceleration():
    """limit_hand_velocity keeps each hand's linear and angular speed within the limits and changes
    them per step by at most the acceleration limits times the step; a command within both passes."""
    from teleop_drake.nullspace import limit_hand_velocity

    config = NullSpaceConfig()
    dt = config.time_step_s
    rng = np.random.default_rng(2)
    last = np.zeros(12)
    for _ in range(500):
        command = rng.normal(size=12) * 3.0
        v, limited = limit_hand_velocity(command, last, config)
        assert limited
        for k in range(2):
            w, u = v[6 * k : 6 * k + 3], v[6 * k + 3 : 6 * k + 6]
            assert np.linalg.norm(u) <= config.max_hand_speed_m_s + 1e-12
            assert np.linalg.norm(w) <= config.max_hand_angular_speed_rad_s + 1e-12
            assert (
                np.linalg.norm(u - last[6 * k + 3 : 6 * k + 6])
                <= config.max_hand_acceleration_m_s2 * dt + 1e-12
            )
            assert (
                np.linalg.norm(w - last[6 * k : 6 * k + 3])
                <= config.max_hand_angular_acceleration_rad_s2 * dt + 1e-12
            )
        last = v
    gentle = last + 1e-4
    v, limited = limit_hand_velocity(gentle, last, config)
    assert not limited and np.allclose(v, gentle)
