"""Rotations and poses on matrices and quaternions (w, x, y, z): Drake's conventions, compiled."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

ROUND_OFF = 1e-9  # command_limits.ROUND_OFF


# --- rotations -----------------------------------------------------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def _quaternion_of_matrix(M):
    """Drake's RotationMatrix.ToQuaternion of the top-left 3 x 3 of M: (w, x, y, z), unit, w >= 0."""
    m00, m01, m02 = M[0, 0], M[0, 1], M[0, 2]
    m10, m11, m12 = M[1, 0], M[1, 1], M[1, 2]
    m20, m21, m22 = M[2, 0], M[2, 1], M[2, 2]
    trace = m00 + m11 + m22
    if trace >= m00 and trace >= m11 and trace >= m22:
        w, x, y, z = 1.0 + trace, m21 - m12, m02 - m20, m10 - m01
    elif m00 >= m11 and m00 >= m22:
        w, x, y, z = m21 - m12, 1.0 - (trace - 2.0 * m00), m01 + m10, m02 + m20
    elif m11 >= m22:
        w, x, y, z = m02 - m20, m01 + m10, 1.0 - (trace - 2.0 * m11), m12 + m21
    else:
        w, x, y, z = m10 - m01, m02 + m20, m12 + m21, 1.0 - (trace - 2.0 * m22)
    scale = (-1.0 if w < 0.0 else 1.0) / math.sqrt(w * w + x * x + y * y + z * z)
    return w * scale, x * scale, y * scale, z * scale


@njit(cache=True, inline="always", error_model="numpy")
def _relative_matrix(D, B):
    """R_WD R_WB^T of the top-left 3 x 3 blocks, as a new 3 x 3."""
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = D[i, 0] * B[j, 0] + D[i, 1] * B[j, 1] + D[i, 2] * B[j, 2]
    return R


@njit(cache=True, error_model="numpy")
def _angle_axis_of_matrix(R):
    """Drake's RotationMatrix.ToAngleAxis: (angle in [0, pi], unit axis x, y, z); axis (1, 0, 0) at 0."""
    w, x, y, z = _quaternion_of_matrix(R)
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        return 0.0, 1.0, 0.0, 0.0
    return 2.0 * math.atan2(n, abs(w)), x / n, y / n, z / n


@njit(cache=True, error_model="numpy")
def rotation_error_kernel(D, B):
    """compliance.rotation_error_W(R_WD, R_WB), on the top-left 3 x 3 blocks of D and B: the
    rotation vector log(R_WD R_WB^T) (rad, world)."""
    angle, x, y, z = _angle_axis_of_matrix(_relative_matrix(D, B))
    return angle * x, angle * y, angle * z


@njit(cache=True, error_model="numpy")
def _axis_angle_matrix(angle, x, y, z):
    """Eigen's AngleAxis.toRotationMatrix (a unit axis)."""
    R = np.empty((3, 3))
    s, c = math.sin(angle), math.cos(angle)
    sx, sy, sz = s * x, s * y, s * z
    cx, cy, cz = (1.0 - c) * x, (1.0 - c) * y, (1.0 - c) * z
    t = cx * y
    R[0, 1] = t - sz
    R[1, 0] = t + sz
    t = cx * z
    R[0, 2] = t + sy
    R[2, 0] = t - sy
    t = cy * z
    R[1, 2] = t - sx
    R[2, 1] = t + sx
    R[0, 0] = cx * x + c
    R[1, 1] = cy * y + c
    R[2, 2] = cz * z + c
    return R


@njit(cache=True, error_model="numpy")
def limit_rotation_kernel(D, B, max_angle_rad, out):
    """command_limits.limit_rotation: writes into out[:3, :3] R_WD turned back toward R_WB to
    at most max_angle_rad from it (or R_WD unchanged); returns whether it was turned."""
    angle, x, y, z = _angle_axis_of_matrix(_relative_matrix(D, B))
    if angle <= max_angle_rad * (1.0 + ROUND_OFF) + 1e-12:
        for i in range(3):
            for j in range(3):
                out[i, j] = D[i, j]
        return False
    T = _axis_angle_matrix(max_angle_rad, x, y, z)
    for i in range(3):
        for j in range(3):
            out[i, j] = T[i, 0] * B[0, j] + T[i, 1] * B[1, j] + T[i, 2] * B[2, j]
    return True


@njit(cache=True, error_model="numpy")
def quaternion_matrix_kernel(q, out):
    """Drake's RotationMatrix(Quaternion(q / |q|)) into out[:3, :3] (q: w, x, y, z, any length
    but zero; a zero quaternion, or one whose squared length overflows, gives NaN, not a
    rotation)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    norm_sq = w * w + x * x + y * y + z * z
    s = 2.0 / norm_sq if norm_sq < math.inf else math.nan
    sx, sy, sz = s * x, s * y, s * z
    swx, swy, swz = sx * w, sy * w, sz * w
    sxx, sxy, sxz = sx * x, sy * x, sz * x
    syy, syz, szz = sy * y, sz * y, sz * z
    out[0, 0] = 1.0 - syy - szz
    out[0, 1] = sxy - swz
    out[0, 2] = sxz + swy
    out[1, 0] = sxy + swz
    out[1, 1] = 1.0 - sxx - szz
    out[1, 2] = syz - swx
    out[2, 0] = sxz - swy
    out[2, 1] = syz + swx
    out[2, 2] = 1.0 - sxx - syy


@njit(cache=True, error_model="numpy")
def turn_quaternion_kernel(q, r0, r1, r2):
    """rotations.turn_quaternion(q, r): exp([r]x) R(q) as a unit quaternion (w, x, y, z), q
    normalised first; not canonicalised (as the reference)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w2, x2, y2, z2 = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    angle = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if angle < 1e-15:
        return w2, x2, y2, z2
    half = 0.5 * angle
    s = math.sin(half) / angle
    w1, x1, y1, z1 = math.cos(half), r0 * s, r1 * s, r2 * s
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


@njit(cache=True, error_model="numpy")
def pose_vectors_kernel(M):
    """rotations.pose_to_vector of each pose of M (n, 4, 4): (n, 7), position and quaternion
    (w, x, y, z, w >= 0)."""
    n = M.shape[0]
    out = np.empty((n, 7))
    for i in range(n):
        out[i, 0], out[i, 1], out[i, 2] = M[i, 0, 3], M[i, 1, 3], M[i, 2, 3]
        out[i, 3], out[i, 4], out[i, 5], out[i, 6] = _quaternion_of_matrix(M[i])
    return out


@njit(cache=True, error_model="numpy")
def pose_matrix_kernel(x):
    """The 4 x 4 matrix of the pose of a 7-vector x (p, quaternion wxyz, normalised), in
    column-major (Fortran) order: Drake's bindings take such a matrix as an Eigen matrix at once,
    where a row-major one sends them through every overload twice (RigidTransform(M): 2 against
    7-12 us)."""
    out = np.zeros((4, 4))
    quaternion_matrix_kernel(x[3:7], out)
    out[0, 3], out[1, 3], out[2, 3], out[3, 3] = x[0], x[1], x[2], 1.0
    return out.T.copy().T


@njit(cache=True, error_model="numpy")
def pose_matrices_kernel(x):
    """rotations.vector_to_pose of each 7-vector of x (n, 7) as (n, 4, 4) (quaternions normalised)."""
    n = x.shape[0]
    out = np.zeros((n, 4, 4))
    for i in range(n):
        quaternion_matrix_kernel(x[i, 3:7], out[i])
        out[i, 0, 3], out[i, 1, 3], out[i, 2, 3], out[i, 3, 3] = x[i, 0], x[i, 1], x[i, 2], 1.0
    return out


@njit(cache=True, error_model="numpy")
def three_pose_matrices_kernel(x0, x1, x2):
    """pose_matrices_kernel of the three 7-vectors x0, x1, x2 stacked (the balancer's desired CoM,
    right and left hand poses), and whether every entry of the result is finite: (D (3, 4, 4),
    finite)."""
    x = np.empty((3, 7))
    x[0], x[1], x[2] = x0, x1, x2
    D = pose_matrices_kernel(x)
    finite = True
    for value in D.flat:
        if not np.isfinite(value):
            finite = False
            break
    return D, finite


@njit(cache=True, error_model="numpy")
def quaternion_error_kernel(q_goal, q):
    """rotations.rotation_error_floats: the rotation vector (rad) that turns the orientation q into
    q_goal (both w, x, y, z, any length but zero): the vector part of q_goal q^-1, taken with
    w >= 0, scaled to its angle 2 atan2(|v|, w)."""
    n1 = math.sqrt(q_goal[0] ** 2 + q_goal[1] ** 2 + q_goal[2] ** 2 + q_goal[3] ** 2)
    n2 = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    a1, b1, c1, d1 = q_goal[0] / n1, q_goal[1] / n1, q_goal[2] / n1, q_goal[3] / n1
    a2, b2, c2, d2 = q[0] / n2, -q[1] / n2, -q[2] / n2, -q[3] / n2  # the inverse of a unit quaternion
    w = a1 * a2 - b1 * b2 - c1 * c2 - d1 * d2
    x = a1 * b2 + b1 * a2 + c1 * d2 - d1 * c2
    y = a1 * c2 - b1 * d2 + c1 * a2 + d1 * b2
    z = a1 * d2 + b1 * c2 - c1 * b2 + d1 * a2
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        return 0.0, 0.0, 0.0
    scale = 2.0 * math.atan2(n, w) / n
    return x * scale, y * scale, z * scale
