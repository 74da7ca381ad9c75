"""The null-space CoM integrator: the paper's eq. (16)-(19), dimensionally consistent reading.

With the feet held (v_f = 0) and the hands commanded (v_h), the CoM frame's twist is

    v_c = Ad^+ (v_h; 0) + [(I - J^+ J) k nu_des]_(1:6)        (eq. 19)

with J the 24 x 31 stack of the hands' and feet's Jacobians (J_nu) in the paper's
coordinates nu = (v_c, qdot), Ad its first six columns, J^+ = J^T (J J^T)^-1, and nu_des =
-grad(H_b + H_d) (eq. 16, from teleop_drake.blocks.haptic_feedback). The first term is the CoM motion the
hand commands imply with the feet fixed: the paper's Ad^+ by default; J^+ (paper-notes.md's
reading) and a mass-weighted, dynamically consistent inverse are the other choices of
NullSpaceConfig.first_term, compared on experiments I-III in the README. The second term
moves the CoM inside the 7-D null space of hands and feet to lower the potentials. v_c is
integrated into the desired CoM pose and v_h into the desired hand poses; the compliance
balancer tracks them.
"""

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from pydrake.math import RigidTransform

from teleop_drake.common.errors import UserError
from teleop_drake.maths.command_limits import (
    CommandLimitsConfig,
    clamp_norm,
    limit_desired_poses,
    limit_rotation,
)
from teleop_drake.maths.kernels import FIRST_TERM_ADJOINT, FIRST_TERM_PSEUDO_INVERSE
from teleop_drake.maths.rotations import integrate_pose, pose_to_vector, vector_to_pose
from teleop_drake.robot.kinematics import FEET, HANDS, KinematicsResults


@dataclass
class NullSpaceConfig:
    """The CoM law's settings.

    Fields:
        enabled: add the null-space balancing term (False: the CoM follows only the
            first term of eq. 19, the motion the hand commands imply).
        gain: k, scales nu_des (m^2/s per unit potential gradient, since nu_des is a gradient)
            [1.0: the projection (I - J^+ J) keeps under 1 % of nu_des's CoM part at the paper's
            keyframe (with hands and feet held the CoM moves only as the body turns), so k = 1
            moves the CoM back at about 1.2 cm/s per mm it is off the polygon's centre, against
            the 1.7 cm/s the first term gives both hands reaching at 3 cm/s].
        max_com_speed_m_s, max_com_angular_speed_rad_s: the null-space term is scaled down (as a
            whole: its direction is kept) until its CoM linear speed and its angular speed are
            at most these. (The whole v_c is then capped again, at max_com_command_*: with the
            defaults the linear cap of the sum, 2 cm/s, is the tighter.)
        max_com_command_speed_m_s, max_com_command_angular_speed_rad_s: the whole v_c (both
            terms) is scaled down as a whole to these (2 cm/s, 0.2 rad/s). The first term moves the CoM
            with the hands (about 0.36 m/s per m/s of one hand): a fast hand would move the
            desired CoM faster than the robot can follow on its feet. 2 cm/s is well below what
            the capture point allows with the CoM 2 cm inside an edge (3.2 rad/s x 2 cm =
            6.4 cm/s, balance-bounds.md).
        integrate_com_orientation: integrate the angular part of v_c into the desired CoM
            frame orientation (False: hold the initial orientation). On by default: a far
            reach needs the pelvis to pitch forward (TORO's waist has only a yaw joint).
        max_hand_speed_m_s, max_hand_angular_speed_rad_s: each hand's commanded twist v_h is
            saturated at these (0.3 m/s, 1 rad/s: well above the paper's reaching, 3 cm/s,
            and what the arms can follow with the balancer's hand gains).
        max_hand_acceleration_m_s2, max_hand_angular_acceleration_rad_s2: and its change per
            step at these times the step (2 m/s^2, 8 rad/s^2: a spike of the operator's force
            moves the hand targets by millimetres, not by the 0.56 m a 3 m/s jump did).
        first_term: the inverse in eq. (19)'s first term, the CoM motion the hand commands
            imply with the feet held [see FIRST_TERMS and README "Eq. (19)'s first term"]:
            "pseudo_inverse": v_c = first six entries of J^+ (v_h; 0), J^+ = J^T (J J^T)^-1 (the
                whole-body least-norm motion: the pelvis turns and shifts as much as the joints);
            "adjoint": v_c = Ad^+ (v_h; 0), Ad^+ = (Ad^T Ad)^-1 Ad^T, as printed: the CoM frame
                motion that moves all four end effectors as one rigid body best (least squares);
            "mass_weighted": the first six entries of J^+_M (v_h; 0), J^+_M = M^-1 J^T (J M^-1
                J^T)^-1 (dynamically consistent: the motion of least kinetic energy).
    """

    enabled: bool = True
    gain: float = 1.0
    max_com_speed_m_s: float = 0.03
    max_com_angular_speed_rad_s: float = 0.2
    integrate_com_orientation: bool = True
    max_com_command_speed_m_s: float = 0.02
    max_com_command_angular_speed_rad_s: float = 0.2
    max_hand_speed_m_s: float = 0.3
    max_hand_angular_speed_rad_s: float = 1.0
    max_hand_acceleration_m_s2: float = 2.0
    max_hand_angular_acceleration_rad_s2: float = 8.0
    first_term: str = "adjoint"


#: The readings of eq. (19)'s first term (NullSpaceConfig.first_term).
FIRST_TERMS = ("pseudo_inverse", "adjoint", "mass_weighted")


def validate_nullspace_config(config: NullSpaceConfig, prefix: str = "nullspace") -> None:
    if config.first_term not in FIRST_TERMS:
        raise UserError(
            f"{prefix}.first_term must be one of {', '.join(FIRST_TERMS)}, got {config.first_term!r}"
        )
    for name in (
        "gain",
        "max_com_speed_m_s",
        "max_com_angular_speed_rad_s",
        "max_com_command_speed_m_s",
        "max_com_command_angular_speed_rad_s",
        "max_hand_speed_m_s",
        "max_hand_angular_speed_rad_s",
        "max_hand_acceleration_m_s2",
        "max_hand_angular_acceleration_rad_s2",
    ):
        value = getattr(config, name)
        if not (math.isfinite(value) and value >= 0):
            raise UserError(f"{prefix}.{name} must be a non-negative finite number, got {value!r}")


class NullSpaceKernelSettings(NamedTuple):
    """A NullSpaceConfig packed for the compiled kernels (teleop_drake.maths.kernels):
    hand_speeds (max_hand_angular_speed_rad_s, max_hand_angular_acceleration_rad_s2,
    max_hand_speed_m_s, max_hand_acceleration_m_s2) for limit_hand_velocity_kernel; com_speeds
    (max_com_speed_m_s, max_com_angular_speed_rad_s, max_com_command_speed_m_s,
    max_com_command_angular_speed_rad_s), first_term (FIRST_TERM_PSEUDO_INVERSE or
    FIRST_TERM_ADJOINT; None for "mass_weighted", which has no kernel) and gain (k; 0 with the
    null-space term off) for com_velocity_command_kernel."""

    hand_speeds: np.ndarray
    com_speeds: np.ndarray
    first_term: int | None
    gain: float


def null_space_kernel_settings(config: NullSpaceConfig) -> NullSpaceKernelSettings:
    """The kernels' arguments for ``config`` (NullSpaceKernelSettings)."""
    return NullSpaceKernelSettings(
        hand_speeds=np.array(
            [
                config.max_hand_angular_speed_rad_s,
                config.max_hand_angular_acceleration_rad_s2,
                config.max_hand_speed_m_s,
                config.max_hand_acceleration_m_s2,
            ],
            float,
        ),
        com_speeds=np.array(
            [
                config.max_com_speed_m_s,
                config.max_com_angular_speed_rad_s,
                config.max_com_command_speed_m_s,
                config.max_com_command_angular_speed_rad_s,
            ],
            float,
        ),
        first_term={"pseudo_inverse": FIRST_TERM_PSEUDO_INVERSE, "adjoint": FIRST_TERM_ADJOINT}.get(
            config.first_term
        ),
        gain=float(config.gain) if config.enabled else 0.0,
    )


def stacked_task_jacobian(kin: KinematicsResults) -> np.ndarray:
    """J (24 x 31): right hand, left hand, right foot, left foot rows of J_nu ([w; v] each)."""
    return np.vstack([kin.end_effectors[name].J_nu for name in HANDS + FEET])


def task_jacobian_and_velocities(
    kin: KinematicsResults, v_hands: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(J (24 x 31), y (24)): the end effectors' J_nu rows and their commanded twists (the hands'
    v_hands, the feet held), in the kinematics' own stack order when it has one (no copy; the
    order of the rows does not change eq. (19)), else stacked_task_jacobian's."""
    stack = kin.stack
    if stack is not None and stack.names == FEET + HANDS:
        return stack.J_nu, np.concatenate([np.zeros(12), v_hands])
    return stacked_task_jacobian(kin), np.concatenate([v_hands, np.zeros(12)])


def com_velocity_command(
    kin: KinematicsResults, v_hands: np.ndarray, nu_des: np.ndarray, config: NullSpaceConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(v_c, first term, null-space term), each a CoM-frame twist [w; v] (6,), eq. (19); v_c is
    the sum, saturated at max_com_command_speed_m_s and max_com_command_angular_speed_rad_s."""
    J, y = task_jacobian_and_velocities(kin, v_hands)
    JJt = J @ J.T
    first = first_term_com_velocity(kin, J, y, config.first_term, JJt)
    null = np.zeros(6)
    if config.enabled and config.gain > 0:
        scaled = config.gain * nu_des
        nu_null = scaled - J.T @ np.linalg.solve(JJt, J @ scaled)
        null = nu_null[:6] * _twist_scale(
            nu_null[:6], config.max_com_speed_m_s, config.max_com_angular_speed_rad_s
        )
    v_c = first + null
    v_c *= _twist_scale(v_c, config.max_com_command_speed_m_s, config.max_com_command_angular_speed_rad_s)
    return v_c, first, null


def first_term_com_velocity(
    kin: KinematicsResults, J: np.ndarray, y: np.ndarray, first_term: str, JJt: np.ndarray | None = None
) -> np.ndarray:
    """Eq. (19)'s first term: the CoM frame twist v_c (6, [w; v]) that the end-effector
    velocities y (24, in J's row order: stacked_task_jacobian's is hands, then feet) imply, with the inverse named by ``first_term`` (see
    NullSpaceConfig). J: the stacked task Jacobian (24 x 31), J J^T when the caller has it."""
    if first_term == "adjoint":
        Ad = J[:, :6]
        return np.linalg.solve(Ad.T @ Ad, Ad.T @ y)
    if first_term == "mass_weighted":
        M = kin.mass_matrix_nu
        if M is None:
            raise ValueError("first_term mass_weighted needs the kinematics' mass matrix")
        Minv_Jt = np.linalg.solve(M, J.T)
        return (Minv_Jt @ np.linalg.solve(J @ Minv_Jt, y))[:6]
    if JJt is None:
        JJt = J @ J.T
    return (J.T @ np.linalg.solve(JJt, y))[:6]


def _twist_scale(twist: np.ndarray, max_speed: float, max_angular_speed: float) -> float:
    """The factor (<= 1) that brings a twist [w; v] within both speed limits, applied to the whole
    twist: the null-space motion is a coupled 6-D motion (the pelvis turns so that the CoM can
    move with the hands and feet held), and saturating its parts apart would change its direction."""
    speed = math.sqrt(float(twist[3:] @ twist[3:]))
    turn = math.sqrt(float(twist[:3] @ twist[:3]))
    scale = 1.0
    if speed > max_speed:
        scale = max_speed / speed
    if turn * scale > max_angular_speed:
        scale = max_angular_speed / turn
    return scale


def limit_hand_velocity(
    v_h: np.ndarray, v_h_last: np.ndarray, config: NullSpaceConfig, time_step_s: float
) -> tuple[np.ndarray, bool]:
    """(v_h (12) within the speed and per-step acceleration limits of config, starting from the
    last step's v_h_last, whether a limit acted). Per hand, [w; v] saturated by norm."""
    dt = time_step_s
    out = np.array(v_h, float)
    limited = False
    for k in range(2):
        for part, speed, accel in (
            (
                slice(6 * k, 6 * k + 3),
                config.max_hand_angular_speed_rad_s,
                config.max_hand_angular_acceleration_rad_s2,
            ),
            (slice(6 * k + 3, 6 * k + 6), config.max_hand_speed_m_s, config.max_hand_acceleration_m_s2),
        ):
            x, fast = clamp_norm(out[part], speed)
            change, sudden = clamp_norm(x - v_h_last[part], accel * dt)
            out[part] = v_h_last[part] + change
            limited = limited or fast or sudden
    return out, limited


def blocked_null_space_fraction(
    p_commanded: np.ndarray, p_limited: np.ndarray, v_null: np.ndarray, dt: float
) -> float:
    """The fraction (0 to 1) of the null-space term's CoM step dt v_null that the limits kept: 1
    minus the share of it, along v_null, of the step the limits took back (p_commanded - p_limited).

    The null-space term is one coupled motion (the body turns so that the CoM can move with the
    hands and feet held): its turn is applied in this same fraction, so that a CoM step the limits
    block does not leave the CoM frame turning on its own, which is no part of any descent of the
    potentials (experiment III's pelvis kept turning, at 0.3 deg/s, with the CoM held at its
    height limit)."""
    step = dt * np.asarray(v_null, float)
    length_sq = float(step @ step)
    if length_sq <= 1e-24:
        return 1.0
    taken_back = float((np.asarray(p_commanded, float) - np.asarray(p_limited, float)) @ step) / length_sq
    return min(max(1.0 - taken_back, 0.0), 1.0)


def null_space_motion(kin: KinematicsResults, nu_des: np.ndarray) -> np.ndarray:
    """(I - J^+ J) nu_des (31,): the state motion that moves neither hands nor feet."""
    J = stacked_task_jacobian(kin)
    return nu_des - J.T @ np.linalg.solve(J @ J.T, J @ nu_des)


def integrate_desired_poses(
    x: np.ndarray,
    v_c: np.ndarray,
    v_null: np.ndarray,
    v_h: np.ndarray,
    hands_limited: bool,
    kin: KinematicsResults,
    polygon_W: np.ndarray | None,
    X_C0: dict,
    limits: CommandLimitsConfig,
    integrate_com_orientation: bool,
    dt: float,
) -> np.ndarray:
    """NullSpaceIntegrator's update, the reference (kernels.integrate_desired_poses_kernel is its
    compiled twin): the next state (37) from the state x (the three desired poses as (p,
    quaternion wxyz), 21; the last limited hand command, 12; the limit flags, 4).

    The CoM frame integrates v_c (its turn only with integrate_com_orientation), each hand its
    part of v_h; the poses then take the balancer's limits (limit_desired_poses), so that a
    limited demand does not wind up. Where the CoM's step was limited, the null-space term's
    turn (v_null, its part of v_c) goes only as far as its step was kept
    (blocked_null_space_fraction), within the tilt limit.
    """
    x = np.array(x, float)
    v_c = np.array(v_c, float)
    if not integrate_com_orientation:
        v_c[:3] = 0.0
    com_start = x[0:7].copy()
    for i, twist in enumerate((v_c, v_h[:6], v_h[6:])):
        p, q = integrate_pose(x[7 * i : 7 * i + 3], x[7 * i + 3 : 7 * i + 7], twist, dt)
        x[7 * i : 7 * i + 3] = p
        x[7 * i + 3 : 7 * i + 7] = q
    com, hands, pose_limited = limit_desired_poses(
        vector_to_pose(x[0:7]),
        {"right_hand": vector_to_pose(x[7:14]), "left_hand": vector_to_pose(x[14:21])},
        kin.X_WC,
        kin.p_WCm,
        {name: kin.end_effectors[name].X_WE for name in HANDS},
        polygon_W,
        X_C0,
        limits,
    )
    if pose_limited[0] and integrate_com_orientation:
        kept = blocked_null_space_fraction(x[0:3], com.translation(), v_null[3:], dt)
        if kept < 1.0:
            turn = v_c.copy()
            turn[:3] -= (1.0 - kept) * np.asarray(v_null[:3], float)
            turn[3:] = 0.0
            _, q = integrate_pose(com_start[0:3], com_start[3:7], turn, dt)
            com = RigidTransform(
                limit_rotation(
                    vector_to_pose(np.concatenate([com.translation(), q])).rotation(),
                    X_C0["com"].rotation(),
                    limits.max_com_tilt_rad,
                )[0],
                com.translation(),
            )
    for i, X in enumerate((com, hands["right_hand"], hands["left_hand"])):
        if pose_limited[i]:
            x[7 * i : 7 * i + 7] = pose_to_vector(X)
    x[21:33] = v_h
    x[33:37] = [*pose_limited, float(hands_limited)]
    return x
