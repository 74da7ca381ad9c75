"""The passivity-based compliance balancer (paper Sec. II-B; Henze, Roa, Ott, IJRR 2016).

Closed loop it aims at, in the paper's coordinates nu (teleop_drake.robot.kinematics):

    M nu_dot + C nu = [F_c; 0] + J_int^T W_int

a 6-D spring-damper on the CoM frame plus one on each hand, with gravity
cancelled exactly (it acts on the CoM frame's rows only). For this the feet
must apply at the CoM

    Ad_bal^T F_bal = g_c + F_c + Ad_int^T W_int                     (eq. 5)

distributed by the QP of teleop_drake.maths.wrench_distribution, and the joints

    tau = -Jbar_bal^T F_bal + Jbar_int^T W_int + N^T tau_posture      (eq. 7)

Sign conventions. F_c and W_int are the wrenches [tau; f] that the springs
apply to the CoM frame and to the hands (world frame, pulling toward the
desired poses); F_bal are the wrenches the ground applies to the feet. The
paper's F_int is the opposite, -W_int, a wrench "from the environment". The
posture term acts in the one-dimensional null space of all four end-effector
tasks (the internal degree of freedom): it changes no end-effector wrench.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from teleop_drake.common.errors import UserError
from teleop_drake.common.validation import require_non_negative, require_positive, require_positive_vector
from teleop_drake.maths.command_limits import (
    CommandLimitsConfig,
    validate_command_limits_config,
)
from teleop_drake.maths.polygon import signed_distance_to_edges
from teleop_drake.maths.wrench_distribution import (
    PITCH_MOMENT_WEIGHT,
    ROLL_MOMENT_WEIGHT,
    CopRectangle,
    WrenchDistributionQP,
    foot_wrench_map,
    gravity_compensation_wrench,
)
from teleop_drake.robot.kinematics import FEET, HANDS, KinematicsResults

GRAVITY_M_S2 = 9.81


@dataclass
class BalancerConfig:
    """Gains and contact model of the compliance balancer. Diagonal gains along world axes.

    Fields (units in the names):
        com_stiffness_N_per_m, com_damping_N_s_per_m: CoM translational spring-damper (x, y, z).
        com_rotational_stiffness_N_m_per_rad, com_rotational_damping_N_m_s_per_rad: the CoM
            frame's orientation (the pelvis's) spring-damper.
        hand_stiffness_N_per_m, hand_damping_N_s_per_m, hand_rotational_stiffness_N_m_per_rad,
            hand_rotational_damping_N_m_s_per_rad: each hand's spring-damper.
        posture_stiffness_N_m_per_rad, posture_damping_N_m_s_per_rad: the joint posture
            term, projected into the tasks' null space.
        arm_joint_damping_N_m_s_per_rad: viscous damping on every arm joint, not projected:
            it damps the arms where the hand tasks do not reach (near a stretched elbow the
            shoulder and wrist yaw axes align and the hand spring cannot hold them). Small
            next to the hand task's own damping seen at a joint (60 N s/m at a 0.5 m lever is
            15 N m s/rad).
        f_min_N: minimum normal force per foot (50 N on TORO).
        friction_coefficient: mu of the friction pyramid. 0.6: the plant's ground friction is
            1.0 (a cone), and a pyramid |f_x|, |f_y| <= mu f_z lies inside that cone only for
            mu <= 1 / sqrt(2) = 0.71; 0.6 leaves a margin, so the feet do not slip at a
            corner of the pyramid.
        torsional_friction_m: |tau_z| <= this * f_z per foot.
        qp_solver: "daqp", "osqp" or "clarabel".
        qp_regularization_torque, qp_regularization_force: the QP's Q diagonal relative to
            the equality weight of a force (1) (1/(N m)^2, 1/N^2).
        qp_roll_moment_weight, qp_pitch_moment_weight: the equality's weight on the moment about
            the feet's forward axis (100: roll first, no foot lifts) and about their lateral axis
            (0.01: the force first, the body pitches, the hip strategy) at the CoM, relative to a
            force's 1 (N^2 / (N m)^2; teleop_drake.maths.wrench_distribution).
        limits: the bounds on the desired poses (teleop_drake.maths.command_limits): demands the
            robot cannot meet are limited, not obeyed.
    """

    com_stiffness_N_per_m: list[float] = field(default_factory=lambda: [3000.0, 3000.0, 3000.0])
    com_damping_N_s_per_m: list[float] = field(default_factory=lambda: [1000.0, 1000.0, 1000.0])
    com_rotational_stiffness_N_m_per_rad: list[float] = field(default_factory=lambda: [800.0, 800.0, 400.0])
    com_rotational_damping_N_m_s_per_rad: list[float] = field(default_factory=lambda: [80.0, 80.0, 40.0])
    hand_stiffness_N_per_m: list[float] = field(default_factory=lambda: [800.0, 800.0, 800.0])
    hand_damping_N_s_per_m: list[float] = field(default_factory=lambda: [60.0, 60.0, 60.0])
    hand_rotational_stiffness_N_m_per_rad: list[float] = field(default_factory=lambda: [20.0, 20.0, 20.0])
    hand_rotational_damping_N_m_s_per_rad: list[float] = field(default_factory=lambda: [1.5, 1.5, 1.5])
    posture_stiffness_N_m_per_rad: float = 60.0
    posture_damping_N_m_s_per_rad: float = 6.0
    arm_joint_damping_N_m_s_per_rad: float = 1.0
    f_min_N: float = 50.0
    friction_coefficient: float = 0.6
    torsional_friction_m: float = 0.02
    qp_solver: str = "daqp"
    qp_regularization_torque: float = 1e-4
    qp_regularization_force: float = 1e-5
    qp_roll_moment_weight: float = ROLL_MOMENT_WEIGHT
    qp_pitch_moment_weight: float = PITCH_MOMENT_WEIGHT
    limits: CommandLimitsConfig = field(default_factory=CommandLimitsConfig)


def validate_balancer_config(
    config: BalancerConfig, weight_N: float | None = None, prefix: str = "balancer"
) -> None:
    """Raises UserError naming the field when a gain is not positive (definite) or out of range."""
    for name in (
        "com_stiffness_N_per_m",
        "com_damping_N_s_per_m",
        "com_rotational_stiffness_N_m_per_rad",
        "com_rotational_damping_N_m_s_per_rad",
        "hand_stiffness_N_per_m",
        "hand_damping_N_s_per_m",
        "hand_rotational_stiffness_N_m_per_rad",
        "hand_rotational_damping_N_m_s_per_rad",
    ):
        require_positive_vector(getattr(config, name), 3, f"{prefix}.{name}")
    for name in (
        "posture_stiffness_N_m_per_rad",
        "posture_damping_N_m_s_per_rad",
        "friction_coefficient",
        "qp_roll_moment_weight",
        "qp_pitch_moment_weight",
    ):
        require_positive(getattr(config, name), f"{prefix}.{name}")
    require_non_negative(config.arm_joint_damping_N_m_s_per_rad, f"{prefix}.arm_joint_damping_N_m_s_per_rad")
    if not (math.isfinite(config.f_min_N) and config.f_min_N >= 0):
        raise UserError(f"{prefix}.f_min_N must be >= 0, got {config.f_min_N!r}")
    if weight_N is not None and config.f_min_N > weight_N / 2:
        raise UserError(
            f"{prefix}.f_min_N = {config.f_min_N} N is above half the robot's weight ({weight_N / 2:.1f} N): "
            "two feet could not both carry it"
        )
    if config.torsional_friction_m < 0:
        raise UserError(f"{prefix}.torsional_friction_m must be >= 0, got {config.torsional_friction_m!r}")
    if config.qp_solver not in ("daqp", "osqp", "clarabel"):
        raise UserError(f"{prefix}.qp_solver must be daqp, osqp or clarabel, got {config.qp_solver!r}")
    validate_command_limits_config(config.limits, prefix=f"{prefix}.limits")


def make_wrench_qp(config: BalancerConfig, cops: list[CopRectangle]) -> WrenchDistributionQP:
    """The foot-wrench QP with the contact model and weights of a BalancerConfig."""
    return WrenchDistributionQP(
        cops,
        f_min_N=config.f_min_N,
        mu=config.friction_coefficient,
        mu_torsion_m=config.torsional_friction_m,
        regularization_torque=config.qp_regularization_torque,
        regularization_force=config.qp_regularization_force,
        solver=config.qp_solver,
        roll_moment_weight=config.qp_roll_moment_weight,
        pitch_moment_weight=config.qp_pitch_moment_weight,
    )


def rotation_error_W(R_WD: RotationMatrix, R_WB: RotationMatrix) -> np.ndarray:
    """The rotation vector (rad, world frame) that turns B's orientation into D's: log(R_WD R_WB^T)."""
    angle_axis = (R_WD @ R_WB.inverse()).ToAngleAxis()
    return angle_axis.axis() * angle_axis.angle()


def compliance_wrench(
    X_WD: RigidTransform,
    X_WB: RigidTransform,
    V_WB: np.ndarray,
    rotational_stiffness: np.ndarray,
    rotational_damping: np.ndarray,
    stiffness: np.ndarray,
    damping: np.ndarray,
) -> np.ndarray:
    """A 6-D spring-damper's wrench [tau; f] on frame B toward the desired pose D (world frame)."""
    tau = (
        rotational_stiffness * rotation_error_W(X_WD.rotation(), X_WB.rotation())
        - rotational_damping * V_WB[:3]
    )
    f = stiffness * (X_WD.translation() - X_WB.translation()) - damping * V_WB[3:]
    return np.concatenate([tau, f])


def null_space_direction(Jbar_stack: np.ndarray, pivot: int = 0) -> np.ndarray:
    """Unit joint-torque directions that no end-effector feels: the null space of Jbar^T (n x k).

    For the usual 24 x 25 stack (feet and hands) the null space is one-dimensional:
    the internal degree of freedom, in which the waist yaw (column ``pivot``)
    takes part. It is then found by one 24 x 24 solve, n = (1, -Jbar_rest^-1 Jbar_pivot),
    normalised; a QR decomposition is the fallback (other sizes, or a singular solve).
    """
    rows, cols = Jbar_stack.shape
    if cols == rows + 1:
        rest = Jbar_stack[:, [c for c in range(cols) if c != pivot]]
        try:
            x = np.linalg.solve(rest, -Jbar_stack[:, pivot])
        except np.linalg.LinAlgError:
            x = None
        if x is not None and np.all(np.isfinite(x)) and np.linalg.norm(x) < 1e6:
            n = np.insert(x, pivot, 1.0)
            return (n / np.linalg.norm(n))[:, None]
    Q, _ = np.linalg.qr(Jbar_stack.T, mode="complete")
    return Q[:, rows:]


@dataclass
class BalancerCommand:
    """What one balancer evaluation produces (world frame unless said).

    joint_torques: (25,) actuator order, N m, after the torque limits; joint_torques_unclipped.
    saturated: number of joints at their limit. F_c: CoM compliance wrench; W_hands: (12,)
    right and left hand compliance wrenches as applied (the springs' times hand_wrench_scale,
    the share the feet carry, in [0, 1]: balance before the hands); F_feet_S: (12,) QP foot wrenches in the sole
    frames; F_feet_W: the same in the world; residual: (6,) the unmet part of eq. (5);
    qp_status, qp_iterations, qp_solve_us.
    """

    joint_torques: np.ndarray
    joint_torques_unclipped: np.ndarray
    saturated: int
    F_c: np.ndarray
    W_hands: np.ndarray
    F_feet_S: np.ndarray
    F_feet_W: np.ndarray
    residual: np.ndarray
    qp_status: int
    qp_iterations: int
    qp_solve_us: float
    hand_wrench_scale: float = 1.0


def hand_share_limit(p_WCm_xy: np.ndarray, polygon_W: np.ndarray, com_margin_m: float) -> float:
    """The most of the hands' wrenches the feet may carry, in [0, 1]: 1 while the CoM is at least
    com_margin_m inside every polygon edge, falling linearly to 0 at the edge. The hands' springs
    pull on the CoM (eq. 5 carries their reaction); near an edge balance comes first and they
    give way, whatever the QP could still carry."""
    if com_margin_m <= 0:
        return 1.0
    distance = float(np.min(signed_distance_to_edges(polygon_W, p_WCm_xy)))
    return min(max(distance / com_margin_m, 0.0), 1.0)


def compute_balancer_command(
    kin: KinematicsResults,
    X_WCd: RigidTransform,
    X_WHd: dict[str, RigidTransform],
    config: BalancerConfig,
    qp: WrenchDistributionQP,
    q_posture: np.ndarray,
    torque_limits: np.ndarray,
    actuator_v_indices: np.ndarray,
    arm_joints: np.ndarray | None = None,
) -> BalancerCommand:
    """The balancer's law, eq. (5)-(7), for one instant. Pure apart from updating the QP in place.

    arm_joints: (25,) bool, actuator order: the joints that get arm_joint_damping_N_m_s_per_rad
    (None: none)."""
    desired = (X_WCd, X_WHd["right_hand"], X_WHd["left_hand"])
    return BalancerLaw(config, torque_limits, actuator_v_indices, arm_joints).command(
        kin, desired, [X.GetAsMatrix4().tolist() for X in desired], qp, np.asarray(q_posture, float)
    )


def reference_balancer_command(
    kin: KinematicsResults,
    X_WCd: RigidTransform,
    X_WHd: dict[str, RigidTransform],
    config: BalancerConfig,
    qp: WrenchDistributionQP,
    q_posture: np.ndarray,
    torque_limits: np.ndarray,
    actuator_v_indices: np.ndarray,
    arm_joints: np.ndarray | None = None,
    hand_share_max: float = 1.0,
) -> BalancerCommand:
    """The balancer's law, eq. (5)-(7), written as the composition of its reference functions
    (compliance_wrench, foot_wrench_map, the QP, null_space_direction): the readable form of
    BalancerLaw.command, which computes the same (a test holds them equal to 1e-9 on random
    states) on Python floats and whole stacks, for speed."""
    hand_gains = (
        np.asarray(config.hand_rotational_stiffness_N_m_per_rad, float),
        np.asarray(config.hand_rotational_damping_N_m_s_per_rad, float),
        np.asarray(config.hand_stiffness_N_per_m, float),
        np.asarray(config.hand_damping_N_s_per_m, float),
    )
    F_c = compliance_wrench(
        X_WCd,
        kin.X_WC,
        kin.V_WC,
        np.asarray(config.com_rotational_stiffness_N_m_per_rad, float),
        np.asarray(config.com_rotational_damping_N_m_s_per_rad, float),
        np.asarray(config.com_stiffness_N_per_m, float),
        np.asarray(config.com_damping_N_s_per_m, float),
    )
    ees = kin.end_effectors
    W_hands = [compliance_wrench(X_WHd[h], ees[h].X_WE, ees[h].V_WE, *hand_gains) for h in HANDS]
    weight_N = kin.mass_kg * GRAVITY_M_S2
    b = gravity_compensation_wrench(kin.mass_kg, GRAVITY_M_S2) + F_c
    h = sum(
        foot_wrench_map(np.eye(3), ees[name].X_WE.translation() - kin.p_WCm) @ W
        for name, W in zip(HANDS, W_hands, strict=True)
    )
    R_WS = [ees[f].X_WE.rotation().matrix() for f in FEET]
    A = np.hstack(
        [foot_wrench_map(R, ees[f].X_WE.translation() - kin.p_WCm) for f, R in zip(FEET, R_WS, strict=True)]
    )
    solution = qp.solve(A, b, qp.default_wrenches(weight_N), h, hand_share_max)
    F_W = np.concatenate(
        [
            np.concatenate([R @ solution.F_S[6 * k : 6 * k + 3], R @ solution.F_S[6 * k + 3 : 6 * k + 6]])
            for k, R in enumerate(R_WS)
        ]
    )
    scale = solution.hand_wrench_scale
    # Eq. (7): tau = -Jbar_bal^T F_bal + Jbar_int^T s W_int + N N^T tau_posture.
    J_nu = np.concatenate([ees[name].J_nu for name in FEET + HANDS])
    w = np.concatenate([-F_W, scale * W_hands[0], scale * W_hands[1]])
    Jbar = J_nu[:, 6:]
    tau_v = Jbar.T @ w
    q_joints, v_joints = kin.q[7:], kin.v[6:]
    tau_posture = config.posture_stiffness_N_m_per_rad * (np.asarray(q_posture, float) - q_joints)
    tau_posture -= config.posture_damping_N_m_s_per_rad * v_joints
    N = null_space_direction(Jbar)
    tau_v += N @ (N.T @ tau_posture)
    joint_index = np.asarray(actuator_v_indices) - 6
    mask = np.zeros(len(joint_index), bool) if arm_joints is None else np.asarray(arm_joints, bool)
    u = tau_v[joint_index] - config.arm_joint_damping_N_m_s_per_rad * mask * v_joints[joint_index]
    limits = np.asarray(torque_limits, float)
    clipped = np.minimum(np.maximum(u, -limits), limits)
    return BalancerCommand(
        joint_torques=clipped,
        joint_torques_unclipped=u,
        saturated=int(np.sum(np.abs(u) >= limits)),
        F_c=F_c,
        W_hands=scale * np.concatenate(W_hands),
        F_feet_S=solution.F_S,
        F_feet_W=F_W,
        residual=solution.residual,
        qp_status=solution.status,
        qp_iterations=solution.iterations,
        qp_solve_us=solution.solve_us,
        hand_wrench_scale=scale,
    )


#: The end effectors' order in the stacks the law works on: the feet, then the hands.
_EE_ORDER = FEET + HANDS


class BalancerLaw:
    """compute_balancer_command with its constants (gains, limits, index maps) computed once.

    The small 3- and 6-vectors (spring errors, wrenches, the foot-wrench map A) are worked
    out on Python floats, the large products (the QP's cost, J^T w, the null space) with
    numpy on whole stacks: per step, each numpy or pydrake call costs more than its flops.
    """

    def __init__(
        self,
        config: BalancerConfig,
        torque_limits: np.ndarray,
        actuator_v_indices: np.ndarray,
        arm_joints: np.ndarray | None = None,
    ):
        def floats(name):
            return [float(x) for x in getattr(config, name)]

        # [tau; f] gains of the CoM frame's, the right and the left hand's spring-dampers.
        hand_k = floats("hand_rotational_stiffness_N_m_per_rad") + floats("hand_stiffness_N_per_m")
        hand_d = floats("hand_rotational_damping_N_m_s_per_rad") + floats("hand_damping_N_s_per_m")
        self.stiffness = (
            floats("com_rotational_stiffness_N_m_per_rad") + floats("com_stiffness_N_per_m") + hand_k + hand_k
        )
        self.damping = (
            floats("com_rotational_damping_N_m_s_per_rad") + floats("com_damping_N_s_per_m") + hand_d + hand_d
        )
        self.kp = config.posture_stiffness_N_m_per_rad
        self.kd = config.posture_damping_N_m_s_per_rad
        self.limit_list = [float(x) for x in torque_limits]
        self.joint_index = np.asarray(actuator_v_indices) - 6
        mask = np.zeros(len(self.joint_index), bool) if arm_joints is None else np.asarray(arm_joints, bool)
        self.joint_damping = config.arm_joint_damping_N_m_s_per_rad * mask

    def command(
        self,
        kin: KinematicsResults,
        desired,
        desired_M,
        qp: WrenchDistributionQP,
        q_posture,
        hand_share_max: float = 1.0,
    ):
        """desired: X_WCd, X_WRd, X_WLd; desired_M: the same as nested lists (GetAsMatrix4().tolist())."""
        ees = kin.end_effectors
        right_hand, left_hand = ees["right_hand"], ees["left_hand"]
        stack = kin.stack
        if stack is not None and stack.names == _EE_ORDER:
            J_nu = stack.J_nu
            V = kin.V_WC.tolist() + stack.V_WE[12:24].tolist()
        else:
            J_nu = np.concatenate([ees[name].J_nu for name in _EE_ORDER])
            V = kin.V_WC.tolist() + right_hand.V_WE.tolist() + left_hand.V_WE.tolist()
        c0, c1, c2 = kin.p_WCm.tolist()
        # The CoM frame (pelvis orientation at the CoM) and the hands, as nested lists.
        M_C = kin.X_WC.GetAsMatrix4().tolist()
        M_R = right_hand.X_WE.GetAsMatrix4().tolist()
        M_L = left_hand.X_WE.GetAsMatrix4().tolist()

        # The spring-dampers' errors [rotation vector; position] of the CoM frame and the hands,
        # then their wrenches F_c, W_right, W_left (compliance_wrench).
        e = []
        for M_D, M_B in ((desired_M[0], M_C), (desired_M[1], M_R), (desired_M[2], M_L)):
            e += _rotation_error(M_D, M_B)
            e += (M_D[0][3] - M_B[0][3], M_D[1][3] - M_B[1][3], M_D[2][3] - M_B[2][3])
        W = [k * x - d * v for k, x, d, v in zip(self.stiffness, e, self.damping, V, strict=True)]

        # b_0 = g_c + F_c, what the balance needs, and h = Ad_hands^T W_hands, the hands'
        # reactions at the CoM: Ad^T [tau; f] = [tau + r x f; f] with r = p_WH - p_WCm.
        mass_kg = kin.mass_kg
        weight_N = mass_kg * GRAVITY_M_S2
        b = np.array((W[0], W[1], W[2], W[3], W[4], weight_N + W[5]))
        h0 = h1 = h2 = h3 = h4 = h5 = 0.0
        for M, k in ((M_R, 6), (M_L, 12)):
            rx, ry, rz = M[0][3] - c0, M[1][3] - c1, M[2][3] - c2
            tx, ty, tz, fx, fy, fz = W[k : k + 6]
            h0 += tx + (ry * fz - rz * fy)
            h1 += ty + (rz * fx - rx * fz)
            h2 += tz + (rx * fy - ry * fx)
            h3 += fx
            h4 += fy
            h5 += fz
        h = np.array((h0, h1, h2, h3, h4, h5))

        # A = [A_r, A_l], A_k = [[R, [r]x R], [0, R]] with r = p_WS - p_WCm (foot_wrench_map).
        M_r = ees["right_foot"].X_WE.GetAsMatrix4().tolist()
        M_l = ees["left_foot"].X_WE.GetAsMatrix4().tolist()
        # fmt: off
        top = ([], [], [])
        for M in (M_r, M_l):
            R0, R1, R2 = M[0], M[1], M[2]
            rx, ry, rz = R0[3] - c0, R1[3] - c1, R2[3] - c2
            top[0].extend((R0[0], R0[1], R0[2], ry * R2[0] - rz * R1[0], ry * R2[1] - rz * R1[1], ry * R2[2] - rz * R1[2]))
            top[1].extend((R1[0], R1[1], R1[2], rz * R0[0] - rx * R2[0], rz * R0[1] - rx * R2[1], rz * R0[2] - rx * R2[2]))
            top[2].extend((R2[0], R2[1], R2[2], rx * R1[0] - ry * R0[0], rx * R1[1] - ry * R0[1], rx * R1[2] - ry * R0[2]))
        A = np.fromiter(
            (
                *top[0], *top[1], *top[2],
                0.0, 0.0, 0.0, M_r[0][0], M_r[0][1], M_r[0][2], 0.0, 0.0, 0.0, M_l[0][0], M_l[0][1], M_l[0][2],
                0.0, 0.0, 0.0, M_r[1][0], M_r[1][1], M_r[1][2], 0.0, 0.0, 0.0, M_l[1][0], M_l[1][1], M_l[1][2],
                0.0, 0.0, 0.0, M_r[2][0], M_r[2][1], M_r[2][2], 0.0, 0.0, 0.0, M_l[2][0], M_l[2][1], M_l[2][2],
            ),
            float,
            72,
        ).reshape(6, 12)
        # fmt: on

        solution = qp.solve(A, b, qp.default_wrenches(weight_N), h, hand_share_max)

        # The foot wrenches in the world; w = [-F_r,W; -F_l,W; s W_right; s W_left] for Jbar^T w:
        # the hands apply the share s of their wrenches that the feet carry.
        F = solution.F_S.tolist()
        F_W = []
        for k, M in enumerate((M_r, M_l)):
            R0, R1, R2 = M[0], M[1], M[2]
            for j in (6 * k, 6 * k + 3):
                x, y, z = F[j], F[j + 1], F[j + 2]
                F_W += (
                    R0[0] * x + R0[1] * y + R0[2] * z,
                    R1[0] * x + R1[1] * y + R1[2] * z,
                    R2[0] * x + R2[1] * y + R2[2] * z,
                )
        w = [-f for f in F_W]
        scale = solution.hand_wrench_scale
        w += [scale * x for x in W[6:]]

        # Posture in the null space of every end-effector task (the internal DoF): with m spanning
        # it, N N^T tau_posture = m (m . tau_posture) / |m|^2, appended to J^T w as one more row.
        null_row = _null_direction_row(J_nu)
        q_joints, v_joints = kin.q[7:], kin.v[6:]
        if null_row is None:
            N = null_space_direction(J_nu[:, 6:])
            tau_v = np.fromiter(w, float, len(w)) @ J_nu[:, 6:]
            tau_v += N @ (N.T @ (self.kp * (q_posture - q_joints) - self.kd * v_joints))
        else:
            J_aug, m_norm_sq = null_row
            m = J_aug[-1]
            sigma = (self.kp * float((q_posture - q_joints) @ m) - self.kd * float(v_joints @ m)) / m_norm_sq
            w.append(sigma)
            tau_v = np.fromiter(w, float, len(w)) @ J_aug
        u = tau_v[self.joint_index]
        u -= self.joint_damping * v_joints[self.joint_index]

        # The torque limits (np.minimum(np.maximum(u, -limit), limit)) and the joints at them.
        clipped, saturated = [], 0
        for x, limit in zip(u.tolist(), self.limit_list, strict=True):
            if x >= limit:
                clipped.append(limit)
                saturated += 1
            elif x <= -limit:
                clipped.append(-limit)
                saturated += 1
            else:
                clipped.append(x)
        W = np.fromiter(W, float, 18)
        return BalancerCommand(
            joint_torques=np.fromiter(clipped, float, len(clipped)),
            joint_torques_unclipped=u,
            saturated=saturated,
            F_c=W[:6],
            W_hands=scale * W[6:],
            F_feet_S=solution.F_S,
            F_feet_W=np.fromiter(F_W, float, 12),
            residual=solution.residual,
            qp_status=solution.status,
            qp_iterations=solution.iterations,
            qp_solve_us=solution.solve_us,
            hand_wrench_scale=scale,
        )


def _rotation_error(D: list, B: list) -> tuple[float, float, float]:
    """rotation_error_W on nested lists (rows of R_WD and R_WB; extra columns ignored):
    log(R_WD R_WB^T), by the quaternion of R_WD R_WB^T (the largest of its trace and diagonal
    first, as Drake's RotationMatrix.ToQuaternion) and its angle-axis."""
    d0, d1, d2 = D[0], D[1], D[2]
    b0, b1, b2 = B[0], B[1], B[2]
    # M = R_WD R_WB^T.
    m00 = d0[0] * b0[0] + d0[1] * b0[1] + d0[2] * b0[2]
    m01 = d0[0] * b1[0] + d0[1] * b1[1] + d0[2] * b1[2]
    m02 = d0[0] * b2[0] + d0[1] * b2[1] + d0[2] * b2[2]
    m10 = d1[0] * b0[0] + d1[1] * b0[1] + d1[2] * b0[2]
    m11 = d1[0] * b1[0] + d1[1] * b1[1] + d1[2] * b1[2]
    m12 = d1[0] * b2[0] + d1[1] * b2[1] + d1[2] * b2[2]
    m20 = d2[0] * b0[0] + d2[1] * b0[1] + d2[2] * b0[2]
    m21 = d2[0] * b1[0] + d2[1] * b1[1] + d2[2] * b1[2]
    m22 = d2[0] * b2[0] + d2[1] * b2[1] + d2[2] * b2[2]
    # The quaternion (w, x, y, z), unnormalised, from the largest of the trace and the diagonal.
    trace = m00 + m11 + m22
    if trace >= m00 and trace >= m11 and trace >= m22:
        w, x, y, z = 1.0 + trace, m21 - m12, m02 - m20, m10 - m01
    elif m00 >= m11 and m00 >= m22:
        w, x, y, z = m21 - m12, 1.0 - (trace - 2.0 * m00), m01 + m10, m02 + m20
    elif m11 >= m22:
        w, x, y, z = m02 - m20, m01 + m10, 1.0 - (trace - 2.0 * m11), m12 + m21
    else:
        w, x, y, z = m10 - m01, m02 + m20, m12 + m21, 1.0 - (trace - 2.0 * m22)
    # Normalised with w >= 0, then the angle 2 atan2(|v|, w) about v / |v|.
    scale = (-1.0 if w < 0.0 else 1.0) / math.sqrt(x * x + y * y + z * z + w * w)
    w, x, y, z = w * scale, x * scale, y * scale, z * scale
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        return (0.0, 0.0, 0.0)
    angle = 2.0 * math.atan2(n, abs(w))
    return (x / n * angle, y / n * angle, z / n * angle)


def _null_direction_row(J_nu: np.ndarray) -> tuple[np.ndarray, float] | None:
    """([J_nu[:, 6:]; m], |m|^2) with m = -(1, x), the unnormalised direction of null_space_direction's
    fast solve (pivot 0) spanning the null space of Jbar^T, as a last row; None where that function
    would take its QR fallback (other sizes, a singular or ill-posed solve)."""
    rows, cols = J_nu.shape
    if cols - 6 != rows + 1:
        return None
    try:
        x = np.linalg.solve(J_nu[:, 7:], J_nu[:, 6])  # = -x of null_space_direction
    except np.linalg.LinAlgError:
        return None
    x_norm_sq = float(x @ x)  # NaN or inf unless every entry is finite (and not huge)
    if not math.sqrt(x_norm_sq) < 1e6:
        return None
    J_aug = np.empty((rows + 1, cols - 6))
    J_aug[:rows] = J_nu[:, 6:]
    J_aug[rows, 0] = -1.0
    J_aug[rows, 1:] = x
    return J_aug, 1.0 + x_norm_sq
