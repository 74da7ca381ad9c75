"""The command limits (teleop_drake.maths.command_limits) and the hands' share, compiled."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from teleop_drake.maths.kernels.linear_algebra import mat_mul
from teleop_drake.maths.kernels.polygon import polygon_centroid_kernel, shrink_polygon_kernel
from teleop_drake.maths.kernels.rotations import ROUND_OFF, limit_rotation_kernel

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


# --- command limits --------------------------------------------------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def clamp_norm3(x0, x1, x2, limit):
    """command_limits.clamp_norm on a 3-vector: (x0, x1, x2, whether it was scaled)."""
    norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if norm <= limit * (1.0 + ROUND_OFF):
        return x0, x1, x2, False
    s = limit / norm
    return x0 * s, x1 * s, x2 * s, True


@njit(cache=True, error_model="numpy")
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
        if dx == 0.0 and dy == 0.0:
            continue  # a repeated vertex (the reference's candidate there is NaN)
        t = ((x - V[i, 0]) * dx + (y - V[i, 1]) * dy) / (dx * dx + dy * dy)
        t = min(max(t, 0.0), 1.0)
        cx, cy = V[i, 0] + t * dx, V[i, 1] + t * dy
        d = (cx - x) ** 2 + (cy - y) ** 2
        if d < best:
            best, bx, by = d, cx, cy
    return bx, by, True


@njit(cache=True, inline="always", error_model="numpy")
def _finish_pose(out, D, acted, px, py, pz):
    """out (its rotation already written) completed with the position (px, py, pz) where a limit
    acted, else D itself, bit for bit; returns whether a limit acted."""
    if not acted:
        out[:, :] = D
        return False
    out[0, 3], out[1, 3], out[2, 3] = px, py, pz
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0
    return True


@njit(cache=True, error_model="numpy")
def _limit_com(D, p_WCm, polygon_mode, inner, centroid, M_C0, bounds, out):
    """command_limits.limit_com_pose into out (4 x 4); returns whether a limit acted."""
    e0, e1, e2, limited = clamp_norm3(D[0, 3] - p_WCm[0], D[1, 3] - p_WCm[1], D[2, 3] - p_WCm[2], bounds[0])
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
    turned = limit_rotation_kernel(D, M_C0, bounds[2], out)
    return _finish_pose(out, D, limited or turned, px, py, pz)


@njit(cache=True, error_model="numpy")
def _limit_hand(D, M_H, p_WCm, M_H0, bounds, out):
    """command_limits.limit_hand_pose into out (4 x 4); returns whether a limit acted."""
    o0, o1, o2, outside = clamp_norm3(
        D[0, 3] - M_H0[0, 3], D[1, 3] - M_H0[1, 3], D[2, 3] - M_H0[2, 3], bounds[6]
    )
    px, py, pz = M_H0[0, 3] + o0, M_H0[1, 3] + o1, M_H0[2, 3] + o2
    r0, r1, r2, beyond = clamp_norm3(px - p_WCm[0], py - p_WCm[1], pz - p_WCm[2], bounds[5])
    px, py, pz = p_WCm[0] + r0, p_WCm[1] + r1, p_WCm[2] + r2
    e0, e1, e2, leashed = clamp_norm3(px - M_H[0, 3], py - M_H[1, 3], pz - M_H[2, 3], bounds[3])
    px, py, pz = M_H[0, 3] + e0, M_H[1, 3] + e1, M_H[2, 3] + e2
    far = np.empty((4, 4))
    turned_far = limit_rotation_kernel(D, M_H0, bounds[7], far)
    turned = limit_rotation_kernel(far, M_H, bounds[4], out)
    return _finish_pose(out, D, outside or beyond or leashed or turned_far or turned, px, py, pz)


@njit(cache=True, error_model="numpy")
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
        M_H0 = mat_mul(M_WC, M_C0H[k])
        flags[k + 1] = 1.0 if _limit_hand(D[k + 1], M_WH[k], p_WCm, M_H0, bounds, out[k + 1]) else 0.0
    return out, flags


@njit(cache=True, error_model="numpy")
def edge_margin_kernel(x, y, V):
    """polygon.signed_distance_to_edges(V, (x, y)).min() for the convex CCW polygon V (N, 2): (the
    point's least distance to an edge's line, positive inside, NaN where the point or the polygon
    is NaN; whether every edge had a length, else the reference raises)."""
    n = V.shape[0]
    distance = np.inf
    for i in range(n):
        j = (i + 1) % n
        dx, dy = V[j, 0] - V[i, 0], V[j, 1] - V[i, 1]
        length = math.sqrt(dx * dx + dy * dy)
        if not length > 0.0:
            return np.nan, False
        nx, ny = dy / length, -dx / length
        d = (nx * V[i, 0] + ny * V[i, 1]) - (nx * x + ny * y)
        if d != d or d < distance:  # a NaN stays, as np.min propagates it
            distance = d
    return distance, True


@njit(cache=True, error_model="numpy")
def hand_share_kernel(x, y, V, com_margin_m):
    """compliance.hand_share_limit for the CoM (x, y) and the convex CCW polygon V (N, 2): (the
    hands' share in [0, 1], whether every edge had a length; else the reference raises)."""
    if com_margin_m <= 0.0:
        return 1.0, True
    distance, ok = edge_margin_kernel(x, y, V)
    if not ok:
        return 1.0, False
    if distance != distance:
        return distance, True
    return min(max(distance / com_margin_m, 0.0), 1.0), True


@njit(cache=True, error_model="numpy")
def polygon_limit_arguments_kernel(polygon, keep_com_in_polygon, com_margin_m):
    """command_limits.DesiredPoseLimits.polygon_arguments on a float polygon (N, 2; N = 0 for
    none): (polygon_mode, inner, centroid, ok): the polygon shrunk by the margin
    (shrink_polygon_kernel), or where nothing is left its centroid (polygon_centroid_kernel). ok
    is False where neither can take the polygon (the references then: the caller's)."""
    if keep_com_in_polygon and polygon.shape[0] >= 3:
        inner, ok = shrink_polygon_kernel(polygon, com_margin_m)
        if ok:
            return POLYGON_PROJECT, inner, np.zeros(2), True
        centroid, ok = polygon_centroid_kernel(polygon)
        return POLYGON_CENTROID, np.zeros((0, 2)), centroid, ok
    return POLYGON_NONE, np.zeros((0, 2)), np.zeros(2), True
