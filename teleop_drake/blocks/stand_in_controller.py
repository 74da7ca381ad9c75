"""A STAND-IN standing controller: joint PD plus a static feedforward.

This is not the paper's balancer (that is ``teleop_drake.blocks.compliance_balancer``, after the
compliance-balancer issue); it only holds the robot at its keyframe so that the
foundation can be tested. Its feedforward is the static joint torque that,
together with the foot wrenches that carry the robot's weight, balances gravity
at the keyframe (computed once by :func:`static_standing_torques`).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, LeafSystem

from teleop_drake.robot.model import actuated_joint_indices


def static_standing_torques(plant: MultibodyPlant, plant_context, sole_frames) -> np.ndarray:
    """Joint torques u (actuator order, N m) that hold a static pose with both feet loaded.

    Statics in Drake's coordinates: 0 = tau_g(q) + B u + sum_k J_Sk^T F_Sk_W, with
    J_Sk the 6 x nv spatial Jacobian of sole frame S_k in the world. The six
    floating-base rows fix the foot wrenches (taken as the minimum-norm
    solution); the joint rows then give u.
    """
    tau_g = plant.CalcGravityGeneralizedForces(plant_context)
    J = np.vstack(
        [
            plant.CalcJacobianSpatialVelocity(
                plant_context,
                JacobianWrtVariable.kV,
                frame,
                np.zeros(3),
                plant.world_frame(),
                plant.world_frame(),
            )
            for frame in sole_frames
        ]
    )
    F = -np.linalg.pinv(J[:, :6].T) @ tau_g[:6]
    generalized = -(tau_g + J.T @ F)
    _, v_idx = actuated_joint_indices(plant)
    return generalized[v_idx]


class StandInController(LeafSystem):
    """Joint-space PD toward a fixed posture plus a constant feedforward (STAND-IN).

    .. pydrake_system::

        name: StandInController
        input_ports:
        - robot_state
        output_ports:
        - joint_torques

    Ports:
        robot_state: (nq + nv) = 63, the plant's state [q; v] (quaternion floating
            base first, then the 25 joints; m, rad, m/s, rad/s).
        joint_torques: 25, actuator order, N m, clipped to each actuator's effort limit.

    Parameters (in the Context): ``q_desired`` (25, rad), ``tau_feedforward``
    (25, N m), ``kp`` (25, N m/rad), ``kd`` (25, N m s/rad).
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        q_desired: np.ndarray,
        tau_feedforward: np.ndarray,
        kp: np.ndarray,
        kd: np.ndarray,
    ):
        super().__init__()
        self._q_idx, self._v_idx = actuated_joint_indices(plant)
        self._nq = plant.num_positions()
        self._limits = np.array(
            [plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()]
        )
        n = len(self._q_idx)
        self._q_desired = self.DeclareNumericParameter(BasicVector(np.asarray(q_desired, float)))
        self._tau_ff = self.DeclareNumericParameter(BasicVector(np.asarray(tau_feedforward, float)))
        self._kp = self.DeclareNumericParameter(BasicVector(np.asarray(kp, float)))
        self._kd = self.DeclareNumericParameter(BasicVector(np.asarray(kd, float)))
        self.robot_state_input = self.DeclareVectorInputPort(
            "robot_state", plant.num_positions() + plant.num_velocities()
        )
        self.joint_torques_output = self.DeclareVectorOutputPort(
            "joint_torques",
            n,
            self._calc_torques,
            prerequisites_of_calc={self.input_port_ticket(self.robot_state_input.get_index())},
        )

    def _calc_torques(self, context, output):
        x = self.robot_state_input.Eval(context)
        q = x[self._q_idx]
        v = x[self._nq + self._v_idx]
        p = context.get_numeric_parameter
        u = (
            p(self._tau_ff).value()
            + p(self._kp).value() * (p(self._q_desired).value() - q)
            - p(self._kd).value() * v
        )
        output.SetFromVector(np.clip(u, -self._limits, self._limits))


def default_standing_gains(joint_names) -> tuple[np.ndarray, np.ndarray]:
    """Joint PD gains for the stand-in (N m/rad, N m s/rad), by joint group."""
    kp, kd = [], []
    for name in joint_names:
        if any(k in name for k in ("hip", "knee", "ankle")):
            kp.append(2000.0)
            kd.append(60.0)
        elif name == "waist_yaw":
            kp.append(1000.0)
            kd.append(40.0)
        elif "wrist" in name:
            kp.append(60.0)
            kd.append(3.0)
        else:
            kp.append(400.0)
            kd.append(20.0)
    return np.array(kp), np.array(kd)
