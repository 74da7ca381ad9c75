"""The null-space integrator's step, compiled: the hand command's limits, the CoM command of
eq. (19) and the integration of the desired poses."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from teleop_drake.maths.kernels.limits import (
    clamp_norm3,
    limit_desired_poses_kernel,
    polygon_limit_arguments_kernel,
)
from teleop_drake.maths.kernels.linear_algebra import (
    cholesky_factor_kernel,
    cholesky_solve_factored_kernel,
    dot,
    lu_solve_vector_kernel,
    mat_mul,
    mat_t_mul,
    mat_t_vec,
    mat_vec,
)
from teleop_drake.maths.kernels.rotations import (
    limit_rotation_kernel,
    pose_matrices_kernel,
    pose_vectors_kernel,
    quaternion_matrix_kernel,
    turn_quaternion_kernel,
)

# --- the null-space integrator ---------------------------------------------------------------------

#: first_term modes of com_velocity_command_kernel (NullSpaceConfig.first_term; "mass_weighted"
#: has no kernel).
FIRST_TERM_PSEUDO_INVERSE, FIRST_TERM_ADJOINT = 0, 1


@njit(cache=True, error_model="numpy")
def limit_hand_velocity_kernel(v_h, v_h_last, speeds, dt):
    """null_space.limit_hand_velocity: (v_h (12) within the speed and per-step acceleration limits,
    whether a limit acted). speeds: (max angular speed, max angular acceleration, max speed, max
    acceleration)."""
    out = np.empty(12)
    limited = False
    for k in range(4):
        o = 3 * k
        speed, accel = (speeds[0], speeds[1]) if k % 2 == 0 else (speeds[2], speeds[3])
        x0, x1, x2, fast = clamp_norm3(v_h[o], v_h[o + 1], v_h[o + 2], speed)
        c0, c1, c2, sudden = clamp_norm3(
            x0 - v_h_last[o], x1 - v_h_last[o + 1], x2 - v_h_last[o + 2], accel * dt
        )
        out[o], out[o + 1], out[o + 2] = v_h_last[o] + c0, v_h_last[o + 1] + c1, v_h_last[o + 2] + c2
        limited = limited or fast or sudden
    return out, limited


@njit(cache=True, inline="always", error_model="numpy")
def _twist_scale(t, max_speed, max_angular_speed):
    """null_space._twist_scale."""
    speed = math.sqrt(t[3] * t[3] + t[4] * t[4] + t[5] * t[5])
    turn = math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
    scale = 1.0
    if speed > max_speed:
        scale = max_speed / speed
    if turn * scale > max_angular_speed:
        scale = max_angular_speed / turn
    return scale


@njit(cache=True, error_model="numpy")
def _solve_factored(L, factored, A, b):
    """(x with A x = b, ok): by A's Cholesky factor L where ``factored``, else by LU (ok False where
    A is singular)."""
    if factored:
        return cholesky_solve_factored_kernel(L, b), True
    return lu_solve_vector_kernel(A, b)


@njit(cache=True, error_model="numpy")
def com_velocity_command_kernel(J, y, nu_des, first_term, gain, speeds):
    """null_space.com_velocity_command on the stacked task Jacobian J (24 x 31) and its end
    effectors' twists y (24): (v_c (6), the null-space term's part of it (6), the first term,
    the null-space term, whether every solve was non-singular).

    first_term: FIRST_TERM_PSEUDO_INVERSE or FIRST_TERM_ADJOINT; gain: k, 0 with the null-space
    term off; speeds: (max_com_speed, max_com_angular_speed, max_com_command_speed,
    max_com_command_angular_speed). The null-space term's part is NullSpaceIntegrator's: the
    projection of the saturated v_c on the sum, times the null-space term.
    """
    # J J^T is factored once, by Cholesky where it is positive definite (J of full row rank), for
    # both the first term's solve and the null-space term's; LU where Cholesky fails. (The full
    # product: a half one of the symmetric matrix takes longer, its inner loop not contiguous.)
    pseudo_inverse = first_term != FIRST_TERM_ADJOINT
    JJt = mat_mul(J, J.T.copy()) if pseudo_inverse or gain > 0.0 else np.zeros((0, 0))
    L, factored = np.zeros((0, 0)), False
    if pseudo_inverse or gain > 0.0:
        L, factored = cholesky_factor_kernel(JJt)
    first = np.zeros(6)
    null = np.zeros(6)
    zero = np.zeros(6)
    if not pseudo_inverse:
        Ad = np.ascontiguousarray(J[:, :6])
        x, ok = lu_solve_vector_kernel(mat_t_mul(Ad, Ad), mat_t_vec(Ad, y))
        if not ok:
            return zero, zero, zero, zero, False
        first[:] = x
    else:
        x, ok = _solve_factored(L, factored, JJt, y)
        if not ok:
            return zero, zero, zero, zero, False
        first[:] = mat_t_vec(J, x)[:6]
    if gain > 0.0:
        scaled = gain * nu_des
        rhs = mat_vec(J, scaled)
        z, ok = _solve_factored(L, factored, JJt, rhs)
        if not ok:
            return zero, zero, zero, zero, False
        nu_null = scaled - mat_t_vec(J, z)
        null[:] = nu_null[:6] * _twist_scale(nu_null[:6], speeds[0], speeds[1])
    v_c = first + null
    v_c *= _twist_scale(v_c, speeds[2], speeds[3])
    total = first + null
    total_sq = dot(total, total)
    share = dot(v_c, total) / total_sq if total_sq > 0.0 else 0.0
    return v_c, share * null, first, null, True


@njit(cache=True, error_model="numpy")
def integrate_desired_poses_kernel(
    x, v_c, v_null, v_h, hands_limited, integrate_com_orientation, dt,
    E, p_WCm, polygon_mode, inner, centroid, M_C0, M_C0H, bounds,
):  # fmt: skip
    """NullSpaceIntegrator's update: the next state (37) from the state x (37: the three desired
    poses as (p, quaternion), the last limited hand command, the limit flags).

    The CoM frame integrates v_c (its turn only with integrate_com_orientation), each hand its
    part of v_h (rotations.integrate_pose); the poses then take the balancer's limits
    (limit_desired_poses_kernel, arguments as there), and where the CoM's step was limited the
    null-space term's turn goes only as far as its step was kept (null_space.blocked_null_space_fraction),
    within the tilt limit. A limited pose is stored as pose_to_vector of its limited matrix.
    """
    out_x = x.copy()
    w0, w1, w2 = (v_c[0], v_c[1], v_c[2]) if integrate_com_orientation else (0.0, 0.0, 0.0)
    twists = np.empty((3, 6))
    twists[0, 0], twists[0, 1], twists[0, 2] = w0, w1, w2
    twists[0, 3:] = v_c[3:]
    twists[1] = v_h[:6]
    twists[2] = v_h[6:]
    for i in range(3):
        o = 7 * i
        for j in range(3):
            out_x[o + j] = x[o + j] + dt * twists[i, 3 + j]
        q = turn_quaternion_kernel(x[o + 3 : o + 7], dt * twists[i, 0], dt * twists[i, 1], dt * twists[i, 2])
        out_x[o + 3], out_x[o + 4], out_x[o + 5], out_x[o + 6] = q
    D = pose_matrices_kernel(out_x[:21].copy().reshape(3, 7))
    limited, flags = limit_desired_poses_kernel(
        D, E[0], p_WCm, E[3:5], polygon_mode, inner, centroid, M_C0, M_C0H, bounds
    )
    if flags[0] != 0.0 and integrate_com_orientation:
        # blocked_null_space_fraction of the CoM's step dt v_null.
        s0, s1, s2 = dt * v_null[3], dt * v_null[4], dt * v_null[5]
        length_sq = s0 * s0 + s1 * s1 + s2 * s2
        kept = 1.0
        if length_sq > 1e-24:
            back = (
                (out_x[0] - limited[0, 0, 3]) * s0
                + (out_x[1] - limited[0, 1, 3]) * s1
                + (out_x[2] - limited[0, 2, 3]) * s2
            ) / length_sq
            kept = min(max(1.0 - back, 0.0), 1.0)
        if kept < 1.0:
            r = 1.0 - kept
            q = turn_quaternion_kernel(
                x[3:7], dt * (w0 - r * v_null[0]), dt * (w1 - r * v_null[1]), dt * (w2 - r * v_null[2])
            )
            R = np.zeros((4, 4))
            quaternion_matrix_kernel(np.array(q), R)
            limit_rotation_kernel(R, M_C0, bounds[2], limited[0])
    vectors = pose_vectors_kernel(limited)
    for i in range(3):
        if flags[i] != 0.0:
            out_x[7 * i : 7 * i + 7] = vectors[i]
    out_x[21:33] = v_h
    out_x[33:36] = flags
    out_x[36] = 1.0 if hands_limited else 0.0
    return out_x


@njit(cache=True, error_model="numpy")
def integrator_command_kernel(v_h, last, hand_speeds, dt, nu_des, J_nu, first_term, gain, com_speeds):
    """NullSpaceIntegrator's step value in one call, for the kinematics' feet-then-hands stack
    J_nu (24 x 31): (v_h limited (12), whether a limit acted, v_c (6), the null-space term's part
    of it (6), ok). The hand command counts as 0 where it is not finite, and then, or where nu_des
    is not finite, v_c is 0; else limit_hand_velocity_kernel, then com_velocity_command_kernel on
    the stack with the feet held (as null_space.task_jacobian_and_velocities orders it).

    first_term: as com_velocity_command_kernel's, or -1 (no kernel: ok is False); ok is False too
    where a solve was singular: the caller then takes the references."""
    finite = True
    for i in range(12):
        if not np.isfinite(v_h[i]):
            finite = False
    v_h_limited, hands_limited = limit_hand_velocity_kernel(
        v_h if finite else np.zeros(12), last, hand_speeds, dt
    )
    for i in range(nu_des.shape[0]):
        if not np.isfinite(nu_des[i]):
            finite = False
    if not finite:
        return v_h_limited, hands_limited, np.zeros(6), np.zeros(6), True
    if first_term < 0:
        return v_h_limited, hands_limited, np.zeros(6), np.zeros(6), False
    y = np.zeros(24)
    y[12:] = v_h_limited
    v_c, v_null, _, _, ok = com_velocity_command_kernel(J_nu, y, nu_des, first_term, gain, com_speeds)
    return v_h_limited, hands_limited, v_c, v_null, ok


@njit(cache=True, error_model="numpy")
def integrate_desired_poses_in_polygon_kernel(
    x, v_c, v_null, v_h, hands_limited, integrate_com_orientation, dt,
    E, p_WCm, polygon, keep_com_in_polygon, com_margin_m, M_C0, M_C0H, bounds,
):  # fmt: skip
    """integrate_desired_poses_kernel with the polygon's arguments from the polygon itself
    (polygon_limit_arguments_kernel; polygon (N, 2), N = 0 for none): (the next state (37), ok;
    where ok is False the polygon needs the references and the state is not meaningful)."""
    mode, inner, centroid, ok = polygon_limit_arguments_kernel(polygon, keep_com_in_polygon, com_margin_m)
    if not ok:
        return x.copy(), False
    out = integrate_desired_poses_kernel(
        x, v_c, v_null, v_h, hands_limited, integrate_com_orientation, dt,
        E, p_WCm, mode, inner, centroid, M_C0, M_C0H, bounds,
    )  # fmt: skip
    return out, True


@njit(cache=True, error_model="numpy")
def integrator_update_kernel(
    x_com, x_right, x_left, x_command, v_h, nu_des, J_nu, hand_speeds, first_term, gain, com_speeds,
    integrate_com_orientation, dt, E, p_WCm, polygon, keep_com_in_polygon, com_margin_m, M_C0, M_C0H,
    bounds,
):  # fmt: skip
    """NullSpaceIntegrator's update in one call: integrator_command_kernel (the last limited hand
    command from the state), then integrate_desired_poses_in_polygon_kernel. The state x (37) comes
    as the integrator's four groups: the desired CoM, right and left hand poses (7 each) and the
    last hand command with the limit flags (16). Returns (the next state (37), ok; where ok is
    False, either part would hand over to the references and the state is not meaningful)."""
    x = np.concatenate((x_com, x_right, x_left, x_command))
    v_h_limited, hands_limited, v_c, v_null, ok = integrator_command_kernel(
        v_h, x[21:33], hand_speeds, dt, nu_des, J_nu, first_term, gain, com_speeds
    )
    if not ok:
        return x.copy(), False
    return integrate_desired_poses_in_polygon_kernel(
        x, v_c, v_null, v_h_limited, hands_limited, integrate_com_orientation, dt,
        E, p_WCm, polygon, keep_com_in_polygon, com_margin_m, M_C0, M_C0H, bounds,
    )  # fmt: skip
