"""The passivity-based compliance balancer (paper Sec. II-B; Henze, Roa, Ott, IJRR 2016).

Closed loop it aims at, in the paper's coordinates nu (teleop_drake.kinematics):

    M nu_dot + C nu = [F_c; 0] + J_int^T W_int

a 6-D spring-damper on the CoM frame plus one on each hand, with gravity
cancelled exactly (it acts on the CoM frame's rows only). For this the feet
must apply at the CoM

    Ad_bal^T F_bal = g_c + F_c + Ad_int^T W_int                     (eq. 5)

distributed by the QP of teleop_drake.wrench_distribution, and the joints

    tau = -Jbar_bal^T F_bal + Jbar_int^T W_int + N^T tau_posture      (eq. 7)

Sign conventions. F_c and W_int are the wrenches [tau; f] that the springs
apply to the CoM frame and to the hands (world frame, pulling toward the
desired poses); F_bal are the wrenches the ground applies to the feet. The
paper's F_int is the opposite, -W_int, a wrench "from the environment". The
posture term acts in the one-dimensional null space of all four end-effector
tasks (the internal degree of freedom): it changes no end-effector wrench.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, NumericParameterIndex, ValueProducer

from teleop_drake.errors import UserError
from teleop_drake.kinematics import FEET, HANDS, RobotKinematics
from teleop_drake.model import actuated_joint_indices
from teleop_drake.wrench_distribution import (
    CopRectangle,
    WrenchDistributionQP,
    foot_wrench_map,
    gravity_compensation_wrench,
)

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
        f_min_N: minimum normal force per foot (50 N on TORO).
        friction_coefficient: mu of the friction pyramid.
        torsional_friction_m: |tau_z| <= this * f_z per foot.
        qp_solver: "daqp", "osqp" or "clarabel".
        qp_regularization_torque, qp_regularization_force: the QP's Q diagonal relative to
            the equality weight 1 (1/(N m)^2, 1/N^2).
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
    f_min_N: float = 50.0
    friction_coefficient: float = 1.0
    torsional_friction_m: float = 0.02
    qp_solver: str = "daqp"
    qp_regularization_torque: float = 1e-4
    qp_regularization_force: float = 1e-5


def validate_balancer_config(config: BalancerConfig, weight_N: float | None = None, prefix: str = "balancer") -> None:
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
        value = getattr(config, name)
        if len(value) != 3 or not all(math.isfinite(v) and v > 0 for v in value):
            raise UserError(f"{prefix}.{name} must be 3 positive numbers (a positive definite diagonal gain), got {value!r}")
    for name in ("posture_stiffness_N_m_per_rad", "posture_damping_N_m_s_per_rad", "friction_coefficient"):
        value = getattr(config, name)
        if not (math.isfinite(value) and value > 0):
            raise UserError(f"{prefix}.{name} must be positive, got {value!r}")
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
    tau = rotational_stiffness * rotation_error_W(X_WD.rotation(), X_WB.rotation()) - rotational_damping * V_WB[:3]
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
    right and left hand compliance wrenches; F_feet_S: (12,) QP foot wrenches in the sole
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


def compute_balancer_command(
    kin: RobotKinematics,
    X_WCd: RigidTransform,
    X_WHd: dict[str, RigidTransform],
    config: BalancerConfig,
    qp: WrenchDistributionQP,
    q_posture: np.ndarray,
    torque_limits: np.ndarray,
    actuator_v_indices: np.ndarray,
) -> BalancerCommand:
    """The balancer's law, eq. (5)-(7), for one instant. Pure apart from updating the QP in place."""
    F_c = compliance_wrench(
        X_WCd,
        kin.X_WC,
        kin.V_WC,
        np.asarray(config.com_rotational_stiffness_N_m_per_rad),
        np.asarray(config.com_rotational_damping_N_m_s_per_rad),
        np.asarray(config.com_stiffness_N_per_m),
        np.asarray(config.com_damping_N_s_per_m),
    )
    b = gravity_compensation_wrench(kin.mass_kg, GRAVITY_M_S2) + F_c
    tau_v = np.zeros(len(kin.v) - 6)
    W_hands = []
    for hand in HANDS:
        ee = kin.end_effectors[hand]
        W = compliance_wrench(
            X_WHd[hand],
            ee.X_WE,
            ee.V_WE,
            np.asarray(config.hand_rotational_stiffness_N_m_per_rad),
            np.asarray(config.hand_rotational_damping_N_m_s_per_rad),
            np.asarray(config.hand_stiffness_N_per_m),
            np.asarray(config.hand_damping_N_s_per_m),
        )
        W_hands.append(W)
        b += ee.Ad.T @ W
        tau_v += ee.Jbar.T @ W
    A_blocks, R_blocks = [], []
    for foot in FEET:
        ee = kin.end_effectors[foot]
        R_WS = ee.X_WE.rotation().matrix()
        A_blocks.append(foot_wrench_map(R_WS, ee.X_WE.translation() - kin.p_WCm))
        R_blocks.append(R_WS)
    A = np.hstack(A_blocks)
    solution = qp.solve(A, b, qp.default_wrenches(kin.mass_kg * GRAVITY_M_S2))
    F_feet_W = np.zeros(12)
    for k, foot in enumerate(FEET):
        R = R_blocks[k]
        F_S = solution.F_S[6 * k : 6 * k + 6]
        F_W = np.concatenate([R @ F_S[:3], R @ F_S[3:]])
        F_feet_W[6 * k : 6 * k + 6] = F_W
        tau_v -= kin.end_effectors[foot].Jbar.T @ F_W
    # Posture in the null space of every end-effector task (the internal DoF).
    q_joints = kin.q[7:]
    tau_posture = config.posture_stiffness_N_m_per_rad * (q_posture - q_joints) - (
        config.posture_damping_N_m_s_per_rad * kin.v[6:]
    )
    Jbar_stack = np.vstack([kin.end_effectors[name].Jbar for name in FEET + HANDS])
    N = null_space_direction(Jbar_stack)
    tau_v += N @ (N.T @ tau_posture)
    u = tau_v[actuator_v_indices - 6]
    u_clipped = np.minimum(np.maximum(u, -torque_limits), torque_limits)
    return BalancerCommand(
        joint_torques=u_clipped,
        joint_torques_unclipped=u,
        saturated=int(np.count_nonzero(np.abs(u) >= torque_limits)),
        F_c=F_c,
        W_hands=np.concatenate(W_hands),
        F_feet_S=solution.F_S,
        F_feet_W=F_feet_W,
        residual=solution.residual,
        qp_status=solution.status,
        qp_iterations=solution.iterations,
        qp_solve_us=solution.solve_us,
    )


def _pose_to_vector(X: RigidTransform) -> np.ndarray:
    return np.concatenate([X.translation(), X.rotation().matrix().ravel()])


def _vector_to_pose(x: np.ndarray) -> RigidTransform:
    return RigidTransform(RotationMatrix(x[3:12].reshape(3, 3)), x[:3])


def _pose_is_valid(X: RigidTransform) -> bool:
    M = X.GetAsMatrix4()
    return bool(np.all(np.isfinite(M)))


POSE_INPUTS = ("desired_com_pose", "desired_right_hand_pose", "desired_left_hand_pose")


class ComplianceBalancer(LeafSystem):
    """The compliance balancer: desired CoM and hand poses in, joint torques out.

    .. pydrake_system::

        name: ComplianceBalancer
        input_ports:
        - robot_kinematics
        - desired_com_pose
        - desired_right_hand_pose
        - desired_left_hand_pose
        output_ports:
        - joint_torques
        - foot_wrenches
        - wrench_residual
        - qp_status
        - torque_saturation
        - desired_pose_invalid
        - com_compliance_wrench
        - desired_positions_W

    Ports:
        robot_kinematics: abstract RobotKinematics.
        desired_com_pose: abstract RigidTransform X_WCd (CoM position, pelvis orientation), m.
        desired_right_hand_pose, desired_left_hand_pose: abstract RigidTransform X_WHd of the hand points.
        joint_torques: 25, actuator order, N m, limited.
        foot_wrenches: 12, right then left foot [tau; f] at the sole centre, sole frame (N m, N).
        wrench_residual: 6, A F - b at the CoM, world (N m, N): the unmet part of eq. (5).
        qp_status: 3, (status: 0 solved, iterations, solve time in microseconds).
        torque_saturation: 1, the number of joints at their torque limit.
        desired_pose_invalid: 3, 1.0 where that desired pose (com, right, left) was NaN/inf
            and the last valid one is held instead.
        com_compliance_wrench: 6, F_c [tau; f], world (N m, N).
        desired_positions_W: 9, the desired CoM, right and left hand positions in use (world, m).

    State (discrete, 1 ms period): the last valid desired poses (3 x 12: p and R).
    Parameters: q_posture (25, rad, plant velocity order of the joints).
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        config: BalancerConfig,
        cops: list[CopRectangle],
        q_posture: np.ndarray,
        initial_desired_poses: dict[str, RigidTransform],
        time_step_s: float = 0.001,
    ):
        super().__init__()
        validate_balancer_config(config, plant.CalcTotalMass(plant.CreateDefaultContext()) * GRAVITY_M_S2)
        self._config = config
        self._qp = WrenchDistributionQP(
            cops,
            f_min_N=config.f_min_N,
            mu=config.friction_coefficient,
            mu_torsion_m=config.torsional_friction_m,
            regularization_torque=config.qp_regularization_torque,
            regularization_force=config.qp_regularization_force,
            solver=config.qp_solver,
        )
        _, self._v_idx = actuated_joint_indices(plant)
        self._limits = np.array([plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()])
        self._q_posture = self.DeclareNumericParameter(BasicVector(np.asarray(q_posture, float)))
        self.robot_kinematics_input = self.DeclareAbstractInputPort(
            "robot_kinematics", AbstractValue.Make(RobotKinematics.__new__(RobotKinematics))
        )
        self._pose_inputs = [self.DeclareAbstractInputPort(name, AbstractValue.Make(RigidTransform())) for name in POSE_INPUTS]
        self.desired_com_pose_input, self.desired_right_hand_pose_input, self.desired_left_hand_pose_input = self._pose_inputs
        initial = np.concatenate([_pose_to_vector(initial_desired_poses[name]) for name in POSE_INPUTS])
        self._held_poses = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(time_step_s, 0.0, self._update_held_poses)
        tickets = {self.input_port_ticket(p.get_index()) for p in [self.robot_kinematics_input, *self._pose_inputs]}
        tickets |= {
            self.discrete_state_ticket(self._held_poses),
            self.numeric_parameter_ticket(NumericParameterIndex(self._q_posture)),
        }
        self._command_cache = self.DeclareCacheEntry(
            description="balancer command",
            value_producer=ValueProducer(allocate=AbstractValue.Make((None, None, None)).Clone, calc=self._calc_command),
            prerequisites_of_calc=tickets,
        )
        after = {self._command_cache.ticket()}

        def vector_output(name, size, getter):
            return self.DeclareVectorOutputPort(
                name, size, lambda context, out: out.SetFromVector(getter(self._command_cache.Eval(context)[0])),
                prerequisites_of_calc=after,
            )

        self.joint_torques_output = vector_output("joint_torques", len(self._limits), lambda c: c.joint_torques)
        self.foot_wrenches_output = vector_output("foot_wrenches", 12, lambda c: c.F_feet_S)
        self.wrench_residual_output = vector_output("wrench_residual", 6, lambda c: c.residual)
        self.qp_status_output = vector_output(
            "qp_status", 3, lambda c: np.array([c.qp_status, c.qp_iterations, c.qp_solve_us], float)
        )
        self.torque_saturation_output = vector_output("torque_saturation", 1, lambda c: np.array([c.saturated], float))
        self.desired_pose_invalid_output = self.DeclareVectorOutputPort(
            "desired_pose_invalid", 3,
            lambda context, out: out.SetFromVector(self._command_cache.Eval(context)[1]),
            prerequisites_of_calc=after,
        )
        self.com_compliance_wrench_output = vector_output("com_compliance_wrench", 6, lambda c: c.F_c)
        self.desired_positions_output = self.DeclareVectorOutputPort(
            "desired_positions_W", 9,
            lambda context, out: out.SetFromVector(self._command_cache.Eval(context)[2]),
            prerequisites_of_calc=after,
        )

    def _valid_poses(self, context) -> tuple[list[RigidTransform], np.ndarray]:
        held = context.get_discrete_state(self._held_poses).get_value()
        poses, invalid = [], np.zeros(3)
        for i, port in enumerate(self._pose_inputs):
            X = port.Eval(context)
            if _pose_is_valid(X):
                poses.append(X)
            else:
                poses.append(_vector_to_pose(held[12 * i : 12 * i + 12]))
                invalid[i] = 1.0
        return poses, invalid

    def _update_held_poses(self, context, discrete_state):
        poses, _ = self._valid_poses(context)  # cheap next to the command; keeps the update self-contained
        discrete_state.get_mutable_vector(self._held_poses).SetFromVector(
            np.concatenate([_pose_to_vector(X) for X in poses])
        )

    def _calc_command(self, context, value):
        kin = self.robot_kinematics_input.Eval(context)
        (X_WCd, X_WRd, X_WLd), invalid = self._valid_poses(context)
        command = compute_balancer_command(
            kin,
            X_WCd,
            {"right_hand": X_WRd, "left_hand": X_WLd},
            self._config,
            self._qp,
            context.get_numeric_parameter(self._q_posture).value(),
            self._limits,
            self._v_idx,
        )
        positions = np.concatenate([X_WCd.translation(), X_WRd.translation(), X_WLd.translation()])
        value.set_value((command, invalid, positions))
