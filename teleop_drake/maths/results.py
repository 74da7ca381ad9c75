"""The per-step results of the balancer and of the haptic shared control: BalancerCommand
(teleop_drake.maths.compliance) and HapticResult (teleop_drake.maths.haptics).

Each is made either field by field (the reference functions) or from one packed array (the
compiled step: common.packed), whose array fields are then views made on first read.
"""

from __future__ import annotations

import numpy as np

from teleop_drake.common.packed import PackedArray, PackedResult


class BalancerCommand(PackedResult):
    """What one balancer evaluation produces (world frame unless said).

    joint_torques: (25,) actuator order, N m, after the torque limits; joint_torques_unclipped.
    saturated: number of joints at their limit. F_c: CoM compliance wrench; W_hands: (12,)
    right and left hand compliance wrenches as applied (the springs' times hand_wrench_scale,
    the share the feet carry, in [0, 1]: balance before the hands); F_feet_S: (12,) QP foot wrenches in the sole
    frames; F_feet_W: the same in the world; residual: (6,) the unmet part of eq. (5);
    qp_status, qp_iterations, qp_solve_us.

    The array fields are read-only by contract: a command made by :meth:`packed` (with
    kernels.command_layout; its other fields by keyword) shares one array among them.
    """

    joint_torques = PackedArray()
    joint_torques_unclipped = PackedArray()
    F_c = PackedArray()
    W_hands = PackedArray()
    F_feet_S = PackedArray()
    F_feet_W = PackedArray()
    residual = PackedArray()

    def __init__(
        self,
        joint_torques: np.ndarray,
        joint_torques_unclipped: np.ndarray,
        saturated: int,
        F_c: np.ndarray,
        W_hands: np.ndarray,
        F_feet_S: np.ndarray,
        F_feet_W: np.ndarray,
        residual: np.ndarray,
        qp_status: int,
        qp_iterations: int,
        qp_solve_us: float,
        hand_wrench_scale: float = 1.0,
    ):
        self.joint_torques, self.joint_torques_unclipped, self.saturated = (
            joint_torques, joint_torques_unclipped, saturated,
        )  # fmt: skip
        self.F_c, self.W_hands, self.F_feet_S, self.F_feet_W, self.residual = (
            F_c, W_hands, F_feet_S, F_feet_W, residual,
        )  # fmt: skip
        self.qp_status, self.qp_iterations, self.qp_solve_us = qp_status, qp_iterations, qp_solve_us
        self.hand_wrench_scale = hand_wrench_scale

    def __repr__(self) -> str:
        return (
            f"BalancerCommand(joint_torques={self.joint_torques!r}, saturated={self.saturated}, "
            f"qp_status={self.qp_status}, hand_wrench_scale={self.hand_wrench_scale})"
        )


class HapticResult(PackedResult):
    """One evaluation of the haptic shared control (world frame unless said).

    Fields: H_b, H_d (sum of both hands), h_hands (2,); dHb_dp_xy (2,); dHd_dpH (2, 3);
    edge_distances_m (N,); hand_distances_m (2,); alpha, alpha_polygon, alpha_hands (2,);
    nu_des (31,); v_tilde (12,); hand_velocity_command (12, robot frame); feedback_force
    (12, master frame).

    The array fields are read-only by contract: a result made by :meth:`packed` (with
    kernels.haptics_layout; its other fields by keyword) shares one array among them.
    """

    #: The fields, in the constructor's order.
    FIELDS = (
        "H_b", "H_d", "h_hands", "dHb_dp_xy", "dHd_dpH", "edge_distances_m", "hand_distances_m",
        "alpha", "alpha_polygon", "alpha_hands", "nu_des", "v_tilde", "hand_velocity_command",
        "feedback_force",
    )  # fmt: skip

    h_hands = PackedArray()
    dHb_dp_xy = PackedArray()
    dHd_dpH = PackedArray()
    edge_distances_m = PackedArray()
    hand_distances_m = PackedArray()
    alpha_hands = PackedArray()
    nu_des = PackedArray()
    v_tilde = PackedArray()
    hand_velocity_command = PackedArray()
    feedback_force = PackedArray()

    def __init__(
        self,
        H_b: float,
        H_d: float,
        h_hands: np.ndarray,
        dHb_dp_xy: np.ndarray,
        dHd_dpH: np.ndarray,
        edge_distances_m: np.ndarray,
        hand_distances_m: np.ndarray,
        alpha: float,
        alpha_polygon: float,
        alpha_hands: np.ndarray,
        nu_des: np.ndarray,
        v_tilde: np.ndarray,
        hand_velocity_command: np.ndarray,
        feedback_force: np.ndarray,
    ):
        self.H_b, self.H_d, self.h_hands, self.dHb_dp_xy, self.dHd_dpH = H_b, H_d, h_hands, dHb_dp_xy, dHd_dpH
        self.edge_distances_m, self.hand_distances_m = edge_distances_m, hand_distances_m
        self.alpha, self.alpha_polygon, self.alpha_hands = alpha, alpha_polygon, alpha_hands
        self.nu_des, self.v_tilde = nu_des, v_tilde
        self.hand_velocity_command, self.feedback_force = hand_velocity_command, feedback_force

    def __repr__(self) -> str:
        return f"HapticResult(H_b={self.H_b}, H_d={self.H_d}, alpha={self.alpha})"
