"""The null-space CoM integrator (teleop_drake.blocks.null_space_integrator): eq. (19) and the pose integration."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

from teleop_drake.blocks.null_space_integrator import NullSpaceIntegrator
from teleop_drake.common.errors import UserError
from teleop_drake.maths.command_limits import CommandLimitsConfig
from teleop_drake.maths.null_space import (
    NullSpaceConfig,
    blocked_null_space_fraction,
    com_velocity_command,
    first_term_com_velocity,
    null_space_motion,
    stacked_task_jacobian,
    validate_nullspace_config,
)
from teleop_drake.maths.rotations import integrate_pose, vector_to_pose
from teleop_drake.robot.kinematics import compute_robot_kinematics
from teleop_drake.robot.model import add_toro, load_keyframe, set_keyframe

#: The loop's time step (s): every block steps with the plant.
DT = 0.001


@pytest.fixture(scope="module")
def kin():
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    set_keyframe(plant, context, load_keyframe())
    return compute_robot_kinematics(plant, context)


@pytest.fixture(scope="module")
def kin_forward_polygon(kin):
    """The keyframe with a support polygon whose centre is 3 cm behind the CoM (x from -6 to +4 cm,
    y within +-14 cm, counter-clockwise): the CoM is off centre, toward the front edge."""
    x0 = kin.p_WCm[0] - 0.03
    polygon = np.array([[x0 - 0.05, -0.14], [x0 + 0.05, -0.14], [x0 + 0.05, 0.14], [x0 - 0.05, 0.14]])
    return kin, polygon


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


def _null_basis(J: np.ndarray) -> np.ndarray:
    """An orthonormal basis (31 x 7) of the motions that move neither hands nor feet."""
    return np.linalg.svd(J)[2][24:].T


def _realising_motion(J: np.ndarray, v_c: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A full motion nu = (v_c, qdot) with J nu = y, given its first six entries (the joints' 24 x 25
    block has full row rank, so one exists for any v_c)."""
    qdot = np.linalg.lstsq(J[:, 6:], y - J[:, :6] @ v_c, rcond=None)[0]
    return np.concatenate([v_c, qdot])


@pytest.mark.parametrize("first_term", ["pseudo_inverse", "adjoint", "mass_weighted"])
def test_first_term_moves_the_com_with_the_hands(kin, first_term):
    """Every reading of eq. (19)'s first term: both hands commanded forward move the CoM forward
    (not back, not sideways beyond a tenth), slower than the hands, and twice the command gives
    twice the motion."""
    v_h = np.zeros(12)
    v_h[[3, 9]] = 0.03
    config = NullSpaceConfig(enabled=False, first_term=first_term)
    v_c, first, _ = com_velocity_command(kin, v_h, np.zeros(31), config)
    assert 0.0 < first[3] < 0.03
    assert abs(first[4]) < 0.1 * first[3]
    twice = com_velocity_command(
        kin, 2 * v_h, np.zeros(31), dataclasses.replace(config, max_com_command_speed_m_s=1.0)
    )
    np.testing.assert_allclose(twice[1], 2 * first, rtol=1e-9, atol=1e-15)


def test_pseudo_inverse_first_term_is_the_least_norm_motion(kin):
    """J^+: among all motions that realise the hand command with the feet still, the one whose CoM
    part the first term gives has the least |nu| (no null-space motion lowers it)."""
    J = stacked_task_jacobian(kin)
    rng = np.random.default_rng(2)
    v_h = rng.normal(size=12) * 0.1
    y = np.concatenate([v_h, np.zeros(12)])
    first = first_term_com_velocity(kin, J, y, "pseudo_inverse")
    nu = _realising_motion(J, first, y)
    nu = nu - _null_basis(J) @ (_null_basis(J).T @ nu)  # the least-norm motion with that v_c
    np.testing.assert_allclose(nu[:6], first, atol=1e-10)  # ...has this v_c: it is the least-norm one


def test_mass_weighted_first_term_is_the_least_kinetic_energy_motion(kin):
    """J^+_M: the motion with the first term's v_c that realises the command has the least kinetic
    energy nu^T M nu / 2 of all that do (M in the paper's coordinates)."""
    J = stacked_task_jacobian(kin)
    M = kin.mass_matrix_nu
    assert M is not None and np.all(np.linalg.eigvalsh(M) > 0)
    rng = np.random.default_rng(5)
    y = np.concatenate([rng.normal(size=12) * 0.1, np.zeros(12)])
    first = first_term_com_velocity(kin, J, y, "mass_weighted")
    N = _null_basis(J)
    nu = _realising_motion(J, first, y)
    # The least-energy motion with this v_c: minimise over the null-space coordinates.
    z = np.linalg.solve(N.T @ M @ N, -N.T @ M @ nu)
    best = nu + N @ z
    np.testing.assert_allclose(best[:6], first, atol=1e-9)


def test_adjoint_first_term_fits_the_end_effector_motion(kin):
    """Ad^+: the first term's v_c, moving the whole robot rigidly, fits the end-effector velocities
    (hands commanded, feet still) best: its residual is orthogonal to every rigid motion Ad w."""
    J = stacked_task_jacobian(kin)
    Ad = J[:, :6]
    y = np.concatenate([np.random.default_rng(6).normal(size=12) * 0.1, np.zeros(12)])
    first = first_term_com_velocity(kin, J, y, "adjoint")
    residual = y - Ad @ first
    np.testing.assert_allclose(Ad.T @ residual, 0.0, atol=1e-10 * np.linalg.norm(y) * np.linalg.norm(Ad))


def test_null_space_term_moves_the_com_down_the_balance_potential(kin_forward_polygon):
    """The null-space term alone (no hand command), with the CoM off the polygon's centre, moves the
    CoM against the balance potential's gradient: H_b falls along v_c."""
    from teleop_drake.maths.haptics import HapticConfig, balance_potential, desired_state_velocity

    kin_forward, polygon = kin_forward_polygon
    nu_des = desired_state_velocity(kin_forward, polygon, HapticConfig())
    assert np.linalg.norm(nu_des) > 0
    _, _, null = com_velocity_command(kin_forward, np.zeros(12), nu_des, NullSpaceConfig())
    cfg = HapticConfig()
    _, dHb_dxy = balance_potential(
        kin_forward.p_WCm[:2], polygon, cfg.balance_gain_mu, cfg.potential_clamp_fraction
    )
    assert float(dHb_dxy @ null[3:5]) < 0.0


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
    right = vector_to_pose(system.pose_outputs["right_hand"].Eval(context)).translation()
    dt, a = 0.001, NullSpaceConfig().max_hand_acceleration_m_s2
    expected = sum(min(0.05, k * a * dt) for k in range(1, 101)) * dt
    np.testing.assert_allclose(right - poses["right_hand"].translation(), [expected, 0.0, 0.0], atol=1e-12)
    com = vector_to_pose(system.pose_outputs["com"].Eval(context)).translation()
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

    def whole_state():
        groups = range(context.num_discrete_state_groups())
        return np.concatenate([context.get_discrete_state(i).get_value() for i in groups])

    before = whole_state()
    context.get_mutable_discrete_state().SetFrom(system.EvalUniquePeriodicDiscreteUpdate(context))
    # The poses, the (zero) hand command and the flags: the whole state as it was.
    np.testing.assert_allclose(whole_state(), before)


def test_config_validation():
    """A negative gain is a UserError naming the field."""
    with pytest.raises(UserError, match="gain"):
        validate_nullspace_config(NullSpaceConfig(gain=-1.0))


def test_hand_velocity_limits_bound_speed_and_acceleration():
    """limit_hand_velocity keeps each hand's linear and angular speed within the limits and changes
    them per step by at most the acceleration limits times the step; a command within both passes."""
    from teleop_drake.maths.null_space import limit_hand_velocity

    config = NullSpaceConfig()
    dt = DT
    rng = np.random.default_rng(2)
    last = np.zeros(12)
    for _ in range(500):
        command = rng.normal(size=12) * 3.0
        v, limited = limit_hand_velocity(command, last, config, DT)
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
    v, limited = limit_hand_velocity(gentle, last, config, DT)
    assert not limited and np.allclose(v, gentle)


def test_blocked_null_space_fraction():
    """The share of the null-space term's CoM step the limits kept: 1 when nothing was taken back,
    0 when all of it was, one half for half, and 1 for a step across it (nothing taken back along it)."""
    v = np.array([0.0, 0.0, 0.01])
    p = np.array([0.1, 0.2, 0.9])
    dt = 0.001
    step = dt * v
    assert blocked_null_space_fraction(p + step, p + step, v, dt) == 1.0
    assert blocked_null_space_fraction(p + step, p, v, dt) == pytest.approx(0.0, abs=1e-9)
    assert blocked_null_space_fraction(p + step, p + 0.5 * step, v, dt) == pytest.approx(0.5)
    assert blocked_null_space_fraction(p + step, p + step + [1e-5, 0, 0], v, dt) == pytest.approx(1.0)
    assert blocked_null_space_fraction(p, p, np.zeros(3), dt) == 1.0


def test_blocked_null_space_term_does_not_turn_the_com_frame(kin):
    """With the CoM pinned by its limits (the desired CoM at most 1 nm from the CoM), a null-space
    command that would move and turn the CoM frame leaves the desired orientation where it was;
    unpinned, the same command turns it by its angular velocity times the elapsed time."""
    poses = {
        "com": kin.X_WC,
        "right_hand": kin.end_effectors["right_hand"].X_WE,
        "left_hand": kin.end_effectors["left_hand"].X_WE,
    }
    nu_des = np.random.default_rng(4).normal(size=31)
    config = NullSpaceConfig(gain=1.0)
    _, _, null = com_velocity_command(kin, np.zeros(12), nu_des, config)
    assert np.linalg.norm(null[:3]) > 1e-3 and np.linalg.norm(null[3:]) > 1e-3
    turns = {}
    for name, limits in (
        ("free", CommandLimitsConfig(max_com_position_error_m=1.0)),
        ("pinned", CommandLimitsConfig(max_com_position_error_m=1e-9)),
    ):
        system = NullSpaceIntegrator(config, poses, limits)
        context = system.CreateDefaultContext()
        system.robot_kinematics_input.FixValue(context, AbstractValue.Make(kin))
        system.hand_velocity_command_input.FixValue(context, np.zeros(12))
        system.desired_state_velocity_input.FixValue(context, nu_des)
        v_c = system.com_velocity_command_output.Eval(context)
        for _ in range(10):
            context.get_mutable_discrete_state().SetFrom(system.EvalUniquePeriodicDiscreteUpdate(context))
        R = vector_to_pose(system.pose_outputs["com"].Eval(context)).rotation()
        turns[name] = ((R @ kin.X_WC.rotation().inverse()).ToAngleAxis().angle(), v_c)
    angle, v_c = turns["free"]
    assert angle == pytest.approx(np.linalg.norm(v_c[:3]) * 10 * DT, rel=1e-6)
    assert turns["pinned"][0] < 1e-3 * angle  # the 1 nm the leash leaves


@pytest.mark.parametrize("polygon", [False, True], ids=["no polygon", "polygon"])
def test_fused_update_equals_the_cached_path(kin_forward_polygon, monkeypatch, polygon):
    """The integrator's update in one compiled call (integrator_update_kernel) gives, bit for bit,
    the state of its parts as they were before the fused calls (the step's cache entry by
    limit_hand_velocity_kernel and com_velocity_command_kernel, then
    integrate_desired_poses_in_polygon_kernel),
    over 50 steps of a hand command fast enough to be limited and a balance gradient, with and
    without the support polygon; and that cache entry's v_c stays what com_velocity_command_output
    reports."""
    import teleop_drake.blocks.null_space_integrator as module

    kin, vertices = kin_forward_polygon
    poses = {
        "com": kin.X_WC,
        "right_hand": kin.end_effectors["right_hand"].X_WE,
        "left_hand": kin.end_effectors["left_hand"].X_WE,
    }
    rng = np.random.default_rng(3)
    commands = [rng.normal(scale=0.3, size=12) for _ in range(50)]
    nu_des = rng.normal(scale=0.2, size=31)

    def run():
        system = NullSpaceIntegrator(NullSpaceConfig(), poses)
        context = system.CreateDefaultContext()
        system.robot_kinematics_input.FixValue(context, AbstractValue.Make(kin))
        system.desired_state_velocity_input.FixValue(context, nu_des)
        if polygon:
            system.support_polygon_input.FixValue(context, AbstractValue.Make(vertices))
        states = []
        for v_h in commands:
            system.hand_velocity_command_input.FixValue(context, v_h)
            # The update first, then the mutable state (which notifies the dependents): in one
            # expression Python fetches the state first, and the update then refreshes the step's
            # cache entry at the old state after that notice.
            update = system.EvalUniquePeriodicDiscreteUpdate(context)
            context.get_mutable_discrete_state().SetFrom(update)
            groups = range(context.num_discrete_state_groups())
            states.append(np.concatenate([context.get_discrete_state(i).get_value() for i in groups]))
        # A copy: the port's value is a view into the context, gone with it.
        return np.array(states), system.com_velocity_command_output.Eval(context).copy()

    fused, v_c = run()
    assert fused[:, 33:37].any()  # the limits acted
    # The parts as before the fused calls: neither integrator_update_kernel nor
    # integrator_command_kernel (the cache entry then takes limit_hand_velocity_kernel and
    # com_velocity_command_kernel).
    monkeypatch.setattr(module, "integrator_update_kernel", lambda *args: (None, False))
    monkeypatch.setattr(module, "integrator_command_kernel", lambda *args: (None, False, None, None, False))
    parts, v_c_parts = run()
    np.testing.assert_array_equal(fused, parts)
    np.testing.assert_array_equal(v_c, v_c_parts)
