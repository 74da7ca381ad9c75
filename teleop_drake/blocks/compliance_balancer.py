"""ComplianceBalancer: the passivity-based compliance balancer block (the law in teleop_drake.maths.compliance)."""

from operator import attrgetter
from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, NumericParameterIndex, ValueProducer

from teleop_drake.maths.command_limits import DesiredPoseLimits, initial_pose_references
from teleop_drake.maths.compliance import (
    GRAVITY_M_S2,
    BalancerCommand,
    BalancerConfig,
    BalancerLaw,
    make_wrench_qp,
    validate_balancer_config,
)
from teleop_drake.maths.kernels import pose_matrices_kernel, three_pose_matrices_kernel
from teleop_drake.maths.rotations import pose_to_vector
from teleop_drake.maths.wrench_distribution import (
    CopRectangle,
    foot_wrench_map,  # noqa: F401 (re-exported: the law writes A = [A_r, A_l] out itself)
    gravity_compensation_wrench,  # noqa: F401 (re-exported)
)
from teleop_drake.robot.kinematics import KinematicsResults
from teleop_drake.robot.model import actuated_joint_indices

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
        - support_polygon_W
        output_ports:
        - joint_torques
        - foot_wrenches
        - wrench_residual
        - qp_status
        - torque_saturation
        - desired_pose_invalid
        - com_compliance_wrench
        - desired_positions_W
        - demand_limited
        - hand_wrench_scale

    Ports:
        robot_kinematics: abstract KinematicsResults.
        desired_com_pose: 7, X_WCd as (p (m), quaternion wxyz), world: the CoM position and the
            pelvis's orientation (rotations.pose_to_vector; the quaternion is normalised).
        desired_right_hand_pose, desired_left_hand_pose: 7 each, X_WHd of the hand points, as
            desired_com_pose.
        support_polygon_W: abstract numpy array (N, 2), the support polygon (world x-y, m), for the
            desired CoM's margin (teleop_drake.maths.command_limits); optional (unconnected: no polygon limit).
        joint_torques: 25, actuator order, N m, limited.
        foot_wrenches: 12, right then left foot [tau; f] at the sole centre, sole frame (N m, N).
        wrench_residual: 6, A F - (b_0 + s h) at the CoM, world (N m, N): the unmet part of what the
            feet were to carry (eq. 5 with the hands' share s; the part the hands gave up, (1 - s) h,
            is not in it: see hand_wrench_scale).
        qp_status: 3, (status: 0 solved, iterations, solve time in microseconds).
        torque_saturation: 1, the number of joints at their torque limit.
        desired_pose_invalid: 3, 1.0 where that desired pose (com, right, left) was NaN/inf
            and the last valid one is held instead.
        com_compliance_wrench: 6, F_c [tau; f], world (N m, N).
        desired_positions_W: 9, the desired CoM, right and left hand positions in use (world, m),
            after the limits.
        demand_limited: 3, 1.0 where a limit of BalancerConfig.limits changed that desired pose
            (com, right hand, left hand) this step.
        hand_wrench_scale: 1, the share s in [0, 1] of the hands' compliance wrenches that the feet
            carry and the hands apply (1: all; less when the feet cannot carry them).

    Every desired pose passes the limits of BalancerConfig.limits (the CoM near the CoM and,
    with limits.keep_com_in_polygon, inside the polygon with a margin; the hands on a leash and
    within reach) before it is tracked; with keep_com_in_polygon the hands' share of the feet's
    support also falls to 0 as the CoM nears an edge.

    State (discrete, 1 ms period): the last valid desired poses (3 x 7: p and quaternion wxyz).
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
        # The foot-wrench QP, updated in place each step: scratch, one per Context.
        qp_model = AbstractValue.Make(make_wrench_qp(config, cops))
        self.wrench_qp_scratch = self.DeclareCacheEntry(
            description="foot-wrench QP (scratch)",
            value_producer=ValueProducer(allocate=qp_model.Clone, calc=lambda context, value: None),
            prerequisites_of_calc={self.nothing_ticket()},
        )
        _, self._v_idx = actuated_joint_indices(plant)
        self._limits = np.array(
            [plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()]
        )
        self._arm_joints = np.array(
            [
                any(
                    part in plant.get_joint_actuator(i).joint().name()
                    for part in ("shoulder", "elbow", "wrist")
                )
                for i in plant.GetJointActuatorIndices()
            ]
        )
        self._law = BalancerLaw(config, self._limits, self._v_idx, self._arm_joints)
        self._q_posture = self.DeclareNumericParameter(BasicVector(np.asarray(q_posture, float)))
        self.robot_kinematics_input = self.DeclareAbstractInputPort(
            "robot_kinematics", AbstractValue.Make(KinematicsResults.__new__(KinematicsResults))
        )
        self._pose_inputs = [self.DeclareVectorInputPort(name, 7) for name in POSE_INPUTS]
        self.desired_com_pose_input, self.desired_right_hand_pose_input, self.desired_left_hand_pose_input = (
            self._pose_inputs
        )
        self.support_polygon_input = self.DeclareAbstractInputPort(
            "support_polygon_W", AbstractValue.Make(np.zeros((0, 2)))
        )
        self._pose_limits = DesiredPoseLimits(
            initial_pose_references(
                {
                    "com": initial_desired_poses["desired_com_pose"],
                    "right_hand": initial_desired_poses["desired_right_hand_pose"],
                    "left_hand": initial_desired_poses["desired_left_hand_pose"],
                }
            ),
            config.limits,
        )
        initial = np.concatenate([pose_to_vector(initial_desired_poses[name]) for name in POSE_INPUTS])
        self._held_poses = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(time_step_s, 0.0, self._update_held_poses)
        # One cached value a step: the desired poses in use (validated and limited), then the
        # command from them and the kinematics; the held-pose update and every output read it.
        tickets = {
            self.input_port_ticket(p.get_index())
            for p in (*self._pose_inputs, self.robot_kinematics_input, self.support_polygon_input)
        }
        tickets.add(self.discrete_state_ticket(self._held_poses))
        tickets.add(self.numeric_parameter_ticket(NumericParameterIndex(self._q_posture)))
        self._step_cache = self.DeclareCacheEntry(
            description="balancer step (desired poses in use, command)",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(_BalancerStep(None, None, None, None)).Clone, calc=self._calc_step
            ),
            prerequisites_of_calc=tickets,
        )
        after = {self._step_cache.ticket()}

        def vector_output(name, size, getter):
            return self.DeclareVectorOutputPort(
                name,
                size,
                lambda context, out: out.SetFromVector(getter(self._step_cache.Eval(context))),
                prerequisites_of_calc=after,
            )

        # attrgetter for the port read every step: no second Python frame per call.
        self.joint_torques_output = vector_output(
            "joint_torques", len(self._limits), attrgetter("command.joint_torques")
        )
        self.foot_wrenches_output = vector_output("foot_wrenches", 12, lambda step: step.command.F_feet_S)
        self.wrench_residual_output = vector_output("wrench_residual", 6, lambda step: step.command.residual)
        self.qp_status_output = vector_output(
            "qp_status",
            3,
            lambda step: np.array(
                [step.command.qp_status, step.command.qp_iterations, step.command.qp_solve_us], float
            ),
        )
        self.torque_saturation_output = vector_output(
            "torque_saturation", 1, lambda step: np.array([step.command.saturated], float)
        )
        self.desired_pose_invalid_output = vector_output("desired_pose_invalid", 3, lambda step: step.invalid)
        self.com_compliance_wrench_output = vector_output(
            "com_compliance_wrench", 6, lambda step: step.command.F_c
        )
        self.desired_positions_output = vector_output(
            "desired_positions_W", 9, lambda step: step.held_next[_POSITION_INDICES]
        )
        self.demand_limited_output = vector_output("demand_limited", 3, lambda step: step.limited)
        self.hand_wrench_scale_output = vector_output(
            "hand_wrench_scale", 1, lambda step: np.array([step.command.hand_wrench_scale])
        )

    def _update_held_poses(self, context, discrete_state):
        discrete_state.set_value(self._held_poses, self._step_cache.Eval(context).held_next)

    def _calc_step(self, context, value):
        """The desired poses in use: each input pose (or the held one where its matrix is not
        finite: an entry that is not, or a zero quaternion), then limited
        (teleop_drake.maths.command_limits); then the command from them (BalancerLaw.step, or
        BalancerLaw.step_from_vectors where it makes the matrices in its compiled call).

        Value: a _BalancerStep (the command, the invalid flags (3), the held-pose vector (21) for
        the next state, the limited flags (3)).
        """
        com, right, left = self._pose_inputs
        x_com = com.EvalBasicVector(context).value()
        x_right = right.EvalBasicVector(context).value()
        x_left = left.EvalBasicVector(context).value()
        kin = self.robot_kinematics_input.Eval(context)
        polygon = (
            self.support_polygon_input.Eval(context) if self.support_polygon_input.HasValue(context) else None
        )
        qp = self.wrench_qp_scratch.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
        q_posture = context.get_numeric_parameter(self._q_posture).value()
        # The matrices made in the law's first compiled call, where every pose is finite.
        fused = self._law.step_from_vectors(
            x_com, x_right, x_left, kin, polygon, self._pose_limits, qp, q_posture
        )
        if fused is not None:
            command, limited, held_next = fused
            value.set_value(_BalancerStep(command, _ALL_VALID, held_next, limited))
            return
        D, all_finite = three_pose_matrices_kernel(x_com, x_right, x_left)
        invalid = _ALL_VALID
        if not all_finite:
            finite = np.isfinite(D).all(axis=(1, 2))
            if not finite.all():
                held = pose_matrices_kernel(
                    context.get_discrete_state(self._held_poses).get_value().reshape(3, 7)
                )
                D[~finite] = held[~finite]
                invalid = (~finite).astype(float)
        command, limited, held_next = self._law.step(D, kin, polygon, self._pose_limits, qp, q_posture)
        value.set_value(_BalancerStep(command, invalid, held_next, limited))


class _BalancerStep(NamedTuple):
    """One step's cached value: the command, the desired poses' invalid flags (3), the held-pose
    vector (21: the limited desired poses as (p, quaternion wxyz)), the limited flags (3)."""

    command: BalancerCommand | None
    invalid: np.ndarray | None
    held_next: np.ndarray | None
    limited: np.ndarray | None


#: The desired positions' entries of the held-pose vector (3 x (p, R)).
_POSITION_INDICES = np.array([0, 1, 2, 7, 8, 9, 14, 15, 16])
_ALL_VALID = np.zeros(3)
_ALL_VALID.flags.writeable = False
