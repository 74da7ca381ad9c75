"""Compiled twins of the per-step maths (numba, nopython mode, compiled once and cached on disk).

Each kernel here computes what a reference function of ``teleop_drake.maths`` computes, on plain
arrays, so that a block's step is one call instead of dozens of numpy and pydrake calls on 3- to
6-vectors (each of which costs more than its flops). The reference functions stay the
definition: every kernel is tested against its reference at 1e-9 on random inputs
(``tests/test_kernels.py``), and the docstrings name the reference.

Conventions: a pose is a 4 x 4 homogeneous matrix (``RigidTransform.GetAsMatrix4()``), a stack of
poses an (n, 4, 4) array; a quaternion is (w, x, y, z). Every kernel lives in this one file:
numba's on-disk cache is checked against the source file of the function compiled, not against
the files of the functions it calls, so kernels spread over files could run stale code after an
edit.

First use compiles (about a second per kernel; the cache in ``__pycache__`` then makes later
processes start in well under a second); ``warm_up()`` compiles them all at once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_ROUND_OFF = 1e-9  # command_limits._ROUND_OFF

#: Indices into the ``bounds`` array of limit_desired_poses_kernel (CommandLimitsConfig's fields).
LIMIT_FIELDS = (
    "max_com_position_error_m",
    "max_com_height_change_m",
    "max_com_tilt_rad",
    "max_hand_position_error_m",
    "max_hand_rotation_error_rad",
    "max_hand_reach_m",
    "hand_workspace_radius_m",
    "max_hand_turn_rad",
)

#: Polygon modes of limit_desired_poses_kernel: no polygon limit, project into the inner polygon,
#: the polygon's centroid (no room for the margin).
POLYGON_NONE, POLYGON_PROJECT, POLYGON_CENTROID = 0, 1, 2


# --- rotations -----------------------------------------------------------------------------------


@njit(cache=True, inline="always")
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


@njit(cache=True, inline="always")
def _relative_matrix(D, B):
    """R_WD R_WB^T of the top-left 3 x 3 blocks, as a new 3 x 3."""
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = D[i, 0] * B[j, 0] + D[i, 1] * B[j, 1] + D[i, 2] * B[j, 2]
    return R


@njit(cache=True)
def _angle_axis_of_matrix(R):
    """Drake's RotationMatrix.ToAngleAxis: (angle in [0, pi], unit axis x, y, z); axis (1, 0, 0) at 0."""
    w, x, y, z = _quaternion_of_matrix(R)
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        return 0.0, 1.0, 0.0, 0.0
    return 2.0 * math.atan2(n, abs(w)), x / n, y / n, z / n


@njit(cache=True)
def rotation_error_kernel(D, B):
    """compliance.rotation_error_W(R_WD, R_WB), on the top-left 3 x 3 blocks of D and B: the
    rotation vector log(R_WD R_WB^T) (rad, world)."""
    angle, x, y, z = _angle_axis_of_matrix(_relative_matrix(D, B))
    return angle * x, angle * y, angle * z


@njit(cache=True)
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


@njit(cache=True)
def _limit_rotation(D, B, max_angle_rad, out):
    """command_limits.limit_rotation: writes into out[:3, :3] R_WD turned back toward R_WB to
    at most max_angle_rad from it (or R_WD unchanged); returns whether it was turned."""
    angle, x, y, z = _angle_axis_of_matrix(_relative_matrix(D, B))
    if angle <= max_angle_rad * (1.0 + _ROUND_OFF) + 1e-12:
        for i in range(3):
            for j in range(3):
                out[i, j] = D[i, j]
        return False
    T = _axis_angle_matrix(max_angle_rad, x, y, z)
    for i in range(3):
        for j in range(3):
            out[i, j] = T[i, 0] * B[0, j] + T[i, 1] * B[1, j] + T[i, 2] * B[2, j]
    return True


@njit(cache=True)
def quaternion_matrix_kernel(q, out):
    """Drake's RotationMatrix(Quaternion(q / |q|)) into out[:3, :3] (q: w, x, y, z, any length
    but zero)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    s = 2.0 / (w * w + x * x + y * y + z * z)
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


@njit(cache=True)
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


# --- command limits --------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _clamp3(x0, x1, x2, limit):
    """command_limits.clamp_norm on a 3-vector: (x0, x1, x2, whether it was scaled)."""
    norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if norm <= limit * (1.0 + _ROUND_OFF):
        return x0, x1, x2, False
    s = limit / norm
    return x0 * s, x1 * s, x2 * s, True


@njit(cache=True)
def _project_into_polygon(x, y, V):
    """command_limits.project_into_polygon: (x', y', whether (x, y) was outside V (k, 2), CCW)."""
    k = V.shape[0]
    inside = True
    for i in range(k):
        j = (i + 1) % k
        dx, dy = V[j, 0] - V[i, 0], V[j, 1] - V[i, 1]
        if not (dx * (y - V[i, 1]) - dy * (x - V[i, 0]) >= -1e-12 * (dx * dx + dy * dy)):
            inside = False
            break
    if inside:
        return x, y, False
    best, bx, by = np.inf, x, y
    for i in range(k):
        j = (i + 1) % k
        dx, dy = V[j, 0] - V[i, 0], V[j, 1] - V[i, 1]
        t = ((x - V[i, 0]) * dx + (y - V[i, 1]) * dy) / (dx * dx + dy * dy)
        t = min(max(t, 0.0), 1.0)
        cx, cy = V[i, 0] + t * dx, V[i, 1] + t * dy
        d = (cx - x) ** 2 + (cy - y) ** 2
        if d < best:
            best, bx, by = d, cx, cy
    return bx, by, True


@njit(cache=True)
def _limit_com(D, p_WCm, polygon_mode, inner, centroid, M_C0, bounds, out):
    """command_limits.limit_com_pose into out (4 x 4); returns whether a limit acted."""
    e0, e1, e2, limited = _clamp3(D[0, 3] - p_WCm[0], D[1, 3] - p_WCm[1], D[2, 3] - p_WCm[2], bounds[0])
    px, py, pz = p_WCm[0] + e0, p_WCm[1] + e1, p_WCm[2] + e2
    if polygon_mode == POLYGON_CENTROID:
        px, py, limited = centroid[0], centroid[1], True
    elif polygon_mode == POLYGON_PROJECT:
        px, py, moved = _project_into_polygon(px, py, inner)
        if moved:
            limited = True
    z0 = M_C0[2, 3]
    z = min(max(pz, z0 - bounds[1]), z0 + bounds[1])
    if z != pz:
        pz = z
        limited = True
    turned = _limit_rotation(D, M_C0, bounds[2], out)
    if not limited and not turned:
        out[:, :] = D
        return False
    out[0, 3], out[1, 3], out[2, 3] = px, py, pz
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0
    return True


@njit(cache=True)
def _limit_hand(D, M_H, p_WCm, M_H0, bounds, out):
    """command_limits.limit_hand_pose into out (4 x 4); returns whether a limit acted."""
    o0, o1, o2, outside = _clamp3(D[0, 3] - M_H0[0, 3], D[1, 3] - M_H0[1, 3], D[2, 3] - M_H0[2, 3], bounds[6])
    px, py, pz = M_H0[0, 3] + o0, M_H0[1, 3] + o1, M_H0[2, 3] + o2
    r0, r1, r2, beyond = _clamp3(px - p_WCm[0], py - p_WCm[1], pz - p_WCm[2], bounds[5])
    px, py, pz = p_WCm[0] + r0, p_WCm[1] + r1, p_WCm[2] + r2
    e0, e1, e2, leashed = _clamp3(px - M_H[0, 3], py - M_H[1, 3], pz - M_H[2, 3], bounds[3])
    px, py, pz = M_H[0, 3] + e0, M_H[1, 3] + e1, M_H[2, 3] + e2
    far = np.empty((4, 4))
    turned_far = _limit_rotation(D, M_H0, bounds[7], far)
    turned = _limit_rotation(far, M_H, bounds[4], out)
    if not (outside or beyond or leashed or turned_far or turned):
        out[:, :] = D
        return False
    out[0, 3], out[1, 3], out[2, 3] = px, py, pz
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0
    return True


@njit(cache=True)
def limit_desired_poses_kernel(D, M_WC, p_WCm, M_WH, polygon_mode, inner, centroid, M_C0, M_C0H, bounds):
    """command_limits.limit_desired_poses on matrices: (the limited poses (3, 4, 4), the flags (3)).

    D: the desired CoM frame, right and left hand poses (3, 4, 4); M_WC: the CoM frame now; p_WCm:
    the CoM (3); M_WH: the right and left hand now (2, 4, 4); polygon_mode: POLYGON_NONE,
    POLYGON_PROJECT (into ``inner`` (k, 2), the polygon shrunk by the margin) or POLYGON_CENTROID
    (``centroid`` (2)); M_C0: X_WC0; M_C0H: X_C0H0 of each hand (2, 4, 4); bounds: the
    CommandLimitsConfig fields in LIMIT_FIELDS order. An unlimited pose is D's, bit for bit.
    """
    out = np.empty((3, 4, 4))
    flags = np.zeros(3)
    flags[0] = 1.0 if _limit_com(D[0], p_WCm, polygon_mode, inner, centroid, M_C0, bounds, out[0]) else 0.0
    for k in range(2):
        M_H0 = _mm(M_WC, M_C0H[k])
        flags[k + 1] = 1.0 if _limit_hand(D[k + 1], M_WH[k], p_WCm, M_H0, bounds, out[k + 1]) else 0.0
    return out, flags


@njit(cache=True)
def pose_vectors_kernel(M):
    """rotations.pose_to_vector of each pose of M (n, 4, 4): (n, 7), position and quaternion
    (w, x, y, z, w >= 0)."""
    n = M.shape[0]
    out = np.empty((n, 7))
    for i in range(n):
        out[i, 0], out[i, 1], out[i, 2] = M[i, 0, 3], M[i, 1, 3], M[i, 2, 3]
        out[i, 3], out[i, 4], out[i, 5], out[i, 6] = _quaternion_of_matrix(M[i])
    return out


@njit(cache=True)
def pose_matrices_kernel(x):
    """rotations.vector_to_pose of each 7-vector of x (n, 7) as (n, 4, 4) (quaternions normalised)."""
    n = x.shape[0]
    out = np.zeros((n, 4, 4))
    for i in range(n):
        quaternion_matrix_kernel(x[i, 3:7], out[i])
        out[i, 0, 3], out[i, 1, 3], out[i, 2, 3], out[i, 3, 3] = x[i, 0], x[i, 1], x[i, 2], 1.0
    return out


@njit(cache=True)
def hand_share_kernel(x, y, V, com_margin_m):
    """compliance.hand_share_limit for the CoM (x, y) and the convex CCW polygon V (N, 2): (the
    hands' share in [0, 1], whether every edge had a length; else the reference raises)."""
    if com_margin_m <= 0.0:
        return 1.0, True
    n = V.shape[0]
    distance = np.inf
    for i in range(n):
        j = (i + 1) % n
        dx, dy = V[j, 0] - V[i, 0], V[j, 1] - V[i, 1]
        length = math.sqrt(dx * dx + dy * dy)
        if not length > 0.0:
            return 1.0, False
        nx, ny = dy / length, -dx / length
        distance = min(distance, (nx * V[i, 0] + ny * V[i, 1]) - (nx * x + ny * y))
    return min(max(distance / com_margin_m, 0.0), 1.0), True


# --- linear algebra ---------------------------------------------------------------------------------
# Loops, not numpy's matrix product: numba's np.dot and @ need SciPy's BLAS, which the project does
# not otherwise depend on; at these sizes (up to 24 x 31) the loops are as fast.


@njit(cache=True)
def _mm(A, B):
    """A B."""
    n, k = A.shape
    m = B.shape[1]
    C = np.zeros((n, m))
    for i in range(n):
        for p in range(k):
            a = A[i, p]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[p, j]
    return C


@njit(cache=True)
def _mtm(A, B):
    """A^T B."""
    k, n = A.shape
    m = B.shape[1]
    C = np.zeros((n, m))
    for p in range(k):
        for i in range(n):
            a = A[p, i]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[p, j]
    return C


@njit(cache=True)
def _mv(A, x):
    """A x."""
    n, k = A.shape
    y = np.zeros(n)
    for i in range(n):
        s = 0.0
        for p in range(k):
            s += A[i, p] * x[p]
        y[i] = s
    return y


@njit(cache=True)
def _mtv(A, x):
    """A^T x."""
    k, n = A.shape
    y = np.zeros(n)
    for p in range(k):
        a = x[p]
        for i in range(n):
            y[i] += A[p, i] * a
    return y


@njit(cache=True)
def _dot(x, y):
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * y[i]
    return s


@njit(cache=True)
def lu_solve_kernel(A, B):
    """np.linalg.solve(A, B) for a square A (n x n) and B (n) or (n x m), by LU with partial pivoting
    (LAPACK's dgesv): (X, whether A was non-singular). A and B are not changed."""
    n = A.shape[0]
    LU = A.copy()
    X = B.copy().reshape(n, -1)
    for k in range(n):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                big, p = abs(LU[i, k]), i
        if big == 0.0:
            return X, False
        if p != k:
            for j in range(n):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
            for j in range(X.shape[1]):
                X[k, j], X[p, j] = X[p, j], X[k, j]
        inv = 1.0 / LU[k, k]
        for i in range(k + 1, n):
            f = LU[i, k] * inv
            if f != 0.0:
                LU[i, k] = f
                for j in range(k + 1, n):
                    LU[i, j] -= f * LU[k, j]
                for j in range(X.shape[1]):
                    X[i, j] -= f * X[k, j]
    for k in range(n - 1, -1, -1):
        for j in range(X.shape[1]):
            s = X[k, j]
            for i in range(k + 1, n):
                s -= LU[k, i] * X[i, j]
            X[k, j] = s / LU[k, k]
    return X, True


# --- the foot-wrench QP's cost ------------------------------------------------------------------------


@njit(cache=True)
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
    WA = _mm(W, A)
    Wh = _mv(W, h)
    hWh = _dot(h, Wh)
    w = hand_yield_weight * hWh + eps
    AAt_inv_A, ok = lu_solve_kernel(_mm(A, A.T.copy()), A)
    if not ok:
        return False
    P = -_mtm(A, AAt_inv_A)
    for i in range(n):
        P[i, i] += 1.0
    PQ = P.copy()
    for i in range(n):
        for j in range(n):
            PQ[i, j] *= q_diagonal[j]
    PQP = _mm(PQ, P)
    AtWA = _mtm(A, WA)
    AtWh = _mtv(A, Wh)
    PQPF = _mv(PQP, F_def)
    WAtb = _mtv(WA, b)
    for i in range(n):
        for j in range(n):
            H[i, j] = 2.0 * (AtWA[i, j] + PQP[i, j])
        H[i, n] = -2.0 * AtWh[i]
        H[n, i] = -2.0 * AtWh[i]
        g[i] = -2.0 * (PQPF[i] + WAtb[i])
    H[n, n] = 2.0 * (hWh + w)
    g[n] = -2.0 * (w - _dot(Wh, b))
    return True


# --- the compliance balancer's law ---------------------------------------------------------------------


@njit(cache=True)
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


@njit(cache=True)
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
    x, ok = lu_solve_kernel(np.ascontiguousarray(J_nu[:, 7:]), np.ascontiguousarray(J_nu[:, 6]))
    if not ok:
        return u, u, 0, F_W, False
    x_norm_sq = 0.0
    for i in range(rows):
        x_norm_sq += x[i, 0] * x[i, 0]
    if not math.sqrt(x_norm_sq) < 1e6:
        return u, u, 0, F_W, False
    # w = [-F_W; s W_hands; sigma] against [J_nu[:, 6:]; m], m = (-1, x).
    m_q, m_v = -(q_posture[0] - q_joints[0]), -v_joints[0]
    for i in range(rows):
        m_q += (q_posture[i + 1] - q_joints[i + 1]) * x[i, 0]
        m_v += v_joints[i + 1] * x[i, 0]
    sigma = (kp * m_q - kd * m_v) / (1.0 + x_norm_sq)
    for i in range(rows):
        wi = -F_W[i] if i < 12 else scale * W[i - 6]
        for j in range(cols - 6):
            tau[j] += wi * J_nu[i, 6 + j]
    tau[0] -= sigma
    for j in range(1, cols - 6):
        tau[j] += sigma * x[j - 1, 0]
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


# --- the null-space integrator ---------------------------------------------------------------------

#: first_term modes of com_velocity_command_kernel (NullSpaceConfig.first_term; "mass_weighted"
#: has no kernel).
FIRST_TERM_PSEUDO_INVERSE, FIRST_TERM_ADJOINT = 0, 1


@njit(cache=True)
def limit_hand_velocity_kernel(v_h, v_h_last, speeds, dt):
    """null_space.limit_hand_velocity: (v_h (12) within the speed and per-step acceleration limits,
    whether a limit acted). speeds: (max angular speed, max angular acceleration, max speed, max
    acceleration)."""
    out = np.empty(12)
    limited = False
    for k in range(4):
        o = 3 * k
        speed, accel = (speeds[0], speeds[1]) if k % 2 == 0 else (speeds[2], speeds[3])
        x0, x1, x2, fast = _clamp3(v_h[o], v_h[o + 1], v_h[o + 2], speed)
        c0, c1, c2, sudden = _clamp3(x0 - v_h_last[o], x1 - v_h_last[o + 1], x2 - v_h_last[o + 2], accel * dt)
        out[o], out[o + 1], out[o + 2] = v_h_last[o] + c0, v_h_last[o + 1] + c1, v_h_last[o + 2] + c2
        limited = limited or fast or sudden
    return out, limited


@njit(cache=True, inline="always")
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


@njit(cache=True)
def com_velocity_command_kernel(J, y, nu_des, first_term, gain, speeds):
    """null_space.com_velocity_command on the stacked task Jacobian J (24 x 31) and its end
    effectors' twists y (24): (v_c (6), the null-space term's part of it (6), the first term,
    the null-space term, whether every solve was non-singular).

    first_term: FIRST_TERM_PSEUDO_INVERSE or FIRST_TERM_ADJOINT; gain: k, 0 with the null-space
    term off; speeds: (max_com_speed, max_com_angular_speed, max_com_command_speed,
    max_com_command_angular_speed). The null-space term's part is NullSpaceIntegrator's: the
    projection of the saturated v_c on the sum, times the null-space term.
    """
    JJt = _mm(J, J.T.copy())
    first = np.zeros(6)
    null = np.zeros(6)
    zero = np.zeros(6)
    if first_term == FIRST_TERM_ADJOINT:
        Ad = np.ascontiguousarray(J[:, :6])
        x, ok = lu_solve_kernel(_mtm(Ad, Ad), _mtv(Ad, y))
        if not ok:
            return zero, zero, zero, zero, False
        first[:] = x[:, 0]
    else:
        x, ok = lu_solve_kernel(JJt, y)
        if not ok:
            return zero, zero, zero, zero, False
        first[:] = _mtv(J, x[:, 0])[:6]
    if gain > 0.0:
        scaled = gain * nu_des
        x, ok = lu_solve_kernel(JJt, _mv(J, scaled))
        if not ok:
            return zero, zero, zero, zero, False
        nu_null = scaled - _mtv(J, x[:, 0])
        null[:] = nu_null[:6] * _twist_scale(nu_null[:6], speeds[0], speeds[1])
    v_c = first + null
    v_c *= _twist_scale(v_c, speeds[2], speeds[3])
    total = first + null
    total_sq = _dot(total, total)
    share = _dot(v_c, total) / total_sq if total_sq > 0.0 else 0.0
    return v_c, share * null, first, null, True


@njit(cache=True)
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
            _limit_rotation(R, M_C0, bounds[2], limited[0])
    vectors = pose_vectors_kernel(limited)
    for i in range(3):
        if flags[i] != 0.0:
            out_x[7 * i : 7 * i + 7] = vectors[i]
    out_x[21:33] = v_h
    out_x[33:36] = flags
    out_x[36] = 1.0 if hands_limited else 0.0
    return out_x


# --- the haptic shared control ----------------------------------------------------------------------

#: Indices into the ``settings`` array of haptics_kernel (HapticConfig's fields, see there).
HAPTIC_SETTINGS = (
    "balance_gain_mu",
    "potential_clamp_fraction",
    "hand_potential_start_m",
    "hand_limit_m",
    "workspace_gain_rho",
    "polygon_activation_distance_m",
    "hand_activation_distance_m",
    "polygon_limit_distance_m",
    "master_to_robot_yaw_rad",
    "max_force_N",
    "max_torque_N_m",
)


@njit(cache=True, inline="always")
def _tan2_barrier(s, gain, clamp):
    """haptics._tan2_barrier_float: (the barrier, its slope)."""
    s_max = 1.0 - clamp
    t = math.tan((0.5 * math.pi) * min(max(s, 0.0), s_max))
    slope = gain * math.pi * t * (1.0 + t * t)
    return gain * t * t + slope * max(s - s_max, 0.0), slope


@njit(cache=True)
def _balance_terms(x, y, normals, offsets, d_l, mu, clamp, d):
    """haptics._balance_terms: (H_b, dH_b/dx, dH_b/dy); the edge distances into d."""
    H, gx, gy = 0.0, 0.0, 0.0
    for i in range(normals.shape[0]):
        nx, ny, dl = normals[i, 0], normals[i, 1], d_l[i]
        di = offsets[i] - (nx * x + ny * y)
        h, dh_ds = _tan2_barrier(1.0 - di / dl, mu, clamp)
        H += h
        gx += dh_ds / dl * nx
        gy += dh_ds / dl * ny
        d[i] = di
    return H, gx, gy


@njit(cache=True)
def _workspace_terms(c, P, d_s, d_th, rho, clamp, h, grad, d):
    """haptics._workspace_terms for the two hands P (2, 3) and the CoM c, into h (2), grad (2, 3), d (2)."""
    span = d_th - d_s
    for k in range(2):
        rx, ry, rz = P[k, 0] - c[0], P[k, 1] - c[1], P[k, 2] - c[2]
        di = math.sqrt(rx * rx + ry * ry + rz * rz)
        hi, dh_ds = _tan2_barrier((di - d_s) / span, rho, clamp)
        scale = dh_ds / (span * di) if di > 0.0 else 0.0
        h[k] = hi
        grad[k, 0], grad[k, 1], grad[k, 2] = scale * rx, scale * ry, scale * rz
        d[k] = di


@njit(cache=True)
def haptics_kernel(
    p_WCm, P_WH, J_nu, normals, offsets, d_l, desired_positions, use_desired,
    handle_twists, coupled_handle_twists, settings, guidance_enabled, damping,
):  # fmt: skip
    """haptics.compute_haptics with the kinematics' stack J_nu (24 x 31: feet, then hands): (H_b,
    h_hands (2), dH_b/dp_xy (2), dH_d/dp_H (2, 3), edge distances (N), hand distances (2), alpha,
    alpha_polygon, alpha_hands (2), nu_des (31), v_tilde (12), the hands' command (12, robot
    frame), the feedback force (12, master frame), whether the feet's 12 x 12 solve was
    non-singular (else the caller takes the reference's least squares)).

    P_WH: the hand points (2, 3); normals, offsets, d_l: polygon_geometry; desired_positions (9)
    used for the gradients when use_desired; settings: HAPTIC_SETTINGS; damping (2): the handles'
    rotational and translational damping, signed as cue_forces applies them.
    """
    mu, clamp, d_s, d_th, rho = settings[0], settings[1], settings[2], settings[3], settings[4]
    d_p, d_act, d_lim, yaw, f_max, tau_max = (
        settings[5],
        settings[6],
        settings[7],
        settings[8],
        settings[9],
        settings[10],
    )
    edge_d = np.empty(normals.shape[0])
    H_b, gx, gy = _balance_terms(p_WCm[0], p_WCm[1], normals, offsets, d_l, mu, clamp, edge_d)
    h_hands, dHd, hand_d = np.empty(2), np.empty((2, 3)), np.empty(2)
    _workspace_terms(p_WCm, P_WH, d_s, d_th, rho, clamp, h_hands, dHd, hand_d)
    # Eq. (20): alpha.
    alpha_polygon = min(max((d_p - edge_d.min()) / (d_p - d_lim), 0.0), 1.0)
    alpha_hands = np.empty(2)
    for k in range(2):
        alpha_hands[k] = min(max((hand_d[k] - d_act) / (d_th - d_act), 0.0), 1.0)
    alpha = max(alpha_polygon, alpha_hands.max())
    if use_desired:
        scratch_d, scratch_h, scratch_hd = np.empty(normals.shape[0]), np.empty(2), np.empty(2)
        _, gx, gy = _balance_terms(
            desired_positions[0], desired_positions[1], normals, offsets, d_l, mu, clamp, scratch_d
        )
        hands = np.ascontiguousarray(desired_positions[3:]).reshape(2, 3)
        _workspace_terms(desired_positions[:3], hands, d_s, d_th, rho, clamp, scratch_h, dHd, scratch_hd)
    # nu_des (eq. 16): minus the gradient through the hands' translational rows.
    cols = J_nu.shape[1]
    nu_des = np.zeros(cols)
    for k in range(2):
        r = 15 + 6 * k
        for j in range(cols):
            nu_des[j] -= dHd[k, 0] * J_nu[r, j] + dHd[k, 1] * J_nu[r + 1, j] + dHd[k, 2] * J_nu[r + 2, j]
    nu_des[3] -= gx
    nu_des[4] -= gy
    for j in range(3):
        nu_des[3 + j] += dHd[0, j] + dHd[1, j]
    # v_tilde (eq. 21): the hands' twists in nu_des's part that moves neither foot.
    J_bal = np.ascontiguousarray(J_nu[:12])
    lam, ok = lu_solve_kernel(_mm(J_bal, J_bal.T.copy()), _mv(J_bal, nu_des))
    n = nu_des - _mtv(J_bal, lam[:, 0])
    v_tilde = _mv(np.ascontiguousarray(J_nu[12:24]), n)
    # The command (eq. 22), robot frame: R_k v_m, scaled where it opposes v_tilde.
    c, s = math.cos(yaw), math.sin(yaw)
    command = np.empty(12)
    for k in range(4):
        o = 3 * k
        x, y = coupled_handle_twists[o], coupled_handle_twists[o + 1]
        command[o], command[o + 1], command[o + 2] = (
            c * x - s * y,
            s * x + c * y,
            coupled_handle_twists[o + 2],
        )
    if guidance_enabled:
        for k in range(2):
            o = 6 * k
            if _dot(v_tilde[o : o + 6], command[o : o + 6]) < 0.0:
                for j in range(6):
                    command[o + j] *= 1.0 - alpha
    # The feedback force (eq. 23 corrected): damping, the cue along v_tilde's translation, capped.
    force = np.empty(12)
    for k in range(2):
        o = 6 * k
        for j in range(3):
            force[o + j] = damping[0] * handle_twists[o + j]
            force[o + 3 + j] = damping[1] * handle_twists[o + 3 + j]
    if guidance_enabled and alpha > 0.0:
        gain = f_max * alpha
        cm, sm = math.cos(-yaw), math.sin(-yaw)
        for o in (3, 9):
            x, y, z = v_tilde[o], v_tilde[o + 1], v_tilde[o + 2]
            norm = math.sqrt(x * x + y * y + z * z)
            if norm > 0.0:
                x, y, z = x / norm, y / norm, z / norm
                force[o] += gain * (cm * x - sm * y)
                force[o + 1] += gain * (sm * x + cm * y)
                force[o + 2] += gain * z
    for o in range(0, 12, 3):
        bound = tau_max if o % 6 == 0 else f_max
        norm = math.sqrt(force[o] * force[o] + force[o + 1] * force[o + 1] + force[o + 2] * force[o + 2])
        if norm > bound:
            scale = bound / norm
            force[o], force[o + 1], force[o + 2] = (
                force[o] * scale,
                force[o + 1] * scale,
                force[o + 2] * scale,
            )
    dHb = np.empty(2)
    dHb[0], dHb[1] = gx, gy
    return (
        H_b, h_hands, dHb, dHd, edge_d, hand_d, alpha, alpha_polygon, alpha_hands,
        nu_des, v_tilde, command, force, ok,
    )  # fmt: skip


# --- the HUG master ---------------------------------------------------------------------------------


@njit(cache=True)
def master_update_kernel(state, F_h, F_m, device, dt, t, sample_time, code, last_event_s, safety, hold):
    """HugMaster's update (master.master_update, the reference): (the next 26-vector of master_step,
    the fault code, the time of the last fault event).

    device: (translational_mass_kg, rotational_inertia_kg_m2, translational_friction_N_s_per_m,
    rotational_friction_N_m_s_per_rad); safety: (max_speed_m_s, operator_timeout_s,
    fault_recovery_s, rearm_max_speed_m_s, rearm_max_angular_speed_rad_s); hold: on_operator_fault
    is "hold". A non-finite haptic force entry counts as 0, a non-finite operator force as none.
    """
    m, inertia, b, b_r = device[0], device[1], device[2], device[3]
    operator_finite = True
    for i in range(12):
        if not math.isfinite(F_h[i]):
            operator_finite = False
    F = np.empty(12)
    for i in range(12):
        f = F_m[i] if math.isfinite(F_m[i]) else 0.0
        F[i] = f + F_h[i] if operator_finite else f
    out = np.empty(26)
    for k in range(2):
        i = 13 * k
        for j in range(3):
            w_next = (inertia / dt * state[i + 7 + j] + F[6 * k + j]) / (inertia / dt + b_r)
            v_next = (m / dt * state[i + 10 + j] + F[6 * k + 3 + j]) / (m / dt + b)
            out[i + 7 + j] = w_next
            out[i + 10 + j] = v_next
            out[i + j] = state[i + j] + dt * v_next
        q = turn_quaternion_kernel(state[i + 3 : i + 7], dt * out[i + 7], dt * out[i + 8], dt * out[i + 9])
        out[i + 3], out[i + 4], out[i + 5], out[i + 6] = q
    # detect_operator_fault, then update_fault_state.
    detected = 0
    if not operator_finite:
        detected = 1
    else:
        for i in (0, 13):
            dx, dy, dz = out[i] - state[i], out[i + 1] - state[i + 1], out[i + 2] - state[i + 2]
            if not math.sqrt(dx * dx + dy * dy + dz * dz) <= safety[0] * dt:
                detected = 2
                break
        if detected == 0 and (not math.isfinite(sample_time) or t - sample_time > safety[1]):
            detected = 3
    if detected != 0:
        return out, detected, t
    if code != 0 and hold and t - last_event_s >= safety[2]:
        for i in (7, 20):  # handles_at_rest: angular, then linear, per arm
            if not math.sqrt(out[i] ** 2 + out[i + 1] ** 2 + out[i + 2] ** 2) <= safety[4]:
                return out, code, last_event_s
            if not math.sqrt(out[i + 3] ** 2 + out[i + 4] ** 2 + out[i + 5] ** 2) <= safety[3]:
                return out, code, last_event_s
        return out, 0, last_event_s
    return out, code, last_event_s


# --- the operator's arm ------------------------------------------------------------------------------


@njit(cache=True)
def human_arm_force_kernel(goal_positions, goal_quaternions, positions, quaternions, twists, gains):
    """human_arm.human_arm_force: the compliant human arm's force (12,) on both handles, [tau; f]
    per arm (gains: K, D, K_r, D_r, f_max, tau_max)."""
    K, D, K_r, D_r, f_max, tau_max = gains[0], gains[1], gains[2], gains[3], gains[4], gains[5]
    F = np.empty(12)
    for k in range(2):
        # rotations.rotation_error_floats: the vector part of q_goal q^-1 (w >= 0), scaled to its angle.
        a1, b1, c1, d1 = (
            goal_quaternions[4 * k],
            goal_quaternions[4 * k + 1],
            goal_quaternions[4 * k + 2],
            goal_quaternions[4 * k + 3],
        )
        a2, b2, c2, d2 = (
            quaternions[4 * k],
            quaternions[4 * k + 1],
            quaternions[4 * k + 2],
            quaternions[4 * k + 3],
        )
        n1 = math.sqrt(a1 * a1 + b1 * b1 + c1 * c1 + d1 * d1)
        n2 = math.sqrt(a2 * a2 + b2 * b2 + c2 * c2 + d2 * d2)
        a1, b1, c1, d1 = a1 / n1, b1 / n1, c1 / n1, d1 / n1
        a2, b2, c2, d2 = a2 / n2, -b2 / n2, -c2 / n2, -d2 / n2
        w = a1 * a2 - b1 * b2 - c1 * c2 - d1 * d2
        x = a1 * b2 + b1 * a2 + c1 * d2 - d1 * c2
        y = a1 * c2 - b1 * d2 + c1 * a2 + d1 * b2
        z = a1 * d2 + b1 * c2 - c1 * b2 + d1 * a2
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        n = math.sqrt(x * x + y * y + z * z)
        e0 = e1 = e2 = 0.0
        if n != 0.0:
            scale = 2.0 * math.atan2(n, w) / n
            e0, e1, e2 = x * scale, y * scale, z * scale
        o = 6 * k
        F[o] = K_r * e0 - D_r * twists[o]
        F[o + 1] = K_r * e1 - D_r * twists[o + 1]
        F[o + 2] = K_r * e2 - D_r * twists[o + 2]
        for j in range(3):
            F[o + 3 + j] = K * (goal_positions[3 * k + j] - positions[3 * k + j]) - D * twists[o + 3 + j]
        for start, bound in ((o, tau_max), (o + 3, f_max)):
            norm = math.sqrt(F[start] ** 2 + F[start + 1] ** 2 + F[start + 2] ** 2)
            if norm > bound:
                for j in range(3):
                    F[start + j] *= bound / norm
    return F


@njit(cache=True)
def scripted_operator_kernel(behaviour, goals, handles, hands, haptic_force, t, start_goals, settings, dt):
    """human_arm.scripted_operator_step: (goals (6), behaviour (25), whether the positions were
    finite; else the first two are the inputs' copies and mean nothing).

    settings: start_s, lag_time_constant_s, held_lag_m, progress_m, done_after_s, reach_speed_m_s,
    yield_gain_m_per_N_s, max_retreat_m, max_lead_m, the dominant arm's index, the time epsilon,
    then the reach direction (3), as ScriptedOperatorLaw packs them."""
    b = behaviour.copy()
    out = goals.copy()
    for i in range(6):
        if not (math.isfinite(handles[i]) and math.isfinite(hands[i])):
            return out, b, False
    start_s, lag_tc, held_lag, progress, done_after = (
        settings[0],
        settings[1],
        settings[2],
        settings[3],
        settings[4],
    )
    reach_speed, yield_gain, max_retreat, max_lead = settings[5], settings[6], settings[7], settings[8]
    dominant, eps = int(settings[9]), settings[10]
    d0, d1, d2 = settings[11], settings[12], settings[13]
    if b[1] < 0.5:
        b[1] = 1.0
        b[2:8] = handles
        b[8:14] = hands
        b[23] = max(start_s, t)
    offset = np.empty(6)
    for i in range(6):
        offset[i] = (handles[i] - b[2 + i]) - (hands[i] - b[8 + i])
        b[14 + i] += (dt / lag_tc) * (offset[i] - b[14 + i])
    held = np.empty(2, np.bool_)
    for k in range(2):
        x, y, z = (
            offset[3 * k] - b[14 + 3 * k],
            offset[3 * k + 1] - b[15 + 3 * k],
            offset[3 * k + 2] - b[16 + 3 * k],
        )
        lag = math.sqrt(x * x + y * y + z * z)
        if not math.isfinite(lag):
            lag = 0.0
        held[k] = lag > 0.5 * held_lag if b[20 + k] > 0.5 else lag > held_lag
    b[20] = 1.0 if held[0] else 0.0
    b[21] = 1.0 if held[1] else 0.0
    if t >= start_s - eps:
        d_norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        k = 3 * dominant
        advance = (
            (hands[k] - b[8 + k]) * d0 + (hands[k + 1] - b[9 + k]) * d1 + (hands[k + 2] - b[10 + k]) * d2
        ) / d_norm
        if not b[22] <= advance - progress:
            if t - b[23] >= done_after - eps:
                b[24] = 1.0
        else:
            b[22], b[23] = advance, t
        # advance_human_goals.
        u0, u1, u2 = d0 / d_norm, d1 / d_norm, d2 / d_norm
        gave_up = b[0] > 0.5 or (held[0] and held[1])
        done = b[24] > 0.5
        for arm in range(2):
            o = 3 * arm
            g0, g1, g2 = out[o], out[o + 1], out[o + 2]
            if done:
                pass
            elif arm == dominant or not gave_up:
                g0, g1, g2 = (
                    g0 + dt * reach_speed * u0,
                    g1 + dt * reach_speed * u1,
                    g2 + dt * reach_speed * u2,
                )
            elif held[dominant] and not held[arm]:
                f = np.empty(3)
                for j in range(3):
                    value = haptic_force[6 * arm + 3 + j]
                    f[j] = value if math.isfinite(value) else 0.0
                g0, g1, g2 = (
                    g0 + dt * yield_gain * f[0],
                    g1 + dt * yield_gain * f[1],
                    g2 + dt * yield_gain * f[2],
                )
                behind = (
                    (g0 - start_goals[o]) * u0
                    + (g1 - start_goals[o + 1]) * u1
                    + (g2 - start_goals[o + 2]) * u2
                )
                behind += max_retreat
                if behind < 0.0:
                    g0, g1, g2 = g0 - behind * u0, g1 - behind * u1, g2 - behind * u2
            e0, e1, e2 = g0 - handles[o], g1 - handles[o + 1], g2 - handles[o + 2]
            norm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if norm > max_lead:
                e0, e1, e2 = e0 * (max_lead / norm), e1 * (max_lead / norm), e2 * (max_lead / norm)
            out[o], out[o + 1], out[o + 2] = handles[o] + e0, handles[o + 1] + e1, handles[o + 2] + e2
        b[0] = 1.0 if gave_up else 0.0
    return out, b, True


def warm_up() -> None:
    """Compiles (or loads from the cache) every public kernel with the argument types the blocks
    use, so that a run's first step pays no compile."""
    eye = np.eye(4)
    stack3, stack2, stack5 = np.stack([eye] * 3), np.stack([eye] * 2), np.stack([eye] * 5)
    bounds = np.ones(len(LIMIT_FIELDS))
    no_polygon, zeros = np.zeros((0, 2)), np.zeros
    limit_desired_poses_kernel(stack3, eye, zeros(3), stack2, 0, no_polygon, zeros(2), eye, stack2, bounds)
    pose_vectors_kernel(stack3)
    pose_matrices_kernel(np.array([[0.0, 0, 0, 1, 0, 0, 0]]))
    rotation_error_kernel(eye, eye)
    quaternion_matrix_kernel(np.array([1.0, 0, 0, 0]), np.eye(4))
    turn_quaternion_kernel(np.array([1.0, 0, 0, 0]), 0.0, 0.0, 0.0)
    lu_solve_kernel(np.eye(2), np.ones(2))
    A = np.hstack([np.eye(6), np.eye(6)])
    H, g = zeros((13, 13)), zeros(13)
    wrench_qp_cost_kernel(A, zeros(6), zeros(6), zeros(12), np.ones(12), 1.0, 1.0, 0.01, 1.0, H, g)
    W, A, b, h = balancer_demand_kernel(
        stack3, stack5, zeros(3), zeros(18), 1.0, 9.81, np.ones(18), np.ones(18)
    )
    J = zeros((24, 31))
    J[:, 7:] = np.eye(24)
    joints = (zeros(25), zeros(25), zeros(25), np.arange(25), zeros(25), np.ones(25))
    balancer_torques_kernel(zeros(12), 1.0, W, stack5, J, 1.0, 1.0, *joints)
    limit_hand_velocity_kernel(zeros(12), zeros(12), np.ones(4), 0.001)
    J = zeros((24, 31))
    J[:, :24] = np.eye(24)
    com_velocity_command_kernel(J, zeros(24), zeros(31), FIRST_TERM_ADJOINT, 1.0, np.ones(4))
    x = zeros(37)
    x[3] = x[10] = x[17] = 1.0
    polygon = (0, no_polygon, zeros(2), eye, stack2, bounds)
    integrate_desired_poses_kernel(
        x, zeros(6), zeros(6), zeros(12), False, True, 0.001, stack5, zeros(3), *polygon
    )
    geometry = (np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]]), np.ones(3), np.ones(3))
    settings = np.array([1.0, 0.01, 0.5, 1.0, 1.0, 0.02, 0.7, 0.0, 0.0, 15.0, 1.0])  # HAPTIC_SETTINGS
    twists = (zeros(12), zeros(12), settings, True, np.ones(2))
    haptics_kernel(zeros(3), zeros((2, 3)) + 1.0, J, *geometry, zeros(9), False, *twists)
    state = zeros(26)
    state[3] = state[16] = 1.0
    master_update_kernel(state, zeros(12), zeros(12), np.ones(4), 0.001, 0.0, 0.0, 0, 0.0, np.ones(5), True)
    quaternions = np.array([1.0, 0, 0, 0, 1.0, 0, 0, 0])
    human_arm_force_kernel(zeros(6), quaternions, zeros(6), quaternions, zeros(12), np.ones(6))
    settings = np.array([0.5, 1.0, 0.02, 0.01, 5.0, 0.03, 0.005, 0.4, 0.07, 0.0, 1e-9, 1.0, 0.0, 0.0])
    scripted_operator_kernel(
        zeros(25), zeros(6), zeros(6), zeros(6), zeros(12), 1.0, zeros(6), settings, 0.001
    )
    hand_share_kernel(0.0, 0.0, geometry[0] + 0.0, 0.02)
