"""The compliance balancer's law and the foot-wrench QP's cost, compiled."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from teleop_drake.common.packed import packed_layout
from teleop_drake.maths.kernels.limits import (
    hand_share_kernel,
    limit_desired_poses_kernel,
    polygon_limit_arguments_kernel,
)
from teleop_drake.maths.kernels.linear_algebra import (
    dot,
    lu_solve_kernel,
    lu_solve_vector_kernel,
    mat_mul,
    mat_t_mul,
    mat_t_vec,
    mat_vec,
)
from teleop_drake.maths.kernels.rotations import (
    pose_vectors_kernel,
    rotation_error_kernel,
    three_pose_matrices_kernel,
)

# --- the foot-wrench QP's cost ------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def wrench_qp_cost_kernel(
    A, b, h, F_def, q_diagonal, roll_weight, pitch_weight, hand_yield_weight, eps, H, g
):
    """wrench_distribution.wrench_qp_cost for two feet (A: 6 x 12), written into H (13 x 13) and
    g (13); returns whether A A^T was invertible (else H and g are not meaningful)."""
    n = A.shape[1]
    c, s = A[3, 3] + A[3, 9], A[4, 3] + A[4, 9]
    norm = math.hypot(c, s)
    if not norm > 0.0:
        c, s = 1.0, 0.0
    else:
        c, s = c / norm, s / norm
    W = np.eye(6)
    W[0, 0] = roll_weight * c * c + pitch_weight * s * s
    W[1, 1] = roll_weight * s * s + pitch_weight * c * c
    W[0, 1] = W[1, 0] = (roll_weight - pitch_weight) * c * s
    WA = mat_mul(W, A)
    Wh = mat_vec(W, h)
    hWh = dot(h, Wh)
    w = hand_yield_weight * hWh + eps
    AAt_inv_A, ok = lu_solve_kernel(mat_mul(A, A.T.copy()), A)
    if not ok:
        return False
    P = -mat_t_mul(A, AAt_inv_A)
    for i in range(n):
        P[i, i] += 1.0
    PQ = P.copy()
    for i in range(n):
        for j in range(n):
            PQ[i, j] *= q_diagonal[j]
    PQP = mat_mul(PQ, P)
    AtWA = mat_t_mul(A, WA)
    AtWh = mat_t_vec(A, Wh)
    PQPF = mat_vec(PQP, F_def)
    WAtb = mat_t_vec(WA, b)
    for i in range(n):
        for j in range(n):
            H[i, j] = 2.0 * (AtWA[i, j] + PQP[i, j])
        H[i, n] = -2.0 * AtWh[i]
        H[n, i] = -2.0 * AtWh[i]
        g[i] = -2.0 * (PQPF[i] + WAtb[i])
    H[n, n] = 2.0 * (hWh + w)
    g[n] = -2.0 * (w - dot(Wh, b))
    return True


# --- the compliance balancer's law ---------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def balancer_demand_kernel(D, E, p_WCm, V, mass_kg, gravity, stiffness, damping):
    """The balancer law's wrenches before the QP (compliance.BalancerLaw.command's first part):
    (W (18): the spring-dampers' wrenches [tau; f] of the CoM frame and the hands, A (6 x 12): the
    feet's wrench map at the CoM, b (6): b_0 = g_c + F_c, h (6): the hands' reactions at the CoM).

    D: desired CoM frame, right and left hand poses (3, 4, 4); E: the CoM frame, right foot, left
    foot, right hand, left hand poses now (5, 4, 4); p_WCm (3); V (18): V_WC and the hands' V_WE;
    stiffness and damping (18): [rotational; translational] gains of the CoM frame and each hand.
    """
    W = np.empty(18)
    for k in range(3):
        B = E[0 if k == 0 else k + 2]
        e0, e1, e2 = rotation_error_kernel(D[k], B)
        i = 6 * k
        W[i] = stiffness[i] * e0 - damping[i] * V[i]
        W[i + 1] = stiffness[i + 1] * e1 - damping[i + 1] * V[i + 1]
        W[i + 2] = stiffness[i + 2] * e2 - damping[i + 2] * V[i + 2]
        for j in range(3):
            W[i + 3 + j] = stiffness[i + 3 + j] * (D[k, j, 3] - B[j, 3]) - damping[i + 3 + j] * V[i + 3 + j]
    c0, c1, c2 = p_WCm[0], p_WCm[1], p_WCm[2]
    b = np.empty(6)
    b[:5] = W[:5]
    b[5] = mass_kg * gravity + W[5]
    h = np.zeros(6)
    for side in range(2):
        M = E[3 + side]
        k = 6 + 6 * side
        rx, ry, rz = M[0, 3] - c0, M[1, 3] - c1, M[2, 3] - c2
        tx, ty, tz, fx, fy, fz = W[k], W[k + 1], W[k + 2], W[k + 3], W[k + 4], W[k + 5]
        h[0] += tx + (ry * fz - rz * fy)
        h[1] += ty + (rz * fx - rx * fz)
        h[2] += tz + (rx * fy - ry * fx)
        h[3] += fx
        h[4] += fy
        h[5] += fz
    A = np.zeros((6, 12))
    for foot in range(2):
        M = E[1 + foot]
        o = 6 * foot
        rx, ry, rz = M[0, 3] - c0, M[1, 3] - c1, M[2, 3] - c2
        for j in range(3):
            A[0, o + j] = M[0, j]
            A[1, o + j] = M[1, j]
            A[2, o + j] = M[2, j]
            A[0, o + 3 + j] = ry * M[2, j] - rz * M[1, j]
            A[1, o + 3 + j] = rz * M[0, j] - rx * M[2, j]
            A[2, o + 3 + j] = rx * M[1, j] - ry * M[0, j]
            A[3, o + 3 + j] = M[0, j]
            A[4, o + 3 + j] = M[1, j]
            A[5, o + 3 + j] = M[2, j]
    return W, A, b, h


@njit(cache=True, error_model="numpy")
def balancer_torques_kernel(
    F_S, scale, W, E, J_nu, kp, kd, q_posture, q_joints, v_joints, joint_index, joint_damping, limits
):
    """The balancer law's joint torques after the QP (compliance.BalancerLaw.command's last part):
    (torques (25, clipped at limits), unclipped, the number at a limit, F_W (12): the foot
    wrenches in the world, whether the posture's null direction came from the fast solve; when
    it did not, the torques are not meaningful and the caller takes the reference's QR path).

    F_S (12): the QP's foot wrenches (sole frames); scale: the hands' share s; W (18): as from
    balancer_demand_kernel; E: the poses (5, 4, 4) as there; J_nu (24 x 31): feet then hands.
    """
    F_W = np.empty(12)
    for foot in range(2):
        M = E[1 + foot]
        for part in range(2):
            j = 6 * foot + 3 * part
            x, y, z = F_S[j], F_S[j + 1], F_S[j + 2]
            for r in range(3):
                F_W[j + r] = M[r, 0] * x + M[r, 1] * y + M[r, 2] * z
    rows, cols = J_nu.shape
    tau = np.zeros(cols - 6)
    u = np.zeros(len(joint_index))
    if cols - 6 != rows + 1:
        return u, u, 0, F_W, False
    x, ok = lu_solve_vector_kernel(np.ascontiguousarray(J_nu[:, 7:]), np.ascontiguousarray(J_nu[:, 6]))
    if not ok:
        return u, u, 0, F_W, False
    x_norm_sq = 0.0
    for i in range(rows):
        x_norm_sq += x[i] * x[i]
    if not math.sqrt(x_norm_sq) < 1e6:
        return u, u, 0, F_W, False
    # w = [-F_W; s W_hands; sigma] against [J_nu[:, 6:]; m], m = (-1, x).
    m_q, m_v = -(q_posture[0] - q_joints[0]), -v_joints[0]
    for i in range(rows):
        m_q += (q_posture[i + 1] - q_joints[i + 1]) * x[i]
        m_v += v_joints[i + 1] * x[i]
    sigma = (kp * m_q - kd * m_v) / (1.0 + x_norm_sq)
    for i in range(rows):
        wi = -F_W[i] if i < 12 else scale * W[i - 6]
        for j in range(cols - 6):
            tau[j] += wi * J_nu[i, 6 + j]
    tau[0] -= sigma
    for j in range(1, cols - 6):
        tau[j] += sigma * x[j - 1]
    clipped = np.empty(len(joint_index))
    saturated = 0
    for k in range(len(joint_index)):
        value = tau[joint_index[k]] - joint_damping[k] * v_joints[joint_index[k]]
        u[k] = value
        limit = limits[k]
        if value >= limit:
            clipped[k] = limit
            saturated += 1
        elif value <= -limit:
            clipped[k] = -limit
            saturated += 1
        else:
            clipped[k] = value
    return clipped, u, saturated, F_W, True


# --- the balancer's step, fused: one call before the QP and one after it ------------------------------

#: The work array balancer_before_qp_kernel hands to balancer_after_qp_kernel (162): the limited
#: desired poses (3 x 4 x 4), W (18), A (6 x 12), b (6), h (6) and F_def (12), in this order.
WORK_LIMITED_D, WORK_W, WORK_A, WORK_B, WORK_H, WORK_F_DEF, WORK_SIZE = 0, 48, 66, 138, 144, 150, 162


def command_layout(num_joints: int) -> dict[str, tuple[slice, tuple]]:
    """Where balancer_after_qp_kernel writes each array of its packed result (one 1-D array,
    2 n + 69 for n joints; common.packed.packed_layout): the torques (clipped, n), unclipped (n),
    F (12), the residual (6), F_W (12), the hands' applied wrenches (12), F_c (6) and the held-pose
    vector (21), in this order."""
    return packed_layout(
        (
            ("joint_torques", num_joints),
            ("joint_torques_unclipped", num_joints),
            ("F_feet_S", 12),
            ("residual", 6),
            ("F_feet_W", 12),
            ("W_hands", 12),
            ("F_c", 6),
            ("held_poses", 21),
        )
    )


@njit(cache=True, error_model="numpy")
def balancer_before_qp_kernel(
    D,
    E,
    p_WCm,
    V_WC,
    V_WE,
    polygon,
    keep_com_in_polygon,
    com_margin_m,
    M_C0,
    M_C0H,
    bounds,
    mass_kg,
    gravity,
    stiffness,
    damping,
    q_diagonal,
    roll_weight,
    pitch_weight,
    hand_yield_weight,
    eps,
    H,
    g,
):
    """The balancer's step up to the QP in one call, for two feet: the kernels of
    command_limits.DesiredPoseLimits.apply (polygon_limit_arguments_kernel, then
    limit_desired_poses_kernel), hand_share_kernel, balancer_demand_kernel, F_def
    (WrenchDistributionQP.default_wrenches) and wrench_qp_cost_kernel (written into H and g), in
    the order and with the arguments the parts take one by one.

    Returns (the limited flags (3), the hands' share, the work array (WORK_SIZE: the limited
    desired poses, W, A, b, h and F_def, at the WORK_ offsets), ok). ok is False where a part would
    hand over to its reference (a polygon neither shrinks nor has a centroid, an edge without
    length, A A^T singular): the caller then takes the parts one by one, and nothing returned is
    meaningful.

    V_WC (6) and V_WE (24: the feet's, then the hands' twists): balancer_demand_kernel's V is V_WC
    and the hands' rows; polygon: the support polygon (N, 2), N = 0 for none;
    keep_com_in_polygon, com_margin_m: as CommandLimitsConfig's; the rest as the parts' arguments."""
    mode, inner, centroid, ok = polygon_limit_arguments_kernel(polygon, keep_com_in_polygon, com_margin_m)
    share = 1.0
    if ok and keep_com_in_polygon and polygon.shape[0] >= 3:
        share, ok = hand_share_kernel(p_WCm[0], p_WCm[1], polygon, com_margin_m)
    limited_D, limited = limit_desired_poses_kernel(
        D, E[0], p_WCm, E[3:5], mode, inner, centroid, M_C0, M_C0H, bounds
    )
    V = np.empty(18)
    V[:6] = V_WC
    V[6:] = V_WE[12:24]
    W, A, b, h = balancer_demand_kernel(limited_D, E, p_WCm, V, mass_kg, gravity, stiffness, damping)
    work = np.empty(WORK_SIZE)
    F_def = work[WORK_F_DEF:WORK_SIZE]
    F_def[:] = 0.0
    F_def[5] = F_def[11] = mass_kg * gravity / 2.0
    if ok:
        ok = wrench_qp_cost_kernel(
            A, b, h, F_def, q_diagonal, roll_weight, pitch_weight, hand_yield_weight, eps, H, g
        )
    work[WORK_LIMITED_D:WORK_W] = limited_D.reshape(48)
    work[WORK_W:WORK_A] = W
    work[WORK_A:WORK_B] = A.reshape(72)
    work[WORK_B:WORK_H] = b
    work[WORK_H:WORK_F_DEF] = h
    return limited, share, work, ok


@njit(cache=True, error_model="numpy")
def balancer_before_qp_from_vectors_kernel(
    x_com, x_right, x_left, E, p_WCm, V_WC, V_WE, polygon, keep_com_in_polygon, com_margin_m, M_C0,
    M_C0H, bounds, mass_kg, gravity, stiffness, damping, q_diagonal, roll_weight, pitch_weight,
    hand_yield_weight, eps, H, g,
):  # fmt: skip
    """balancer_before_qp_kernel from the three desired poses as the balancer's inputs give them
    (7-vectors: p, quaternion wxyz), made matrices here (three_pose_matrices_kernel): one call
    fewer a step. Returns balancer_before_qp_kernel's (limited, share, work, ok) and whether
    every pose's matrix was finite; where one was not, nothing else is meaningful (ok is False)
    and the caller takes the held poses in its place."""
    D, finite = three_pose_matrices_kernel(x_com, x_right, x_left)
    if not finite:
        return np.zeros(3), 1.0, np.zeros(WORK_SIZE), False, False
    limited, share, work, ok = balancer_before_qp_kernel(
        D, E, p_WCm, V_WC, V_WE, polygon, keep_com_in_polygon, com_margin_m, M_C0, M_C0H, bounds,
        mass_kg, gravity, stiffness, damping, q_diagonal, roll_weight, pitch_weight, hand_yield_weight,
        eps, H, g,
    )  # fmt: skip
    return limited, share, work, ok, True


@njit(cache=True, error_model="numpy")
def balancer_after_qp_kernel(
    x,
    solved,
    s_max,
    work,
    E,
    J_nu,
    kp,
    kd,
    q_posture,
    q,
    v,
    joint_index,
    joint_damping,
    limits,
):
    """The balancer's step after the QP in one call: the QP's solution as
    WrenchDistributionQP.solve takes it (F and s clamped to [0, s_max] where it solved, else F_def
    and s_max), its residual A F - (b + s h), balancer_torques_kernel, the hands' applied wrenches
    s W[6:] and the held-pose vector (pose_vectors_kernel of the limited poses, 21).

    Returns (the packed result (command_layout(n) for the n joints of joint_index: the torques
    (clipped), unclipped, F (12), the residual (6), F_W (12), s W_hands (12), F_c (6), the
    held-pose vector (21)), s, the number at a limit, fast: as balancer_torques_kernel's; where
    it is False the torques are not meaningful and the caller takes the reference's QR path).
    x: the QP's (F, s) (13), read only where solved; work: balancer_before_qp_kernel's; q (32)
    and v (31): the plant's positions and velocities (the joints' are q[7:] and v[6:])."""
    W = work[WORK_W:WORK_A]
    A = work[WORK_A:WORK_B].reshape((6, 12))
    b = work[WORK_B:WORK_H]
    h = work[WORK_H:WORK_F_DEF]
    n = len(joint_index)
    out = np.empty(2 * n + 69)
    F = out[2 * n : 2 * n + 12]
    if solved:
        F[:] = x[:12]
        scale = x[12]
        scale = 0.0 if 0.0 > scale else scale  # max(s, 0.0) and min(s, s_max) as Python's
        scale = s_max if s_max < scale else scale
    else:
        F[:] = work[WORK_F_DEF:WORK_SIZE]
        scale = s_max
    residual = out[2 * n + 12 : 2 * n + 18]
    for i in range(6):
        total = 0.0
        for j in range(12):
            total += A[i, j] * F[j]
        residual[i] = total - b[i] - scale * h[i]
    clipped, u, saturated, F_W, fast = balancer_torques_kernel(
        F, scale, W, E, J_nu, kp, kd, q_posture, q[7:], v[6:], joint_index, joint_damping, limits
    )
    out[:n] = clipped
    out[n : 2 * n] = u
    out[2 * n + 18 : 2 * n + 30] = F_W
    for i in range(12):
        out[2 * n + 30 + i] = scale * W[6 + i]
    out[2 * n + 42 : 2 * n + 48] = W[:6]
    out[2 * n + 48 : 2 * n + 69] = pose_vectors_kernel(
        work[WORK_LIMITED_D:WORK_W].reshape((3, 4, 4))
    ).reshape(21)
    return out, scale, saturated, fast
