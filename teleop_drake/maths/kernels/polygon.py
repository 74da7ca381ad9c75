"""The support polygon and its derived geometry (teleop_drake.maths.polygon, the polygon parts of
teleop_drake.maths.haptics and teleop_drake.maths.command_limits), compiled.

Each kernel follows its reference step for step (the same point order, the same tolerances, the
same tests in the same order), so that it gives the same vertices; where the reference raises, the
kernel returns ``ok = False`` and its caller calls the reference for the error.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: teleop_drake.maths.polygon's tolerances (the same numbers; tests/test_kernels.py holds them equal).
HULL_RELATIVE_TOLERANCE = 1e-12
POLYGON_VERTEX_TOLERANCE_M = 1e-4


@njit(cache=True, inline="always", error_model="numpy")
def _cross(ox, oy, ax, ay, bx, by):
    """polygon._cross: z of (a - o) x (b - o)."""
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@njit(cache=True, error_model="numpy")
def simplify_convex_polygon_kernel(V, tolerance_m):
    """polygon.simplify_convex_polygon: the convex polygon V (n, 2)'s true corners (m, 2)."""
    P = V.copy()
    n = P.shape[0]
    changed = True
    while changed and n > 3:
        changed = False
        for i in range(n):
            p = i - 1 if i > 0 else n - 1
            q = (i + 1) % n
            cx, cy = P[q, 0] - P[p, 0], P[q, 1] - P[p, 1]
            length = math.hypot(cx, cy)
            gap = math.hypot(P[i, 0] - P[p, 0], P[i, 1] - P[p, 1])
            if length > 0.0:
                off_line = abs(_cross(P[p, 0], P[p, 1], P[i, 0], P[i, 1], P[q, 0], P[q, 1])) / length
            else:
                off_line = gap
            if gap <= tolerance_m or off_line <= tolerance_m:
                for k in range(i, n - 1):
                    P[k, 0], P[k, 1] = P[k + 1, 0], P[k + 1, 1]
                n -= 1
                changed = True
                break
    return P[:n].copy()


@njit(cache=True, error_model="numpy")
def polygon_area_kernel(V):
    """polygon.polygon_area: the signed area of V (n, 2) (0 below 3 vertices)."""
    n = V.shape[0]
    if n < 3:
        return 0.0
    total = 0.0
    for i in range(n):
        j = (i + 1) % n
        x, y = V[i, 0] - V[0, 0], V[i, 1] - V[0, 1]
        xn, yn = V[j, 0] - V[0, 0], V[j, 1] - V[0, 1]
        total += x * yn - xn * y
    return 0.5 * total


@njit(cache=True, error_model="numpy")
def _half_chain(U, n, reverse, out):
    """The monotone chain of U[:n] (forward, or backward): its length, the points in out."""
    m = 0
    for s in range(n):
        k = n - 1 - s if reverse else s
        while (
            m >= 2
            and _cross(out[m - 2, 0], out[m - 2, 1], out[m - 1, 0], out[m - 1, 1], U[k, 0], U[k, 1]) <= 0.0
        ):
            m -= 1
        out[m, 0], out[m, 1] = U[k, 0], U[k, 1]
        m += 1
    return m


@njit(cache=True, error_model="numpy")
def convex_hull_kernel(points):
    """polygon.convex_hull_2d of finite points (m, 2), m >= 1: the hull, counter-clockwise, from
    the lexicographically smallest vertex kept (one vertex, or two, for degenerate input)."""
    m = points.shape[0]
    # Sorted by x, then y (np.lexsort's order; equal points are equal, so stability is moot).
    P = points.copy()
    for i in range(1, m):
        x, y = P[i, 0], P[i, 1]
        j = i - 1
        while j >= 0 and (P[j, 0] > x or (P[j, 0] == x and P[j, 1] > y)):
            P[j + 1, 0], P[j + 1, 1] = P[j, 0], P[j, 1]
            j -= 1
        P[j + 1, 0], P[j + 1, 1] = x, y
    x_lo, x_hi, y_lo, y_hi = P[0, 0], P[0, 0], P[0, 1], P[0, 1]
    for i in range(m):
        x_lo, x_hi = min(x_lo, P[i, 0]), max(x_hi, P[i, 0])
        y_lo, y_hi = min(y_lo, P[i, 1]), max(y_hi, P[i, 1])
    extent = max(x_hi - x_lo, y_hi - y_lo)
    tol_dist = math.sqrt(HULL_RELATIVE_TOLERANCE) * extent
    U = np.empty((m, 2))
    U[0, 0], U[0, 1] = P[0, 0], P[0, 1]
    n = 1
    for i in range(1, m):
        if max(abs(P[i, 0] - U[n - 1, 0]), abs(P[i, 1] - U[n - 1, 1])) > 0.0:
            U[n, 0], U[n, 1] = P[i, 0], P[i, 1]
            n += 1
    if n == 1 or extent == 0.0:
        return U[:1].copy()
    lower, upper = np.empty((n, 2)), np.empty((n, 2))
    n_lower = _half_chain(U, n, False, lower)
    n_upper = _half_chain(U, n, True, upper)
    hull = np.empty((n_lower + n_upper - 2, 2))
    hull[: n_lower - 1] = lower[: n_lower - 1]
    hull[n_lower - 1 :] = upper[: n_upper - 1]
    if hull.shape[0] >= 3:
        hull = simplify_convex_polygon_kernel(hull, tol_dist)
    if hull.shape[0] < 3 or abs(polygon_area_kernel(hull)) <= tol_dist * extent:
        ends = np.empty((2, 2))
        ends[0, 0], ends[0, 1] = U[0, 0], U[0, 1]
        ends[1, 0], ends[1, 1] = U[n - 1, 0], U[n - 1, 1]
        return ends
    return hull


@njit(cache=True, error_model="numpy")
def support_polygon_kernel(M_WS, cops, eps):
    """polygon.support_polygon of the feet whose sole poses are M_WS (K, 4, 4) (each foot's x, y
    and yaw, the angle of its x axis in the world's x-y plane, as foot_contacts_from_kinematics),
    their CoP rectangles cops (K, 4: x_min, x_max, y_min, y_max in the sole frame, m) and
    eps = f_min / (m g): (the vertices (N, 2), counter-clockwise, whether every foot's pose was
    finite; else the reference raises)."""
    K = M_WS.shape[0]
    corners = np.empty((K, 4, 2))
    for k in range(K):
        px, py = M_WS[k, 0, 3], M_WS[k, 1, 3]
        yaw = math.atan2(M_WS[k, 1, 0], M_WS[k, 0, 0])
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(yaw)):
            return np.zeros((0, 2)), False
        c, s = math.cos(yaw), math.sin(yaw)
        x_min, x_max, y_min, y_max = cops[k, 0], cops[k, 1], cops[k, 2], cops[k, 3]
        for j in range(4):
            cx = x_min if j == 0 or j == 3 else x_max
            cy = y_min if j < 2 else y_max
            # p_WS + p_SC R_WS^T, as FootContact.cop_corners_W.
            corners[k, j, 0] = px + (cx * c + cy * -s)
            corners[k, j, 1] = py + (cx * s + cy * c)
    candidates = np.empty((0, 2))
    for heavy in range(K):
        w = np.full(K, eps)
        w[heavy] = 1.0 - (K - 1) * eps
        points = w[0] * corners[0]
        for k in range(1, K):
            n = points.shape[0]
            summed = np.empty((4 * n, 2))
            for i in range(n):
                for j in range(4):
                    summed[4 * i + j, 0] = points[i, 0] + w[k] * corners[k, j, 0]
                    summed[4 * i + j, 1] = points[i, 1] + w[k] * corners[k, j, 1]
            points = convex_hull_kernel(summed)
        grown = np.empty((candidates.shape[0] + points.shape[0], 2))
        grown[: candidates.shape[0]] = candidates
        grown[candidates.shape[0] :] = points
        candidates = grown
    return simplify_convex_polygon_kernel(convex_hull_kernel(candidates), POLYGON_VERTEX_TOLERANCE_M), True


@njit(cache=True, error_model="numpy")
def polygon_centroid_kernel(V):
    """polygon.polygon_centroid of V (n >= 3, 2): (the area centroid (2,), whether the area is not
    zero; else the reference raises)."""
    n = V.shape[0]
    ox, oy = V[0, 0], V[0, 1]
    cross_sum, cx, cy = 0.0, 0.0, 0.0
    for i in range(n):
        j = (i + 1) % n
        x, y = V[i, 0] - ox, V[i, 1] - oy
        xn, yn = V[j, 0] - ox, V[j, 1] - oy
        cross = x * yn - xn * y
        cross_sum += cross
        cx += (x + xn) * cross
        cy += (y + yn) * cross
    area = 0.5 * cross_sum
    out = np.empty(2)
    if area == 0.0:
        out[0], out[1] = np.nan, np.nan
        return out, False
    out[0], out[1] = ox + cx / (6.0 * area), oy + cy / (6.0 * area)
    return out, True


@njit(cache=True, error_model="numpy")
def polygon_geometry_kernel(vertices):
    """haptics.polygon_geometry of a support polygon (n >= 3, 2): (outward unit normals (m, 2),
    offsets (m,), centroid-to-edge distances (m,), of its true edges; whether it is a
    counter-clockwise polygon of positive area whose edges all have a length; else the reference
    raises)."""
    V = simplify_convex_polygon_kernel(vertices, POLYGON_VERTEX_TOLERANCE_M)
    m = V.shape[0]
    normals, offsets, distances = np.empty((m, 2)), np.empty(m), np.empty(m)
    if not polygon_area_kernel(V) > 0.0:
        return normals, offsets, distances, False
    for i in range(m):
        j = (i + 1) % m
        dx, dy = V[j, 0] - V[i, 0], V[j, 1] - V[i, 1]
        length = math.sqrt(dx * dx + dy * dy)
        if not length > 0.0:
            return normals, offsets, distances, False
        normals[i, 0], normals[i, 1] = dy / length, -dx / length
        offsets[i] = normals[i, 0] * V[i, 0] + normals[i, 1] * V[i, 1]
    centroid, ok = polygon_centroid_kernel(V)
    if not ok:
        return normals, offsets, distances, False
    for i in range(m):
        distances[i] = offsets[i] - (normals[i, 0] * centroid[0] + normals[i, 1] * centroid[1])
    return normals, offsets, distances, True


@njit(cache=True, error_model="numpy")
def shrink_polygon_kernel(V, margin_m):
    """command_limits.shrink_polygon: (the points of the convex CCW polygon V (n, 2) at least
    margin_m inside every edge, whether anything is left)."""
    n = V.shape[0]
    if n < 3:
        return np.zeros((0, 2)), False
    # Each clip adds at most one vertex: n + n edges' worth of room.
    size = 2 * n + 2
    poly, clipped = np.empty((size, 2)), np.empty((size, 2))
    poly[:n] = V
    count = n
    for e in range(n):
        f = (e + 1) % n
        dx, dy = V[f, 0] - V[e, 0], V[f, 1] - V[e, 1]
        length = math.hypot(dx, dy)
        if not length > 0.0:
            continue
        nx, ny = dy / length, -dx / length
        o = (nx * V[e, 0] + ny * V[e, 1]) - margin_m
        kept = 0
        for i in range(count):
            j = (i + 1) % count
            px, py, qx, qy = poly[i, 0], poly[i, 1], poly[j, 0], poly[j, 1]
            sp, sq = nx * px + ny * py - o, nx * qx + ny * qy - o
            if kept + 2 > size:
                return np.zeros((0, 2)), False  # not convex: more than one vertex a clip (the reference then)
            if sp <= 0.0:
                clipped[kept, 0], clipped[kept, 1] = px, py
                kept += 1
            if (sp < 0.0 < sq) or (sq < 0.0 < sp):
                t = sp / (sp - sq)
                clipped[kept, 0], clipped[kept, 1] = px + t * (qx - px), py + t * (qy - py)
                kept += 1
        poly, clipped = clipped, poly
        count = kept
        if count < 3:
            return np.zeros((0, 2)), False
    out = poly[:count].copy()
    total = 0.0
    for i in range(count):
        j = (i + 1) % count
        total += (out[i, 0] - out[0, 0]) * (out[j, 1] - out[0, 1]) - (out[j, 0] - out[0, 0]) * (
            out[i, 1] - out[0, 1]
        )
    if 0.5 * total <= 0.0:
        return np.zeros((0, 2)), False
    return out, True
