"""The static support polygon of a humanoid standing with K flat feet on flat ground.

Each foot k is in flat contact; its sole frame S_k has a planar pose in the world
frame W (position p_WSk = (x_k, y_k) in m, yaw_k in rad), and its centre of
pressure (CoP) may lie anywhere in a rectangle given in S_k as
(x_min, x_max, y_min, y_max) in m.

Static equilibrium with total weight m g (N) and a minimum normal force f_min (N)
on every foot: the ground projection p_WC of the centre of mass satisfies

    m g p_WC = sum_k f_k p_WPk,   p_WPk in rectangle k,   f_k >= f_min,   sum_k f_k = m g.

The set of feasible p_WC is a convex polygon, the projection of the polyhedron in
the variables (f_k, y_k = f_k p_WPk). With weights w_k = f_k / (m g) it is the
union over the weight simplex {w_k >= eps = f_min / (m g), sum_k w_k = 1} of the
Minkowski sums sum_k w_k S_k; since it is convex and piecewise linear in w, it is
the convex hull over the simplex's K vertices (one foot takes 1 - (K - 1) eps,
the others eps) of those Minkowski sums. With f_min = 0 it is the convex hull of
the union of the rectangles. On flat ground friction does not shrink it (a static
stance needs no tangential force).

Pure numpy; all lengths in metres, forces in newtons.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from teleop_drake.common.errors import UserError
from teleop_drake.common.memo import memoize_on_values

# Relative tolerance (on the squared extent of the point set) below which a turn
# in the convex hull counts as collinear, and below which two points coincide.
_HULL_RELATIVE_TOLERANCE = 1e-12

#: A polygon's vertex closer than this (m) to the line through its two neighbours, or to
#: the vertex before it, is not a corner (:func:`simplify_convex_polygon`). 0.1 mm: far
#: below what the contact model resolves (a foot yawed by 1e-4 rad moves its sole's
#: corners by 1e-5 m), far above round-off.
POLYGON_VERTEX_TOLERANCE_M = 1e-4


@dataclass
class FootContact:
    """One foot in flat contact with the ground, and where its CoP may be.

    Attributes:
        x_m, y_m: position p_WS of the sole frame S's origin in the world, m.
        yaw_rad: rotation of S about the world z axis, rad.
        cop_x_min_m, cop_x_max_m, cop_y_min_m, cop_y_max_m: the CoP rectangle,
            expressed in the sole frame S, m.
    """

    x_m: float
    y_m: float
    yaw_rad: float
    cop_x_min_m: float
    cop_x_max_m: float
    cop_y_min_m: float
    cop_y_max_m: float

    def p_WS(self) -> np.ndarray:
        """Position (2,) of the sole frame's origin in the world, m."""
        return np.array([self.x_m, self.y_m], dtype=float)

    def R_WS(self) -> np.ndarray:
        """Planar rotation (2, 2) from the sole frame S to the world W."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, -s], [s, c]])

    def cop_corners_S(self) -> np.ndarray:
        """Corners (4, 2) of the CoP rectangle in the sole frame, m, counter-clockwise."""
        return np.array(
            [
                [self.cop_x_min_m, self.cop_y_min_m],
                [self.cop_x_max_m, self.cop_y_min_m],
                [self.cop_x_max_m, self.cop_y_max_m],
                [self.cop_x_min_m, self.cop_y_max_m],
            ],
            dtype=float,
        )

    def cop_corners_W(self) -> np.ndarray:
        """Corners (4, 2) of the CoP rectangle in the world, m, counter-clockwise.

        p_WC = p_WS + R_WS p_SC for each corner C; a rotation keeps the order
        counter-clockwise. In floats, each product written out (the compiled twin,
        teleop_drake.maths.kernels.support_polygon_kernel, does the same operations, so that both
        find the same lexicographically first vertex where two corners tie but for round-off).
        """
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        x, y = float(self.x_m), float(self.y_m)
        return np.array(
            [[x + (cx * c + cy * -s), y + (cx * s + cy * c)] for cx, cy in self.cop_corners_S().tolist()]
        )


def validate_foot_contact(foot: FootContact, field_prefix: str) -> None:
    """Raise UserError if a field of ``foot`` is non-finite or its CoP rectangle has no area.

    Args:
        foot: the foot contact to check.
        field_prefix: how the caller names this foot (e.g. ``"feet[0]"``); the
            message names ``{field_prefix}.{field}`` and the offending value.
    """
    for field in fields(foot):
        value = getattr(foot, field.name)
        try:
            finite = math.isfinite(float(value))
        except (TypeError, ValueError):
            finite = False
        if not finite:
            raise UserError(f"{field_prefix}.{field.name} = {value!r} must be a finite number")
    for axis in ("x", "y"):
        lo_name, hi_name = f"cop_{axis}_min_m", f"cop_{axis}_max_m"
        lo, hi = getattr(foot, lo_name), getattr(foot, hi_name)
        if not hi > lo:
            raise UserError(
                f"{field_prefix}.{hi_name} = {hi!r} must be greater than "
                f"{field_prefix}.{lo_name} = {lo!r} (the CoP rectangle needs positive area)"
            )


def support_polygon(feet: Sequence[FootContact], f_min_N: float, weight_N: float) -> np.ndarray:
    """Vertices (N, 2) of the static support polygon in the world, m, counter-clockwise.

    The polygon is the set of CoM ground projections p_WC for which the weight
    ``weight_N`` (m g, N) can be shared among the feet with each foot's normal
    force at least ``f_min_N`` (N) and each foot's CoP in its rectangle. The
    vertices have no repeats and no collinear points.

    Raises:
        UserError: no feet, a bad foot (see :func:`validate_foot_contact`),
            f_min_N < 0, weight_N <= 0, or K * f_min_N > weight_N (infeasible).
    """
    feet = list(feet)
    if not feet:
        raise UserError("feet: at least one foot contact is required (got none)")
    for k, foot in enumerate(feet):
        validate_foot_contact(foot, f"feet[{k}]")
    if not (math.isfinite(weight_N) and weight_N > 0.0):
        raise UserError(f"weight_N = {weight_N!r} must be a finite number > 0 N")
    if not (math.isfinite(f_min_N) and f_min_N >= 0.0):
        raise UserError(f"f_min_N = {f_min_N!r} must be a finite number >= 0 N")
    K = len(feet)
    if K * f_min_N > weight_N:
        raise UserError(
            f"f_min_N = {f_min_N!r} N is infeasible: {K} feet x f_min_N = {K * f_min_N!r} N "
            f"exceeds weight_N = {weight_N!r} N (f_min_N must be <= weight_N / {K} = {weight_N / K!r} N)"
        )
    eps = f_min_N / weight_N
    corners_W = [foot.cop_corners_W() for foot in feet]
    candidate_points = []
    for heavy in range(K):
        w = np.full(K, eps)
        w[heavy] = 1.0 - (K - 1) * eps
        # Minkowski sum sum_k w_k S_k, accumulated foot by foot; the hull of
        # (hull(A) + B) is the hull of (A + B), so the point set stays small.
        points = w[0] * corners_W[0]
        for k in range(1, K):
            summed = points[:, np.newaxis, :] + w[k] * corners_W[k][np.newaxis, :, :]
            points = convex_hull_2d(summed.reshape(-1, 2))
        candidate_points.append(points)
    return simplify_convex_polygon(convex_hull_2d(np.vstack(candidate_points)))


def simplify_convex_polygon(
    vertices: np.ndarray, tolerance_m: float = POLYGON_VERTEX_TOLERANCE_M
) -> np.ndarray:
    """The convex CCW polygon's true corners (M, 2): its edges, whatever its tessellation.

    Drops every vertex within ``tolerance_m`` of the vertex before it (duplicates) or of
    the line through its two neighbours (collinear and near-collinear points, as a foot
    yawed by a fraction of a milliradian leaves), repeatedly, so that the polygon has one
    vertex per corner and one edge per side. The tolerance is a distance, so the result does
    not depend on how far the polygon is from the origin or how large it is. Never drops
    below 3 vertices. The first remaining vertex keeps its place in the order.
    """
    V = [np.asarray(v, dtype=float) for v in np.asarray(vertices, dtype=float).reshape(-1, 2)]
    changed = True
    while changed and len(V) > 3:
        changed = False
        for i in range(len(V)):
            prev, here, nxt = V[i - 1], V[i], V[(i + 1) % len(V)]
            chord = nxt - prev
            length = math.hypot(chord[0], chord[1])
            gap = math.hypot(here[0] - prev[0], here[1] - prev[1])
            # Distance from `here` to the chord's line, either side (a clockwise polygon keeps
            # its corners, and is refused by whoever needs counter-clockwise).
            off_line = abs(_cross(prev, here, nxt)) / length if length > 0.0 else gap
            if gap <= tolerance_m or off_line <= tolerance_m:
                del V[i]
                changed = True
                break
    return np.array(V)


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """z component of (a - o) x (b - o); positive for a counter-clockwise turn."""
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Convex hull (N, 2) of 2-D points (Andrew's monotone chain), counter-clockwise.

    The chain uses the exact sign of each turn, so no extreme point is ever dropped; then
    repeated and collinear vertices, to a distance of 1e-6 of the set's extent, are merged
    (:func:`simplify_convex_polygon`). The first vertex is the lexicographically smallest
    (x, then y) of those kept. Degenerate input returns one vertex (all points coincide)
    or two (all points collinear).

    Args:
        points: (M, 2) array-like, M >= 1, in any length unit.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    if P.shape[0] == 0:
        raise ValueError("convex_hull_2d needs at least one point")
    if not np.all(np.isfinite(P)):
        raise ValueError("convex_hull_2d needs finite points")
    order = np.lexsort((P[:, 1], P[:, 0]))
    P = P[order]
    extent = float(np.max(np.ptp(P, axis=0)))
    tol_dist = math.sqrt(_HULL_RELATIVE_TOLERANCE) * extent
    unique = [P[0]]
    for p in P[1:]:
        if np.max(np.abs(p - unique[-1])) > 0.0:
            unique.append(p)
    if len(unique) == 1 or extent == 0.0:
        return unique[0][np.newaxis, :].copy()

    def half_chain(seq: Sequence[np.ndarray]) -> list[np.ndarray]:
        chain: list[np.ndarray] = []
        for p in seq:
            while len(chain) >= 2 and _cross(chain[-2], chain[-1], p) <= 0.0:
                chain.pop()
            chain.append(p)
        return chain

    lower = half_chain(unique)
    upper = half_chain(unique[::-1])
    hull = lower[:-1] + upper[:-1]
    if len(hull) >= 3:
        hull = list(simplify_convex_polygon(np.array(hull), tol_dist))
    if len(hull) < 3 or abs(polygon_area(np.array(hull))) <= tol_dist * extent:
        # Collinear input: the two extreme points.
        return np.array([unique[0], unique[-1]])
    return np.array(hull)


def polygon_edges(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-plane form of a convex counter-clockwise polygon.

    Edge i runs from vertex i to vertex i + 1 (cyclically); its outward unit
    normal n_i is the edge direction turned by -90 degrees.

    Returns:
        (normals (N, 2), offsets (N,)) such that a point p is inside exactly when
        normals @ p <= offsets; offsets are in the vertices' length unit. Both read-only:
        they are memoised on the vertices (teleop_drake.common.memo).
    """
    return _polygon_edges(np.asarray(vertices, dtype=float).reshape(-1, 2))


@memoize_on_values()
def _polygon_edges(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if V.shape[0] < 3:
        raise ValueError(f"polygon_edges needs at least 3 vertices (got {V.shape[0]})")
    d = np.roll(V, -1, axis=0) - V
    lengths = np.linalg.norm(d, axis=1)
    if np.any(lengths <= 0.0):
        raise ValueError("polygon_edges: repeated consecutive vertices")
    normals = np.column_stack([d[:, 1], -d[:, 0]]) / lengths[:, np.newaxis]
    offsets = np.einsum("ij,ij->i", normals, V)
    return normals, offsets


def signed_distance_to_edges(vertices: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distance (N,) from point p to each edge's line of a convex CCW polygon, positive inside.

    The minimum over the edges is the distance to the boundary when p is inside
    (positive), and a lower bound on minus the distance to the polygon when p is
    outside (negative).
    """
    normals, offsets = polygon_edges(vertices)
    return offsets - normals @ np.asarray(p, dtype=float).reshape(2)


def polygon_centroid(vertices: np.ndarray) -> np.ndarray:
    """Area centroid (2,) of a simple polygon given by its vertices in order (shoelace formula).
    Read-only: memoised on the vertices."""
    return _polygon_centroid(np.asarray(vertices, dtype=float).reshape(-1, 2))


@memoize_on_values()
def _polygon_centroid(V: np.ndarray) -> np.ndarray:
    if V.shape[0] < 3:
        raise ValueError(f"polygon_centroid needs at least 3 vertices (got {V.shape[0]})")
    # Shift to the first vertex for accuracy far from the origin.
    origin = V[0]
    X = V - origin
    Xn = np.roll(X, -1, axis=0)
    cross = X[:, 0] * Xn[:, 1] - Xn[:, 0] * X[:, 1]
    area = 0.5 * float(np.sum(cross))
    if area == 0.0:
        raise ValueError("polygon_centroid: the polygon has zero area")
    centroid = np.sum((X + Xn) * cross[:, np.newaxis], axis=0) / (6.0 * area)
    return origin + centroid


def polygon_area(vertices: np.ndarray) -> float:
    """Signed area of a polygon given by its vertices in order (positive when counter-clockwise)."""
    V = np.asarray(vertices, dtype=float).reshape(-1, 2)
    if V.shape[0] < 3:
        return 0.0
    X = V - V[0]
    Xn = np.roll(X, -1, axis=0)
    return 0.5 * float(np.sum(X[:, 0] * Xn[:, 1] - Xn[:, 0] * X[:, 1]))


def is_inside(vertices: np.ndarray, p: np.ndarray, margin: float = 0.0) -> bool:
    """Whether p is inside the convex CCW polygon by at least ``margin`` from every edge line.

    A positive margin demands p be that far inside; a negative one admits points
    up to that far outside each edge's line. Units are the vertices' (m here).
    """
    return bool(np.all(signed_distance_to_edges(vertices, p) >= margin))
