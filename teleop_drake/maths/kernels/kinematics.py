"""The kinematics' stacking of Jacobians and velocities (teleop_drake.robot.kinematics), compiled."""

from __future__ import annotations

import numpy as np
from numba import njit

from teleop_drake.maths.kernels.linear_algebra import mat_vec


@njit(cache=True, error_model="numpy")
def com_jacobian_from_mass_matrix_kernel(M, mass_kg):
    """robot_kinematics's J_Cm_v = M[3:6] / m (3, nv), C-ordered, from Drake's mass matrix M (nv, nv;
    column-major as Drake gives it: numpy divides such a row slice some ten times slower)."""
    nv = M.shape[1]
    J = np.empty((3, nv))
    for i in range(3):
        for j in range(nv):
            J[i, j] = M[3 + i, j] / mass_kg
    return J


@njit(cache=True, error_model="numpy")
def kinematics_stack_kernel(J_Cm_v, J_0, J_1, J_2, J_3, v):
    """robot.kinematics.stack_jacobians(J_Cm_v, (J_0, J_1, J_2, J_3), v): (J_all (3 + 24, nv), the
    CoM's translational Jacobian over the end effectors' spatial ones; V_all = J_all v; nu, v with
    its translational base velocity replaced by the CoM's; J_nu (24, nv), the end effectors'
    Jacobians in the paper's coordinates)."""
    nv = v.shape[0]
    J_all = np.empty((27, nv))
    J_all[:3] = J_Cm_v
    J_all[3:9] = J_0
    J_all[9:15] = J_1
    J_all[15:21] = J_2
    J_all[21:27] = J_3
    V_all, nu, J_nu = _velocities_and_paper_jacobians(J_all, v)
    return J_all, V_all, nu, J_nu


@njit(cache=True, error_model="numpy")
def _velocities_and_paper_jacobians(J_all, v):
    """(V_all = J_all v; nu, v with its translational base velocity replaced by the CoM's; J_nu
    (rows - 3, nv), the end effectors' Jacobians in the paper's coordinates) of a stack J_all =
    [J_Cm_v; the end effectors' J_v]."""
    nv = v.shape[0]
    V_all = mat_vec(J_all, v)
    nu = v.copy()
    nu[3:6] = V_all[:3]
    # J_nu = J_v - J_lin J_Cm (J_lin: J_v's translational base columns), those columns then J_lin.
    J_nu = np.empty((J_all.shape[0] - 3, nv))
    for i in range(J_all.shape[0] - 3):
        a0, a1, a2 = J_all[3 + i, 3], J_all[3 + i, 4], J_all[3 + i, 5]
        for j in range(nv):
            J_nu[i, j] = J_all[3 + i, j] - (a0 * J_all[0, j] + a1 * J_all[1, j] + a2 * J_all[2, j])
        J_nu[i, 3], J_nu[i, 4], J_nu[i, 5] = a0, a1, a2
    return V_all, nu, J_nu


@njit(cache=True, error_model="numpy")
def kinematic_tree_kernel(
    q, v, bodies, joint_frames, body_parameters, end_effector_bodies, end_effector_frames, reflected_inertia,
    with_mass_matrix,
):  # fmt: skip
    """Drake's kinematics of a floating base with revolute joints (teleop_drake.robot.kinematic_tree,
    whose arrays these are), in one call: (poses (1 + k, 4, 4), X_WC (the base's rotation at the
    CoM) then each end effector's X_WE; p_WCm (3); M (nv, nv), CalcMassMatrix's, reflected inertia
    on the diagonal; J_all (3 + 6 k, nv), J_Cm_v (= M[3:6] / m) over each end effector's spatial
    Jacobian [w; v] in the world, CalcJacobianSpatialVelocity's; then, as kinematics_stack_kernel
    for any k: V_all = J_all v, nu and J_nu (6 k, nv)). References: Drake's functions and
    robot.kinematics.stack_jacobians, tested equal at 1e-9 (tests/test_kinematic_tree.py).

    The mass matrix by composite rigid bodies, every spatial quantity about the world origin and in
    the world: body b's spatial inertia there is [[I_b + m_b [c]x^T [c]x, m_b [c]x], [-m_b [c]x,
    m_b I]] (c = p_WBcm); a revolute joint's motion is S = [a; o x a] (a its axis, o its origin);
    M_ij = S_i . (Phi_i S_j) for i in j's subtree, Phi_i the composite inertia of i's subtree."""
    n = bodies.shape[0]
    nv = v.shape[0]
    k = end_effector_bodies.shape[0]
    R = np.empty((n, 3, 3))
    p = np.empty((n, 3))
    axis_W = np.zeros((n, 3))
    origin_W = np.zeros((n, 3))
    # Forward kinematics.
    w, x, y, z = q[0], q[1], q[2], q[3]
    s = 2.0 / (w * w + x * x + y * y + z * z)
    R[0, 0, 0] = 1.0 - s * (y * y + z * z)
    R[0, 0, 1] = s * (x * y - w * z)
    R[0, 0, 2] = s * (x * z + w * y)
    R[0, 1, 0] = s * (x * y + w * z)
    R[0, 1, 1] = 1.0 - s * (x * x + z * z)
    R[0, 1, 2] = s * (y * z - w * x)
    R[0, 2, 0] = s * (x * z - w * y)
    R[0, 2, 1] = s * (y * z + w * x)
    R[0, 2, 2] = 1.0 - s * (x * x + y * y)
    p[0, 0], p[0, 1], p[0, 2] = q[4], q[5], q[6]
    R_WF = np.empty((3, 3))
    R_WM = np.empty((3, 3))
    R_FM = np.empty((3, 3))
    for b in range(1, n):
        a = bodies[b, 0]
        X_PF = joint_frames[b, 0]
        X_MB = joint_frames[b, 1]
        for i in range(3):
            total = p[a, i]
            for j in range(3):
                total += R[a, i, j] * X_PF[j, 3]
                R_WF[i, j] = R[a, i, 0] * X_PF[0, j] + R[a, i, 1] * X_PF[1, j] + R[a, i, 2] * X_PF[2, j]
            origin_W[b, i] = total
        ux, uy, uz = body_parameters[b, 0], body_parameters[b, 1], body_parameters[b, 2]
        angle = q[bodies[b, 1]]
        co, si = np.cos(angle), np.sin(angle)
        t = 1.0 - co
        R_FM[0, 0] = co + t * ux * ux
        R_FM[0, 1] = t * ux * uy - si * uz
        R_FM[0, 2] = t * ux * uz + si * uy
        R_FM[1, 0] = t * ux * uy + si * uz
        R_FM[1, 1] = co + t * uy * uy
        R_FM[1, 2] = t * uy * uz - si * ux
        R_FM[2, 0] = t * ux * uz - si * uy
        R_FM[2, 1] = t * uy * uz + si * ux
        R_FM[2, 2] = co + t * uz * uz
        for i in range(3):
            axis_W[b, i] = R_WF[i, 0] * ux + R_WF[i, 1] * uy + R_WF[i, 2] * uz
            for j in range(3):
                R_WM[i, j] = R_WF[i, 0] * R_FM[0, j] + R_WF[i, 1] * R_FM[1, j] + R_WF[i, 2] * R_FM[2, j]
        for i in range(3):
            total = origin_W[b, i]
            for j in range(3):
                total += R_WM[i, j] * X_MB[j, 3]
                R[b, i, j] = R_WM[i, 0] * X_MB[0, j] + R_WM[i, 1] * X_MB[1, j] + R_WM[i, 2] * X_MB[2, j]
            p[b, i] = total
    # Each body's centre of mass, and its spatial inertia about the world origin, summed over its
    # subtree (children after parents: a backward pass adds each body to its parent).
    mass = np.empty(n)
    first_moment = np.empty((n, 3))
    rotational = np.empty((n, 3, 3))
    p_WCm = np.zeros(3)
    for b in range(n):
        m = body_parameters[b, 3]
        mass[b] = m
        c = np.empty(3)
        for i in range(3):
            c[i] = p[b, i] + (
                R[b, i, 0] * body_parameters[b, 4]
                + R[b, i, 1] * body_parameters[b, 5]
                + R[b, i, 2] * body_parameters[b, 6]
            )
            first_moment[b, i] = m * c[i]
            p_WCm[i] += m * c[i]
        if not with_mass_matrix:
            continue
        # R I_B R^T + m (|c|^2 I - c c^T)
        RI = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                RI[i, j] = (
                    R[b, i, 0] * body_parameters[b, 7 + j]
                    + R[b, i, 1] * body_parameters[b, 10 + j]
                    + R[b, i, 2] * body_parameters[b, 13 + j]
                )
        cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        for i in range(3):
            for j in range(3):
                total = RI[i, 0] * R[b, j, 0] + RI[i, 1] * R[b, j, 1] + RI[i, 2] * R[b, j, 2]
                total -= m * c[i] * c[j]
                if i == j:
                    total += m * cc
                rotational[b, i, j] = total
    mass_kg = 0.0
    for b in range(n):
        mass_kg += mass[b]
    for i in range(3):
        p_WCm[i] /= mass_kg
    for b in range(n - 1, 0, -1):
        a = bodies[b, 0]
        mass[a] += mass[b]
        for i in range(3):
            first_moment[a, i] += first_moment[b, i]
            if with_mass_matrix:
                for j in range(3):
                    rotational[a, i, j] += rotational[b, i, j]
    # The mass matrix, or only its rows 3-5 (m J_Cm_v).
    M = np.zeros((nv, nv)) if with_mass_matrix else np.zeros((0, 0))
    M_com = np.zeros((3, nv))
    S = np.empty(6)
    F = np.empty(6)
    base_S = np.zeros((6, 6))
    for j in range(3):
        base_S[j, j] = 1.0
        base_S[3 + j, 3 + j] = 1.0
    # Base angular columns: [e_j; p_WPo x e_j].
    px, py, pz = p[0, 0], p[0, 1], p[0, 2]
    base_S[3, 1], base_S[3, 2] = -pz, py
    base_S[4, 0], base_S[4, 2] = pz, -px
    base_S[5, 0], base_S[5, 1] = -py, px
    for b in range(n):
        m = mass[b]
        h = first_moment[b]
        A = rotational[b]
        columns = 6 if b == 0 else 1
        for col in range(columns):
            if not with_mass_matrix:
                # Rows 3-5 only: the base's columns 3-5 (S = e_col, so F = [h x e; m e]) and each
                # joint's F[3:6], as the full matrix's code below computes them.
                if b == 0 and col < 3:
                    continue
                if b == 0:
                    for i in range(6):
                        S[i] = base_S[i, col]
                    F[0] = h[1] * S[5] - h[2] * S[4]
                    F[1] = h[2] * S[3] - h[0] * S[5]
                    F[2] = h[0] * S[4] - h[1] * S[3]
                    F[3] = m * S[3] - (h[1] * S[2] - h[2] * S[1])
                    F[4] = m * S[4] - (h[2] * S[0] - h[0] * S[2])
                    F[5] = m * S[5] - (h[0] * S[1] - h[1] * S[0])
                    for other in range(6):
                        total = 0.0
                        for i in range(6):
                            total += base_S[i, other] * F[i]
                        M_com[col - 3, other] = total
                    continue
                a0, a1, a2 = axis_W[b, 0], axis_W[b, 1], axis_W[b, 2]
                o0, o1, o2 = origin_W[b, 0], origin_W[b, 1], origin_W[b, 2]
                S[0], S[1], S[2] = a0, a1, a2
                S[3], S[4], S[5] = o1 * a2 - o2 * a1, o2 * a0 - o0 * a2, o0 * a1 - o1 * a0
                vi = bodies[b, 2]
                M_com[0, vi] = m * S[3] - (h[1] * S[2] - h[2] * S[1])
                M_com[1, vi] = m * S[4] - (h[2] * S[0] - h[0] * S[2])
                M_com[2, vi] = m * S[5] - (h[0] * S[1] - h[1] * S[0])
                continue
            if b == 0:
                for i in range(6):
                    S[i] = base_S[i, col]
                vi = col
            else:
                a0, a1, a2 = axis_W[b, 0], axis_W[b, 1], axis_W[b, 2]
                o0, o1, o2 = origin_W[b, 0], origin_W[b, 1], origin_W[b, 2]
                S[0], S[1], S[2] = a0, a1, a2
                S[3], S[4], S[5] = o1 * a2 - o2 * a1, o2 * a0 - o0 * a2, o0 * a1 - o1 * a0
                vi = bodies[b, 2]
            # F = Phi S: [A s_w + h x s_v; m s_v - h x s_w].
            for i in range(3):
                F[i] = A[i, 0] * S[0] + A[i, 1] * S[1] + A[i, 2] * S[2]
            F[0] += h[1] * S[5] - h[2] * S[4]
            F[1] += h[2] * S[3] - h[0] * S[5]
            F[2] += h[0] * S[4] - h[1] * S[3]
            F[3] = m * S[3] - (h[1] * S[2] - h[2] * S[1])
            F[4] = m * S[4] - (h[2] * S[0] - h[0] * S[2])
            F[5] = m * S[5] - (h[0] * S[1] - h[1] * S[0])
            if b == 0:
                for other in range(col + 1):  # the base's block, made exactly symmetric
                    total = 0.0
                    for i in range(6):
                        total += base_S[i, other] * F[i]
                    M[other, vi] = total
                    M[vi, other] = total
                continue
            total = 0.0
            for i in range(6):
                total += S[i] * F[i]
            M[vi, vi] = total + reflected_inertia[vi]
            a = bodies[b, 0]
            while a > 0:
                a0, a1, a2 = axis_W[a, 0], axis_W[a, 1], axis_W[a, 2]
                o0, o1, o2 = origin_W[a, 0], origin_W[a, 1], origin_W[a, 2]
                total = a0 * F[0] + a1 * F[1] + a2 * F[2]
                total += (o1 * a2 - o2 * a1) * F[3] + (o2 * a0 - o0 * a2) * F[4] + (o0 * a1 - o1 * a0) * F[5]
                vj = bodies[a, 2]
                M[vi, vj] = total
                M[vj, vi] = total
                a = bodies[a, 0]
            for other in range(6):
                total = 0.0
                for i in range(6):
                    total += base_S[i, other] * F[i]
                M[vi, other] = total
                M[other, vi] = total
    # The poses and Jacobians: X_WC, then each end effector's.
    poses = np.zeros((1 + k, 4, 4))
    for i in range(3):
        for j in range(3):
            poses[0, i, j] = R[0, i, j]
        poses[0, i, 3] = p_WCm[i]
    poses[:, 3, 3] = 1.0
    J_all = np.zeros((3 + 6 * k, nv))
    for i in range(3):
        for j in range(nv):
            J_all[i, j] = (M[3 + i, j] if with_mass_matrix else M_com[i, j]) / mass_kg
    for e in range(k):
        b = end_effector_bodies[e]
        X_BE = end_effector_frames[e]
        pe = np.empty(3)
        for i in range(3):
            total = p[b, i]
            for j in range(3):
                total += R[b, i, j] * X_BE[j, 3]
                poses[1 + e, i, j] = (
                    R[b, i, 0] * X_BE[0, j] + R[b, i, 1] * X_BE[1, j] + R[b, i, 2] * X_BE[2, j]
                )
            poses[1 + e, i, 3] = total
            pe[i] = total
        row = 3 + 6 * e
        # The base: [I; -[r]x] for w_WP, [0; I] for v_WPo (r = p_WE - p_WPo).
        r0, r1, r2 = pe[0] - px, pe[1] - py, pe[2] - pz
        for i in range(3):
            J_all[row + i, i] = 1.0
            J_all[row + 3 + i, 3 + i] = 1.0
        J_all[row + 3, 1], J_all[row + 3, 2] = r2, -r1
        J_all[row + 4, 0], J_all[row + 4, 2] = -r2, r0
        J_all[row + 5, 0], J_all[row + 5, 1] = r1, -r0
        while b > 0:
            a0, a1, a2 = axis_W[b, 0], axis_W[b, 1], axis_W[b, 2]
            d0, d1, d2 = pe[0] - origin_W[b, 0], pe[1] - origin_W[b, 1], pe[2] - origin_W[b, 2]
            vj = bodies[b, 2]
            J_all[row, vj], J_all[row + 1, vj], J_all[row + 2, vj] = a0, a1, a2
            J_all[row + 3, vj] = a1 * d2 - a2 * d1
            J_all[row + 4, vj] = a2 * d0 - a0 * d2
            J_all[row + 5, vj] = a0 * d1 - a1 * d0
            b = bodies[b, 0]
    # The velocities and the paper's coordinates, as kinematics_stack_kernel's (for any k).
    V_all, nu, J_nu = _velocities_and_paper_jacobians(J_all, v)
    return poses, p_WCm, M, J_all, V_all, nu, J_nu
