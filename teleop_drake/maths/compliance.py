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
    NO_POLYGON,
    CommandLimitsConfig,
    DesiredPoseLimits,
    is_float_polygon,
    validate_command_limits_config,
)
from teleop_drake.maths.kernels import (
    balancer_after_qp_kernel,
    balancer_before_qp_from_vectors_kernel,
    balancer_before_qp_kernel,
    balancer_demand_kernel,
    balancer_torques_kernel,
    command_layout,
    hand_share_kernel,
    pose_vectors_kernel,
)
from teleop_drake.maths.polygon import signed_distance_to_edges
from teleop_drake.maths.results import BalancerCommand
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
        kin, np.stack([X.GetAsMatrix4() for X in desired]), qp, np.asarray(q_posture, float)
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
#: balancer_after_qp_kernel's x where the QP did not solve (not read).
_NO_SOLUTION = np.zeros(13)


class BalancerLaw:
    """compute_balancer_command with its constants (gains, limits, index maps) computed once.

    The block's step is :meth:`step`: the desired poses' limits, the hands' share and the law, as
    two compiled calls around the QP (balancer_before_qp_kernel, balancer_after_qp_kernel;
    teleop_drake.maths.kernels). :meth:`command` is the law alone, on limited poses, as two
    kernels around the QP: balancer_demand_kernel (the spring-dampers' wrenches, the feet's wrench
    map A, b_0 and h) and balancer_torques_kernel (the foot wrenches in the world, J^T w and the
    posture in the null space, the torque limits); step's parts, where a fused call hands over.
    Where the null direction's fast 24 x 24 solve does not apply (other sizes, a singular solve),
    the posture takes null_space_direction's QR, as the reference.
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
        self.stiffness = np.array(
            floats("com_rotational_stiffness_N_m_per_rad") + floats("com_stiffness_N_per_m") + hand_k + hand_k
        )
        self.damping = np.array(
            floats("com_rotational_damping_N_m_s_per_rad") + floats("com_damping_N_s_per_m") + hand_d + hand_d
        )
        self.kp = float(config.posture_stiffness_N_m_per_rad)
        self.kd = float(config.posture_damping_N_m_s_per_rad)
        self.limits = np.array(torque_limits, float)
        self.joint_index = np.asarray(actuator_v_indices, np.int64) - 6
        mask = np.zeros(len(self.joint_index), bool) if arm_joints is None else np.asarray(arm_joints, bool)
        self.joint_damping = config.arm_joint_damping_N_m_s_per_rad * mask.astype(float)
        # Where balancer_after_qp_kernel's packed result holds each array (command_layout).
        self.layout = command_layout(len(self.joint_index))
        self.held_poses = self.layout["held_poses"][0]

    def command(
        self,
        kin: KinematicsResults,
        desired_M: np.ndarray,
        qp: WrenchDistributionQP,
        q_posture: np.ndarray,
        hand_share_max: float = 1.0,
    ) -> BalancerCommand:
        """desired_M: X_WCd, X_WRd, X_WLd as matrices (3, 4, 4)."""
        stack = kin.stack
        if stack is not None and stack.names == _EE_ORDER:
            J_nu = stack.J_nu
            V = np.concatenate((kin.V_WC, stack.V_WE[12:24]))
        else:
            ees = kin.end_effectors
            J_nu = np.concatenate([ees[name].J_nu for name in _EE_ORDER])
            V = np.concatenate([kin.V_WC] + [ees[name].V_WE for name in HANDS])
        E = kin.pose_stack
        W, A, b, h = balancer_demand_kernel(
            desired_M, E, kin.p_WCm, V, kin.mass_kg, GRAVITY_M_S2, self.stiffness, self.damping
        )
        solution = qp.solve(A, b, qp.default_wrenches(kin.mass_kg * GRAVITY_M_S2), h, hand_share_max)
        scale = solution.hand_wrench_scale
        q_joints, v_joints = kin.q[7:], kin.v[6:]
        clipped, u, saturated, F_W, fast = balancer_torques_kernel(
            solution.F_S,
            scale,
            W,
            E,
            J_nu,
            self.kp,
            self.kd,
            np.asarray(q_posture, float),
            q_joints,
            v_joints,
            self.joint_index,
            self.joint_damping,
            self.limits,
        )
        if not fast:
            clipped, u, saturated = self._torques_by_qr(
                F_W, scale * W[6:], J_nu, q_posture, q_joints, v_joints
            )
        return BalancerCommand(
            joint_torques=clipped,
            joint_torques_unclipped=u,
            saturated=int(saturated),
            F_c=W[:6],
            W_hands=scale * W[6:],
            F_feet_S=solution.F_S,
            F_feet_W=F_W,
            residual=solution.residual,
            qp_status=solution.status,
            qp_iterations=solution.iterations,
            qp_solve_us=solution.solve_us,
            hand_wrench_scale=scale,
        )

    def _torques_by_qr(self, F_W, W_hands, J_nu, q_posture, q_joints, v_joints):
        """(clipped, unclipped, the number at a limit): the torques with the posture's null
        direction from null_space_direction's QR (the reference's), where the fast solve fails."""
        w = np.concatenate([-F_W, W_hands])
        N = null_space_direction(J_nu[:, 6:])
        tau_v = w @ J_nu[:, 6:]
        tau_v += N @ (N.T @ (self.kp * (np.asarray(q_posture, float) - q_joints) - self.kd * v_joints))
        u = tau_v[self.joint_index] - self.joint_damping * v_joints[self.joint_index]
        clipped = np.minimum(np.maximum(u, -self.limits), self.limits)
        return clipped, u, int(np.sum(np.abs(u) >= self.limits))

    def _fuses(self, kin: KinematicsResults, polygon_W, qp: WrenchDistributionQP) -> bool:
        """Whether the step is the two compiled calls around the QP: two feet, the feet-then-hands
        stack and a float polygon (or none)."""
        stack = kin.stack
        return (
            stack is not None
            and stack.names == _EE_ORDER
            and len(qp.F) == 12
            and (polygon_W is None or is_float_polygon(polygon_W))
        )

    def _before_qp_arguments(self, kin, polygon_W, pose_limits, qp) -> tuple:
        """balancer_before_qp_kernel's arguments after the desired poses."""
        limits = pose_limits.config
        return (
            kin.pose_stack,
            kin.p_WCm,
            kin.V_WC,
            kin.stack.V_WE,
            NO_POLYGON if polygon_W is None else polygon_W,
            limits.keep_com_in_polygon,
            limits.com_margin_m,
            pose_limits.M_C0,
            pose_limits.M_C0H,
            pose_limits.bounds,
            kin.mass_kg,
            GRAVITY_M_S2,
            self.stiffness,
            self.damping,
            *qp.cost_weights,
            *qp.cost_arrays,
        )

    def _after_qp(self, limited, share, work, kin, qp, q_posture):
        """The QP and balancer_after_qp_kernel after balancer_before_qp_kernel's (limited, share,
        work): (the command, the limited flags, the held-pose vector)."""
        stack = kin.stack
        x, status, iterations, solve_us, _, s_max = qp.solve_cost(share)
        out, scale, saturated, fast = balancer_after_qp_kernel(
            x if status == 0 else _NO_SOLUTION,
            status == 0,
            s_max,
            work,
            kin.pose_stack,
            stack.J_nu,
            self.kp,
            self.kd,
            np.asarray(q_posture, float),
            kin.q,
            kin.v,
            self.joint_index,
            self.joint_damping,
            self.limits,
        )
        layout = self.layout
        if not fast:
            n = len(self.joint_index)
            clipped, u, saturated = self._torques_by_qr(
                out[layout["F_feet_W"][0]], out[layout["W_hands"][0]], stack.J_nu, q_posture,
                kin.q[7:], kin.v[6:],
            )  # fmt: skip
            out[:n], out[n : 2 * n] = clipped, u
        command = BalancerCommand.packed(
            out,
            layout,
            saturated=int(saturated),
            qp_status=status,
            qp_iterations=iterations,
            qp_solve_us=solve_us,
            hand_wrench_scale=scale,
        )
        return command, limited, out[self.held_poses]

    def step_from_vectors(
        self,
        x_com: np.ndarray,
        x_right: np.ndarray,
        x_left: np.ndarray,
        kin: KinematicsResults,
        polygon_W: np.ndarray | None,
        pose_limits: DesiredPoseLimits,
        qp: WrenchDistributionQP,
        q_posture: np.ndarray,
    ) -> tuple[BalancerCommand, np.ndarray, np.ndarray] | None:
        """:meth:`step` from the desired poses as 7-vectors (p, quaternion wxyz), their matrices
        made in the first compiled call (balancer_before_qp_from_vectors_kernel): the block's
        step, one call fewer. None where :meth:`step` would not be its two compiled calls, or a
        pose's matrix is not finite: the caller then makes the matrices (holding the last valid
        poses) and calls :meth:`step`."""
        if not self._fuses(kin, polygon_W, qp):
            return None
        limited, share, work, ok, finite = balancer_before_qp_from_vectors_kernel(
            x_com, x_right, x_left, *self._before_qp_arguments(kin, polygon_W, pose_limits, qp)
        )
        if not (ok and finite):
            return None
        return self._after_qp(limited, share, work, kin, qp, q_posture)

    def step(
        self,
        desired_M: np.ndarray,
        kin: KinematicsResults,
        polygon_W: np.ndarray | None,
        pose_limits: DesiredPoseLimits,
        qp: WrenchDistributionQP,
        q_posture: np.ndarray,
    ) -> tuple[BalancerCommand, np.ndarray, np.ndarray]:
        """The balancer's step from its desired poses: they are limited (pose_limits.apply, with
        the support polygon polygon_W (N, 2) or None), the hands' share falls near the polygon's
        edge (hand_share_limit, with limits.keep_com_in_polygon), then :meth:`command`.

        Returns (the command, the limited flags (3), the held-pose vector (21): the limited poses
        as (p, quaternion wxyz)). For two feet and the feet-then-hands stack this is two compiled
        calls around the QP (balancer_before_qp_kernel, balancer_after_qp_kernel: the same parts,
        fused); elsewhere, and wherever a part hands over to its reference, the parts one by one.
        """
        limits = pose_limits.config
        if self._fuses(kin, polygon_W, qp):
            limited, share, work, ok = balancer_before_qp_kernel(
                desired_M, *self._before_qp_arguments(kin, polygon_W, pose_limits, qp)
            )
            if ok:
                return self._after_qp(limited, share, work, kin, qp, q_posture)
        limited_D, limited = pose_limits.apply(desired_M, kin.pose_stack, kin.p_WCm, polygon_W)
        share = 1.0
        if polygon_W is not None and len(polygon_W) >= 3 and limits.keep_com_in_polygon:
            share, ok = hand_share_kernel(
                kin.p_WCm[0], kin.p_WCm[1], np.asarray(polygon_W, float), limits.com_margin_m
            )
            if not ok:
                share = hand_share_limit(kin.p_WCm[:2], polygon_W, limits.com_margin_m)
        command = self.command(kin, limited_D, qp, q_posture, share)
        return command, limited, pose_vectors_kernel(limited_D).ravel()
